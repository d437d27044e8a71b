"""What success means for a task, declared as data and judged against the world.

The tree's own word ("every leaf succeeded") is not proof: a screwdriver released on the tray's wall rolls
off, a box toppled by a carry still lets the tree finish. So each task says what its end state is, and in
simulation the verdict comes from the simulator's ground truth, for any destination.

A declaration is a list of conditions, each a one-key mapping ``{condition: {argument: value}}``:

    success:
      - placed: {object: $target, "on": $destination}     # quoted: YAML reads a bare on as true

Conditions (lengths in mm; ``[...]`` arguments are optional, with their defaults in ``config/success.yaml``):

- ``inside``: {object, container, [margin_mm]}: the object rests in the container's open volume: its centre
  of mass over the inner floor, its lowest point below the walls' top, not held.
- ``resting_on``: {object, surface, [gap_mm, max_tilt_deg, margin_mm]}: the object rests on top of the
  surface object (or ``table``): its centre of mass over the surface's top face, its lowest point within
  ``gap_mm`` of that face, touching it, both upright within ``max_tilt_deg``, not held.
- ``placed``: {object, on, ...}: ``inside`` when ``on`` is a container (its spec has ``container`` or its
  role is ``container``), else ``resting_on``.
- ``at_pose``: {object, xyz_mm, [tolerance_mm]}: the object's frame origin is within tolerance of xyz_mm.
- ``seen``: {objects: [labels], [tolerance_mm]}: every listed object has a world-model estimate near its true
  tag position.
- ``hovering``: {object, [height_mm, tolerance_mm, dwell_s]}: the TCP held still ``height_mm`` above the
  object's grasp point for ``dwell_s`` (the grasp the executor aimed at, when the object's shape admits it; else
  the declared one). Hovering is a moment of a task, not its end (the approach template
  rises and goes home after its look), so it is judged over the TCP trace when one is given.
- ``holding``: {object, [min_lift_mm]}: the gripper holds the object off the table.
- ``released``: {[object]}: the robot touches nothing (or not that object): the gripper let go.
- ``at_home``: {[tolerance_mm]}: the measured TCP is at the home pose.
- ``tcp_at``: {xyz_mm, [tolerance_mm]}: the measured TCP is at a position (what ``MOVE_TO_POSE`` establishes).

The thresholds (``gap_mm``, tilt, tolerances, ...) are data: their defaults, and the tight range a declaration
may set each within, are in ``config/success.yaml`` (:class:`arrc_bt.config.SuccessSettings`, given to the judge
as ``JudgeInputs.settings``; the shipped file's values when none is given).

Task templates in ``knowledge/`` declare ``success`` in their front matter with ``$target`` /
``$destination`` / ``$held`` placeholders; the offline planner instantiates it (:func:`instantiate`) into
the plan's optional top-level ``success`` key. Every action of the registry declares the condition its step
establishes, so the plan's steps imply conditions too (:func:`derive`). A plan is judged by both
(:func:`for_plan`): its declaration adds conditions or tightens the derived ones, and never replaces them, so a
plan cannot grade itself (a plan for "place it on the tray" that declares only ``released`` is still judged by
the object placed on the tray).

On hardware there is no ground truth: conditions about objects are not judged (``ok`` None, with the reason),
never guessed. Conditions about the measured TCP (``at_home``, ``tcp_at``) are judged everywhere.

The package keeps one concept per module: :mod:`~arrc_bt.success.conditions` (the vocabulary),
:mod:`~arrc_bt.success.declarations` (schema, checking, instantiate/derive/for_plan),
:mod:`~arrc_bt.success.verdicts` (what a judgement takes and returns) and :mod:`~arrc_bt.success.judges` (the
per-condition judges and :func:`judge`). Every name is re-exported here: ``from arrc_bt.success import X``.
"""

from __future__ import annotations

from arrc_bt.success.conditions import (
    ARGS,
    ROLES,
    TABLE,
    TCP_CONDITIONS,
    Arg,
    Declaration,
    coordinate_bounds,
    max_labels,
    thresholds,
)
from arrc_bt.success.declarations import check_declaration, declaration_schema, derive, for_plan, instantiate
from arrc_bt.success.judges import (
    judge,
    judge_at_home,
    judge_at_pose,
    judge_holding,
    judge_hovering,
    judge_inside,
    judge_placed,
    judge_released,
    judge_resting_on,
    judge_seen,
    judge_tcp_at,
)
from arrc_bt.success.verdicts import JudgeInputs, TaskVerdict, Verdict

__all__ = [
    "ARGS", "ROLES", "TABLE", "TCP_CONDITIONS", "Arg", "Declaration", "JudgeInputs", "TaskVerdict",
    "Verdict", "check_declaration", "coordinate_bounds", "declaration_schema", "derive", "for_plan", "instantiate",
    "judge", "judge_at_home", "judge_at_pose", "judge_holding", "judge_hovering", "judge_inside", "judge_placed",
    "judge_released", "judge_resting_on", "judge_seen", "judge_tcp_at", "max_labels", "thresholds",
]
