"""WAIT: hold still for a while (e.g. to let an object settle); a held object is still watched."""

from __future__ import annotations

from typing import TYPE_CHECKING

from arrc_bt.actions.registry import ActionDef, Param, common
from arrc_bt.lifecycle import Script

if TYPE_CHECKING:
    from arrc_bt.executor import CellExecutor
    from arrc_bt.plan import Step


def wait(ex: CellExecutor, step: Step) -> Script:
    """Dwell, watching a held object's grasp every tick."""
    yield from ex.dwell(step.params["duration_sec"])


ACTION = ActionDef(
    "WAIT", "Hold still for a while (e.g. to let an object settle).",
    common(duration_sec=Param("number", "how long to wait", "s", "plan_bounds.wait_sec", required=True)),
    wait, moves_arm=False)
