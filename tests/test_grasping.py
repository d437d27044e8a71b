"""Grasps from geometry, the grasp check on every object of the library, and recovery that names the right object."""

from __future__ import annotations

import math

import numpy as np
import pytest

from arrc_bt import grasping
from arrc_bt import kinematics as kin
from arrc_bt.config import load_config
from arrc_bt.failures import FailureKind
from arrc_bt.knowledge import Hit, load_entries
from arrc_bt.manipulation import manipulation
from arrc_bt.objects import load_objects
from arrc_bt.planners.base import PlannerError, PlanRequest, ReplanContext
from arrc_bt.planners.offline import OfflinePlanner
from arrc_bt.ports import GripperState
from arrc_bt.safety import GraspMonitor, GraspOutcome

CONFIG = load_config()
LIBRARY = load_objects(CONFIG.objects_file)
DT = CONFIG.robot.control.period_s
STROKE = CONFIG.gripper.stroke_mm[1]
#: every object the gripper can take from above (tagged, not furniture, not a container)
GRASPABLE = [n for n in LIBRARY.labels() if LIBRARY[n].tag is not None and LIBRARY[n].role in ("object", "clutter")]


def _feed(gm: GraspMonitor, states, t0: float = 0.0) -> str:
    out = GraspOutcome.PENDING
    for k, s in enumerate(states):
        out = gm.update(t0 + k * DT, s)
    return out


def _close_onto(width: float, load: float, moving_after: bool, hold_s: float = 2.0) -> list[GripperState]:
    """Jaws closing from fully open onto ``width`` in 0.3 s, then resting there ``hold_s`` at ``load``; a
    position servo squeezing at its current limit keeps reporting "moving" (``moving_after``)."""
    n = int(0.3 / DT)
    closing = [GripperState(STROKE + (width - STROKE) * k / n, 0.0, True) for k in range(n)]
    return closing + [GripperState(width, load, moving_after)] * int(hold_s / DT)


@pytest.mark.parametrize("label", GRASPABLE)
def test_the_grasp_check_tells_held_empty_and_stalled_apart_on_every_object(label):
    """At the commanded force on the object's grasp width, the verdict is held whether or not the servo still
    says "moving" (the 35.9 mm screwdriver handle was called a stall); closed is empty; stuck unloaded, a stall."""
    grasp = grasping.best(LIBRARY[label], CONFIG)
    assert grasp is not None, f"{label}: no feasible grasp"
    force = CONFIG.robot.defaults.grip_force_sdk
    squeezed = grasp.width_mm - 0.1
    for moving in (False, True):
        gm = GraspMonitor.from_config(CONFIG)
        gm.start(0.0)
        assert _feed(gm, _close_onto(squeezed, force, moving)) == GraspOutcome.HOLDING, (label, moving)
        assert not gm.emergency_open
    gm = GraspMonitor.from_config(CONFIG)
    gm.start(0.0)
    assert _feed(gm, _close_onto(0.0, 0.3, moving_after=False)) == GraspOutcome.NOTHING
    gm = GraspMonitor.from_config(CONFIG)
    gm.start(0.0)
    assert _feed(gm, _close_onto(squeezed, 0.5, moving_after=True)) == GraspOutcome.STALL
    assert gm.emergency_open


def test_a_held_grasp_still_slips_when_the_load_goes():
    gm = GraspMonitor.from_config(CONFIG)
    gm.start(0.0)
    assert _feed(gm, _close_onto(35.9, 45.0, moving_after=True)) == GraspOutcome.HOLDING
    assert gm.update(10.0, GripperState(35.9, 1.0, True)) == GraspOutcome.SLIPPED


@pytest.mark.parametrize("label", GRASPABLE)
def test_every_graspable_object_gets_a_grasp_whose_opening_clears_it(label):
    """The opening leaves the descent clearance and the pose uncertainty on both sides of what the fingers
    pass, and never exceeds the stroke; the width is the object's between the pads."""
    s = manipulation(CONFIG).grasping
    grasp = grasping.best(LIBRARY[label], CONFIG)
    assert grasp is not None
    assert grasp.width_mm <= grasping.max_width_mm(CONFIG)
    assert grasp.width_mm + 2 * (s.descent_clearance_mm + s.position_uncertainty_mm) - 1e-6 <= grasp.opening_mm
    assert grasp.opening_mm <= STROKE
    if LIBRARY[label].grasp is not None:
        assert grasp.source == "hint"
        assert grasp.width_mm == pytest.approx(LIBRARY[label].grasp.width_mm, abs=1.0)


def test_objects_wider_than_the_stroke_admits_are_refused_with_the_reason():
    for label in ("cup", "tape"):                              # 80 and 100 mm cylinders
        assert grasping.best(LIBRARY[label], CONFIG) is None
        assert "stroke is 85 mm" in grasping.grasps(LIBRARY[label], CONFIG)[0].why


def test_objects_without_a_hint_get_one_from_their_shape():
    """The sponge (95 x 65 x 30) and the marker (130 x 20 x 20) have no grasp hint: across the narrow side."""
    for label, width in (("sponge", 65.0), ("marker", 20.0)):
        g = grasping.best(LIBRARY[label], CONFIG)
        assert g is not None and g.source.startswith("part") and g.width_mm == pytest.approx(width, abs=0.5)
        assert CONFIG.gripper.finger_below_tcp_mm < g.height_mm < LIBRARY[label].height_mm()


