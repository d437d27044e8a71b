"""The main path, top to bottom: instruction → plan → tree → ticks → record.

:func:`run_task` is what ``arrc run`` does. It builds the cell through :func:`arrc_bt.backends.make_cell`
(the PyBullet twin by default), retrieves knowledge and plans (or reads a reviewed plan file), compiles the
plan into a guarded tree, ticks it at the control rate with the safety monitor watching every tick, and
writes the run record, whatever happens: success, failure, an invalid plan, Ctrl-C.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.actions import REGISTRY, prepare
from arrc_bt.backends import DEFAULT_BACKEND, get_backend, make_cell, sim_tools
from arrc_bt.compiler import Compiler
from arrc_bt.config import Config
from arrc_bt.config.rated import beyond_table_i, loud_line
from arrc_bt.context import TaskContext
from arrc_bt.executor import CellExecutor
from arrc_bt.lifecycle import ActionFailed
from arrc_bt.plan import Plan, Step, validate
from arrc_bt.ports import Cell
from arrc_bt.record import RunRecord, default_run_dir
from arrc_bt.render import review_text
from arrc_bt.runner import Observer, Pacer, Runner, RunResult, StopRequest
from arrc_bt.success import TaskVerdict


@dataclass
class RunOptions:
    """What ``arrc run`` was asked to do (see ``arrc run --help`` for each option)."""

    instruction: str = ""
    backend: str = DEFAULT_BACKEND
    scene: str = "default"
    seed: int = 0
    planner: str = "offline"
    rag: bool = True
    k: int | None = None              # entries retrieved; None: the configured default
    max_replans: int | None = None
    record_dir: Path | None = None
    gui: bool = False
    pace: float | None = None         # simulated seconds per wall-clock second (1.0: real time); None: flat out
    confirm: bool = False
    rate_hz: float | None = None
    plan_file: Path | None = None
    video: Path | None = None
    caps_off: bool = False
    renderer: str = "auto"
    chroma_url: str | None = None
    llm_url: str | None = None
    model: str | None = None
    timeout_s: float | None = None
    max_reprompts: int | None = None
    knowledge: Path | None = None
    kb_store: Path | None = None
    max_ticks: int | None = None
    ablations: frozenset[str] = frozenset()   # evaluation switches (arrc_bt.eval.conditions), recorded in the summary
    faults: tuple[tuple[str, float], ...] = ()  # injected faults (kind, rate), simulation only (arrc_bt.sim.faults)
    robot_ip: str | None = None       # xarm cell: the controller's IPv4 address
    gripper_port: str | None = None   # xarm cell: the Dynamixel serial device, or "emulated"
    camera: str | None = None         # xarm cell: the RealSense serial number, or "emulated"
    emulate: str | None = None        # xarm cell: "lockstep" or "realtime": the real SDKs on emulators of the twin
    clear_errors: bool = False        # xarm cell: the operator allows clearing controller errors
    dry_run: bool = False             # connect and check the cell, validate and render the plan; move nothing


@dataclass
class RunOutcome:
    success: bool
    reason: str
    record_dir: Path
    summary: dict[str, Any]
    result: RunResult | None = None


class CellMonitor:
    """Adapts the safety monitor to the runner: polls the cell's ports once per tick."""

    def __init__(self, monitor: Any, cell: Cell):
        self.monitor, self.cell = monitor, cell

    def update(self, now: float) -> Any:
        return self.monitor.poll(now, self.cell.arm, self.cell.gripper)


class ConfirmGate:
    """``--confirm``: ask a person before steps the validator marked high-risk; decline means refuse."""

    def __init__(self, inner: Any, ask: Callable[[str], str] = input):
        self.inner, self.ask = inner, ask

    def precheck(self, step: Step) -> str | None:
        reason = self.inner.precheck(step)
        if reason or not step.risks:
            return reason
        question = f"step {step.number} {step.describe()}: {'; '.join(step.risks)}. Run it? [y/N] "
        try:
            answer = self.ask(question)
        except EOFError:
            answer = ""
        return None if answer.strip().lower() in ("y", "yes") else "declined by the operator (--confirm)"


