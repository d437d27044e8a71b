"""The planner protocol, its request and replan-context types, and the validate-and-re-prompt loop.

Every planner turns a :class:`PlanRequest` into a validated :class:`~arrc_bt.plan.Plan`; none returns
anything the validator has not accepted. Language models get the validator's exact errors back and try
again, a bounded number of times (``config.robot.defaults.max_reprompts``); each attempt is recorded in a
:class:`PlanResult` so evaluation can count plans valid at the first try and after re-prompts.

Model output is data: it is parsed as JSON and validated, never evaluated.
"""

from __future__ import annotations

import json
import re
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

from arrc_bt.config import Config
from arrc_bt.failures import FailureKind
from arrc_bt.knowledge import Hit
from arrc_bt.plan import Plan, PlanError, PlanIssue, validate


class PlannerError(RuntimeError):
    """A planner could not produce a valid plan; the message says why (and what to do, where possible).

    Attributes:
        reason: the short reason.
        result: the attempts made so far, when the failure came from the re-prompt loop.
    """

    def __init__(self, reason: str, result: PlanResult | None = None):
        self.reason = reason
        self.result = result
        super().__init__(reason)


@dataclass(frozen=True)
class PlanRequest:
    """What a planner is asked.

    Attributes:
        instruction: the user's instruction, verbatim.
        config: the cell's configuration (limits, defaults, max_reprompts).
        hits: retrieved knowledge entries, best first (empty when retrieval is off).
        world: the world summary, one dict per object (label, position_mm, yaw_deg, confidence, age_s,
            stale, reachable[, reason]) as ``World.summary(now)`` returns it.
        use_rag: False for the "RAG off" ablation: planners must then ignore ``hits``.
        knowledge: the knowledge folder (lexicon and exemplars); None = the default folder.
        flags: free-form options (e.g. ``{"scene": "default"}``), recorded with the plan.
        held: what the gripper holds when the planner is asked (None = nothing, or not known): a template's
            ``$held`` success role needs it, or its condition is dropped.
    """

    instruction: str
    config: Config
    hits: tuple[Hit, ...] = ()
    world: tuple[Mapping[str, Any], ...] = ()
    use_rag: bool = True
    knowledge: Any = None
    flags: Mapping[str, Any] = field(default_factory=dict)
    held: str | None = None

    @property
    def knowledge_hits(self) -> tuple[Hit, ...]:
        return self.hits if self.use_rag else ()


@dataclass(frozen=True)
class ReplanContext:
    """What a planner is told about the runtime failure a replan answers.

    Built by :meth:`arrc_bt.planning.Planning.replanner` from the tree's :class:`arrc_bt.failures.Failure`,
    with what a planner needs besides it: the plan that failed, the world now, the attempt number.

    Attributes:
        reason: the failed step's reason, e.g. ``"target 'bottle' not observed"``.
        step_index: 0-based index of the failed step in ``plan`` (None for plan-level failures).
        action: the failed step's action.
        target: the object the failed step was about, if any.
        world: the world summary at the time of failure.
        attempt: 1 for the first replan of this run, 2 for the second, ...
        plan: the plan that failed (planners continue from the failed step).
        hits: knowledge retrieved for the failure (e.g. recovery entries), if the caller queried for them.
        kind: the tree's classification, if it has one; for :attr:`FailureKind.FAILED` or None the reason
            text decides.
    """

    reason: str
    step_index: int | None = None
    action: str = ""
    target: str | None = None
    world: tuple[Mapping[str, Any], ...] = ()
    attempt: int = 1
    plan: Plan | None = None
    hits: tuple[Hit, ...] = ()
    kind: FailureKind | None = None

    def to_json(self) -> dict[str, Any]:
        return {"reason": self.reason, "kind": None if self.kind is None else self.kind.value,
                "step": None if self.step_index is None else self.step_index + 1,
                "action": self.action, "target": self.target, "attempt": self.attempt}


@dataclass(frozen=True)
class Attempt:
    """One answer of a planner: the raw text, and the validator's verdict on it."""

    number: int                          # 1 = first try
    raw: str
    valid: bool
    issues: tuple[PlanIssue, ...] = ()
    seconds: float = 0.0

    @property
    def errors(self) -> list[str]:
        return [str(i) for i in self.issues]

    def to_json(self) -> dict[str, Any]:
        return {"attempt": self.number, "valid": self.valid, "errors": self.errors, "raw": self.raw[:4000],
                "seconds": round(self.seconds, 4)}


@dataclass
class PlanResult:
    """The outcome of planning with every attempt, for the run record and the evaluation."""

    planner: str
    plan: Plan | None = None
    attempts: list[Attempt] = field(default_factory=list)
    prompt: str = ""
    hit_ids: tuple[str, ...] = ()
    notes: list[str] = field(default_factory=list)

    @property
    def valid(self) -> bool:
        return self.plan is not None

    @property
    def first_try_valid(self) -> bool:
        return bool(self.attempts) and self.attempts[0].valid

    @property
    def valid_after_reprompts(self) -> bool:
        """Valid, but only after at least one re-prompt."""
        return self.valid and not self.first_try_valid

    @property
    def reprompts(self) -> int:
        return max(0, len(self.attempts) - 1)

    def to_json(self) -> dict[str, Any]:
        return {"planner": self.planner, "valid": self.valid, "first_try_valid": self.first_try_valid,
                "valid_after_reprompts": self.valid_after_reprompts, "reprompts": self.reprompts,
                "retrieved": list(self.hit_ids), "notes": list(self.notes),
                "attempts": [a.to_json() for a in self.attempts],
                "plan": None if self.plan is None else self.plan.to_json()}


