"""The station's warm state: what ``arrc serve`` keeps loaded between instructions, and the one run at a time.

Warm: the embedding model and the knowledge store (one :class:`~arrc_bt.knowledge.Retriever`, indexed once),
the planner, and the validated configuration, so an instruction is planned without start-up cost. Each run
opens its own cell (a fresh twin in its scene: a run never inherits the last one's objects).

What runs is exactly the plan the operator reviewed: a preview is planned (or pasted) and validated, kept by
id, and ``Run`` hands that plan to :func:`arrc_bt.pipeline.run_task` as a plan file
(``runs/.reviewed/<run>.json``, which the record cites), where it is validated again, as ``arrc run --plan``
does. A refused plan has no id, so it cannot run.

Stop is the terminal's Ctrl-C and more: the runner cancels the running action and holds the arm, then the
emergency retreat's capped move takes it to the safe height (``run_task(retreat_on_stop=True)``).
"""

from __future__ import annotations

import itertools
import json
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from arrc_bt.config import Config
from arrc_bt.serve.live import Hub, LiveFeed
from arrc_bt.serve.trees import from_behaviour

KEEP_PREVIEWS = 50


class StationError(Exception):
    """A request the station refuses; ``status`` is the HTTP status the page gets."""

    def __init__(self, message: str, status: int = 400):
        super().__init__(message)
        self.status = status


@dataclass
class StationSettings:
    """What ``arrc serve`` was started with (the run options every run of this station shares)."""

    runs: Path = Path("runs")
    backend: str = "sim"
    scene: str = "default"
    seed: int = 0
    planner: str = "offline"
    knowledge: Path | None = None
    kb_store: Path | None = None
    confirm: bool = False
    rate_hz: float = 20.0
    max_ticks: int | None = None
    pace: float | None = None        # the twin held to this × real time (``arrc serve`` default 1); None: flat out


@dataclass
class Preview:
    id: str
    instruction: str
    plan: Any                                    # a validated arrc_bt.plan.Plan
    scene: str
    created: float = field(default_factory=time.time)