@dataclass
class Session:
    """Everything one run holds: the cell, the shared context, the executor, the monitor and the record.

    ``run_task`` uses it top to bottom; tests open one to tick a compiled plan themselves.
    """

    config: Config
    options: RunOptions
    cell: Cell
    context: TaskContext
    executor: CellExecutor
    monitor: Any
    record: RunRecord
    timings: dict[str, float] = field(default_factory=dict)
    tcp_trace: list[tuple[float, np.ndarray]] = field(default_factory=list)   # (t, TCP xyz mm), each tick
    verdict: TaskVerdict | None = None
    stop: StopRequest = field(default_factory=StopRequest)   # a Stop from another thread or a signal handler
    ask: Callable[[str], str] = input          # --confirm's question to the operator (the station asks its page)
    retreat_on_stop: bool = False              # after a Stop: hold, then rise to the safe height (the station)

    @classmethod
    def open(cls, config: Config, options: RunOptions) -> Session:
        from arrc_bt.objects import load_objects
        from arrc_bt.perception import TagPerception
        from arrc_bt.safety import SafetyMode, SafetyMonitor
        from arrc_bt.world import WorldModel

        t = time.perf_counter()
        prepare(config)              # the config's own action modules, and every bound the actions need
        cell = open_cell(config, options)
        try:
            mode = SafetyMode.for_cell(cell, caps_off=options.caps_off)
            record = RunRecord(Path(options.record_dir) if options.record_dir else default_run_dir())
            context = TaskContext.create(cell.clock, world=WorldModel.from_config(config),
                                         ablations=frozenset(options.ablations))
            context.events.subscribe(record.event)
            monitor = SafetyMonitor(config, mode=mode)
            executor = CellExecutor(cell, config, context, _perception(config, options, TagPerception, context),
                                    load_objects(config.objects_file), mode, monitor, actions=REGISTRY)
        except BaseException:
            cell.close()
            raise
        session = cls(config, options, cell, context, executor, monitor, record)
        session.timings["startup_s"] = time.perf_counter() - t
        return session

    @property
    def period(self) -> float:
        return 1.0 / (self.options.rate_hz or self.config.robot.control.rate_hz)

    def compile(self, plan: Plan, replanner: Any = None) -> Any:
        gate = ConfirmGate(self.executor, self.ask) if self.options.confirm else self.executor
        compiler = Compiler(self.config, self.executor, self.context, gate)
        return compiler.compile(plan, replanner, self.options.max_replans)

    def runner(self, task: Any, say: Callable[[str], None] | None = None,
               observers: Sequence[Observer] = ()) -> Runner:
        """A runner wired to the monitor, the trace, the snapshots file and progress lines (with ``say``).

        ``observers`` watch each tick after those (e.g. a film of the run); with ``options.pace`` a simulated
        run is then held to that pace (a real cell keeps the wall clock's own).
        """
        watch: list[Observer] = [_sampler(self.cell, self.record, self.period, self.tcp_trace, self.monitor)]
        if say is not None:
            watch.append(_progress(say))
        pace: list[Observer] = [Pacer(self.options.pace)] if self.options.pace and not self.cell.is_hardware else []
        return Runner(task, self.cell.advance, self.period, monitor=CellMonitor(self.monitor, self.cell),
                      observers=[*watch, *observers, *pace], on_interrupt=self.executor.hold,
                      on_snapshot=lambda snap: self.record.snapshot(snap.text), stop=self.stop)

    def max_ticks(self) -> int:
        d = self.config.robot.defaults
        return self.options.max_ticks or math.ceil((d.plan_timeout_s + 2 * d.retreat_timeout_s) / self.period)

    def finish(self, plan: Plan | None, status: str, reason: str, result: RunResult | None,
               wall0: float) -> dict[str, Any]:
        """Write the run's summary (``summary.json``) and close the record; returns the summary."""
        from arrc_bt.knowledge import kb_dir

        cell, config, context, options = self.cell, self.config, self.context, self.options
        now = cell.clock.now()
        state = context.state
        summary = {
            "instruction": options.instruction,
            "plan_file": str(options.plan_file) if options.plan_file else None,
            "backend": cell.backend,
            "cell": facts() if callable(facts := getattr(cell, "connect_facts", None)) else None,   # hardware
            "scene": options.scene,
            "seed": options.seed,
            "config_dir": str(config.root),
            "knowledge_dir": None if options.plan_file else str(kb_dir(options.knowledge)),
            "planner": "plan-file" if options.plan_file else options.planner,
            "rag": options.rag,
            "ablations": sorted(options.ablations),
            "faults": injected.report() if (injected := getattr(cell, "faults", None)) is not None else None,
            "max_replans": options.max_replans,
            "perception": type(self.executor.perception).__name__,
            "success": status == "SUCCESS",
            "status": status,
            "reason": reason,
            "check": self.verdict.to_json() if self.verdict is not None else None,
            "plan_valid": plan is not None,
            "plan_versions": len(state.plans),
            "replans": len(context.events.of_kind("replan")),
            "ticks": result.ticks if result else 0,
            "sim_time_s": round(now, 3),
            "wall_time_s": round(time.perf_counter() - wall0, 3),
            "timings_s": {k: round(v, 3) for k, v in self.timings.items()},
            "safety": self.monitor.report(),
            "failures": [f.to_json() for f in context.failures],
            "world": context.world.summary(now) if context.world is not None else [],
            "ground_truth": _truth_json(cell),
            "planning": state.planning.to_json(),
            "caps_beyond_table_i": beyond_table_i(config.limits),
            "height_map": self._save_height_map(),
        }
        self.record.finish(summary)
        return summary

    def _save_height_map(self) -> dict[str, Any] | None:
        """What the arm believed stands on the table (``height_map.npz``/``.png``), for a reviewer; None unscanned."""
        world = self.context.world
        height_map = getattr(world, "height_map", None)
        if height_map is None or not height_map.frames:
            return None
        files = height_map.save(self.record.folder)
        return {**height_map.summary(), "files": [f.name for f in files]}

    def close(self) -> None:
        self.cell.close()


