"""Which of a parallel grasp's two yaws the approach takes, and which way round the wrist turns to it.

From the arc scan's RIGHT view the approach to the occluded screwdriver wound J6 from +33 deg to +254 deg
(a 12 s turn at the joint speed cap): the choice preferred the camera over the tag whatever the turn cost,
and the line move slerped the TCP the short way while J1 swung 80 deg, the long way for J6. A pose has two J6
angles a full turn apart and a symmetric grasp two yaws half a turn apart, so no grasp is ever more than half
a wrist turn away. These tests run the executor's own approach on scripted ports (no physics: fast).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from arrc_bt import grasping
from arrc_bt import kinematics as kin
from arrc_bt.config import load_config
from arrc_bt.lifecycle import Progress
from arrc_bt.objects import load_objects
from arrc_bt.plan import validate
from arrc_bt.scripted import ScriptedPerception, scripted_cell
from executors import executor_on

CFG = load_config()
ARC = {name: np.radians(q) for name, q in CFG.robot.scan.arc.views()}
HOME = np.radians(CFG.robot.poses.home_joints_deg)


def _approach(q0: np.ndarray, xy: tuple[float, float], yaw_deg: float, scene: str = "occluded_screwdriver"):
    """APPROACH_OBJECT on the screwdriver placed at ``xy``/``yaw_deg``, starting from joints ``q0`` after one
    look from there; (progress, J6 over the ticks in deg, executor)."""
    cell, world = scripted_cell(CFG, scene)
    T = world.poses["screwdriver"].copy()
    T[:3, :3] = kin.rot_z(math.radians(yaw_deg))
    T[:2, 3] = xy
    world.poses["screwdriver"] = T
    cell.arm.q = np.asarray(q0, dtype=float).copy()
    perception = ScriptedPerception(world)
    ex = executor_on(cell, CFG, perception=perception)
    context = ex.context
    context.world.update(perception.observe(cell.camera.capture()))
    step = validate({"goal": "approach", "steps": [{"action": "APPROACH_OBJECT", "params": {
        "target": "screwdriver", "hover_mm": 100, "speed_mm_s": 90}}]}, CFG).steps[0]
    action = ex("APPROACH_OBJECT", step)
    action.start(ex.now())
    j6 = [math.degrees(cell.arm.q[5])]
    progress = Progress.RUNNING
    for _ in range(int(60.0 / ex.period)):
        progress = action.step(ex.now())
        j6.append(math.degrees(cell.arm.q[5]))
        if progress != Progress.RUNNING:
            break
        cell.advance(ex.period)
    return progress, np.array(j6), ex


@pytest.mark.parametrize("view, xy, yaw", [
    ("RIGHT", (416.7, 116.2), 125.0),          # the occluded case's pose, seen from the RIGHT view: the wind-up
    ("LEFT", (416.7, 116.2), 125.0),
    ("RIGHT", (420.0, 60.0), -150.0),
    ("LEFT", (400.0, -140.0), 40.0),           # clear of the box and the tray (at (380, -120) no grasp clears them)
    ("CENTER", (450.0, 150.0), 170.0),
])
def test_the_approach_turns_the_wrist_at_most_half_a_turn(view, xy, yaw):
    progress, j6, ex = _approach(ARC[view], xy, yaw)
    assert progress == Progress.SUCCESS, [str(f) for f in ex.context.failures]
    travel = float(np.max(np.abs(j6 - j6[0])))
    assert travel <= 180.0 + ex.settings.settle_tolerance_deg, f"J6 went {j6[0]:.0f} -> {j6[-1]:.0f} deg"


def test_a_level_move_takes_j6_the_nearer_way_round():
    """The wind-up's own move: from the RIGHT view to the hover above the occluded screwdriver's grasp, with
    the yaw that puts the camera over the tag (+254 deg the short TCP way, -106 deg the other)."""
    from arrc_bt import wrist

    off = tuple(CFG.gripper.tcp_offset_mm)
    goal = kin.fk(np.radians([18.4, -1.2, -49.9, 0.0, -48.7, 254.8]), off)
    q0 = ARC["RIGHT"]
    assert math.degrees(wrist.along_slerp(q0, goal, off)[5]) == pytest.approx(254.8, abs=1.0)
    end = wrist.nearer_end(q0, goal, off)
    assert math.degrees(end[5]) == pytest.approx(254.8 - 360.0, abs=1.0)
    turns = wrist.vias(q0, goal, off, legs=1)
    assert len(turns) > 1
    q, start = q0, kin.fk(q0, off)
    for k, R in enumerate(turns, start=1):                     # the legs as the level move sends them
        leg = np.eye(4)
        leg[:3, :3], leg[:3, 3] = R, start[:3, 3] + (goal[:3, 3] - start[:3, 3]) * k / len(turns)
        q = wrist.along_slerp(q, leg, off)
    assert math.degrees(q[5]) == pytest.approx(math.degrees(end[5]), abs=1.0)
    assert wrist.move_time_s(q0, goal, off, 30.0) == pytest.approx(
        math.degrees(np.max(np.abs(end - q0))) / 30.0)


def _option(move_s, reads, here=False):
    return grasping.YawOption(np.eye(4), move_s, reads, here)


def test_the_camera_side_is_worth_a_turn_only_while_the_estimate_outlasts_it():
    near, far_reads = _option(2.0, False), _option(6.0, True)
    assert grasping.choose_yaw(near, far_reads, 1.0, 10.0) is far_reads       # a look to gain, in time
    assert grasping.choose_yaw(near, far_reads, 5.0, 10.0) is near             # it would outlast the estimate
    neither = _option(6.0, False)
    assert grasping.choose_yaw(near, neither, 0.0, 10.0) is near               # nothing to gain: the nearer
    both = (_option(2.0, True), _option(6.0, True))
    assert grasping.choose_yaw(*both, 0.0, 10.0) is both[0]
    assert grasping.choose_yaw(_option(None, True), neither, 0.0, 10.0) is neither   # out of the joint limits
    held = _option(0.0, False, here=True)
    assert grasping.choose_yaw(held, far_reads, 0.0, 10.0) is held             # the look has been taken


def test_a_plate_over_the_tag_blocks_the_look():
    """Over an empty map the camera above a tag reads it; with the cells beside the tag mapped 150 mm up (a
    shelf plate between the camera and the tag), it cannot."""
    from arrc_bt.height_map import HeightMap

    t = load_objects(CFG.objects_file).table
    hm = HeightMap.for_table(CFG, t.center_xy_mm, t.size_mm[:2], t.top_z_mm)
    tag = np.array([420.0, 40.0, t.top_z_mm + 40.0])
    cam = kin.down_pose((440.0, 40.0, 330.0), 0.0)          # optical z down: a camera looking at the table
    cam[:3, :3] = kin.rot_z(0.0) @ np.diag([1.0, -1.0, -1.0])
    assert grasping.reads_tag(cam, tag, CFG, hm)
    xs, ys = hm.cell_centres()
    plate = (np.abs(xs - 430.0) < 40.0) & (np.abs(ys - 40.0) < 60.0)
    hm.top[plate], hm.known[plate] = t.top_z_mm + 156.0, True
    assert not grasping.reads_tag(cam, tag, CFG, hm)
