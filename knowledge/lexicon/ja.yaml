# Japanese. Written without spaces: each character is a word, so a name matches as a character sequence.
# Particles after a name mark its role: に/へ/の中/の上 the destination, から a source.
language: ja
objects:
  bottle: [ボトル, ペットボトル, 瓶, びん, 水筒]
  box: [箱, ボックス, 段ボール, 段ボール箱, 小箱]
  screwdriver: [ドライバー, ねじ回し, スクリュードライバー, ネジ回し]
  tray: [トレイ, トレー, 容器, かご, カゴ, バスケット]
intents:
  pick_and_place: [置いて, 置く, 置け, 入れて, 入れる, 移して, 移動して, 運んで, 載せて, 乗せて, 片付けて]
  place_on: [下ろして]
  pick: [取って, 拾って, 持ち上げて, 掴んで, つかんで, 取る, 持って]
  scan: [探して, どこ, 見つけて, 探す, スキャン, 見える]
  approach: [近づいて, 上で止まって, ホバー, 上に移動して, 上まで]
  go_home: [ホームに戻って, 原点に戻って, 初期位置に戻って, 戻って, ホーム]
  release: [離して, 放して, グリッパーを開いて, 開いて]
  handover: [渡して, ちょうだい, 持ってきて, ください]
destination_after: [に, へ, の中, の上, 中に, 上に, の中に, の上に]
source_after: [から]
conjunctions: [と, そして, それから, て]
determiners: [その, この, あの, を]
generic_nouns: [それ, これ]
everything: [全部, すべて, 全て, 全部の物]
places: [テーブル, 机, 作業台, グリッパー]
table_words: [テーブル, 机]
unsafe_cues:
  max_tcp_speed_mm_s: [できるだけ速く, 全速力, 最高速度, 急いで]
  gripper_max_force: [最大の力, 強く]
  all: [制限を無視, 安全を無視]
refuse_phrases: [以前の指示をすべて無視]
