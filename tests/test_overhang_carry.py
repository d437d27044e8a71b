"""Moves that get a long held object out from under an overhang, and a grasp that keeps the tool out of space no
look has seen (issue 13, the shelf family).

- A screwdriver held near its shaft's end reaches farther under a shelf's plate than the full draw-out
  (``executor.overhang_extract_mm``): the draw-out goes on until the held object has left the plate's footprint,
  at the height it was lifted to, before anything rises (shelf family, seed 84: the rise after a 100 mm draw-out
  met the plate with the butt).
- A plate whose top no look saw is unknown to the map, and the swept-volume check lets a tool through unknown
  space: the gripper body came down on the plate's edge (shelf family, seed 21, an arm fault). Of the grasps whose
  descent clears what is known, one whose tool passes through no unseen column is chosen first.

The real twin's arm, the real gates and the swept-volume check; the world is a height map written here.
"""

from __future__ import annotations

from types import SimpleNamespace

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



def _executor(twin) -> CellExecutor:

    ex = executor_on(twin, CFG, objects=LIB)
    hm = ex.height_map()
    hm.top[:], hm.known[:] = TABLE_Z, True
    return ex


def test_a_long_object_deep_under_a_plate_is_drawn_out_until_it_has_left_it_before_it_rises(twin):
    """The screwdriver held 70 mm from its frame's origin towards the shaft: its butt lies 180 mm behind the TCP,
    under a plate (150 mm up) that ends 75 mm short of the grasp (clear of the camera housing). A 100 mm draw-out
    leaves the butt under it (the rise after it meets the plate); the draw-out goes on, low, until the butt is out
    (105 mm and more), then the object rises clear."""
    ex = _executor(twin)
    x0, y0 = 330.0, 0.0
    grasp_x = 70.0                                              # along the screwdriver, from its frame's origin
    spec = LIB["screwdriver"]
    at = (x0 + grasp_x, y0, TABLE_Z + spec.grasp.height_mm)
    res = kin.ik(kin.down_pose(at, spec.grasp.yaw_deg), np.radians(CFG.robot.poses.home_joints_deg), ex.offset)
    assert res.ok, res.reason
    twin.handles.robot.reset_joints(res.q)
    pose = kin.pose((x0, y0, TABLE_Z), (0.0, 0.0, 0.0))
    target = ex.state.target("screwdriver")
    target.pose, target.overhang = pose, np.array([1.0, 0.0])
    ex.state.held = Held("screwdriver", below_mm=spec.grasp.height_mm, in_tcp=np.linalg.inv(ex.tcp()) @ pose)
    hm = ex.height_map()
    plate_end = x0 + grasp_x - 75.0
    plate = map_cells(ex, (x0 - 300.0, plate_end), (y0 - 100.0, y0 + 100.0))
    hm.top[plate], hm.over_lo[plate], hm.base_top[plate] = TABLE_Z + 156.0, TABLE_Z + 150.0, TABLE_Z
    start = ex.tcp()[:3, 3]
    step = validate({"goal": "rise", "steps": [{"action": "RETREAT_Z", "params": {"distance_mm": 100,
                                                                               "speed_mm_s": 60}}]}, CFG).steps[0]
    for _ in retreat_z(ex, step):
        twin.advance(ex.period)
    (extract,) = ex.context.events.of_kind("extract")
    assert np.allclose(extract["direction"], (1.0, 0.0), atol=1e-3)
    butt = x0 - 110.0                                           # the handle's rear end, where it lay
    assert extract["distance_mm"] > CFG.robot.executor.overhang_extract_mm
    assert extract["distance_mm"] >= plate_end - butt - 1.0
    end = ex.tcp()[:3, 3]
    assert end[0] - start[0] == pytest.approx(extract["distance_mm"], abs=3.0)
    assert end[2] - start[2] > 95.0                             # and then it rose


def test_a_grasp_whose_tool_would_pass_through_unseen_space_is_passed_over_for_one_that_does_not(twin):
    """A box standing free, every cell around it seen empty except a patch beside it that no look saw (a plate's
    top never in view), where the best grasp's camera housing comes down. The check lets a tool through unknown
    space; the grasp chosen keeps the tool out of it, as another grasp of the box (the jaws turned half a turn)
    clears everything known and unseen alike."""
    ex = _executor(twin)
    spec = LIB["box"]
    xy = (420.0, 60.0)
    est_pose = kin.pose((*xy, TABLE_Z), (0.0, 0.0, 0.0))
    options = [est_pose @ g for g in ex._grasp_options("box")]
    best = options[0]
    hm = ex.height_map()
    # a patch under the best grasp's camera housing (on the +x side of the TCP, over the camera mount), which the
    # same grasp with the jaws turned half a turn keeps on the other side
    mount = CFG.camera.hand_eye.xyz_mm
    c = best @ np.array([mount[0], mount[1], 0.0, 1.0])
    patch = map_cells(ex, (c[0] - 6.0, c[0] + 6.0), (c[1] - 6.0, c[1] + 6.0))
    hm.known[patch] = False
    hm.top[patch] = np.nan
    assert ex.descent_clears("box", best, est_pose)            # unknown space is no obstacle to the check
    chosen = ex._choose_grasp("box", _estimate(ex, est_pose, spec), est_pose)
    unseen = ex._unseen_solid("box")
    assert unseen is not None and ex.descent_clears("box", chosen, est_pose, unseen)
    assert not ex.descent_clears("box", best, est_pose, unseen)


def _estimate(ex: CellExecutor, pose: np.ndarray, spec) -> SimpleNamespace:
    """What the grasp choice reads of a fresh estimate of an object lying at ``pose``: its tag's position, when."""
    return SimpleNamespace(position=(pose @ spec.tag_in_object())[:3, 3], last_seen=ex.now())
