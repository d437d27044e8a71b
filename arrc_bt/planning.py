"""Planning for one run: retrieval, the chosen planner, replanning on failure, and what the record keeps.

This is the glue between the pieces ``arrc plan`` and ``arrc run`` share: it retrieves knowledge for the
instruction and the current world summary, asks the planner (which validates and, for LLMs, re-prompts),
and later turns a runtime failure from the tree into the planner's failure context for a replan. Every
plan version, the prompt and the planning statistics go into the run record.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from arrc_bt.config import Config
from arrc_bt.context import Failure as TreeFailure
from arrc_bt.context import TaskContext
from arrc_bt.plan import Plan


def make_planner(name: str, config: Config, retriever: Any = None, llm_url: str | None = None,
                 model: str | None = None) -> Any:
    """The planner called ``name``: ``offline`` (default), ``anthropic`` or ``openai`` (OpenAI-compatible)."""
    if name == "offline":
        from arrc_bt.planners.offline import OfflinePlanner

        return OfflinePlanner(retriever=retriever)
    if name == "anthropic":
        from arrc_bt.planners.anthropic import AnthropicPlanner

        return AnthropicPlanner(**({"model": model} if model else {}))
    if name == "openai":
        from arrc_bt.planners.openai_compat import OpenAICompatPlanner

        return OpenAICompatPlanner(**({"base_url": llm_url} if llm_url else {}), **({"model": model} if model else {}))
    raise ValueError(f"unknown planner {name!r} (offline, anthropic, openai)")


class Planning:
    """Retrieval + planner for one run; :meth:`replanner` gives the tree its Replan callback."""

    def __init__(self, config: Config, instruction: str, planner: Any, retriever: Any, context: TaskContext,
                 k: int = 5, use_rag: bool = True, flags: dict[str, Any] | None = None,
                 record: Any = None, say: Callable[[str], None] = print):
        self.config, self.instruction, self.planner, self.retriever = config, instruction, planner, retriever
        self.context, self.k, self.use_rag, self.flags = context, k, use_rag, flags or {}
        self.record, self.say = record, say
        self.results: list[Any] = []
        self.current: Plan | None = None

    @classmethod
    def create(cls, config: Config, options: Any, context: TaskContext, record: Any = None,
               say: Callable[[str], None] = print) -> Planning:
        from arrc_bt.knowledge import Retriever

        retriever = Retriever(config, chroma_url=options.chroma_url) if options.rag else None
        planner = make_planner(options.planner, config, retriever, options.llm_url, options.model)
        return cls(config, options.instruction, planner, retriever, context, options.k, options.rag,
                   {"scene": options.scene, "seed": options.seed}, record, say)

    def world(self) -> tuple[dict[str, Any], ...]:
        world = self.context.world
        return tuple(world.summary(self.context.clock.now())) if world is not None else ()

    def request(self, hits: tuple = ()) -> Any:
        from arrc_bt.planners.base import PlanRequest

        return PlanRequest(instruction=self.instruction, config=self.config, hits=hits, world=self.world(),
                           use_rag=self.use_rag, flags=self.flags)

    def retrieve(self) -> tuple:
        if not self.use_rag or self.retriever is None:
            return ()
        return tuple(self.retriever.retrieve(self.instruction, self.world(), k=self.k))

    def first_plan(self) -> Plan:
        """Retrieve, plan and record the first plan (raises the planner's error when there is none)."""
        hits = self.retrieve()
        if hits:
            self.say("retrieved: " + ", ".join(f"{h.id} ({h.score:.2f})" for h in hits))
        elif not self.use_rag:
            self.say("retrieval off (--no-rag): generic defaults")
        try:
            plan = self.planner.plan(self.request(hits))
        finally:
            self._keep("first plan")
        self.current = plan
        return plan

    def replanner(self, compiler: Any = None) -> Callable[[TreeFailure, int], Plan]:
        """The Replan node's callback: the tree's failure becomes the planner's failure context."""
        from arrc_bt.planners.base import Failure

        def replan(failure: TreeFailure, attempt: int) -> Plan:
            current = self.current
            target = None
            if current is not None and failure.step is not None and failure.step < len(current.steps):
                target = current.steps[failure.step].target
            context = Failure(reason=failure.reason, step_index=failure.step, action=failure.action, target=target,
                              world=self.world(), attempt=attempt, plan=current)
            self.say(f"replanning ({attempt}) after: {failure}")
            try:
                plan = self.planner.replan(self.request(self.retrieve()), context)
            finally:
                self._keep(f"replan {attempt} after: {failure}")
            self.current = plan
            return plan

        return replan

    def _keep(self, note: str) -> None:
        result = getattr(self.planner, "last_result", None)
        if result is None:
            return
        self.results.append(result)
        stats = self.context.data.setdefault("planning_stats", {"calls": []})
        stats["calls"].append({"note": note, **{k: v for k, v in result.to_json().items() if k != "plan"}})
        stats["first_try_valid"] = self.results[0].first_try_valid
        if self.record is not None:
            if result.prompt:
                self.record.prompt(result.prompt if len(self.results) == 1 else
                                   (self.record.folder / "prompt.txt").read_text(encoding="utf-8")
                                   + f"\n\n===== {note} =====\n" + result.prompt)
            if result.plan is not None:
                self.record.plan(result.plan, note=note)
