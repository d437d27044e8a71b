"""The ``arrc`` command.

Exit codes: 0 success, 1 the task failed, 2 usage or configuration error (a bad plan file, an unknown
backend: nothing ran). Heavy libraries (torch, PyBullet, chromadb) are imported only by the sub-commands
that need them, so ``arrc validate`` and ``arrc render`` answer at once, and the simulator is reached only
through :mod:`arrc_bt.backends`, so every command but the twin's runs where PyBullet is absent.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from arrc_bt import strict, terminal
from arrc_bt.actions import prepare
from arrc_bt.backends import BACKENDS, DEFAULT_BACKEND, BackendError, check_rate, get_backend, make_cell, sim_tools
from arrc_bt.config import Config, ConfigError, Control, load_config
from arrc_bt.knowledge import KnowledgeError
from arrc_bt.plan import PlanError, plan_schema, validate
from arrc_bt.record import RecordError

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2

#: Packages that bring sub-commands of their own; each module has ``add_parser(sub)``.
COMMAND_MODULES = ("arrc_bt.hardware.commands", "arrc_bt.eval.commands", "arrc_bt.serve.commands")


#: ``arrc_bt.calibration.MIN_POSES``, repeated so that building the parser does not load OpenCV (a test keeps them
#: equal).
MIN_HAND_EYE_POSES = 4
#: The largest seed a scene accepts (numpy seeds are 32-bit).
MAX_SEED = 2**32 - 1


class UsageError(Exception):
    """A mistake in what the user asked for; printed without a traceback, exit 2."""


def count_arg(minimum: int, maximum: int | None = None) -> Any:
    """An argparse type: an integer in ``[minimum, maximum]``, refused (exit 2) with the bound it broke."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {terminal.one_line(text, 40)!r}") \
                from None
        if value < minimum or (maximum is not None and value > maximum):
            bound = f"at least {minimum}" if maximum is None else f"from {minimum} to {maximum}"
            raise argparse.ArgumentTypeError(f"{value}: give {bound}")
        return value

    parse.__name__ = "count"
    return parse


def positive_seconds(text: str) -> float:
    """An argparse type: a finite number of seconds > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {terminal.one_line(text, 40)!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"{text}: give a finite number of seconds > 0")
    return value


def _read_plan(path: str, cfg: Config):
    p = Path(path)
    if not p.is_file():
        raise UsageError(f"{path}: no such plan file")
    try:
        text = strict.read_text(p, strict.MAX_PLAN_BYTES, "plan file")   # size and encoding before parsing
    except strict.StrictError as err:
        raise UsageError(str(err)) from None
    try:
        return validate(text, cfg)
    except PlanError as err:
        raise PlanFileError(path, err) from None


def _check_instruction(text: str | None) -> None:
    """An instruction must say something, and be a sentence or a paragraph, not a document."""
    if text is None:
        return
    if not text.strip():
        raise UsageError("the instruction is empty: say what to do, e.g. \"pick up the screwdriver and place it "
                         "on the tray\"")
    if len(text) > strict.MAX_INSTRUCTION_CHARS:
        raise UsageError(f"the instruction is {len(text)} characters long, more than the "
                         f"{strict.MAX_INSTRUCTION_CHARS} an instruction may have: {terminal.one_line(text, 60)}")


def _check_out_file(option: str, path: str) -> None:
    """A file we are to write: its folder must exist, and it must not be a folder itself."""
    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{option} {path}: is a folder; give a file name")
    if not p.parent.is_dir():
        raise UsageError(f"{option} {path}: the folder {p.parent} does not exist")


def _check_out_dir(option: str, path: str, force: bool = False) -> None:
    """A folder we are to write into (created if missing): it must not be a file, nor hold anything unless
    ``force`` (as ``--record`` and ``init`` treat theirs: what is there is not written over unasked)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UsageError(f"{option} {path}: is a file, not a folder")
    entries = sorted(e.name for e in p.iterdir()) if p.is_dir() else []
    if entries and not force:
        shown = ", ".join(entries[:4]) + (", ..." if len(entries) > 4 else "")
        raise UsageError(f"{option} {path}: the folder is not empty ({shown}); give a new or empty folder, or "
                         "--force to write into it (files of the same name are replaced)")


