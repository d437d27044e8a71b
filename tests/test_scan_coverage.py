"""Scans that find what the task needs from anywhere: legs within the single-move limit, a coverage map of the
reachable table that says what was seen, and a search that goes on for everything the plan needs."""

from __future__ import annotations

import numpy as np
import pytest

from arrc_bt import kinematics as kin
from arrc_bt.actions.scan_area import joint_legs, needed_labels, sweep_order
from arrc_bt.config import load_config
from arrc_bt.coverage import CoverageMap
from arrc_bt.objects import load_objects
from arrc_bt.perception import hand_eye_matrix
from arrc_bt.plan import validate

CONFIG = load_config()
TABLE = load_objects(CONFIG.objects_file).table
OFFSET = tuple(CONFIG.gripper.tcp_offset_mm)
LIMIT = CONFIG.robot.executor.single_move_leg_factor * CONFIG.limits.max_single_move_mm


def _map(*heights: float) -> CoverageMap:
    return CoverageMap.for_table(CONFIG, tuple(TABLE.center_xy_mm), tuple(TABLE.size_mm[:2]),
                                 heights or (TABLE.top_z_mm,))


def _camera(tcp: np.ndarray) -> np.ndarray:
    T_flange_tcp = np.eye(4)
    T_flange_tcp[:3, 3] = OFFSET
    return tcp @ np.linalg.inv(T_flange_tcp) @ hand_eye_matrix(CONFIG.camera.hand_eye)


@pytest.mark.parametrize("start, goal", [("LEFT", "RIGHT"), ("RIGHT", "LEFT"), ("CENTER", "RIGHT")])
def test_a_joint_move_between_far_views_is_split_into_legs_within_the_single_move_limit(start, goal):
    """LEFT -> RIGHT is a 436 mm straight move and more along its arc: every leg stays within the limit of its
    own start at every point of its path, and the last leg ends at the view."""
    views = dict(CONFIG.robot.scan.arc.views())
    q0, q1 = np.radians(views[start]), np.radians(views[goal])
    legs = joint_legs(q0, q1, OFFSET, LIMIT)
    assert np.allclose(legs[-1], q1)
    far = np.linalg.norm(kin.fk(q1, OFFSET)[:3, 3] - kin.fk(q0, OFFSET)[:3, 3]) > LIMIT
    assert (len(legs) > 1) == far
    for a, b in zip([q0, *legs[:-1]], legs):
        start_xyz = kin.fk(a, OFFSET)[:3, 3]
        path = [kin.fk(a + (b - a) * t, OFFSET)[:3, 3] for t in np.linspace(0, 1, 41)]
        assert max(np.linalg.norm(p - start_xyz) for p in path) <= CONFIG.limits.max_single_move_mm


def test_the_fixed_sweep_does_not_cover_the_table_and_added_views_do():
    """The four sweep waypoints leave part of the reachable table unseen (at a tall object's tag height
    most of all); views chosen from the map cover it."""
    tall_tag = TABLE.top_z_mm + 211.0                     # the bottle's cap
    cover = _map(TABLE.top_z_mm, tall_tag)
    h = CONFIG.robot.scan.horizontal.height_mm
    for x, y in CONFIG.robot.scan.horizontal.waypoints_xy_mm:
        cover.mark(_camera(kin.down_pose((x, y, h), 0.0)))
    assert not cover.complete
    before = cover.fraction
    ws = CONFIG.limits.workspace_mm
    poses = [kin.down_pose((float(x), float(y), h), 0.0) for x in np.linspace(ws.x[0] + 30, ws.x[1] - 30, 6)
             for y in np.linspace(ws.y[0] + 30, ws.y[1] - 30, 7)]
    for _ in range(12):
        best = cover.best_view([_camera(T) for T in poses])
        if best is None:
            break
        cover.mark(_camera(poses.pop(best)))
    assert cover.fraction > before and cover.complete, cover.to_json()
    record = cover.to_json()
    assert record["heights_mm"] == [TABLE.top_z_mm, tall_tag] and record["views"] > 4


def test_a_camera_looking_away_covers_nothing():
    cover = _map()
    up = kin.pose((400.0, 0.0, 400.0), (0.0, 0.0, 0.0))            # TCP pointing up: the camera looks at the sky
    assert cover.mark(_camera(up)) == 0 and cover.fraction == 0.0


def test_the_scan_searches_for_every_object_the_rest_of_the_plan_needs():
    """A scan for the screwdriver also looks for the tray the plan places it on, not for what is in the hand."""
    from types import SimpleNamespace

    from arrc_bt.state import TaskState

    plan = validate({"goal": "g", "steps": [
        {"action": "SCAN_AREA", "params": {"target": "screwdriver"}},
        {"action": "APPROACH_OBJECT", "params": {"target": "screwdriver"}},
        {"action": "DESCEND_TO_GRASP", "params": {"target": "screwdriver"}},
        {"action": "CLOSE_GRIPPER", "params": {}},
        {"action": "PLACE_ON", "params": {"target": "tray"}},
        {"action": "OPEN_GRIPPER", "params": {}},
        {"action": "SCAN_AREA", "params": {"target": "bottle"}},
        {"action": "PLACE_ON", "params": {"target": "box"}}]}, CONFIG)
    state = TaskState()
    state.plans.append(plan)
    ex = SimpleNamespace(state=state, held=None, objects=load_objects(CONFIG.objects_file))
    assert needed_labels(ex, plan.steps[0]) == ["screwdriver", "tray", "bottle", "box"]
    ex.held = "screwdriver"
    assert needed_labels(ex, plan.steps[6]) == ["bottle", "box"]


def test_the_sweep_keeps_its_configured_order_from_midway_and_starts_from_the_near_end_otherwise():
    """From home both ends are equally far: fp32 joints read back from a controller (a fraction of a mm off)
    must not flip the sweep, or the real cell runs another scan, and another task, than its twin."""
    ends = load_config().robot.scan.horizontal.waypoints_xy_mm
    first, last = np.asarray(ends[0], float), np.asarray(ends[-1], float)
    mid = (first + last) / 2
    towards_last = (last - first) / np.linalg.norm(last - first)
    for nudge in (-0.3, 0.0, 0.3):                                   # fp noise either way
        assert sweep_order(ends, mid + nudge * towards_last)[0] == ends[0]
    assert sweep_order(ends, last)[0] == ends[-1]                    # a second sweep, from the far end
    assert sweep_order(ends, mid + 5.0 * towards_last)[0] == ends[-1]
