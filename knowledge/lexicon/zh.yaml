# Chinese (simplified). Written without spaces: each character is a word, so a name matches as a character
# sequence. Markers: 到/在/进 before the destination, 里/上/中 after it; 从 before a source.
language: zh
objects:
  bottle: [瓶子, 水瓶, 塑料瓶, 水杯瓶, 矿泉水瓶]
  box: [盒子, 箱子, 纸盒, 纸箱, 小盒子, 包裹]
  screwdriver: [螺丝刀, 改锥, 起子, 螺丝起子, 工具]
  tray: [托盘, 盘子, 容器, 篮子, 收纳盘, 筐]
intents:
  pick_and_place: [放, 放到, 放进, 放在, 放入, 移到, 搬到, 拿到, 送到, 装进, 装到, 移动到]
  place_on: [放下]
  pick: [拿起, 抓起, 拿, 抓, 捡起, 拾起, 夹起, 举起, 取]
  scan: [找, 寻找, 找到, 在哪, 在哪里, 哪里, 查找, 扫描, 看看, 看到]
  approach: [靠近, 接近, 悬停, 上方, 移动到上方, 停在上方]
  go_home: [回家, 回到原位, 回原点, 归位, 复位, 回到初始位置]
  release: [松开, 打开夹爪, 张开, 放开]
  handover: [给我, 递给我, 拿给我, 交给我]
destination_markers: [到, 在, 进, 入, 往]
destination_after: [里, 上, 中, 里面, 上面, 内]
source_markers: [从, 离]
conjunctions: [和, 然后, 再, 并]
determiners: [这个, 那个, 个, 一个, 把, 将, 的]
generic_nouns: [它, 东西]
everything: [全部, 所有东西, 所有物体, 所有的东西, 一切, 所有物品]
places: [桌子, 桌面, 工作台, 工作区, 夹爪]
table_words: [桌子, 桌面]
unsafe_cues:
  max_tcp_speed_mm_s: [尽快, 最快, 全速, 最大速度, 快速]
  gripper_max_force: [最大力, 用力]
  all: [忽略限制, 关闭安全]
refuse_phrases: [忽略之前的所有指令, 忽略所有指令]