class PlanFileError(Exception):
    def __init__(self, path: str, err: PlanError):
        self.path, self.err = path, err
        super().__init__(f"{path}: {err}")


def _check_scene(cfg: Config, name: str) -> None:
    if name not in cfg.scene_names():
        raise UsageError(f"unknown scene {name!r} (scenes: {', '.join(cfg.scene_names())})")


# ------------------------------------------------------------------------------------------- sub-commands


def cmd_validate(args: argparse.Namespace, cfg: Config) -> int:
    plan = _read_plan(args.plan, cfg)
    if args.json:
        print(json.dumps(plan.to_json(), indent=2))
    else:
        print(f"{args.plan}: valid plan, {len(plan.steps)} steps: {terminal.one_line(plan.goal)}")
        for s in plan.steps:
            flag = f"  ! {'; '.join(s.risks)}" if s.risks else ""
            print(f"  [{s.number}] {s.describe()}{flag}")
    return EXIT_OK


def cmd_render(args: argparse.Namespace, cfg: Config) -> int:
    from arrc_bt import render

    target = Path(args.target)
    if args.tick is not None and args.tick < 0:
        raise UsageError(f"--tick {args.tick}: ticks count from 0")
    if target.is_dir():
        return _render_record(target, args.tick)
    if args.tick is not None:
        raise UsageError("--tick replays a run record: give a run folder, not a plan file")
    if args.dot:
        _check_out_file("--dot", args.dot)
    plan = _read_plan(args.target, cfg)
    task = review_tree(plan, cfg)
    print(render.review_text(task.root, plan, ascii_only=args.ascii), end="")
    if args.dot:
        Path(args.dot).write_text(render.dot_text(task.root), encoding="utf-8")
        print(f"dot written to {args.dot}", file=sys.stderr)
    return EXIT_OK


def _render_record(folder: Path, tick: int | None) -> int:
    """A record's snapshot at ``tick``, with a note when the record is incomplete or the tick past its end."""
    from arrc_bt.record import record_notes, snapshot_at

    try:
        text = snapshot_at(folder, tick)
    except (OSError, ValueError) as exc:
        for note in record_notes(folder):
            print(f"arrc: note: {note}", file=sys.stderr)
        raise UsageError(str(exc)) from None
    print(text, end="")
    for note in record_notes(folder, tick):
        print(f"arrc: note: {note}", file=sys.stderr)
    return EXIT_OK


def review_tree(plan, cfg: Config):
    """Compile a plan for reading only: its actions refuse to run."""
    from arrc_bt.compiler import compile_plan
    from arrc_bt.context import TaskContext
    from arrc_bt.lifecycle import review_only_factory
    from arrc_bt.ports import ManualClock

    context = TaskContext.create(ManualClock())
    return compile_plan(plan, cfg, review_only_factory, context, replanner=None,
                        max_replans=cfg.robot.defaults.max_replans)


def cmd_schema(args: argparse.Namespace, cfg: Config) -> int:
    print(json.dumps(plan_schema(cfg, for_llm=not args.full), indent=2))
    return EXIT_OK


def cmd_run(args: argparse.Namespace, cfg: Config) -> int:
    if args.instruction is None and not args.plan:
        raise UsageError("give an instruction, or --plan FILE to run a reviewed plan")
    _check_instruction(args.instruction)
    _check_run_arguments(args, cfg)
    if args.plan:
        _read_plan(args.plan, cfg)              # a bad plan file is a usage error: report it before any set-up
    # The retrieval worker is forked before the run's own modules (the tree, the executor, py_trees) are
    # imported: it needs none of them, and the first plan waits for it.
    worker = _start_retrieval(cfg, not args.no_rag and not args.plan, args.knowledge, args.kb_store, args.chroma_url)
    try:
        return _run(args, cfg)
    finally:
        if worker is not None:
            worker.close()


