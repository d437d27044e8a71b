"""``config/planning.yaml``: retrieval sizes, the offline planner's working values, the model clients.

The values a plan carries (the offline planner's timeouts, its slip retreat) are checked against the plan
bounds of ``robot.yaml`` (:meth:`PlanningConfig.check_against`), so this file cannot widen them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from arrc_bt.config.loader import _non_negative, _positive
from arrc_bt.config.robot import Range, RobotConfig


@dataclass(frozen=True)
class RetrievalSettings:
    """How much knowledge a planner is given.

    Attributes:
        k: entries retrieved per instruction (the prompt grows with it; ``-k`` overrides it per call).
        templates: task templates retrieved on top of the ``k`` (a planner needs one whatever else ranks high).
        recovery_k: entries retrieved for a runtime failure when the offline planner looks for a recovery.
    """

    k: int
    templates: int
    recovery_k: int

    def check(self) -> list[tuple[str, str]]:
        return _positive(self, "k", "recovery_k") + _non_negative(self, "templates")


#: The tasks the offline planner's generic (no-retrieval) skeletons must cover.
GENERIC_TASKS = ("pick_and_place", "pick", "place_on", "scan")
#: Tasks a config may also give a skeleton for (the other tasks the lexicon's intents name).
OPTIONAL_GENERIC_TASKS = ("approach", "handover", "go_home", "release")


@dataclass(frozen=True)
class OfflineSettings:
    """The offline planner's working values (the plan bounds still bound every one of them).

    Attributes:
        generic: task -> its action sequence when no template is retrieved (the RAG-off ablation).
        generic_gripper_timeout_s: timeout of the generic skeletons' gripper steps, short so that the whole
            skeleton at the default step timeout fits ``defaults.plan_timeout_s``.
        slip_release_timeout_s: timeout of the OPEN_GRIPPER that starts a regrasp after a slip.
        slip_retreat_mm: how far the arm backs off before the re-scan of a regrasp.
        timeout_factor: a timeout recovery with no recovery entry multiplies the remaining steps' timeouts
            by this (capped by ``plan_bounds.timeout_sec``).
        honest_timeout_factor, honest_timeout_margin_s: a plan over ``defaults.plan_timeout_s`` first has its
            motion steps' timeouts set to what their motion can take: the longest path the step can travel in
            the workspace over its speed, times the factor, plus the margin (before any retry is dropped).
        home_joint_travel_deg: the most a joint turns on the way home (GO_HOME's bound is this over its speed).
        move_aside: after a collision refusal that names a tagged, graspable bystander (neither a target nor a
            destination of the plan), replan to move it onto the table out of the way and try again.
        move_aside_max: at most this many objects moved aside in one run (0: none).
        home_between_objects: a plan for several objects goes home between them (the template's GO_HOME after
            each), not only at the end.
    """

    generic: Mapping[str, tuple[str, ...]]
    generic_gripper_timeout_s: float
    slip_release_timeout_s: float
    slip_retreat_mm: float
    timeout_factor: float
    honest_timeout_factor: float = 1.5
    honest_timeout_margin_s: float = 5.0
    home_joint_travel_deg: float = 360.0
    move_aside: bool = True
    move_aside_max: int = 2
    home_between_objects: bool = True

    def check(self) -> list[tuple[str, str]]:
        problems = _positive(self, "generic_gripper_timeout_s", "slip_release_timeout_s", "slip_retreat_mm",
                             "honest_timeout_margin_s", "home_joint_travel_deg")
        problems += _non_negative(self, "move_aside_max")
        if not self.honest_timeout_factor >= 1:
            problems.append(("honest_timeout_factor", f"must be >= 1, got {self.honest_timeout_factor}"))
        if not self.timeout_factor > 1:
            problems.append(("timeout_factor", f"must be > 1 (it lengthens timeouts), got {self.timeout_factor}"))
        missing = [t for t in GENERIC_TASKS if t not in self.generic]
        if missing:
            problems.append(("generic", f"missing tasks {missing} (needs {list(GENERIC_TASKS)})"))
        for task in sorted(set(self.generic) - set(GENERIC_TASKS) - set(OPTIONAL_GENERIC_TASKS)):
            problems.append((f"generic.{task}", "unknown task (known: "
                             f"{', '.join((*GENERIC_TASKS, *OPTIONAL_GENERIC_TASKS))})"))
        problems += [(f"generic.{t}", "needs at least one action") for t, seq in self.generic.items() if not seq]
        return problems


@dataclass(frozen=True)
class ModelSettings:
    """How a model planner talks to its endpoint (``--timeout`` and ``--max-reprompts`` override per call).

    Attributes:
        timeout_s: the deadline of one plan call (s): every request, retry and wait on the endpoint within it.
        max_retries: the client library's own retries of transient errors (429, 5xx) before one is reported.
        max_tokens: the answer budget (a plan of the maximum length fits well inside 4096).
        temperature: sampling temperature (0 for repeatable plans); None = the endpoint's default, not sent.
    """

    timeout_s: float
    max_retries: int
    max_tokens: int
    temperature: float | None = None

    def check(self) -> list[tuple[str, str]]:
        problems = _positive(self, "timeout_s", "max_tokens") + _non_negative(self, "max_retries")
        if self.temperature is not None and not 0 <= self.temperature <= 2:
            problems.append(("temperature", f"must be in [0, 2], got {self.temperature}"))
        return problems

    def options(self) -> dict[str, Any]:
        """Keyword options for a planner's constructor (those set)."""
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}


@dataclass(frozen=True)
class PlanningConfig:
    """``config/planning.yaml``: retrieval sizes, the offline planner's working values, the model clients."""

    retrieval: RetrievalSettings
    offline: OfflineSettings
    anthropic: ModelSettings
    openai: ModelSettings

    def check_against(self, robot: RobotConfig) -> list[tuple[str, str]]:
        """The values a plan carries must lie inside the plan bounds of ``robot.yaml``."""
        off = self.offline
        checks = [(f"offline.{key}", getattr(off, key), "timeout_sec")
                  for key in ("generic_gripper_timeout_s", "slip_release_timeout_s")]
        checks.append(("offline.slip_retreat_mm", off.slip_retreat_mm, "retreat_mm"))
        problems = []
        for key, value, bound in checks:
            span = robot.plan_bounds.get(bound)
            if not isinstance(span, tuple):
                problems.append((key, f"robot.yaml has no plan_bounds.{bound} range to check {value} against"))
            elif value not in Range(*span):
                problems.append((key, f"{value} is outside robot.yaml plan_bounds.{bound} {list(span)}"))
        return problems