def test_the_opening_covers_a_wide_box_turned_by_the_yaw_uncertainty():
    """The 62 mm tea box at its grasp, turned by up to the yaw uncertainty: its wall inside the finger's band
    stays at least the descent clearance inside the opening."""
    spec, s, f = LIBRARY["tea_box"], manipulation(CONFIG).grasping, manipulation(CONFIG).fingers
    g = grasping.best(spec, CONFIG)
    assert g.opening_mm > 62.0 + 2 * s.descent_clearance_mm
    lo, hi = spec.bounds_mm()
    for turn in np.linspace(-s.yaw_uncertainty_deg, s.yaw_uncertainty_deg, 9):
        T = g.in_object @ kin.pose((0.0, 0.0, 0.0), (0.0, 0.0, float(turn)))
        corners = np.array([[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        inner = (np.linalg.inv(T) @ corners.T).T
        # the box's extent across the jaws within the finger's width: its faces are planes, so a corner bounds it
        band = np.abs(inner[:, 0]) <= f.pad_width_mm / 2 + 60.0
        assert np.abs(inner[band, 1]).max() * math.cos(math.radians(abs(turn))) <= g.opening_mm / 2


def test_regrasp_alternatives_turn_or_move():
    spec = LIBRARY["cube"]
    first = grasping.best(spec, CONFIG)
    others = grasping.alternatives(spec, CONFIG, first.in_object)
    assert others, "a cube can be taken across its other pair of faces"
    turn = abs(math.degrees(math.remainder(math.atan2(others[0].in_object[1, 0], others[0].in_object[0, 0])
                                           - math.atan2(first.in_object[1, 0], first.in_object[0, 0]), math.pi)))
    assert turn == pytest.approx(90.0, abs=1.0)


def test_a_slip_while_placing_is_blamed_on_the_held_object_not_the_destination():
    """After a slip during PLACE_ON (whose target is the tray) the recovery regrasps the screwdriver and a
    give-up says the screwdriver cannot be grasped, never the tray."""
    entries = {e.id: e for e in load_entries(CONFIG)}
    hits = [Hit.from_entry(entries[i], 0.5 - n * 0.01)
            for n, i in enumerate(["template-pick-and-place", "affordance-screwdriver", "safety-recovery-slip"])]
    world = ({"label": "screwdriver", "position_mm": [400.0, 100.0, 80.0], "yaw_deg": 0.0, "confidence": 0.9,
              "age_s": 0.5, "stale": False, "reachable": True},
             {"label": "tray", "position_mm": [450.0, -200.0, 46.0], "yaw_deg": 0.0, "confidence": 0.9, "age_s": 0.5,
              "stale": False, "reachable": True})
    req = PlanRequest(instruction="put the screwdriver on the tray", config=CONFIG, hits=tuple(hits), world=world)
    planner = OfflinePlanner()
    plan = planner.plan(req)
    place = next(s.index for s in plan.steps if s.action == "PLACE_ON")
    reason = "'screwdriver' slipped: grasp lost while moving (slipped)"
    new = planner.replan(req, ReplanContext(reason, place, "PLACE_ON", "tray", kind=FailureKind.SLIP, plan=plan))
    scan = next(s for s in new.steps if s.action == "SCAN_AREA")
    assert scan.params["target"] == "screwdriver"
    with pytest.raises(PlannerError, match="the screwdriver cannot be grasped reliably"):
        planner.replan(req, ReplanContext(reason, place, "PLACE_ON", "tray", kind=FailureKind.SLIP, plan=new,
                                          attempt=9))


@pytest.mark.parametrize("label, rpy, width", [
    ("bottle", (90.0, 0.0, 0.0), 66.0), ("can", (0.0, 90.0, 0.0), 66.0), ("box", (0.0, 90.0, 0.0), 50.0),
    ("screwdriver", (90.0, 0.0, 0.0), 40.0)])
def test_objects_lying_on_their_side_are_grasped_from_their_shape(label, rpy, width):
    """A bottle or can lying on its side is taken across its body, a box on its end across its 50 mm side, the
    screwdriver on its edge across its handle: grasps from the turned parts alone, the opening within the stroke."""
    lying = LIBRARY[label].resting(rpy)
    assert lying.check() == []                                   # lowest point at z = 0, a valid object
    lo, hi = lying.bounds_mm()
    assert np.allclose((lo[:2] + hi[:2]) / 2, 0.0, atol=1e-6)
    g = grasping.best(lying, CONFIG)
    assert g is not None and g.source.startswith("part")
    assert g.opening_mm <= STROKE and g.width_mm <= grasping.max_width_mm(CONFIG)
    assert any(abs(c.width_mm - width) < 1.0 for c in grasping.grasps(lying, CONFIG) if c.feasible)


def test_a_box_lying_on_its_broad_side_is_refused_across_sides_wider_than_the_stroke_admits():
    """The 70 x 50 x 90 box lying on its 70 x 90 face offers 70 and 90 mm across: wider than the stroke admits."""
    lying = LIBRARY["box"].resting((90.0, 0.0, 0.0))
    assert lying.height_mm() == pytest.approx(50.0)
    assert grasping.best(lying, CONFIG) is None
    assert "stroke is 85 mm" in grasping.grasps(lying, CONFIG)[0].why