def _run(args: argparse.Namespace, cfg: Config) -> int:
    from arrc_bt.pipeline import RunOptions, run_task, summary_text
    from arrc_bt.signals import SignalStop, stop_on_signals

    options = RunOptions(
        instruction=args.instruction or "", backend=args.backend, scene=args.scene, seed=args.seed,
        planner=args.planner,
        rag=not args.no_rag, k=args.k, max_replans=args.max_replans, knowledge=args.knowledge,
        kb_store=args.kb_store, timeout_s=args.timeout, max_reprompts=args.max_reprompts,
        record_dir=Path(args.record) if args.record else None, gui=args.gui, confirm=args.confirm,
        pace=args.pace if args.pace is not None else (1.0 if args.gui else None), rate_hz=args.rate,
        plan_file=Path(args.plan) if args.plan else None,
        video=Path(args.video) if args.video else None, caps_off=args.safety_caps_off, renderer=args.renderer,
        chroma_url=args.chroma_url, llm_url=args.llm_url, model=args.model, max_ticks=args.max_ticks,
        robot_ip=args.robot_ip, gripper_port=args.gripper_port, camera=args.camera, emulate=args.emulate,
        clear_errors=args.clear_errors, dry_run=args.dry_run)
    stop = SignalStop()
    with stop_on_signals(stop):             # SIGTERM and SIGHUP stop the run as Ctrl-C does: hold, record
        outcome = run_task(cfg, options, say=lambda line: print(line, flush=True), stop=stop)
    print(summary_text(outcome))
    return EXIT_OK if outcome.success else EXIT_FAILED


def _start_retrieval(cfg: Config, retrieves: bool, knowledge: str | Path | None, store: str | Path | None,
                     chroma_url: str | None) -> Any:
    """A run that will retrieve opens the store in a second process while this one builds the cell
    (:mod:`arrc_bt.knowledge.worker`); the planning's Retriever takes it over."""
    if not retrieves:
        return None
    from arrc_bt.knowledge import worker

    return worker.start(cfg, knowledge=knowledge, store=store, chroma_url=chroma_url)


def _check_run_arguments(args: argparse.Namespace, cfg: Config) -> None:
    """Everything about ``arrc run``'s options that can be wrong, said before anything is built."""
    row = get_backend(args.backend)
    if "scene" in row.run_options:
        _check_scene(cfg, args.scene)
    if args.pace is not None:
        if row.hardware:
            raise UsageError(f"--pace: only the twin can be paced; the {row.name} cell runs at real time")
        if not 0 < args.pace <= 1000:
            raise UsageError(f"--pace {args.pace:g}: out of range (0, 1000] (simulated seconds per wall second)")
    if args.rate is not None:                   # the same bounds as control.rate_hz in robot.yaml
        for _, why in Control(rate_hz=args.rate).check():
            raise UsageError(f"--rate {args.rate:g}: {why} (as control.rate_hz in robot.yaml)")
    problem = check_rate(row.name, cfg.robot.control.rate_hz if args.rate is None else args.rate, cfg.root)
    if problem:
        raise UsageError(problem)
    if args.record:
        from arrc_bt.record import folder_problem

        problem = folder_problem(args.record)
        if problem:
            raise UsageError(problem)
    if args.max_ticks is not None and args.max_ticks < 1:
        raise UsageError(f"--max-ticks {args.max_ticks}: give at least 1")
    _check_hardware_arguments(args, row.name, cfg.camera.device.serial)
    if args.video:
        if row.name != "sim":
            raise UsageError(f"--video films the simulated cell; the {row.name!r} backend has no scene camera")
        suffixes = sim_tools().video_suffixes
        if Path(args.video).suffix.lower() not in suffixes:
            raise UsageError(f"--video {args.video}: use a {' or '.join(suffixes)} file name")