def _perception(config: Config, options: RunOptions, tags: Any, context: TaskContext) -> Any:
    """Tag perception, or for the ``scripted`` evaluation baseline the scene file's nominal poses (no camera read),
    known from the start like a scripted cell's."""
    from arrc_bt.eval.nominal import NOMINAL_POSES, NominalPerception

    if NOMINAL_POSES not in options.ablations:
        return tags.from_config(config)
    nominal = NominalPerception.for_scene(config, options.scene, options.seed)
    assert context.world is not None
    context.world.update(nominal.observations(context.clock.now()))
    return nominal


def open_cell(config: Config, options: RunOptions) -> Cell:
    """The cell of ``options.backend``, given the run options that backend takes (sim: scene, seed, gui, renderer).

    Raises:
        arrc_bt.backends.BackendError: an unknown backend, or one that cannot load here.
    """
    row = get_backend(options.backend)
    return make_cell(config, row.name, **{name: getattr(options, name) for name in row.run_options})


def run_task(config: Config, options: RunOptions, say: Callable[[str], None] = print,
             stop: StopRequest | None = None, *, watch: Callable[[Session], Sequence[Observer]] | None = None,
             ask: Callable[[str], str] | None = None, retreat_on_stop: bool = False) -> RunOutcome:
    """Run one instruction (or plan file) on the chosen cell and write its record.

    Args:
        config: the loaded configuration.
        options: what to run and how.
        say: where progress lines go (the CLI prints; tests collect).
        stop: lets another thread (a Stop button) or a signal handler stop the run safely, like Ctrl-C.
        watch: given the open session, the observers to add to the runner (the station's live feed).
        ask: how ``--confirm`` asks the operator (default: the terminal).
        retreat_on_stop: after a stop request, rise to the safe height once the arm holds (the station's Stop).

    Returns:
        The outcome; in simulation ``success`` is judged by the simulator's ground truth, not by the tree alone.

    Raises:
        Exception: only for faults of our own (a bug, a broken install); the record is written first.
    """
    wall0 = time.perf_counter()
    if options.caps_off:
        say("!!! SAFETY CAPS OFF: evaluation ablation, simulation only !!!")
    if beyond_table_i(config.limits):               # caps looser than the paper's: said on every run
        say(loud_line(config.limits) or "")
    session = Session.open(config, options)
    if stop is not None:
        session.stop = stop
    if ask is not None:
        session.ask = ask
    session.retreat_on_stop = retreat_on_stop
    plan: Plan | None = None
    result: RunResult | None = None
    status, reason = "FAILURE", ""
    try:
        plan, planning = _first_plan(session, say)
        result = (_dry_run(session, plan, say) if options.dry_run
                  else _execute(session, plan, planning, say, watch(session) if watch is not None else ()))
        status, reason = result.status, result.reason
    except KeyboardInterrupt:
        session.executor.hold()
        why = session.stop.reason or "interrupted by the operator (Ctrl-C)"      # or a SIGTERM/SIGHUP
        status, reason = "INTERRUPTED", f"{why} before execution"
    except Exception as exc:
        from arrc_bt.plan import PlanError
        from arrc_bt.planners.base import PlannerError

        session.executor.hold()
        reason = f"invalid plan: {exc}" if isinstance(exc, PlanError) else f"{type(exc).__name__}: {exc}"
        if not isinstance(exc, (PlanError, PlannerError)):
            _fail_hard(session, plan, result, wall0, reason)
            raise
    try:
        session.verdict = _judge(session, status)
    except Exception as exc:          # a broken success hook (e.g. a user's action module): keep the record
        _fail_hard(session, plan, result, wall0, f"judging the task failed: {type(exc).__name__}: {exc}")
        raise
    success, status, reason = _outcome(status, reason, session.verdict)
    summary = session.finish(plan, status, reason, result, wall0)
    session.close()
    return RunOutcome(success=success, reason=reason, record_dir=session.record.folder, summary=summary,
                      result=result)


