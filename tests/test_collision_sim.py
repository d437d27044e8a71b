"""Collision-aware motion in the twin: the depth height map sees what has no tag, a move into the bottle is refused
before it starts, and a travel past the shelf goes over it (real PyBullet scenes, real depth renders)."""

from __future__ import annotations

import shutil
from typing import Any

import numpy as np
import pytest

from arrc_bt import kinematics as kin
from arrc_bt.config import load_config
from arrc_bt.executor import CellExecutor
from arrc_bt.failures import FailureKind
from arrc_bt.lifecycle import ActionFailed
from arrc_bt.manipulation import manipulation
from arrc_bt.plan import validate
from executors import executor_on

pytestmark = pytest.mark.sim

CFG = load_config()
#: the map's cells are 5 mm and a cell holds its 3rd-highest point: a top within this of the truth
TOP_TOL_MM = 4.0

#: A scene of our own: the shelf and an untagged cup (neither has a tag), the tray for the look to see.
SCENE = """description: the shelf and an untagged cup, for the height map
fixed:
  - {object: shelf, xy_mm: [470.0, 110.0], yaw_deg: 0.0}
  - {object: cup, xy_mm: [330.0, -90.0], yaw_deg: 0.0}
  - {object: tray, xy_mm: [520.0, -180.0], yaw_deg: 0.0}
"""


def _executor(cell: Any, cfg: Any) -> CellExecutor:

    return executor_on(cell, cfg)


def _look_from(ex: CellExecutor, cell: Any, xyz: tuple[float, float, float]) -> None:
    """Put the arm at a top-down view (set-up, not a move) and look once."""
    res = kin.ik(kin.down_pose(xyz, 0.0), ex.q(), ex.offset)
    assert res.ok, res.reason
    cell.handles.robot.reset_joints(res.q)
    for _ in ex.observe():
        cell.advance(ex.period)


def _run(ex: CellExecutor, cell: Any, script: Any, watch: Any = None, max_s: float = 60.0) -> None:
    for _ in range(int(max_s / ex.period)):
        try:
            next(script)
        except StopIteration:
            return
        cell.advance(ex.period)
        if watch is not None:
            watch()
    raise AssertionError("the script did not finish")


@pytest.fixture(scope="module")
def shelf_cell(tmp_path_factory):
    from arrc_bt.backends import make_cell

    root = tmp_path_factory.mktemp("cfg") / "config"
    shutil.copytree(CFG.root, root)
    (root / "scenes" / "shelf_and_cup.yaml").write_text(SCENE)
    cfg = load_config(root)
    with make_cell(cfg, scene="shelf_and_cup") as cell:
        ex = _executor(cell, cfg)
        for xyz in ((470.0, 40.0, 420.0), (470.0, 230.0, 420.0)):
            _look_from(ex, cell, xyz)
        yield ex, cell


def test_the_height_map_sees_untagged_things_at_their_true_height_and_nothing_that_is_not_there(shelf_cell):
    """The shelf (156 mm) and the cup (95 mm) have no tag: the map has their tops within TOP_TOL_MM; every cell it
    calls occupied lies on one of the scene's objects; the table between them is free; a corner no view saw
    is unknown, not free."""
    ex, cell = shelf_cell
    hm, truth, table_z = ex.world.height_map, cell.ground_truth, ex.floor_z_mm
    for label in ("shelf", "cup"):
        T = truth.object_T(label)
        lo, hi = ex.objects[label].bounds_mm()
        yaw = np.degrees(np.arctan2(T[1, 0], T[0, 0]))
        top = hm.max_in_box(T[:2, 3], (hi[:2] - lo[:2]) / 2, yaw)
        assert top is not None and abs(top - (table_z + hi[2])) <= TOP_TOL_MM, (label, top)
    occupied = hm.occupied()
    assert len(occupied) > 100
    near = np.zeros(len(occupied), dtype=bool)
    for label in truth.labels():
        T = truth.object_T(label)
        local = (occupied[:, :2] - T[:2, 3]) @ T[:2, :2]
        lo, hi = ex.objects[label].bounds_mm()
        near |= np.all((local >= lo[:2] - 8.0) & (local <= hi[:2] + 8.0), axis=1)
    assert near.all(), occupied[~near][:5]
    assert len(hm.free_cells((400.0, 0.0), (30.0, 30.0))) > 20
    assert hm.height_at((400.0, 0.0)) == pytest.approx(table_z)
    assert 0.0 < hm.known.mean() < 1.0                              # two views do not see the whole table
    gx, gy = hm.cell_centres()
    i, j = np.argwhere(~hm.known)[0]
    assert hm.height_at((gx[i, j], gy[i, j])) is None and hm.unknown_fraction((gx[i, j], gy[i, j]), (1.0, 1.0)) == 1.0


def test_a_travel_past_the_shelf_goes_over_it_and_a_straight_line_through_it_is_refused(shelf_cell):
    """From one side of the shelf to the other at 120 mm: the straight line is refused naming the untagged
    obstacle; travel_above rises over the shelf's mapped top plus the travel clearance and never touches it."""
    ex, cell = shelf_cell
    start, goal = kin.down_pose((470.0, -20.0, 130.0), 0.0), kin.down_pose((470.0, 240.0, 130.0), 0.0)
    res = kin.ik(start, ex.q(), ex.offset)
    cell.handles.robot.reset_joints(res.q)
    with pytest.raises(ActionFailed) as refused:
        _run(ex, cell, ex.move(ex.gated_line(goal, 80.0), "straight through"))
    assert refused.value.kind == FailureKind.REFUSED
    assert "untagged obstacle 15" in refused.value.reason and "straight through refused" in refused.value.reason
    assert np.allclose(ex.q(), res.q, atol=1e-3)                    # refused before anything moved
    shelf_top = ex.floor_z_mm + ex.objects["shelf"].height_mm()
    clear = ex.clear_height(np.array([start[:2, 3], goal[:2, 3]]))
    assert clear >= shelf_top + ex.settings.travel_clearance_mm - TOP_TOL_MM
    touched, peak = [], []

    def watch() -> None:
        touched.extend(c for c in cell.ground_truth.contacts("shelf") if c == "robot")
        peak.append(ex.tcp()[2, 3])

    _run(ex, cell, ex.travel_above(goal, 80.0, "over the shelf"), watch)
    assert not touched
    assert max(peak) >= shelf_top + ex.settings.travel_clearance_mm - TOP_TOL_MM
    assert np.linalg.norm(ex.tcp()[:3, 3] - goal[:3, 3]) < 2.0