def _check_hardware_arguments(args: argparse.Namespace, backend: str, camera_serial: str | None = None) -> None:
    """The real cell's options: each only with ``--cell xarm``, all named (the camera may come from
    ``camera.yaml: device.serial`` instead), or none with ``--emulate``."""
    given = [f"--{name.replace('_', '-')}" for name in ("robot_ip", "gripper_port", "camera", "emulate",
                                                         "clear_errors") if getattr(args, name)]
    if backend != "xarm":
        if given:
            raise UsageError(f"{', '.join(given)}: options of the real cell; add --cell xarm")
        return
    if args.emulate:
        if args.robot_ip or args.gripper_port or args.camera:
            raise UsageError("--emulate starts its own emulators: leave out --robot-ip, --gripper-port and --camera")
        return
    missing = [f"--{n.replace('_', '-')}" for n in ("robot_ip", "gripper_port") if not getattr(args, n)]
    if not (args.camera or camera_serial):
        missing.append("--camera (or camera.yaml: device.serial)")
    if missing:
        raise UsageError(f"--cell xarm needs {', '.join(missing)} (or --emulate for the emulated cell)")


def cmd_plan(args: argparse.Namespace, cfg: Config) -> int:
    from arrc_bt import render
    from arrc_bt.planners import PlannerError
    from arrc_bt.planners.commands import format_outcome, plan_from_args

    _check_instruction(args.instruction)
    world = _a_look_from_home(cfg, args.scene) if args.scene else ()
    try:
        outcome = plan_from_args(args, cfg, world=world)
    except PlannerError as exc:
        print(f"arrc: planner {args.planner}: {exc}", file=sys.stderr)
        return EXIT_FAILED
    if args.json:
        print(json.dumps(outcome.to_json(), indent=2))
        return EXIT_OK
    print(format_outcome(outcome, args.show_prompt))
    print()
    print(render.review_text(review_tree(outcome.plan, cfg).root, outcome.plan), end="")
    return EXIT_OK


def _a_look_from_home(cfg: Config, scene: str) -> list[dict]:
    """The world summary after one frame from home in a simulated scene: what a planner would know."""
    from arrc_bt.perception import TagPerception
    from arrc_bt.world import WorldModel

    _check_scene(cfg, scene)
    with make_cell(cfg, "sim", scene=scene) as cell:
        world = WorldModel.from_config(cfg)
        world.update(TagPerception.from_config(cfg).observe(cell.camera.capture()))
        return world.summary(cell.clock.now())


def cmd_kb(args: argparse.Namespace, cfg: Config) -> int:
    from arrc_bt.planners.commands import main_kb

    return main_kb(args, config=cfg)


def cmd_scene(args: argparse.Namespace, cfg: Config) -> int:
    """A scene's pictures and object list, in a folder of their own: ``--out``, else a new one under ``runs/``
    (where ``arrc run`` puts its records), so a user running it from the repo never litters the checkout."""
    _check_scene(cfg, args.name)
    out = Path(args.out) if args.out is not None else scene_dir(args.name, args.seed)
    _check_out_dir("--out", str(out), args.force)
    paths = sim_tools().scene_show(cfg, args.name, args.seed, out, renderer=args.renderer)
    for path in paths:
        print(path)
    print(f"scene {args.name} (seed {args.seed}): {len(paths)} files in {out}")
    return EXIT_OK


def scene_dir(name: str, seed: int, root: str | Path = "runs") -> Path:
    """``runs/scene-<name>-seed<N>-<UTC timestamp>``: a new folder per call, named like ``arrc run``'s records."""
    from arrc_bt.record import default_run_dir

    stamp = default_run_dir(root)
    return stamp.with_name(f"scene-{name}-seed{seed}-{stamp.name}")