def _fail_hard(session: Session, plan: Plan | None, result: RunResult | None, wall0: float, reason: str) -> None:
    """A fault of our own (a bug, a broken install): write the record as ERROR and release the cell."""
    session.record.event({"t": session.cell.clock.now(), "event": "error", "error": reason})
    session.finish(plan, "ERROR", reason, result, wall0)
    session.close()


def _first_plan(session: Session, say: Callable[[str], None]) -> tuple[Plan, Any]:
    """The plan to run, read from ``--plan`` (validated, no planner) or planned; and the planning, if any."""
    from arrc_bt.planning import Planning

    options, record, timings = session.options, session.record, session.timings
    if options.plan_file is not None:
        plan = validate(Path(options.plan_file).read_bytes(), session.config)   # strict: encoding, size, keys
        record.plan(plan, note=f"from {options.plan_file}")
        record.prompt(f"(no planner: the plan was read from {options.plan_file} and validated)\n")
        say(f"plan: {options.plan_file} (validated, no planner)")
        return plan, None
    from arrc_bt.planners.offline import SurveyNeeded

    t = time.perf_counter()
    planning = Planning.create(session.config, options, session.context, record, say)
    timings["planner_setup_s"] = time.perf_counter() - t
    if planning.needs_survey() and not options.dry_run:   # "put everything on the tray" before anything was seen
        survey(session, planning, say)
    try:
        try:
            plan = planning.first_plan()
        except SurveyNeeded:                      # the planner's own word that it needs the world first
            if planning.survey is not None or options.dry_run:       # a dry run moves nothing, a survey would
                raise
            survey(session, planning, say)
            plan = planning.first_plan()
    finally:
        timings.update(planning.timings)
    for note in _not_honoured(planning):          # e.g. a speed over a cap: say so, it is in the record too
        say(f"note: {note}")
    return plan, planning


