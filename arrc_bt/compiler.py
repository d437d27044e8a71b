"""Plan → py_trees tree.

The shape every plan compiles to (docs/ARCHITECTURE.md §5)::

    Selector "ARRC task"
    ├── Timeout <plan_timeout> (plan)
    │   └── Replan ≤<max_replans>
    │       └── Sequence "Plan: <goal>"
    │           ├── SafetyGate → Retry ×n → Timeout t → [1] ACTION(params)
    │           ├── SCAN_AREA → Selector[guarded horizontal sweep, guarded arc scan]
    │           └── ...
    └── EmergencyRetreat: Timeout → Retreat to safe height, then Task failed

Each step's leaf runs an executor action made by the :class:`~arrc_bt.lifecycle.ActionFactory`; the
guards take their parameters from the step (validated against config) and run on the context's clock.
Structure the plan does not spell out (a fallback of variants an action declares, such as SCAN_AREA's,
the replan node, the retreat) is added here, so a planner only ever chooses bounded parameters, never
control flow.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import py_trees

from arrc_bt.actions import REGISTRY
from arrc_bt.behaviours.action import ActionLeaf
from arrc_bt.behaviours.guards import Retry, SafetyGate, Timeout
from arrc_bt.behaviours.replan import Replan, Replanner
from arrc_bt.behaviours.retreat import emergency_retreat
from arrc_bt.behaviours.scan import fallback
from arrc_bt.config import Config
from arrc_bt.context import TaskContext
from arrc_bt.lifecycle import SCAN_ARC, SCAN_HORIZONTAL, ActionFactory, Gate, OpenGate
from arrc_bt.plan import Plan, Step

#: The evaluation ablation (``arrc eval --condition no-arc-fallback``): scans compile without their arc branch.
NO_ARC_FALLBACK = "no-arc-fallback"


@dataclass
class CompiledTask:
    """A compiled tree and the run's context it ticks on."""

    tree: py_trees.trees.BehaviourTree
    context: TaskContext

    @property
    def root(self) -> py_trees.behaviour.Behaviour:
        return self.tree.root

    @property
    def plans(self) -> list[Plan]:
        """Every plan version compiled, in order (grows when the Replan node swaps plans)."""
        return self.context.state.plans


def step_name(step: Step, kind: str | None = None) -> str:
    """The leaf's display name: the 1-based step number, the action and its parameters.

    A variant kind (SCAN_ARC for a SCAN_AREA step) shows its label instead of the step's parameters.
    """
    label = REGISTRY[kind].label if kind is not None and kind != step.action and kind in REGISTRY else ""
    if label:
        return f"[{step.number}] {kind} ({label}{', target=' + step.target if step.target else ''})"
    return f"[{step.number}] {step.describe()}"


class Compiler:
    """Builds trees for one run: the factory, gate and context are shared by every plan version.

    Args:
        config: the loaded configuration (defaults for timeouts, replans, the plan timeout).
        factory: makes executor actions.
        context: the run's shared context.
        gate: step pre-conditions (the safety gate); default none.
    """

    def __init__(self, config: Config, factory: ActionFactory, context: TaskContext, gate: Gate | None = None):
        self.config = config
        self.factory = factory
        self.context = context
        self.gate = gate or OpenGate()

    def guarded(self, step: Step, kind: str) -> py_trees.behaviour.Behaviour:
        """SafetyGate → Retry → Timeout → leaf for one action kind of a step."""
        leaf = ActionLeaf(step_name(step, kind), self.factory(kind, step), self.context, step)
        node: py_trees.behaviour.Behaviour = Timeout(leaf, self.context, step.timeout_sec, step)
        if step.retries > 0:
            node = Retry(node, self.context, step.retries, step)
        return SafetyGate(node, self.context, self.gate, step)

    def compile_step(self, step: Step) -> py_trees.behaviour.Behaviour:
        """One step behind its guards; an action that declares variants becomes a fallback of them, named by
        the action's label when it has one."""
        defn = REGISTRY[step.action]
        kinds = defn.variants(step) if defn.variants is not None else ()
        if SCAN_ARC in kinds and NO_ARC_FALLBACK in self.context.ablations:
            kinds = tuple(k for k in kinds if k != SCAN_ARC) or (SCAN_HORIZONTAL,)
            return fallback(step, kinds, lambda kind: self.guarded(step, kind))     # no label: no arc to name
        if kinds:
            name = defn.label.format(target=step.target or "any object") if defn.label else None
            return fallback(step, kinds, lambda kind: self.guarded(step, kind), name)
        return self.guarded(step, step.action)

    def compile_steps(self, plan: Plan) -> py_trees.behaviour.Behaviour:
        """The plan's own subtree: its steps in order, each behind its guards."""
        plans = self.context.state.plans
        plans.append(plan)
        self.context.events.emit("plan", version=len(plans), goal=plan.goal, steps=[s.describe() for s in plan.steps])
        return py_trees.composites.Sequence(
            name=f"Plan v{len(plans)}: {plan.goal}", memory=True,
            children=[self.compile_step(s) for s in plan.steps])

    def compile(self, plan: Plan, replanner: Replanner | None = None, max_replans: int | None = None,
                plan_timeout_s: float | None = None) -> CompiledTask:
        """Compile a validated plan into the full task tree (replan, plan timeout, emergency retreat)."""
        defaults = self.config.robot.defaults
        budget = defaults.max_replans if max_replans is None else max_replans
        replan = Replan(self.compile_steps(plan), self.context, self.compile_steps, replanner, budget)
        timed = Timeout(replan, self.context, plan_timeout_s or defaults.plan_timeout_s,
                        name=f"Plan timeout {plan_timeout_s or defaults.plan_timeout_s:g} s")
        retreat = emergency_retreat(self.factory, self.context, defaults.retreat_timeout_s)
        root = py_trees.composites.Selector(name="ARRC task", memory=True, children=[timed, retreat])
        return CompiledTask(tree=py_trees.trees.BehaviourTree(root), context=self.context)


def compile_plan(plan: Plan, config: Config, factory: ActionFactory, context: TaskContext,
                 gate: Gate | None = None, replanner: Callable | None = None,
                 max_replans: int | None = None) -> CompiledTask:
    """Compile ``plan`` into a task tree: the one-call form of :class:`Compiler`."""
    return Compiler(config, factory, context, gate).compile(plan, replanner, max_replans)