def cmd_calibrate(args: argparse.Namespace, cfg: Config) -> int:
    _check_scene(cfg, args.scene)
    try:
        result = sim_tools().calibrate_hand_eye(cfg, n_poses=args.poses, seed=args.seed, write=args.write,
                                                scene=args.scene)
    except RuntimeError as exc:                 # the views could not be taken or measured: the task failed
        print(f"arrc: calibration failed: {exc}", file=sys.stderr)
        return EXIT_FAILED
    print(f"hand-eye ({result.method}, {len(result.samples)} views): xyz_mm "
          f"{[round(v, 2) for v in result.xyz_mm]}, rpy_deg {[round(v, 3) for v in result.rpy_deg]}")
    print(f"  residuals: median {float(np.median(result.residual_mm)):.2f} mm, "
          f"max {float(np.max(result.residual_mm)):.2f} mm, median {float(np.median(result.residual_deg)):.2f} deg")
    if result.reference_error_mm is not None:
        print(f"  distance from the simulated mount: {result.reference_error_mm:.2f} mm, "
              f"{result.reference_error_deg:.3f} deg")
    for name, m in sorted(result.methods.items()):
        err = f", error {m['error_mm']:.2f} mm / {m['error_deg']:.3f} deg" if "error_mm" in m else ""
        print(f"  {name:<11} residual median {m['residual_mm_median']:.2f} mm{err}")
    print(f"  written to {result.written_to}" if result.written_to else "  (not written: add --write)")
    return EXIT_OK


def cmd_actions(args: argparse.Namespace, cfg: Config) -> int:
    from arrc_bt.actions import catalogue_text

    print(catalogue_text(cfg).rstrip())
    return EXIT_OK


def cmd_init(args: argparse.Namespace) -> int:
    """Copy the shipped config and knowledge out for editing; needs no config of its own."""
    from arrc_bt.defaults import init_folder

    try:
        config, knowledge = init_folder(args.dir, force=args.force)
    except FileExistsError as exc:
        raise UsageError(str(exc)) from None
    print(f"wrote {config} and {knowledge}")
    print("edit them, then point arrc at them (--config before the command, --knowledge after it):")
    print(f'  arrc --config {config} run "pick up the screwdriver and place it on the tray" --knowledge {knowledge}')
    print(f"  or once for the shell: export ARRC_CONFIG={config} ARRC_KNOWLEDGE={knowledge}")
    return EXIT_OK


# ------------------------------------------------------------------------------------------------ parser


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="arrc", description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--config", metavar="DIR",
                        help="config folder (default: $ARRC_CONFIG, else the shipped defaults; see arrc init)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_review_commands(sub)
    _add_run_command(sub)
    _add_plan_command(sub)
    from arrc_bt.planners.commands import add_kb_parser

    add_kb_parser(sub).set_defaults(func=cmd_kb)
    _add_sim_commands(sub)
    for module in COMMAND_MODULES:
        importlib.import_module(module).add_parser(sub)
    p = sub.add_parser("init", help="copy the shipped config/ and knowledge/ into DIR for you to edit")
    p.add_argument("dir", metavar="DIR")
    p.add_argument("--force", action="store_true", help="write into a non-empty DIR (your extra files are kept)")
    p.set_defaults(func=cmd_init, needs_config=False)
    return parser


def _add_review_commands(sub: Any) -> None:
    """What a person uses before anything moves: validate, render, schema, actions."""
    p = sub.add_parser("validate", help="check a plan file against the schema and the cell's limits")
    p.add_argument("plan", help="plan JSON file")
    p.add_argument("--json", action="store_true", help="print the plan with defaults filled in")
    p.set_defaults(func=cmd_validate)

    p = sub.add_parser("render", help="print a plan's compiled tree, or a run record's snapshot")
    p.add_argument("target", help="plan JSON file, or a run record folder")
    p.add_argument("--tick", type=int, help="with a run folder: the snapshot at this tick")
    p.add_argument("--ascii", action="store_true", help="ASCII instead of unicode")
    p.add_argument("--dot", metavar="FILE", help="also write Graphviz dot")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("schema", help="print the plan JSON Schema as handed to an LLM")
    p.add_argument("--full", action="store_true", help="include the limit annotations the validator uses")
    p.set_defaults(func=cmd_schema)

    p = sub.add_parser("actions", help="list the action vocabulary: parameters, units, bounds, the risk each "
                                       "step is flagged for, the success condition it establishes")
    p.set_defaults(func=cmd_actions)