def survey(session: Session, planning: Any, say: Callable[[str], None]) -> dict[str, Any]:
    """Look over the whole reachable table before planning, for a request whose objects come from the world.

    A scan-only tree (SCAN_AREA with no target: the sweep, then views added until the coverage map says the
    reachable table is covered) is ticked like any plan, with the monitor watching; then the planner plans with
    what it saw, told that the world is complete. The record has the survey's plan (version 1), its
    ``scan_coverage`` event, a ``survey`` event, and the survey in the first planning call of ``summary.json``.
    """
    doc = {"goal": "survey the reachable table before planning",
           "reasoning": f"the instruction's objects come from the world ({planning.instruction!r}) and nothing "
                        "has been seen yet: look over the whole reachable table, then plan",
           "steps": [{"action": "OPEN_GRIPPER", "params": {}}, {"action": "SCAN_AREA", "params": {}}]}
    plan = validate(doc, session.config)
    session.record.plan(plan, note="survey before planning")
    say("survey: nothing seen yet and the instruction names what is there; looking over the reachable table")
    t = time.perf_counter()
    task = session.compile(plan, None)
    result = session.runner(task, say).run(max_ticks=session.max_ticks())
    session.timings["survey_s"] = time.perf_counter() - t
    if result.status == "INTERRUPTED":            # a Stop or Ctrl-C during the survey: no plan follows
        raise KeyboardInterrupt
    cover = session.executor.coverage
    now = session.cell.clock.now()
    seen = sorted({str(r["label"]) for r in session.context.world.summary(now)}) if session.context.world else []
    out = {"status": result.status, "reason": result.reason, "seen": seen,
           **({"views": cover.views, "covered_fraction": round(cover.fraction, 3)} if cover is not None else {}),
           "sim_time_s": round(now, 3)}
    session.context.events.emit("survey", **out)
    say(f"survey: {result.status.lower()}, saw {', '.join(seen) or 'nothing'}"
        + (f" ({cover.views} views, {100 * cover.fraction:.0f} % of the reachable table covered)" if cover else ""))
    planning.surveyed(out)
    return out


def _not_honoured(planning: Any) -> list[str]:
    """The planner's notes on what the instruction asked for that the plan does not do (and why)."""
    from arrc_bt.planners.offline import NOT_HONOURED

    results = getattr(planning, "results", None) or []
    return [n for n in (results[-1].notes if results else ()) if str(n).startswith(NOT_HONOURED)]


def _execute(session: Session, plan: Plan, planning: Any, say: Callable[[str], None],
             watchers: Sequence[Observer] = ()) -> RunResult:
    """Compile, show the tree, and tick it to the end (filming it with ``--video``)."""
    t = time.perf_counter()
    task = session.compile(plan, None if planning is None else planning.replanner())
    session.timings["compile_s"] = time.perf_counter() - t
    say(review_text(task.root, plan).rstrip())
    video = None
    if session.options.video is not None:
        video = sim_tools().video_recorder(session.cell, session.options.video)
    try:
        runner = session.runner(task, say, observers=[*([video] if video is not None else ()), *watchers])
        t, cpu = time.perf_counter(), time.process_time()
        result = runner.run(max_ticks=session.max_ticks())
        if result.status == "INTERRUPTED" and session.stop.is_set() and session.retreat_on_stop:
            _retreat_after_stop(session, runner)
        session.timings["execution_s"] = time.perf_counter() - t
        # What execution cost this process (all its threads): on a busy machine wall time says more about the load.
        session.timings["execution_cpu_s"] = time.process_time() - cpu
        return result
    finally:
        if video is not None:
            video.close()
            say(f"video: {session.options.video} ({video.frames} frames)")


