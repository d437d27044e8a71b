"""PLACE_ON chooses a placement on the tray the arm can get to: the carry to the placement's hover (rise, level
move, straight down: ``CellExecutor.travel_above``) is planned through the same gates before the placement is
chosen, and one whose carry is refused is passed over for another spot or yaw on the tray
(``family_shelf_clutter`` seed 73: "carry screwdriver above tray refused: ... the held screwdriver within 3 mm of
an untagged overhang 151-156 mm above the table"). When no placement can be reached the refusal is the gate's,
saying how many placements were tried and what blocked them.

Real PyBullet twin and depth, a real plate standing over one corner of the tray (and written into the height map
as a scan from the side sees it: an overhang with free space under it), the real collision model and gates."""

from __future__ import annotations

import re
from types import SimpleNamespace

import numpy as np
import pybullet as pb
import pytest

from arrc_bt.actions.place_on import place_on, place_pose
from arrc_bt.config import load_config
from arrc_bt.lifecycle import ActionFailed
from arrc_bt.state import Held
from executors import executor_on, look_down_at

pytestmark = pytest.mark.sim

CFG = load_config()
HOVER = 100.0
#: A plate 160-166 mm above the table over the tray's +x end, -y half (tray frame, mm): the held screwdriver's far
#: end, at the hover of the centred placement, is under it, and its way down from the clear height goes through it.
PLATE = ((90.0, 170.0), (-100.0, 0.0), (160.0, 166.0))


def _step() -> SimpleNamespace:
    return SimpleNamespace(params={"clearance_mm": 15.0, "hover_mm": HOVER, "speed_mm_s": 60.0}, target="tray",
                           index=0, action="PLACE_ON")


def _holding_over_tray(cell, plates) -> tuple:
    """An executor on the twin, the tray seen from above, the screwdriver held as its grasp holds it, and each
    plate ``((x0, x1), (y0, y1), (lo, hi))`` (tray frame, heights above the table) in the twin and in the map."""
    ex = executor_on(cell, CFG)
    look_down_at(ex, "tray", dx_mm=-40.0, dy_mm=20.0)
    T_tray = cell.ground_truth.object_T("tray")
    hm, table = ex.world.height_map, ex.objects.table.top_z_mm
    gx, gy = hm.cell_centres()
    bodies = []
    for (x0, x1), (y0, y1), (lo, hi) in plates:
        x, y = gx - T_tray[0, 3], gy - T_tray[1, 3]
        cells = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
        hm.top[cells], hm.known[cells], hm.over_lo[cells], hm.base_top[cells] = table + hi, True, table + lo, table
        hm.extent[cells] = np.nan
        half = [(x1 - x0) / 2000.0, (y1 - y0) / 2000.0, (hi - lo) / 2000.0]
        centre = [(T_tray[0, 3] + (x0 + x1) / 2) / 1000.0, (T_tray[1, 3] + (y0 + y1) / 2) / 1000.0,
                  (table + (lo + hi) / 2) / 1000.0]
        shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=cell.handles.client)
        bodies.append(pb.createMultiBody(0, shape, basePosition=centre, physicsClientId=cell.handles.client))
    hm._solid_cache = None
    cell.gripper.command(36.0, 200.0, 50.0)                              # the jaws on the 36 mm handle
    for _ in range(round(1.0 / ex.period)):
        cell.advance(ex.period)
    in_tcp = np.linalg.inv(ex.spec("screwdriver").grasp_in_object())
    ex.world.forget("screwdriver")
    ex.state.held = Held("screwdriver", below_mm=float(in_tcp[2, 3]), in_tcp=in_tcp)
    ex.current = ("PLACE_ON", _step())
    return ex, T_tray, bodies


def _remove(cell, bodies) -> None:
    for body in bodies:
        pb.removeBody(body, physicsClientId=cell.handles.client)


def _run(ex, step) -> None:
    for _ in place_on(ex, step):
        ex.cell.advance(ex.period)


def _carry_refused(ex, T) -> bool:
    """Whether the carry from here to ``T``'s hover is refused by the gates (as travel_above plans it)."""
    above = T.copy()
    above[2, 3] += HOVER
    return ex.travel_refusal(above, 60.0, "carry") is not None


def test_the_screwdriver_goes_to_a_spot_on_the_tray_whose_carry_clears_a_plate_over_one_corner(twin):
    ex, T_tray, bodies = _holding_over_tray(twin, [PLATE])
    try:
        step = _step()
        best = place_pose(ex, step, ex.world.estimate("tray", ex.now()))           # the fit alone: centred
        assert _carry_refused(ex, best), "the construction: the best fit's carry meets the plate"

        _run(ex, step)                                                                # the real carry and lowering

        events = ex.context.events.events
        passed = [e for e in events if e["event"] == "place_carry_refused"]
        assert passed and np.allclose(passed[0]["tcp_xyz_mm"], best[:3, 3], atol=0.1), "the best fit passed over"
        chosen = next(e for e in events if e["event"] == "place")["tcp_xyz_mm"]
        assert np.linalg.norm(np.subtract(chosen, best[:3, 3])) > 10.0, "another placement on the tray"

        placed = np.linalg.inv(T_tray) @ ex.placed["screwdriver"]                    # where it was let go, tray frame
        spec = ex.spec("screwdriver")
        corners = (np.c_[spec.footprint_corners_mm(), np.zeros(4), np.ones(4)] @ placed.T)[:, :2]
        half = np.asarray(ex.spec("tray").container.inner_size_mm) / 2.0
        assert (np.abs(corners) <= half + 0.5).all(), "inside the tray"
        (x0, _), (_, y1), _ = PLATE
        assert corners[:, 1].min() > y1 or corners[:, 0].max() < x0, "beside the plate, not under it"
    finally:
        _remove(twin, bodies)


def test_with_no_placement_reachable_the_refusal_says_how_many_were_tried_and_what_blocked_them(twin):
    # Plates over both ends: every placement along the tray, at either yaw, has an end of the screwdriver under one.
    (x0, x1), _, z = PLATE
    ex, _, bodies = _holding_over_tray(twin, [((x0, x1), (-100.0, 100.0), z), ((-170.0, -x0), (-100.0, 100.0), z)])
    try:
        with pytest.raises(ActionFailed) as err:
            _run(ex, _step())
        why = err.value.reason
        assert why.startswith("carry screwdriver above tray"), why
        assert re.search(r"; \d+ of \d+ placements on 'tray' tried: the way to the hover of \d+ refused", why), why
        assert "the held screwdriver met an untagged overhang 160-166 mm above the table" in why, why
        assert ex.state.held is not None and "screwdriver" not in ex.placed, "nothing let go"
    finally:
        _remove(twin, bodies)