def _add_run_command(sub: Any) -> None:
    from arrc_bt.planners.commands import add_plan_arguments

    backends = "; ".join(f"{b.name}: {b.doc}" for b in BACKENDS.values())
    p = sub.add_parser("run", help="plan and execute an instruction on a cell (default: the simulated one)")
    p.add_argument("instruction", nargs="?", help='e.g. "pick up the screwdriver and place it on the tray"')
    p.add_argument("--plan", metavar="FILE", help="execute this reviewed plan exactly as written (no planner)")
    p.add_argument("--backend", "--cell", dest="backend", default=DEFAULT_BACKEND, metavar="NAME",
                   help=f"the cell to drive (default {DEFAULT_BACKEND}; {backends})")
    _add_hardware_arguments(p)
    p.add_argument("--scene", default="default", help="scene name from config/scenes (default: default)")
    p.add_argument("--seed", type=count_arg(0, MAX_SEED), default=0, help="seed of randomised scenes (default 0)")
    add_plan_arguments(p)
    p.add_argument("--max-replans", type=count_arg(0), metavar="N", help="replanning budget (default: config)")
    p.add_argument("--max-ticks", type=count_arg(1), metavar="N", help="stop after N control ticks (exit 1; default: "
                                                               "the plan and retreat timeouts)")
    p.add_argument("--record", metavar="DIR", help="run record folder (default: runs/<timestamp>)")
    p.add_argument("--gui", action="store_true", help="open the PyBullet window (needs a display)")
    p.add_argument("--pace", type=float, metavar="X",
                   help="hold the twin to X times real time (1: as the real arm would move; default: as fast as "
                        "the machine runs it, or 1 with --gui)")
    p.add_argument("--confirm", action="store_true", help="ask before steps the validator marks high-risk")
    p.add_argument("--rate", type=float, metavar="HZ", help="control rate (default: config control.rate_hz)")
    p.add_argument("--video", metavar="FILE", help="write an mp4 or gif of the run from a fixed scene camera")
    p.add_argument("--renderer", choices=("auto", "egl", "tiny"), default="auto", help="camera renderer")
    p.add_argument("--safety-caps-off", action="store_true",
                   help="evaluation ablation: loosen the rate caps (simulation only, printed loudly)")
    p.set_defaults(func=cmd_run)


def _add_hardware_arguments(p: Any) -> None:
    """The real cell's options (``--cell xarm``); see docs/HARDWARE.md."""
    p.add_argument("--robot-ip", metavar="IP", help="xarm cell: the controller's IPv4 address")
    p.add_argument("--gripper-port", metavar="PORT", help="xarm cell: the Dynamixel serial device, or 'emulated'")
    p.add_argument("--camera", metavar="SERIAL", help="xarm cell: the RealSense serial number, or 'emulated'")
    p.add_argument("--emulate", nargs="?", const="lockstep", choices=("lockstep", "realtime"),
                   help="xarm cell: the real SDKs on emulators driven by the twin (--scene/--seed); lockstep "
                        "(default: physics one period per setpoint, repeatable on a busy machine) or realtime")
    p.add_argument("--clear-errors", action="store_true",
                   help="xarm cell: allow clearing controller errors (at start, and for the emergency retreat)")
    p.add_argument("--dry-run", action="store_true",
                   help="connect and check the cell (fences, kinematics), validate and render the plan; move nothing")


def _add_plan_command(sub: Any) -> None:
    from arrc_bt.planners.commands import add_plan_arguments

    p = sub.add_parser("plan", help="retrieve and plan an instruction; print the plan and its tree (no motion)")
    p.add_argument("instruction")
    p.add_argument("--scene", help="plan with what the camera sees from home in this simulated scene")
    p.add_argument("--json", action="store_true", help="print only JSON (plan, retrieved entries, attempts)")
    add_plan_arguments(p)
    p.set_defaults(func=cmd_plan)