class Station:
    """Plans, validates, runs (one at a time), stops, and tells every page (see the module docstring)."""

    def __init__(self, config: Config, settings: StationSettings | None = None, hub: Hub | None = None):
        from arrc_bt.actions import prepare
        from arrc_bt.serve.security import Redactor

        self.config, self.settings = config, settings or StationSettings()
        prepare(config)
        self.redactor = Redactor()
        self.hub = hub or Hub(self.redactor.dumps)
        self._previews: OrderedDict[str, Preview] = OrderedDict()
        self._ids = itertools.count(1)
        self._lock = threading.Lock()
        self._run: dict[str, Any] | None = None
        self._thread: threading.Thread | None = None
        self._stop: Any = None
        self._question: dict[str, Any] | None = None
        self._answer = threading.Event()
        self._answer_yes = False
        self._last: dict[str, Any] | None = None
        self._feed: LiveFeed | None = None
        self._retriever: Any = None
        self._planner: Any = None
        self.timings: dict[str, float] = {}

    # ------------------------------------------------------------------------------------------ warm

    def warm(self) -> dict[str, float]:
        """Load the embedding model, index the knowledge store and make the planner; returns the seconds each took."""
        from arrc_bt.knowledge import Retriever
        from arrc_bt.knowledge.store import embedding_model
        from arrc_bt.planners import make_planner

        t = time.perf_counter()
        embedding_model()
        self.timings["model_s"] = time.perf_counter() - t
        t = time.perf_counter()
        s = self.settings
        self._retriever = Retriever(self.config, knowledge=s.knowledge, store=s.kb_store)
        self._retriever.collection()
        self.timings["index_s"] = time.perf_counter() - t
        self._planner = make_planner(s.planner, retriever=self._retriever, knowledge=s.knowledge, config=self.config)
        return dict(self.timings)

    # --------------------------------------------------------------------------------------- preview

    def preview(self, instruction: str | None = None, plan_text: str | None = None,
                scene: str | None = None) -> dict[str, Any]:
        """Plan an instruction (or validate a pasted plan) and compile it for review; nothing moves.

        Returns the page's view: retrieved entries with scores, the prompt, the plan or the validator's errors,
        the tree, the steps flagged high-risk, and the preview id ``Run`` needs (only for a valid plan).
        """
        scene = self._scene(scene)
        if plan_text is not None and plan_text.strip():
            return self._preview_plan_text(plan_text, instruction or "", scene)
        instruction = (instruction or "").strip()
        if not instruction:
            raise StationError("instruction: empty (type what the arm should do, or paste a plan)")
        if len(instruction) > 2000:
            raise StationError(f"instruction: {len(instruction)} characters (at most 2000)")
        return self._plan(instruction, scene, world=(), failure=None)

    def replan(self, preview_id: str) -> dict[str, Any]:
        """Ask the planner again for a preview's instruction, told how the last run of it ended (its failure and
        the world model it left), so the new plan answers what went wrong."""
        old = self._preview(preview_id)
        if not old.instruction:
            raise StationError(f"preview {preview_id}: a pasted plan has no instruction to replan")
        last = self._last if self._last and self._last.get("preview") == preview_id else None
        summary = (last or {}).get("summary") or {}
        failures = summary.get("failures") or []
        return self._plan(old.instruction, old.scene, world=tuple(summary.get("world") or ()),
                          failure=failures[-1] if failures else None, plan=old.plan)

    def _plan(self, instruction: str, scene: str, world: tuple, failure: dict[str, Any] | None,
              plan: Any = None) -> dict[str, Any]:
        from arrc_bt.plan import PlanError
        from arrc_bt.planners.base import PlannerError, PlanRequest, ReplanContext

        if self._planner is None:
            self.warm()
        t0 = time.perf_counter()
        hits = tuple(self._retriever.retrieve_for_planning(instruction, world))
        t_retrieval = time.perf_counter() - t0
        request = PlanRequest(instruction=instruction, config=self.config, hits=hits, world=world,
                              knowledge=self.settings.knowledge, flags={"scene": scene, "seed": self.settings.seed})
        errors: list[str] = []
        result_plan = None
        try:
            if failure is None:
                result_plan = self._planner.plan(request)
            else:
                context = ReplanContext(reason=str(failure.get("reason", "")), step_index=failure.get("step"),
                                        action=str(failure.get("action", "")), world=world, plan=plan, attempt=1)
                result_plan = self._planner.replan(request, context)
        except PlanError as err:
            errors = [str(i) for i in err.issues]
        except PlannerError as err:
            errors = [err.reason]
        result = getattr(self._planner, "last_result", None)
        attempts = [a.to_json() for a in getattr(result, "attempts", [])]
        for a in attempts:
            errors += [e for e in a["errors"] if e not in errors]
        view = {"instruction": instruction, "scene": scene, "replan_of": failure,
                "hits": [{**h.to_json(), "text": h.text[:600]} for h in hits],
                "prompt": self._prompt(request, result), "attempts": attempts,
                "timings_s": {"retrieval": round(t_retrieval, 4), "total": round(time.perf_counter() - t0, 4)}}
        return self._review(view, result_plan, errors)

    def _prompt(self, request: Any, result: Any) -> str:
        if result is not None and getattr(result, "prompt", ""):
            return str(result.prompt)
        from arrc_bt.planners import show_prompt

        return ("(offline planner: no model was called; this is the prompt an LLM planner would get)\n"
                + show_prompt(request.instruction, self.config, list(request.hits), request.world,
                              knowledge=request.knowledge))

    def _preview_plan_text(self, text: str, instruction: str, scene: str) -> dict[str, Any]:
        from arrc_bt.plan import PlanError, validate

        if len(text) > 200_000:
            raise StationError(f"plan: {len(text)} characters (at most 200000)")
        try:
            plan = validate(text, self.config)
            errors: list[str] = []
        except PlanError as err:
            plan, errors = None, [str(i) for i in err.issues]
        view = {"instruction": instruction, "scene": scene, "hits": [], "attempts": [], "replan_of": None,
                "prompt": "(no planner: the plan was pasted and validated)"}
        return self._review(view, plan, errors)

    def _review(self, view: dict[str, Any], plan: Any, errors: list[str]) -> dict[str, Any]:
        """Add the plan, the tree it compiles to and the flagged steps; keep it runnable when it is valid."""
        from arrc_bt.compiler import Compiler
        from arrc_bt.context import TaskContext
        from arrc_bt.lifecycle import review_only_factory
        from arrc_bt.ports import ManualClock

        view.update(valid=plan is not None, errors=errors, plan=None, tree=None, flagged=[], id=None)
        if plan is None:
            return view
        task = Compiler(self.config, review_only_factory, TaskContext.create(ManualClock())).compile(plan)
        pid = f"p{next(self._ids)}"
        self._previews[pid] = Preview(pid, view["instruction"], plan, view["scene"])
        while len(self._previews) > KEEP_PREVIEWS:
            self._previews.popitem(last=False)
        view.update(id=pid, plan=plan.to_json(), tree=from_behaviour(task.root),
                    flagged=[{"step": s.number, "action": s.action, "describe": s.describe(), "risks": list(s.risks)}
                             for s in plan.steps if s.risks])
        return view

    def _preview(self, preview_id: str) -> Preview:
        p = self._previews.get(str(preview_id))
        if p is None:
            raise StationError(f"preview {preview_id!r}: unknown (plan again: only a validated plan can run)", 404)
        return p

    def _scene(self, scene: str | None) -> str:
        scene = scene or self.settings.scene
        known = self.config.scene_names()
        if scene not in known:
            raise StationError(f"scene {scene!r}: unknown (known: {', '.join(known)})")
        return scene

    # ------------------------------------------------------------------------------------------ runs

    def start(self, preview_id: str, confirm: bool | None = None, film: bool = False) -> dict[str, Any]:
        """Run a reviewed plan on a fresh cell in its own thread; refused while another run is active."""
        from arrc_bt.record import default_run_dir
        from arrc_bt.runner import StopRequest

        preview = self._preview(preview_id)
        with self._lock:
            if self._run is not None:
                raise StationError(f"a run is already active ({self._run['id']}): stop it or wait for it", 409)
            folder = default_run_dir(self.settings.runs)
            reviewed = self.settings.runs / ".reviewed" / f"{folder.name}.json"     # the record cites it
            reviewed.parent.mkdir(parents=True, exist_ok=True)
            reviewed.write_text(json.dumps(preview.plan.to_json(), indent=2) + "\n", encoding="utf-8")
            self._stop = StopRequest()
            confirm = self.settings.confirm if confirm is None else bool(confirm)
            self._run = {"id": folder.name, "preview": preview.id, "instruction": preview.instruction,
                         "scene": preview.scene, "confirm": confirm, "phase": "starting", "started": time.time()}
            self.hub.reset()
            self._thread = threading.Thread(target=self._execute, args=(preview, folder, reviewed, confirm, film),
                                            name="arrc-serve-run", daemon=True)
            self._thread.start()
        self._publish_state()
        return self.state()

    def _execute(self, preview: Preview, folder: Path, reviewed: Path, confirm: bool, film: bool) -> None:
        from arrc_bt.pipeline import RunOptions, run_task

        s = self.settings
        options = RunOptions(instruction=preview.instruction, backend=s.backend, scene=preview.scene, seed=s.seed,
                             planner=s.planner, record_dir=folder, confirm=confirm,
                             plan_file=reviewed, knowledge=s.knowledge, kb_store=s.kb_store,
                             video=folder / "run.mp4" if film else None, max_ticks=s.max_ticks, pace=s.pace)
        feeds: list[LiveFeed] = []

        def watch(session: Any) -> list[Any]:
            feeds.append(LiveFeed(self.hub, session, rate_hz=s.rate_hz))
            self._feed = feeds[-1]
            self._phase("running")
            return feeds

        outcome: dict[str, Any]
        try:
            out = run_task(self.config, options, say=self._say, stop=self._stop, watch=watch, ask=self._ask,
                           retreat_on_stop=True)
            outcome = {"success": out.success, "status": out.summary["status"], "reason": out.reason,
                       "record": folder.name, "summary": out.summary}
        except Exception as exc:          # a fault of our own: the record was written as ERROR first
            outcome = {"success": False, "status": "ERROR", "reason": f"{type(exc).__name__}: {exc}",
                       "record": folder.name, "summary": None}
        finally:
            self._feed = None
            for feed in feeds:
                feed.close()
        with self._lock:
            self._last = {**outcome, "preview": preview.id}
            self._run, self._question = None, None
        self.hub.publish({"type": "done", **{k: v for k, v in outcome.items() if k != "summary"}})
        self._publish_state()

    def stop(self, reason: str = "stopped by the operator (station)") -> dict[str, Any]:
        """Stop the active run safely (cancel, hold, retreat); with nothing running there is nothing to do."""
        with self._lock:
            active = self._run is not None and self._stop is not None
            if active:
                self._stop.request(reason)
                self._run["phase"] = "stopping"
            self._answer_yes = False
            self._answer.set()
        self._publish_state()
        return {**self.state(), "stopped": active}

    def answer(self, question_id: str, yes: bool) -> dict[str, Any]:
        """The operator's answer to the confirmation the run is waiting for."""
        with self._lock:
            if self._question is None or self._question["id"] != question_id:
                raise StationError(f"confirmation {question_id!r}: no such question is waiting", 409)
            self._answer_yes = bool(yes)
            self._answer.set()
        return self.state()

    def _ask(self, question: str) -> str:
        """ConfirmGate's question, asked of every open page; the tick loop waits (the arm holds) until answered."""
        with self._lock:
            self._question = {"id": f"q{next(self._ids)}", "question": question}
            self._answer.clear()
            self._answer_yes = False
        if self._feed is not None:
            self._feed.publish_tree()
        self._publish_state()
        while not self._answer.wait(0.1):
            if self._stop is not None and self._stop.is_set():
                break
        with self._lock:
            yes = self._answer_yes and not (self._stop is not None and self._stop.is_set())
            self._question = None
        self._publish_state()
        return "y" if yes else "n"

    def wait(self, timeout: float | None = None) -> bool:
        """Wait for the active run's thread to end (tests, benchmarks); True when no run is left active."""
        thread = self._thread
        if thread is not None:
            thread.join(timeout)
        return self._run is None

    # ------------------------------------------------------------------------------------------ state

    def state(self) -> dict[str, Any]:
        with self._lock:
            last = None if self._last is None else {k: v for k, v in self._last.items() if k != "summary"}
            return {"type": "state", "run": dict(self._run) if self._run else None, "question": self._question,
                    "last": last, "pages": self.hub.pages,
                    "settings": {"backend": self.settings.backend, "scene": self.settings.scene,
                                 "scenes": self.config.scene_names(), "planner": self.settings.planner,
                                 "confirm": self.settings.confirm}}

    def _phase(self, phase: str) -> None:
        with self._lock:
            if self._run is not None and self._run["phase"] not in ("stopping",):
                self._run["phase"] = phase
        self._publish_state()

    def _publish_state(self) -> None:
        self.hub.publish(self.state())

    def _say(self, line: str) -> None:
        self.hub.publish({"type": "log", "line": line})
