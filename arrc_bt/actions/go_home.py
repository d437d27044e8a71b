"""GO_HOME: a joint move to the home configuration (``poses.home_joints_deg``), by default at
``defaults.joint_speed_deg_s``."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from arrc_bt.actions.registry import ActionDef, Param, common
from arrc_bt.lifecycle import Script

if TYPE_CHECKING:
    from arrc_bt.executor import CellExecutor
    from arrc_bt.plan import Step


def go_home(ex: CellExecutor, step: Step) -> Script:
    """One safety-gated joint move; the home configuration is config, not a plan parameter."""
    home = np.radians(ex.config.robot.poses.home_joints_deg)
    yield from ex.move(ex.gated_joint(home, step.params["joint_speed_deg_s"]), "go home")


def _at_home(step: Step, held: str | None) -> dict[str, Any]:
    """The measured TCP at the home pose (at_home)."""
    return {"at_home": {}}


ACTION = ActionDef(
    "GO_HOME", "Joint move to the home configuration.",
    common(joint_speed_deg_s=Param("number", "peak joint speed", "deg/s",
                                   ("plan_bounds.min_joint_speed_deg_s", "limits.max_joint_speed_deg_s"),
                                   default_key="defaults.joint_speed_deg_s")),
    go_home, success=_at_home)