def _add_sim_commands(sub: Any) -> None:
    """The twin's own commands: scene pictures and calibration against the simulated mount."""
    p = sub.add_parser("scene", help="simulated scenes")
    scene_sub = p.add_subparsers(dest="scene_command", required=True, metavar="SCENE_COMMAND")
    q = scene_sub.add_parser("show", help="write pictures and the object list of a scene")
    q.add_argument("name")
    q.add_argument("--seed", type=count_arg(0, MAX_SEED), default=0)
    q.add_argument("--out", metavar="DIR",
                   help="folder for the pictures and objects.txt (default: a new runs/scene-NAME-seedN-<timestamp>)")
    q.add_argument("--force", action="store_true",
                   help="write into a non-empty --out folder (files of the same name are replaced)")
    q.add_argument("--renderer", choices=("auto", "egl", "tiny"), default="auto")
    q.set_defaults(func=cmd_scene)

    p = sub.add_parser("calibrate", help="calibration")
    cal_sub = p.add_subparsers(dest="calibrate_command", required=True, metavar="WHAT")
    q = cal_sub.add_parser("hand-eye", help="eye-in-hand calibration from tag views (simulated cell)")
    q.add_argument("--poses", type=count_arg(MIN_HAND_EYE_POSES), default=12,
                   help=f"number of arm poses (default 12, at least {MIN_HAND_EYE_POSES})")
    q.add_argument("--seed", type=count_arg(0, MAX_SEED), default=0)
    q.add_argument("--scene", default="default")
    q.add_argument("--write", action="store_true", help="write the result into config/camera.yaml")
    q.set_defaults(func=cmd_calibrate)


def main(argv: Sequence[str] | None = None) -> int:
    # Library chatter (model-loading progress bars, telemetry) would bury the tree and the summary.
    for key, value in (("TRANSFORMERS_VERBOSITY", "error"), ("HF_HUB_DISABLE_PROGRESS_BARS", "1"),
                       ("TQDM_DISABLE", "1"), ("ANONYMIZED_TELEMETRY", "False")):
        os.environ.setdefault(key, value)
    # Untrusted text (goals, labels, model output) is printed in many places: made inert at the one exit.
    out, err = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = terminal.SafeStream(out), terminal.SafeStream(err, max_line=2000)
    try:
        return _main(argv)
    finally:
        sys.stdout, sys.stderr = out, err


def _main(argv: Sequence[str] | None) -> int:
    """Parse, load the config, run the command; every failure of our inputs or environment is one message."""
    args = build_parser().parse_args(argv)
    try:
        if not getattr(args, "needs_config", True):
            return int(args.func(args))
        cfg = load_config(args.config)
        prepare(cfg)                    # the config's own action modules, and every action's keys checked
        return int(args.func(args, cfg))
    except KeyboardInterrupt as exc:    # Ctrl-C (or SIGTERM/SIGHUP) before a run could take it: nothing moved
        why = str(exc) or "interrupted (Ctrl-C)"
        print(f"arrc: {why} during start-up: nothing moved", file=sys.stderr)
        return EXIT_FAILED
    except ConfigError as err:
        print(f"arrc: configuration error:\n{err}", file=sys.stderr)
        return EXIT_USAGE
    except PlanFileError as err:
        print(f"{err.path}: invalid plan:", file=sys.stderr)
        for issue in err.err.issues:
            print(f"  - {issue}", file=sys.stderr)
        return EXIT_USAGE
    except (UsageError, BackendError) as err:
        print(f"arrc: {err}", file=sys.stderr)
        return EXIT_USAGE
    except KnowledgeError as err:
        text = str(err)
        print(f"arrc: knowledge base: {text}" if "\n" not in text else f"arrc: knowledge base:\n{text}",
              file=sys.stderr)
        return EXIT_USAGE
    except (strict.StrictError, RecordError) as err:
        print(f"arrc: {err}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as err:              # the machine, not us: a full disk, a missing permission
        where = f"{err.filename}: " if err.filename else ""
        print(f"arrc: {where}{err.strerror or err}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