def _retreat_after_stop(session: Session, runner: Runner) -> None:
    """After a Stop (the tree stopped, the arm held): the emergency retreat's capped rise to the safe height.

    Ticked like any action, with the runner's observers still watching (the trace, the live feed), within the
    configured retreat timeout; a retreat that cannot be planned leaves the arm holding, and says so.
    """
    from arrc_bt.lifecycle import EMERGENCY_RETREAT, Progress

    clock, events = session.cell.clock, session.context.events
    action = session.executor(EMERGENCY_RETREAT, None)
    events.emit("stop_retreat", phase="start")
    action.start(clock.now())
    deadline = clock.now() + session.config.robot.defaults.retreat_timeout_s
    progress = Progress.RUNNING
    while progress is Progress.RUNNING and clock.now() < deadline:
        progress = action.step(clock.now())
        for observe in runner.observers:
            observe(runner)
        session.cell.advance(session.period)
    if progress is Progress.RUNNING:
        action.cancel(clock.now())
    events.emit("stop_retreat", phase="end", result=progress.value, reason=action.reason,
                tcp_z_mm=round(float(session.executor.tcp()[2, 3]), 1))


def _dry_run(session: Session, plan: Plan, say: Callable[[str], None]) -> RunResult:
    """``--dry-run``: the cell is open and checked, the plan valid; show the tree and tick nothing."""
    task = session.compile(plan, None)
    say(review_text(task.root, plan).rstrip())
    return RunResult(status="DRY_RUN", ticks=0, sim_time_s=0.0, wall_time_s=0.0,
                     reason=f"dry run on the {session.cell.backend} cell: connected and checked, plan valid "
                            f"({len(plan.steps)} steps); nothing moved")


def _sampler(cell: Cell, record: RunRecord, period: float, tcp_trace: list[tuple[float, np.ndarray]],
             monitor: Any) -> Observer:
    """Each tick: one trace.csv row, and the TCP sample the success judge reads (``hovering``).

    The TCP position is the monitor's for the reading it judged this tick (``SafetyMonitor.tcp``): the same
    joints, so composing the chain again would only repeat its arithmetic.
    """
    last: list[tuple[float, float, float]] = []

    def sample(runner: Runner) -> None:
        q = cell.arm.joint_positions()
        p = monitor.tcp(q)
        speed = math.dist(p, last[0]) / period if last else 0.0
        last[:] = [p]
        now = cell.clock.now()
        tcp_trace.append((now, np.array(p)))
        g = cell.gripper.state()
        record.trace([now, *p, *map(math.degrees, q), float(g.width_mm), float(g.load), speed])

    return sample


def _progress(say: Callable[[str], None]) -> Observer:
    state = {"node": None}

    def on_tick(runner: Runner) -> None:
        tip = runner.task.root.tip()
        name = tip.name if tip is not None else ""
        if name != state["node"] and tip is not None and tip.status.value == "RUNNING":
            state["node"] = name
            say(f"  t={runner.context.clock.now():7.2f}s  tick {runner.tick_count:5d}  {name}")

    return on_tick


def _judge(session: Session, status: str) -> TaskVerdict | None:
    """Did the task do what it declared, by the world (ground truth in the twin), not by the tree's word?

    The conditions are the final plan's declared ``success`` (from its task template) plus whatever its steps
    establish that it did not declare: a declaration adds or tightens, never replaces, so a plan cannot grade
    itself. A condition that needs ground truth on a backend without it is reported as not judged.
    """
    from arrc_bt import success

    if not session.context.state.plans or status in ("ERROR", "DRY_RUN"):
        return None
    cell, config = session.cell, session.config
    declarations, source = success.for_plan(session.context.state.plans[-1], settings=config.success)
    executor = session.executor
    inputs = success.JudgeInputs(
        truth=cell.ground_truth, objects=executor.objects, world=session.context.world,
        tcp=executor.tcp(), now=cell.clock.now(), tcp_trace=session.tcp_trace,
        home_tcp=kin.fk(np.radians(config.robot.poses.home_joints_deg), executor.offset), settings=config.success,
        aimed=_admitted_grasps(executor, config))
    return success.judge(declarations, inputs, source)


