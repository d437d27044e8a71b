"""Moving a blocker aside onto the table: the spot keeps from the objects of the rest of the plan what the tool
needs to work there (the reach of the part that would come down to the put-down object's top), and something in
the way may go anywhere on the reachable table when nothing near is free. The layouts are those of the runs the
old fixed 100 mm clearance and 300 mm window failed (``family_reach_edge`` seed 112, ``family_shelf_clutter``
seeds 33 and 80)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from arrc_bt.actions import place_on
from arrc_bt.actions.place_on import _tool_parts, table_pose
from arrc_bt.config import load_config
from arrc_bt.manipulation import manipulation
from arrc_bt.objects import load_objects
from arrc_bt.placement import _edge_points, _gap, occupant, work_clearance_mm
from executors import PlacementExecutor

CONFIG = load_config()
LIBRARY = load_objects(CONFIG.objects_file)
GAP = manipulation(CONFIG).placement.gap_mm
TOP = LIBRARY.table.top_z_mm


def _est(label: str, x: float, y: float, yaw_deg: float) -> SimpleNamespace:
    """An estimate that puts ``label``'s frame at (x, y) on the table at ``yaw_deg`` (the tag's frame turns with it)."""
    tag = LIBRARY[label].tag_in_object()
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    at = np.array([x, y, TOP]) + np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ tag[:3, 3]
    return SimpleNamespace(position=at, yaw_deg=yaw_deg, last_seen=0.0)


def _step(action: str, **params) -> SimpleNamespace:
    return SimpleNamespace(action=action, params=params, target=params.get("target"))


def _put_down(ex: PlacementExecutor, away: str, near: tuple[float, float]) -> tuple[np.ndarray, dict]:
    """PLACE_ON table with ``away_from`` as the plan's first step; the held footprint's gap to each known object."""
    step = ex.state.plans[-1].steps[0]
    step.index = 0
    T = table_pose(ex, step, np.asarray(near, float))
    held = ex.state.held
    corners = np.c_[LIBRARY[held.label].footprint_corners_mm(), np.zeros(4), np.ones(4)]
    box = (T @ held.in_tcp @ corners.T).T[:, :2]
    gaps = {}
    for label in ex.world.labels():
        other = occupant(label, ex.object_pose(label, ex.world.estimate(label, 0.0)), *LIBRARY[label].bounds_mm())
        gaps[label] = float(_gap(np.zeros((1, 2)), _edge_points(box), box, other)[0])
    return T, gaps


@pytest.fixture(autouse=True)
def _gate_passes(monkeypatch):
    """The lowering's and the rise's swept-volume checks are the gate's (tested with the collision model and in
    ``tests/test_placement_overhang.py``)."""
    monkeypatch.setattr(place_on, "_lowering_clear", lambda *_: True)
    monkeypatch.setattr(place_on, "_rise_clear", lambda *_: True)
    monkeypatch.setattr(place_on, "_column_clear", lambda *_: True)


def test_the_clearance_is_the_reach_of_the_part_that_comes_down_to_the_top():
    """From the gripper's geometry: nothing reaches a top under the fingers' tips (the gap alone), the open
    fingers one a little above them, the gripper body and then the camera housing taller ones."""
    parts = {p.name: p for p in _tool_parts(CONFIG)}
    tip, body, camera = parts["left finger"], parts["gripper body"], parts["camera housing"]
    assert tip.low_mm < 0 < body.low_mm < camera.low_mm and tip.reach_mm < body.reach_mm < camera.reach_mm
    tcp = 200.0
    assert work_clearance_mm(list(parts.values()), tcp, tcp + tip.low_mm - GAP - 1, GAP) == (0.0, None)
    assert work_clearance_mm(list(parts.values()), tcp, tcp + tip.low_mm, GAP)[0] == tip.reach_mm
    assert work_clearance_mm(list(parts.values()), tcp, tcp + body.low_mm, GAP) == (body.reach_mm, "gripper body")
    assert work_clearance_mm(list(parts.values()), tcp, tcp + camera.low_mm, GAP) == (camera.reach_mm,
                                                                                      "camera housing")


def test_a_box_put_down_beside_a_bottle_grasped_at_its_neck_keeps_only_the_gap():
    """``family_shelf_clutter`` seed 33: the box held while the bottle (in the way of a scan view) is moved aside
    first. The bottle is grasped at its neck, its lowest grasp 141 mm up: the open fingers pass above the 90 mm
    box, so the box may go back where it was, beside the bottle. With a fixed 100 mm from the bottle nothing
    within 300 mm was free ("no free spot on the table for 'box' ... beside ... bottle (kept 100 mm clear)")."""
    estimates = {"bottle": _est("bottle", 346.5, 170.7, 118.5), "can": _est("can", 321.4, 269.4, 19.4),
                 "cube": _est("cube", 258.0, 152.5, 136.0), "screwdriver": _est("screwdriver", 616.4, 134.5, -43.4)}
    steps = [_step("PLACE_ON", target="table", away_from="tray", clearance_mm=10.0, hover_mm=120.0,
                   speed_mm_s=100.0),
             _step("OPEN_GRIPPER"), _step("APPROACH_OBJECT", target="bottle"),
             _step("DESCEND_TO_GRASP", target="bottle"),
             _step("CLOSE_GRIPPER"), _step("PLACE_ON", target="table", away_from="tray", clearance_mm=8.0),
             _step("APPROACH_OBJECT", target="box"), _step("DESCEND_TO_GRASP", target="box"),
             _step("PLACE_ON", target="tray", clearance_mm=15.0)]
    ex = PlacementExecutor("box", estimates, steps)
    T, gaps = _put_down(ex, "tray", (459.7, 118.6))
    assert np.hypot(*(T[:2, 3] - [459.7, 118.6])) < 75.0                     # back near where it stood
    assert GAP - 1.0 <= gaps["bottle"] < 60.0                               # beside the bottle: the gap, no more
    (_kind, info), = [e for e in ex.events if e[0] == "place_free_space"]
    assert not any("bottle (kept" in o for o in info["occupants"])


def test_a_bottle_moved_out_of_the_way_near_the_reach_limit_goes_where_the_camera_housing_clears():
    """``family_reach_edge`` seed 112: the bottle is in the way of the screwdriver's grasp at the far edge of the
    workspace, with the tray beside them. Within 300 mm of the bottle nothing keeps the camera housing's reach
    from both (the 211 mm bottle comes up to it at the screwdriver's grasp and at the release into the tray), so
    it goes farther across the table, clear of both by that reach. It used to be refused ("no free spot on the
    table for 'bottle' within 300 mm of (618, -133) mm")."""
    estimates = {"tray": _est("tray", 381.6, -50.8, -0.2), "screwdriver": _est("screwdriver", 606.6, -220.6, 174.4),
                 "box": _est("box", 509.0, 204.4, 115.9)}
    steps = [_step("PLACE_ON", target="table", away_from="screwdriver", clearance_mm=8.0, hover_mm=120.0,
                   speed_mm_s=60.0),
             _step("OPEN_GRIPPER"), _step("RETREAT_Z"), _step("APPROACH_OBJECT", target="screwdriver"),
             _step("DESCEND_TO_GRASP", target="screwdriver"), _step("CLOSE_GRIPPER"),
             _step("PLACE_ON", target="tray", clearance_mm=15.0)]
    ex = PlacementExecutor("bottle", estimates, steps)
    T, gaps = _put_down(ex, "screwdriver", (617.9, -133.3))
    camera = {p.name: p for p in _tool_parts(CONFIG)}["camera housing"].reach_mm
    assert gaps["screwdriver"] >= camera - 1.0 and gaps["tray"] >= camera - 1.0
    assert gaps["box"] >= GAP - 1.0
    ws = CONFIG.limits.workspace_mm
    assert ws.x[0] <= T[0, 3] <= ws.x[1] and ws.y[0] <= T[1, 3] <= ws.y[1]


def test_an_ordinary_put_down_on_the_table_still_stays_near_where_it_was_picked():
    """Without ``away_from`` nothing is kept clear but the gap and the search stays within
    ``placement.table_window_mm``: the bottle goes down beside where it stood, between the tray and the
    screwdriver."""
    estimates = {"tray": _est("tray", 381.6, -50.8, -0.2), "screwdriver": _est("screwdriver", 606.6, -220.6, 174.4),
                 "box": _est("box", 509.0, 204.4, 115.9)}
    step = _step("PLACE_ON", target="table", clearance_mm=8.0, hover_mm=120.0, speed_mm_s=60.0)
    ex = PlacementExecutor("bottle", estimates, [step])
    T, gaps = _put_down(ex, "", (617.9, -133.3))
    assert np.hypot(*(T[:2, 3] - [617.9, -133.3])) <= manipulation(CONFIG).placement.table_window_mm / 2
    assert min(gaps.values()) >= GAP - 1.0

