"""Putting a held long object down to move a bystander: an object not carried yet is let go where it hangs.

``family_occluded`` (seeds 2, 3, 7, 9, 11, 25, 26, 27 of ``arrc eval --task occluded --trials 30 --seed 0``):
the screwdriver is grasped under the shelf's plate, lifted 2 mm, and its draw-out is refused because a bystander
stands in the way. The move-aside puts the screwdriver down on the table first; the free-space search then
found no strip 260 mm long anywhere ("no free spot on the table for 'screwdriver' anywhere on the table beside
..."), and its own place was never offered (depth sees the plate over it), nor reachable by the carry (the
rise out from under the plate is the very move refused). It still lies there, 2 mm up: PLACE_ON lets it go.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.actions.place_on import TABLE, place_on, resting_here
from arrc_bt.config import load_config
from arrc_bt.objects import load_objects
from arrc_bt.state import Held

CONFIG = load_config()
LIBRARY = load_objects(CONFIG.objects_file)
TOP = LIBRARY.table.top_z_mm


class _Executor:
    """What PLACE_ON reads before it moves: the held object and how it sits in the hand, the TCP, the plan. No
    motion: a PLACE_ON that tries to carry or lower calls a method this double does not have."""

    def __init__(self, held: str, T_obj: np.ndarray, lift_mm: float):
        self.config, self.settings, self.objects = CONFIG, CONFIG.robot.executor, LIBRARY
        self.placed, self.events = {}, []
        in_tcp = np.linalg.inv(LIBRARY[held].grasp_in_object())
        self._tcp = T_obj @ LIBRARY[held].grasp_in_object()
        self._tcp[2, 3] += lift_mm
        self.state = SimpleNamespace(held=Held(held, below_mm=float(in_tcp[2, 3]), in_tcp=in_tcp), plans=[])
        self.context = SimpleNamespace(events=SimpleNamespace(emit=lambda kind, **kw: self.events.append((kind, kw))))

    def spec(self, label):
        return LIBRARY[label]

    def tcp(self):
        return self._tcp.copy()

    @property
    def held(self):
        return self.state.held.label


def _lying(x: float, y: float, yaw_deg: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = kin.rot_z(math.radians(yaw_deg)), (x, y, TOP)
    return T


def _put_down(clearance_mm: float = 10.0) -> SimpleNamespace:
    return SimpleNamespace(action="PLACE_ON", target=TABLE, index=0,
                           params={"target": TABLE, "away_from": "screwdriver", "clearance_mm": clearance_mm,
                                   "hover_mm": 120.0, "speed_mm_s": 60.0})


def test_a_screwdriver_lifted_from_under_the_shelf_is_let_go_where_it_lay():
    """Seed 2's screwdriver, lifted 2 mm and held there: no move, and it is recorded lying where it was."""
    lay = _lying(412.7, 100.3, 136.0)
    ex = _Executor("screwdriver", lay, lift_mm=2.0)
    assert list(place_on(ex, _put_down())) == []                       # nothing moved: no carry, no lowering
    np.testing.assert_allclose(ex.placed["screwdriver"], lay, atol=1e-6)
    (_kind, info), = [e for e in ex.events if e[0] == "place_here"]
    assert info["held"] == "screwdriver" and abs(info["height_mm"] - 2.0) < 1e-6


def test_an_object_carried_above_its_release_height_is_placed_by_the_search():
    """Raised 100 mm (after a retreat), or higher than the step's release clearance, it is not let go there."""
    lay = _lying(412.7, 100.3, 136.0)
    assert resting_here(_Executor("screwdriver", lay, lift_mm=100.0), _put_down()) is None
    assert resting_here(_Executor("screwdriver", lay, lift_mm=6.0), _put_down(clearance_mm=5.0)) is None
    assert resting_here(_Executor("screwdriver", lay, lift_mm=5.0), _put_down(clearance_mm=5.0)) is not None
    low = resting_here(_Executor("screwdriver", lay, lift_mm=-2.0), _put_down())   # its pose estimate a bit low
    assert low is not None and abs(low[2, 3] - TOP) < 1e-6