def _admitted_grasps(executor: CellExecutor, config: Config) -> dict[str, np.ndarray]:
    """The grasps the executor aimed at that the object's shape admits (:func:`arrc_bt.grasping.check`): the judge
    measures a hover against the grasp actually chosen, never against one a plan or a bug made up."""
    from arrc_bt import grasping

    admitted = {}
    for label, G in executor.aimed.items():
        try:
            if grasping.check(executor.spec(label), G, config).feasible:
                admitted[label] = G
        except ActionFailed:
            continue
    return admitted


def _outcome(status: str, reason: str, verdict: TaskVerdict | None) -> tuple[bool, str, str]:
    """``(success, status, reason)``: a finished tree succeeds only when its declared condition holds."""
    if status == "DRY_RUN":
        return True, status, reason
    if status != "SUCCESS":
        return False, status, reason
    if verdict is None:
        return True, status, reason
    if verdict.ok is False:
        return False, "FAILURE", f"the tree finished but the task did not: {verdict.text()}"
    return True, status, verdict.text()       # ok None: nothing could be judged here; the text says why


def _truth_json(cell: Cell) -> dict[str, Any]:
    """Where every object really is (simulation only; empty on hardware)."""
    gt = cell.ground_truth
    truth: dict[str, Any] = {}
    if gt is None:
        return truth
    for label in gt.labels():
        xyz, quat = gt.object_pose(label)
        truth[label] = {"position_mm": [round(float(v), 2) for v in xyz],
                        "quaternion_xyzw": [round(float(v), 5) for v in quat]}
        with contextlib.suppress(KeyError, ValueError):
            truth[label]["tag_position_mm"] = [round(float(v), 2) for v in gt.tag_world_pose(label)[:3, 3]]
    return truth


def _mm(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.1f} mm"


def summary_text(outcome: RunOutcome) -> str:
    """The one-screen summary ``arrc run`` ends with."""
    s = outcome.summary
    safety = s["safety"]
    lines = [
        "",
        f"{'SUCCESS' if outcome.success else 'FAILED'}: {s['instruction'] or s['plan_file']}",
        *([f"  {'reason' if not outcome.success else 'check'}: {outcome.reason}"] if outcome.reason else []),
        f"  scene {s['scene']} (seed {s['seed']}), planner {s['planner']}{'' if s['rag'] else ' (no RAG)'}, "
        f"plan versions {s['plan_versions']}, replans {s['replans']}",
        f"  sim time {s['sim_time_s']:.1f} s in {s['wall_time_s']:.1f} s wall, {s['ticks']} ticks",
        f"  peak TCP speed {safety['peak_tcp_speed_mm_s']:.1f} mm/s (cap {safety['caps']['max_tcp_speed_mm_s']:g}), "
        f"peak joint speed {safety['peak_joint_speed_deg_s']:.1f} deg/s "
        f"(cap {safety['caps']['max_joint_speed_deg_s']:g}), min workspace margin "
        f"{_mm(safety['min_workspace_margin_mm'])}, violations {len(safety['violations'])}",
    ]
    for obj in s["world"]:
        tag = s["ground_truth"].get(obj["label"], {}).get("tag_position_mm")
        err = ""
        if tag is not None:
            err = f", {math.dist(tag, obj['position_mm']):.1f} mm from the true tag position"
        lines.append(f"  seen {obj['label']:<12} tag at {obj['position_mm']} mm, confidence {obj['confidence']}"
                     f"{', stale' if obj['stale'] else ''}{err}")
    lines.append(f"  record: {outcome.record_dir}")
    return "\n".join(lines)