def test_move_to_pose_into_the_bottle_is_refused_before_it_starts_naming_the_finger_and_the_bottle():
    """The default scene from home: MOVE_TO_POSE [330, 0, 140] would drive a finger into the bottle. The look
    from home maps it; the move is refused with the part, the obstacle and where, and the arm never moves."""
    from arrc_bt.backends import make_cell
    from arrc_bt.compiler import Compiler
    from arrc_bt.runner import Runner

    with make_cell(CFG) as cell:
        ex = _executor(cell, CFG)
        for _ in ex.observe():
            cell.advance(ex.period)
        q0 = ex.q()
        plan = validate({"goal": "into the bottle", "steps": [
            {"action": "MOVE_TO_POSE", "params": {"xyz_mm": [330.0, 0.0, 140.0]}}]}, CFG)
        task = Compiler(CFG, ex, ex.context, ex).compile(plan, None, 0)
        result = Runner(task, cell.advance, ex.period).run(max_ticks=600)
        assert result.status == "FAILURE"
        reason = ex.context.failures[0].reason
        assert ex.context.failures[0].kind == FailureKind.REFUSED
        assert "finger" in reason and "the bottle" in reason and "move to (330, 0, 140) mm" in reason, reason
        assert "% of the move" in reason
        assert np.max(np.abs(ex.q() - q0)) < 1e-3
        assert "robot" not in cell.ground_truth.contacts("bottle")


def _occupied_by_truth(cell: Any, objects: Any, pts: np.ndarray) -> np.ndarray:
    """Per base-frame point (N, 3): inside some part of some object of the twin (parts as their boxes, cylinders
    by their bounding boxes)."""
    truth = cell.ground_truth
    inside = np.zeros(len(pts), dtype=bool)
    for label in truth.labels():
        if label not in objects:
            continue
        for part in objects[label].all_parts():
            T = np.linalg.inv(truth.object_T(label) @ part.transform())
            local = pts @ T[:3, :3].T + T[:3, 3]
            inside |= np.all(np.abs(local) <= part.half_extents_mm(), axis=1)
    return inside


def test_the_left_arc_view_sees_under_the_shelf_and_every_gap_it_claims_is_truly_empty():
    """The occluded scene's LEFT arc view looks under the shelf's plate: cells under the plate get a free gap
    between what stands on the table (the screwdriver's handle, at its true top) and the plate, and in every cell
    the map calls a gap the twin has nothing anywhere across the cell between them (less the check's margin)."""
    from arrc_bt.backends import make_cell

    with make_cell(CFG, scene="occluded_screwdriver") as cell:
        ex = _executor(cell, CFG)
        cell.handles.robot.reset_joints(np.radians(CFG.robot.scan.arc.LEFT))
        for _ in ex.observe():
            cell.advance(ex.period)
        hm, truth = ex.world.height_map, cell.ground_truth
        gx, gy = hm.cell_centres()
        shelf = truth.object_T("shelf")
        local = np.stack([gx - shelf[0, 3], gy - shelf[1, 3]], -1) @ shelf[:2, :2]
        under = (np.abs(local[..., 0]) < 80.0) & (local[..., 1] > -60.0) & (local[..., 1] < 70.0)
        gap = under & np.isfinite(hm.over_lo)
        assert gap.sum() > 0.4 * under.sum(), (gap.sum(), under.sum())
        plate_top = ex.floor_z_mm + ex.objects["shelf"].height_mm()
        assert np.allclose(hm.top[gap], plate_top, atol=TOP_TOL_MM)
        handle_top = ex.floor_z_mm + 40.0
        on_handle = gap & (np.abs(hm.base_top - handle_top) <= TOP_TOL_MM)
        assert on_handle.sum() >= 20                                    # the screwdriver's handle, seen under it
        margin, half = manipulation(CFG).collision.margin_mm, 0.45 * hm.cell_mm
        i, j = np.nonzero(gap)
        lo, hi = hm.base_top[i, j] + margin, hm.over_lo[i, j] - margin
        t = np.linspace(0.0, 1.0, 40)
        z = (lo[:, None] + t[None, :] * (hi - lo)[:, None]).ravel()
        ring = [(dx, dy) for dx in (-half, 0.0, half) for dy in (-half, 0.0, half)]    # across the whole cell
        bad = np.zeros(len(i), dtype=bool)
        for dx, dy in ring:
            pts = np.c_[np.repeat(gx[i, j] + dx, len(t)), np.repeat(gy[i, j] + dy, len(t)), z]
            bad |= _occupied_by_truth(cell, ex.objects, pts).reshape(len(i), len(t)).any(axis=1) & (hi > lo)
        bad = [(float(gx[a, b]), float(gy[a, b])) for a, b in zip(i[bad], j[bad])]
        assert not bad, (len(bad), int(gap.sum()), bad[:5])