@runtime_checkable
class Planner(Protocol):
    """What ``arrc plan`` / ``arrc run`` call. ``last_result`` holds the attempts of the latest call."""

    name: str
    last_result: PlanResult | None

    def plan(self, request: PlanRequest) -> Plan: ...

    def replan(self, request: PlanRequest, failure: ReplanContext) -> Plan: ...


# --------------------------------------------------------------------------------------- JSON from text


_FENCE = re.compile(r"```(?:json|JSON)?\s*\n(.*?)```", re.S)


def extract_json(text: str) -> str:
    """The plan's JSON inside a model's reply: a fenced block, else the first balanced ``{...}``, else the text.

    Returns text for :func:`arrc_bt.plan.validate` to parse, so a reply with no JSON still yields the
    validator's own "not valid JSON" error (with line and column) to send back.
    """
    s = text.strip()
    if s.startswith("{"):
        return s
    m = _FENCE.search(s)
    if m:
        return m.group(1).strip()
    start = s.find("{")
    if start < 0:
        return s
    depth, in_str, esc = 0, False, False
    for i in range(start, len(s)):
        c = s[i]
        if in_str:
            if esc:
                esc = False
            elif c == "\\":
                esc = True
            elif c == '"':
                in_str = False
        elif c == '"':
            in_str = True
        elif c == "{":
            depth += 1
        elif c == "}":
            depth -= 1
            if depth == 0:
                return s[start:i + 1]
    return s[start:]


def check_answer(answer: Any, cfg: Config) -> tuple[Plan | None, tuple[PlanIssue, ...], str]:
    """Validate one model answer (text or already-parsed data). Returns (plan or None, issues, raw text)."""
    if isinstance(answer, (dict, list)):
        raw = json.dumps(answer, sort_keys=True)
        data: Any = answer
    else:
        raw = "" if answer is None else str(answer)
        data = extract_json(raw)
        if not data.strip():
            return None, (PlanIssue(None, "$", "", None, "empty answer: expected a JSON plan object"),), raw
    try:
        return validate(data, cfg), (), raw
    except PlanError as exc:
        return None, tuple(exc.issues), raw
    except (TypeError, ValueError, RecursionError) as exc:     # data so odd the validator cannot even walk it
        return None, (PlanIssue(None, "$", raw[:80], None, f"unusable answer: {exc}"),), raw


# ------------------------------------------------------------------------------------- re-prompt loop


def reprompt_loop(ask: Callable[[str | None], Any], cfg: Config, planner: str,
                  feedback: Callable[[str, Sequence[PlanIssue], int], str] | None = None,
                  max_reprompts: int | None = None, prompt_text: str = "",
                  hit_ids: Sequence[str] = ()) -> PlanResult:
    """Ask, validate, and send the exact validator errors back until the plan is valid or attempts run out.

    Args:
        ask: one turn of a conversation the caller keeps: called with ``None`` for the first answer, then
            with the re-prompt text (the validator's errors); returns the model's answer as text or parsed
            JSON. Transport problems must raise :class:`PlannerError`: they are not re-prompted.
        cfg: the config to validate against; ``cfg.robot.defaults.max_reprompts`` bounds the loop.
        planner: name recorded in the result.
        feedback: builds the re-prompt from (raw answer, issues, attempt number);
            default :func:`arrc_bt.prompt.feedback_text`.
        max_reprompts: overrides the config's bound.

    Returns:
        A :class:`PlanResult` whose ``plan`` is valid.

    Raises:
        PlannerError: every attempt was invalid; ``.result`` holds them all and the message lists each
            attempt's errors.
    """
    if feedback is None:
        from arrc_bt.prompt import feedback_text as feedback
    limit = cfg.robot.defaults.max_reprompts if max_reprompts is None else max_reprompts
    result = PlanResult(planner=planner, prompt=prompt_text, hit_ids=tuple(hit_ids))
    message: str | None = None
    for n in range(1, limit + 2):
        t0 = time.perf_counter()
        try:
            answer = ask(message)
        except PlannerError as exc:        # a transport failure mid-way keeps the attempts made before it
            if exc.result is None:
                exc.result = result
            raise
        plan, issues, raw = check_answer(answer, cfg)
        result.attempts.append(Attempt(n, raw, plan is not None, issues, time.perf_counter() - t0))
        if plan is not None:
            result.plan = plan
            return result
        message = feedback(raw, issues, n)
    lines = [f"{planner} planner gave no valid plan in {len(result.attempts)} attempts "
             f"(1 + {limit} re-prompts, defaults.max_reprompts):"]
    for a in result.attempts:
        lines.append(f"  attempt {a.number}:")
        lines += [f"    - {e}" for e in a.errors]
    raise PlannerError("\n".join(lines), result)
