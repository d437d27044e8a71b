"""RETREAT_Z after a grasp whose tag the hover did not see: rise when the straight rise clears and the map knows
nothing above the object; draw out only when it must, along a way that stays inside the workspace.

- family_tray_anywhere, seed 273: the screwdriver's tag was hidden from the hover (no plate above it), and the
  draw-out ran 1 mm into a 20 mm untagged neighbour; the straight rise, which cleared, was never tried.
- family_shelf_clutter, seeds 25 and 90: the draw-out was refused because its full length left the workspace
  ("target y -345.4 mm is below workspace y min -300.0 mm") before any shorter or other way was tried.

The real twin's arm and the real gates and swept-volume check; the world is a height map written here (every
cell seen), so the situation is exact and the test takes a few seconds.
"""

from __future__ import annotations

import numpy as np
import pytest

from arrc_bt import kinematics as kin
from arrc_bt.actions.retreat_z import retreat_z
from arrc_bt.config import load_config
from arrc_bt.executor import CellExecutor
from arrc_bt.objects import load_objects
from arrc_bt.plan import validate
from arrc_bt.state import Held
from executors import executor_on, map_cells

pytestmark = pytest.mark.sim

CFG = load_config()
LIB = load_objects(CFG.objects_file)
TABLE_Z = LIB.table.top_z_mm



def _executor(twin, label: str, xy: tuple[float, float], out: tuple[float, float]) -> CellExecutor:
    """``label`` (lying at yaw 0 with its frame at ``xy``) held as just grasped at its grasp point, its tag unseen
    from the hover (the approach noted ``out``), and a map that has seen the whole table empty."""
    ex = executor_on(twin, CFG, objects=LIB)
    grasp = LIB[label].grasp
    at = (xy[0] + grasp.offset_mm[0], xy[1] + grasp.offset_mm[1], TABLE_Z + grasp.height_mm)
    res = kin.ik(kin.down_pose(at, grasp.yaw_deg), np.radians(CFG.robot.poses.home_joints_deg), ex.offset)
    assert res.ok, res.reason
    twin.handles.robot.reset_joints(res.q)
    pose = kin.pose((*xy, TABLE_Z), (0.0, 0.0, 0.0))
    target = ex.state.target(label)
    target.pose, target.overhang = pose, np.asarray(out, dtype=float)
    ex.state.held = Held(label, below_mm=grasp.height_mm, in_tcp=np.linalg.inv(ex.tcp()) @ pose)
    hm = ex.height_map()
    hm.top[:], hm.known[:] = TABLE_Z, True
    return ex


def _retreat(twin, ex: CellExecutor) -> None:
    plan = validate({"goal": "rise", "steps": [{"action": "RETREAT_Z", "params": {"distance_mm": 100,
                                                                               "speed_mm_s": 60}}]}, CFG)
    for _ in retreat_z(ex, plan.steps[0]):
        twin.advance(ex.period)


def test_a_tag_hidden_with_nothing_above_rises_straight_past_a_neighbour_in_the_way_out(twin):
    xy = (420.0, 60.0)
    ex = _executor(twin, "box", xy, (1.0, 0.0))
    hm = ex.height_map()
    hm.top[map_cells(ex, (xy[0] + 60.0, xy[0] + 100.0), (xy[1] - 40.0, xy[1] + 40.0))] = TABLE_Z + 20.0   # in the way
    start = ex.tcp()[:3, 3]
    _retreat(twin, ex)
    assert ex.context.events.of_kind("extract_skipped") and not ex.context.events.of_kind("extract")
    end = ex.tcp()[:3, 3]
    assert np.linalg.norm(end[:2] - start[:2]) < 3.0 and end[2] - start[2] > 95.0


def test_a_plate_mapped_above_draws_out_as_far_as_the_workspace_allows(twin):
    """A screwdriver grasped at its handle's front, its butt under a plate 150 mm up (a 100 mm rise would clear,
    the carry after it would not): drawn out along tag -> grasp point, shortened to stay inside the workspace's
    x max, which still takes the butt out from under the plate."""
    x_max = CFG.limits.workspace_mm.x[1]
    x0, y0 = x_max - 90.0, 0.0                                  # the grasp point 68 mm inside x max
    ex = _executor(twin, "screwdriver", (x0, y0), (1.0, 0.0))
    hm = ex.height_map()
    plate = map_cells(ex, (x0 - 250.0, x0 - 60.0), (y0 - 100.0, y0 + 100.0))
    hm.top[plate], hm.over_lo[plate], hm.base_top[plate] = TABLE_Z + 156.0, TABLE_Z + 150.0, TABLE_Z
    _retreat(twin, ex)
    (extract,) = ex.context.events.of_kind("extract")
    assert np.allclose(extract["direction"], (1.0, 0.0), atol=1e-3) and "above the screwdriver" in extract["reason"]
    assert 50.0 < extract["distance_mm"] < CFG.robot.executor.overhang_extract_mm
    end = ex.tcp()[:3, 3]
    assert end[0] <= x_max and end[2] > TABLE_Z + 24.0 + 95.0
