"""What the language-model planners share: prompt building, the re-prompt loop, the recorded result.

A subclass only opens a conversation (:meth:`LLMPlanner.conversation`): a callable that sends the first
prompt, or a re-prompt text, and returns the model's answer. Everything else (prompt, validation,
bounded re-prompting with the validator's errors, the record of attempts) is the same for every model.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from arrc_bt.plan import Plan
from arrc_bt.planners.base import PlannerError, PlanRequest, PlanResult, ReplanContext, reprompt_loop
from arrc_bt.prompt import Prompt, build_prompt, build_replan_prompt


class LLMPlanner:
    """Base of the model-backed planners.

    Args:
        knowledge: knowledge folder for exemplars (None = default).
        max_reprompts: overrides ``config.robot.defaults.max_reprompts``.
        exemplars: few-shot examples; None loads ``knowledge/exemplars``.
    """

    name = "llm"

    def __init__(self, knowledge: Any = None, max_reprompts: int | None = None,
                 exemplars: Sequence[Mapping[str, Any]] | None = None):
        self.knowledge = knowledge
        self.max_reprompts = max_reprompts
        self.exemplars = exemplars
        self.last_result: PlanResult | None = None
        self.last_prompt: Prompt | None = None

    def conversation(self, prompt: Prompt, request: PlanRequest) -> Callable[[str | None], Any]:
        """A stateful turn function: ``ask(None)`` sends the prompt, ``ask(text)`` a re-prompt."""
        raise NotImplementedError

    def prompt_for(self, request: PlanRequest) -> Prompt:
        """The prompt :meth:`plan` would send (``arrc plan --show-prompt``)."""
        return build_prompt(request.instruction, request.knowledge_hits, request.world, request.config,
                            self.exemplars, request.knowledge or self.knowledge)

    def plan(self, request: PlanRequest) -> Plan:
        return self._run(self.prompt_for(request), request)

    def replan(self, request: PlanRequest, failure: ReplanContext) -> Plan:
        prompt = build_replan_prompt(request.instruction, request.knowledge_hits, request.config, failure,
                                     request.world, self.exemplars, request.knowledge or self.knowledge)
        return self._run(prompt, request)

    def _run(self, prompt: Prompt, request: PlanRequest) -> Plan:
        self.last_prompt = prompt
        self.last_result = None
        ask = self.conversation(prompt, request)
        try:
            result = reprompt_loop(ask, request.config, self.name, max_reprompts=self.max_reprompts,
                                   prompt_text=prompt.text(), hit_ids=[h.id for h in request.knowledge_hits])
        except PlannerError as exc:
            self.last_result = exc.result
            raise
        self.last_result = result
        assert result.plan is not None
        return result.plan


def tool_schema(schema: Mapping[str, Any]) -> dict[str, Any]:
    """The plan schema as a tool's input schema: the ``$schema`` marker is left out, the rest is unchanged."""
    return {k: v for k, v in schema.items() if k != "$schema"}
