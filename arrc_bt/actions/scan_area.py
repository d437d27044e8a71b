"""SCAN_AREA and its two variants: a horizontal sweep, then an arc scan if the target is still unseen.

The compiler builds SCAN_AREA as a fallback of its variants (each guarded on its own, so one variant's
timeout does not eat the other's time): ``SCAN_HORIZONTAL`` looks straight down from a fixed height, and
objects under an overhang or beside a tall neighbour can hide their tags from it; ``SCAN_ARC`` looks
obliquely from the LEFT, CENTER and RIGHT joint configurations (all from ``config/robot.yaml`` ``scan``).
SCAN_AREA itself has no script: only its variants run.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.actions._params import SPEED, target
from arrc_bt.actions.registry import ActionDef, Param, common
from arrc_bt.failures import FailureKind
from arrc_bt.lifecycle import SCAN_ARC, SCAN_HORIZONTAL, ActionFailed, Script

if TYPE_CHECKING:
    from arrc_bt.executor import CellExecutor
    from arrc_bt.plan import Step

#: strategy -> the variant kinds tried, in order
VARIANTS = {"horizontal": (SCAN_HORIZONTAL,), "arc": (SCAN_ARC,), "auto": (SCAN_HORIZONTAL, SCAN_ARC)}


def scan_horizontal(ex: CellExecutor, step: Step) -> Script:
    """Sweep the configured waypoints at a fixed height, looking down; stop early once the target is seen."""
    scan = ex.config.robot.scan.horizontal
    speed = min(step.params["speed_mm_s"], scan.speed_mm_s)
    yaw = math.degrees(math.atan2(ex.tcp()[1, 0], ex.tcp()[0, 0]))
    waypoints = list(scan.waypoints_xy_mm)
    here = ex.tcp()[:3, 3]
    if math.dist(waypoints[-1], here[:2]) < math.dist(waypoints[0], here[:2]):
        waypoints.reverse()                          # a second sweep starts from the end it is at
    views = [(f"sweep waypoint {i + 1}", ex.gated_line(kin.down_pose((x, y, scan.height_mm), yaw), speed))
             for i, (x, y) in enumerate(waypoints)]
    yield from look_around(ex, step, views, scan.dwell_s, "horizontal sweep")


def scan_arc(ex: CellExecutor, step: Step) -> Script:
    """Look obliquely from the LEFT, CENTER and RIGHT configurations; stop once the target is seen.

    The views are visited nearest first from wherever the arm is (after a sweep that may be the far end of
    the table), so no leg between views is longer than the single-move limit needs it to be.
    """
    arc = ex.config.robot.scan.arc
    views, here = list(arc.views()), ex.tcp()[:3, 3]
    order = []
    while views:
        nearest = min(views, key=lambda v: float(np.linalg.norm(kin.fk(np.radians(v[1]), ex.offset)[:3, 3] - here)))
        views.remove(nearest)
        order.append(nearest)
        here = kin.fk(np.radians(nearest[1]), ex.offset)[:3, 3]
    moves = [(f"arc view {name}", ex.gated_joint(np.radians(joints_deg), arc.joint_speed_deg_s))
             for name, joints_deg in order]
    yield from look_around(ex, step, moves, arc.dwell_s, "arc scan")


def look_around(ex: CellExecutor, step: Step, views: list[tuple[str, Callable[[np.ndarray], Any]]],
                dwell_s: float, what: str) -> Script:
    """Move to each view in turn and look; done as soon as the target is seen, a failure if it never is."""
    for name, plan_move in views:
        yield from ex.move(plan_move, name)
        yield from ex.observe(dwell_s)
        if step.target and ex.seen(step.target):
            return
    if not ex.seen(step.target):
        label = f"'{step.target}'" if step.target else "any tagged object"
        raise ActionFailed(f"{label} not seen by the {what}", FailureKind.NOT_FOUND)


def variants(step: Step) -> tuple[str, ...]:
    """The scan kinds the step's strategy tries, in order."""
    return VARIANTS[step.params.get("strategy", "auto")]


def _seen(step: Step, held: str | None) -> dict[str, Any] | None:
    """The target's tag seen where it truly is (seen), when the step names a target."""
    return {"seen": {"objects": [step.target]}} if step.target else None


_PARAMS = common(
    target=target("object that must be seen for the scan to succeed (optional)", required=False),
    strategy=Param("enum", "auto = horizontal, falling back to arc", "-", choices=tuple(VARIANTS), default="auto"),
    speed_mm_s=SPEED)

ACTIONS = [
    ActionDef("SCAN_AREA", "Look for objects: a horizontal sweep, then an arc scan if the target is unseen.",
              _PARAMS, success=_seen, variants=variants, label="Scan for {target}: horizontal, then arc"),
    ActionDef(SCAN_HORIZONTAL, "The horizontal sweep of SCAN_AREA (compiler kind).", _PARAMS, scan_horizontal,
              success=_seen, in_plan=False, label="horizontal sweep"),
    ActionDef(SCAN_ARC, "The arc scan of SCAN_AREA (compiler kind).", _PARAMS, scan_arc, success=_seen,
              in_plan=False, label="arc scan LEFT/CENTER/RIGHT"),
]
