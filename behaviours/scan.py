"""The SCAN_AREA fallback: a horizontal sweep first, an arc scan when the sweep did not see the target.

The horizontal sweep looks straight down from a fixed height; objects under an overhang or beside a tall
neighbour can hide their tags from it. The arc scan looks obliquely from LEFT, CENTER and RIGHT joint
configurations (all from ``config/robot.yaml``). Each variant is guarded on its own, so one variant's
timeout does not eat the other's time.
"""

from __future__ import annotations

from collections.abc import Callable

import py_trees

from arrc_bt.executor import SCAN_ARC, SCAN_HORIZONTAL
from arrc_bt.plan import Step

VARIANTS = {"horizontal": (SCAN_HORIZONTAL,), "arc": (SCAN_ARC,), "auto": (SCAN_HORIZONTAL, SCAN_ARC)}


def scan_fallback(step: Step, guarded: Callable[[str], py_trees.behaviour.Behaviour]) -> py_trees.behaviour.Behaviour:
    """Build the scan subtree for a SCAN_AREA step.

    Args:
        step: the SCAN_AREA step (its ``strategy`` picks the variants).
        guarded: builds the guarded leaf for one variant kind.

    Returns:
        ``Selector[horizontal, arc]`` for ``auto``; the single guarded variant otherwise.
    """
    kinds = VARIANTS[step.params.get("strategy", "auto")]
    if len(kinds) == 1:
        return guarded(kinds[0])
    target = step.target or "any object"
    return py_trees.composites.Selector(
        name=f"Scan for {target}: horizontal, then arc", memory=True, children=[guarded(k) for k in kinds])
