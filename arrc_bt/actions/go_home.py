"""GO_HOME: a joint move to the home configuration (``poses.home_joints_deg``), by default at
``defaults.joint_speed_deg_s``.

From a far corner of the table (a tray near the reach limit, a coverage view at the edge) the TCP would travel
more than the single-move limit in one command, and the safety gate rightly refuses that. The move home is
therefore sent as joint-space legs whose TCP stays within ``single_move_leg_factor × max_single_move_mm`` of
each leg's start, the same split the arc scan's views use (:func:`arrc_bt.actions.scan_area.joint_legs`); each
leg is gated on its own.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from arrc_bt.actions.registry import ActionDef, Param, common
from arrc_bt.lifecycle import Script

if TYPE_CHECKING:
    from arrc_bt.executor import CellExecutor
    from arrc_bt.plan import Step


def go_home(ex: CellExecutor, step: Step) -> Script:
    """Safety-gated joint legs to home; the home configuration is config, not a plan parameter."""
    from arrc_bt.actions.scan_area import joint_legs

    home = np.radians(ex.config.robot.poses.home_joints_deg)
    limit = ex.settings.single_move_leg_factor * ex.config.limits.max_single_move_mm
    legs = joint_legs(ex.q(), home, ex.offset, limit)
    for i, q in enumerate(legs):
        what = "go home" if len(legs) == 1 else f"go home ({i + 1}/{len(legs)})"
        yield from ex.move(ex.gated_joint(q, step.params["joint_speed_deg_s"]), what)


def _at_home(step: Step, held: str | None) -> dict[str, Any]:
    """The measured TCP at the home pose (at_home)."""
    return {"at_home": {}}


ACTION = ActionDef(
    "GO_HOME", "Joint move to the home configuration, in legs within the single-move limit.",
    common(joint_speed_deg_s=Param("number", "peak joint speed", "deg/s",
                                   ("plan_bounds.min_joint_speed_deg_s", "limits.max_joint_speed_deg_s"),
                                   default_key="defaults.joint_speed_deg_s")),
    go_home, success=_at_home)