def test_an_object_that_would_not_stand_where_it_hangs_is_not_let_go_there():
    """Its centre of mass past the table's far edge (x 730 mm), it would fall off: the search decides. Turned
    the other way, only its other end past the edge, it stands."""
    edge = LIBRARY.table.center_xy_mm[0] + LIBRARY.table.size_mm[0] / 2.0
    assert resting_here(_Executor("screwdriver", _lying(edge - 20.0, 0.0, 180.0), lift_mm=2.0), _put_down()) is None
    assert resting_here(_Executor("screwdriver", _lying(edge - 80.0, 0.0, 0.0), lift_mm=2.0), _put_down()) \
        is not None


class _Table(_Executor):
    """What PLACE_ON's table placement reads, for the bystander's put-down: the world's estimates and the plan
    too, the put-back screwdriver among what this run placed."""

    def __init__(self, held: str, estimates: dict, steps: list, placed: dict, picked: dict):
        T = _at(estimates[held])
        super().__init__(held, T, lift_mm=100.0)
        self.offset = tuple(CONFIG.gripper.tcp_offset_mm)
        self.placed = dict(placed)
        self.state.plans = [SimpleNamespace(steps=steps)]
        self.state.target = lambda label: SimpleNamespace(grasp=None, pose=picked.get(label))
        self.cell = SimpleNamespace(gripper=SimpleNamespace(state=lambda: SimpleNamespace(width_mm=50.0)))
        others = {k: v for k, v in estimates.items() if k != held}
        self.world = SimpleNamespace(labels=lambda: list(others), estimate=lambda label, now: others.get(label),
                                     height_map=None)
        self._q = np.radians(CONFIG.robot.poses.home_joints_deg)

    def object_pose(self, label, est):
        return _at(est)

    def q(self):
        return self._q

    def now(self):
        return 0.0

    def held_below_mm(self):
        return self.state.held.below_mm


def _at(est: SimpleNamespace) -> np.ndarray:
    return _lying(est.x, est.y, est.yaw)


def test_a_bystander_moved_out_of_the_draw_out_is_put_down_out_of_its_lane(monkeypatch):
    """Seed 11: the box stood in the screwdriver's way out from under the shelf. With the screwdriver put back,
    the box is moved aside and set down clear of the lane the screwdriver is drawn out along (its footprint
    swept ``overhang_extract_mm`` from its tag towards its grasp point), not 25 mm from where it stood."""
    from arrc_bt.actions import place_on as module
    from arrc_bt.manipulation import manipulation
    from arrc_bt.placement import _edge_points, _gap, occupant

    for name in ("_lowering_clear", "_rise_clear", "_column_clear"):      # the gate's (tested elsewhere)
        monkeypatch.setattr(module, name, lambda *_: True)
    screwdriver = _lying(445.6, 44.4, 124.0)
    estimates = {"box": SimpleNamespace(x=324.0, y=218.0, yaw=20.0)}
    steps = [SimpleNamespace(action="PLACE_ON", target=TABLE, index=0,
                             params={"target": TABLE, "away_from": "screwdriver", "clearance_mm": 10.0,
                                     "hover_mm": 120.0, "speed_mm_s": 60.0}),
             SimpleNamespace(action="OPEN_GRIPPER", target=None, params={}),
             SimpleNamespace(action="APPROACH_OBJECT", target="screwdriver", params={"target": "screwdriver"}),
             SimpleNamespace(action="DESCEND_TO_GRASP", target="screwdriver", params={"target": "screwdriver"}),
             SimpleNamespace(action="PLACE_ON", target="tray", params={"target": "tray", "clearance_mm": 15.0})]
    ex = _Table("box", estimates, steps, placed={"screwdriver": screwdriver}, picked={"screwdriver": screwdriver})
    T = module.table_pose(ex, steps[0], ex.tcp()[:2, 3])
    box = (T @ ex.state.held.in_tcp @ np.c_[LIBRARY["box"].footprint_corners_mm(), np.zeros(4), np.ones(4)].T).T
    box = box[:, :2]
    lane = []
    for f in np.linspace(0.0, 1.0, 5):                                            # drawn out along its length
        P = screwdriver.copy()
        P[:2, 3] += P[:2, 0] * f * CONFIG.robot.executor.overhang_extract_mm
        lane.append(occupant("screwdriver", P, *LIBRARY["screwdriver"].bounds_mm()))
    gap = manipulation(CONFIG).placement.gap_mm
    for occ in lane:
        assert float(_gap(np.zeros((1, 2)), _edge_points(box), box, occ)[0]) >= gap - 1.0
