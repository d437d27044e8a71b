"""EmergencyRetreat: the subtree that runs when the plan has failed for good.

It brings the arm to a safe height with a capped move, then fails with the plan's reason, so the task
ends FAILURE with the arm out of harm's way. The retreat has its own timeout so a stuck retreat cannot
hang the run.
"""

from __future__ import annotations

import py_trees

from arrc_bt.behaviours.action import ActionLeaf
from arrc_bt.behaviours.guards import Timeout
from arrc_bt.context import TaskContext
from arrc_bt.lifecycle import EMERGENCY_RETREAT, ActionFactory


def emergency_retreat(factory: ActionFactory, context: TaskContext, timeout_s: float) -> py_trees.composites.Sequence:
    """Build ``Sequence[Timeout[retreat leaf], Task failed]``."""
    leaf = ActionLeaf("Retreat to safe height", factory(EMERGENCY_RETREAT, None), context)
    return py_trees.composites.Sequence(
        name="EmergencyRetreat",
        memory=True,
        children=[Timeout(leaf, context, timeout_s), py_trees.behaviours.Failure(name="Task failed")],
    )
