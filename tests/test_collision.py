"""The swept-volume check and the height map without the twin: the held object is part of what moves, a move may
leave a contact but not press into it, one flying pixel cannot raise the map, and the gripper's sizes have one
source."""

from __future__ import annotations

import re

import numpy as np
import pytest
import yaml

from arrc_bt import kinematics as kin
from arrc_bt.config import ConfigError, load_config
from arrc_bt.height_map import HeightMap
from arrc_bt.manipulation import manipulation
from arrc_bt.objects import load_objects
from arrc_bt.ports import Frame, Intrinsics
from arrc_bt.safety import Refusal, gate_linear
from arrc_bt.safety.collision import Obstacles, ToolModel, check_swept, first_contact

CFG = load_config()
LIB = load_objects(CFG.objects_file)
OFFSET = tuple(CFG.gripper.tcp_offset_mm)
TABLE_Z = LIB.table.top_z_mm
SETTINGS = manipulation(CFG).collision


def _world(height_map: HeightMap | None = None) -> Obstacles:
    (cx, cy), (sx, sy) = LIB.table.center_xy_mm, LIB.table.size_mm[:2]
    return Obstacles(TABLE_Z, ((cx - sx / 2, cy - sy / 2), (cx + sx / 2, cy + sy / 2)), SETTINGS,
                     height_map=height_map)


def _line(a: tuple[float, float, float], b: tuple[float, float, float]):
    q = kin.ik(kin.down_pose(a, 0.0), np.radians(CFG.robot.poses.home_joints_deg), OFFSET).q
    return gate_linear(q, kin.down_pose(b, 0.0), CFG, 80.0, OFFSET)


def _place(world: Obstacles, label: str, xyz: tuple[float, float, float], yaw_deg: float = 0.0) -> None:
    T = kin.pose(xyz, (0.0, 0.0, yaw_deg))
    world.add_object(label, LIB[label], T)


def test_the_held_object_is_part_of_the_swept_volume():
    """A box carried level past the cube at a height the empty gripper clears: only the load hits it, and the
    refusal names the held object and the cube."""
    world = _world()
    _place(world, "cube", (450.0, 0.0, TABLE_Z))                     # top at 85 mm
    traj = _line((450.0, -150.0, 130.0), (450.0, 150.0, 130.0))      # finger tips at 116 mm: clear
    empty = ToolModel.build(CFG, 60.0)
    check_swept(traj, OFFSET, empty, world)
    in_tcp = kin.pose((0.0, 0.0, 60.0), (180.0, 0.0, 0.0))           # upright, its bottom 60 mm below the TCP (70 mm)
    loaded = ToolModel.build(CFG, 50.0, ("box", LIB["box"], in_tcp))
    with pytest.raises(Refusal) as refused:
        check_swept(traj, OFFSET, loaded, world)
    assert "held box" in str(refused.value) and "the cube" in str(refused.value), refused.value
    assert refused.value.limit == "collision"


def test_a_move_may_leave_a_contact_it_starts_in_but_not_press_deeper():
    """Fingers round a can the gripper just let go of (the pads 1 mm off its sides): rising is allowed; the same
    fingers coming down onto it from above, or pushed sideways into it, are refused."""
    world = _world()
    _place(world, "can", (450.0, 0.0, TABLE_Z))                      # 66 mm wide, top at 155 mm
    tool = ToolModel.build(CFG, 68.0)

    def contact(a: tuple[float, float, float], b: tuple[float, float, float]):
        traj = _line(a, b)
        return first_contact([traj.joints_at(t) for t in np.linspace(0, traj.duration, 30)], OFFSET, tool, world)

    assert contact((450.0, 0.0, 120.0), (450.0, 0.0, 260.0)) is None
    side = contact((450.0, 0.0, 120.0), (450.0, 20.0, 120.0))
    assert side is not None and side.obstacle == "the can" and side.depth_mm > 5
    assert re.search(r"the move to \(450, 20, 120\) mm would put the \w+ finger \d+ mm into the can", side.text()), \
        side.text()
    assert contact((450.0, 30.0, 220.0), (450.0, 30.0, 150.0)) is not None


def _frame_down(tops: dict[tuple[int, int], float], camera_z: float = 600.0, spike: tuple[int, int] | None = None
                ) -> tuple[Frame, np.ndarray]:
    """A synthetic depth frame from a camera looking straight down at (450, 0): the table, boxes whose top
    heights are given per pixel block, and optionally one flying pixel."""
    intr = Intrinsics(320, 240, 600.0, 600.0, 159.5, 119.5)
    T = np.eye(4)
    T[:3, :3] = kin.rot_x(np.pi)                                     # optical z down, x along base x, y along -y
    T[:3, 3] = (450.0, 0.0, camera_z)
    z = np.full((intr.height, intr.width), camera_z - TABLE_Z)
    for (v0, u0), top in tops.items():
        z[v0:v0 + 40, u0:u0 + 40] = camera_z - top
    if spike is not None:
        z[spike] = 50.0                                              # a pixel 550 mm above the table
    return Frame(np.zeros((intr.height, intr.width, 3), np.uint8), (z / 1000.0).astype(np.float32), intr, 0.0), T


