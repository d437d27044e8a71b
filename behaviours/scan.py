"""The fallback of an action's variants (SCAN_AREA: a horizontal sweep, then an arc scan).

An action may declare variants (:attr:`arrc_bt.actions.registry.ActionDef.variants`): kinds tried in
order until one succeeds. SCAN_AREA's are the horizontal sweep, which looks straight down from a fixed
height (objects under an overhang or beside a tall neighbour can hide their tags from it), and the arc scan,
which looks obliquely from LEFT, CENTER and RIGHT joint configurations (all from ``config/robot.yaml``).
Each variant is guarded on its own, so one variant's timeout does not eat the other's time.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import py_trees

from arrc_bt.plan import Step


def fallback(step: Step, kinds: Sequence[str], guarded: Callable[[str], py_trees.behaviour.Behaviour],
             name: str | None = None) -> py_trees.behaviour.Behaviour:
    """Build the subtree for a step with variants.

    Args:
        step: the step (its action and target name the selector when ``name`` is not given).
        kinds: the variant kinds, in the order they are tried.
        guarded: builds the guarded leaf for one variant kind.
        name: the selector's name (the action's label, e.g. ``Scan for tray: horizontal, then arc``).

    Returns:
        ``Selector[kinds...]`` for several variants; the single guarded variant otherwise.
    """
    if len(kinds) == 1:
        return guarded(kinds[0])
    name = name or f"{step.action} for {step.target or 'any object'}: " + ", then ".join(kinds)
    return py_trees.composites.Selector(name=name, memory=True, children=[guarded(k) for k in kinds])