def test_the_map_takes_a_cells_nth_highest_point_keeps_unknown_apart_and_lets_a_new_scan_replace_an_old_one(tmp_path):
    hm = HeightMap.for_table(CFG, LIB.table.center_xy_mm, LIB.table.size_mm[:2], TABLE_Z)
    frame, T = _frame_down({(100, 140): 130.0}, spike=(30, 30))
    hm.begin_scan()
    hm.add_frame(frame, T, np.eye(4))
    # pixel (v, u) = (120, 160) looks at (450, 0); the block at rows 100-139, cols 140-179 covers it
    assert hm.height_at((450.0, 0.0)) == pytest.approx(130.0, abs=0.5)
    assert hm.height_at((450.0, 80.0)) == pytest.approx(TABLE_Z)       # seen: free
    spike_xy = (450.0 + (30 - 159.5) / 600.0 * 550.0, -(30 - 119.5) / 600.0 * 550.0)
    assert hm.height_at(spike_xy) == pytest.approx(TABLE_Z)            # one flying pixel: not an obstacle
    assert hm.height_at((200.0, -280.0)) is None                        # never seen: unknown, not free
    assert len(hm.occupied()) > 0 and np.all(np.abs(hm.occupied()[:, 2] - 130.0) < 0.5)
    hm.add_frame(*_frame_down({})[:2], np.eye(4))                      # same scan: the highest view stays
    assert hm.height_at((450.0, 0.0)) == pytest.approx(130.0, abs=0.5)
    npz, png = hm.save(tmp_path)                                       # what the record keeps
    saved = np.load(npz)
    assert np.array_equal(saved["known"], hm.known) and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert hm.summary()["tallest_mm"]["top_z"] == pytest.approx(130.0, abs=0.5)
    hm.begin_scan()
    hm.add_frame(*_frame_down({})[:2], np.eye(4))                      # a later scan: the box was taken away
    assert hm.height_at((450.0, 0.0)) == pytest.approx(TABLE_Z)


def test_cells_a_tagged_object_explains_are_not_map_obstacles_but_something_on_top_of_it_is():
    """The map sees a tray and, in it, something 60 mm tall: the tray's own cells are the tray (its parts are
    checked as solids), the thing in it is an obstacle only the map knows."""
    hm = HeightMap.for_table(CFG, LIB.table.center_xy_mm, LIB.table.size_mm[:2], TABLE_Z)
    hm.top[:] = TABLE_Z
    hm.known[:] = True
    tray = hm.box_mask((450.0, 0.0), (135.0, 90.0))
    hm.top[tray] = TABLE_Z + 6.0
    hm.top[hm.box_mask((450.0, 0.0), (20.0, 20.0))] = TABLE_Z + 60.0
    world = _world(hm)
    _place(world, "tray", (450.0, 0.0, TABLE_Z))
    grid = world.obstacle_grid()
    assert np.isfinite(grid).sum() == hm.box_mask((450.0, 0.0), (20.0, 20.0)).sum()
    assert world.clear_top(np.array([[450.0, -200.0], [450.0, 200.0]]), 50.0) == pytest.approx(TABLE_Z + 60.0)


def test_the_gripper_sizes_have_one_source_the_twin_and_the_check_read(tmp_path):
    """``gripper_config.yaml geometry`` builds the twin's finger and body boxes; the old copy in
    manipulation.yaml is refused naming where the sizes live now."""
    from arrc_bt.sim.robot import urdf_text

    g = CFG.gripper
    text = urdf_text(g.tcp_offset_mm, g.stroke_mm, 100.0, 40.0, g.geometry, g.finger_below_tcp_mm)
    body = " ".join(f"{v / 1000:.9g}" for v in g.geometry.body_size_mm)
    assert f'<box size="{body}"/>' in text
    pad = f"{g.geometry.pad_width_mm / 1000:.9g} {g.geometry.pad_thickness_mm / 1000:.9g}"
    assert f'<box size="{pad}' in text
    import shutil

    root = tmp_path / "config"
    shutil.copytree(CFG.root, root)
    data = yaml.safe_load((root / "manipulation.yaml").read_text())
    data["fingers"] = {"pad_width_mm": 24.0, "plate_thickness_mm": 8.0, "pad_thickness_mm": 4.0,
                       "body_size_mm": [70.0, 130.0, 85.0], "camera_size_mm": [30.0, 95.0, 30.0]}
    (root / "manipulation.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"gripper_config\.yaml"):
        manipulation(load_config(root))


def test_a_descent_whose_finger_meets_a_neighbour_is_told_apart_from_the_turned_one_that_clears():
    """A low neighbour (a cube, top at 85 mm) 42 mm beside the grasp point along y: jaws opened to 70 mm across y put
    a finger into it; the same descent turned a quarter (jaws across x) clears it (what the grasp choice asks of
    each candidate)."""
    from arrc_bt.safety.collision import tool_contact

    world = _world()
    _place(world, "cube", (450.0, 64.0, TABLE_Z))
    tool = ToolModel.build(CFG, 70.0)

    def descent(yaw: float) -> np.ndarray:
        return np.array([kin.down_pose((450.0, 0.0, z), yaw) for z in np.linspace(160.0, 62.0, 14)])

    hit = tool_contact(descent(0.0), tool, world)
    assert hit is not None and "finger" in hit.part and hit.obstacle == "the cube" and hit.depth_mm > 3
    assert tool_contact(descent(90.0), tool, world) is None
