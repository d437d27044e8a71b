"""``arrc eval``: run an evaluation, rebuild its report, compare two (registered by :func:`arrc_bt.cli.build_parser`).

    arrc eval --task pick-place --trials 100 --condition baseline --condition no-vision-gating --out evals/pp
    arrc eval report evals/pp
    arrc eval compare evals/before evals/after

Kept free of heavy imports: building the parser must stay instant (everything else is imported when it runs).
Exit codes: 0 the eval ran and every record shows its condition held; 1 a trial could not run (an ERROR row) or
a record contradicts its condition; 2 a usage or configuration error (nothing ran).
"""

from __future__ import annotations

import argparse
import fnmatch
import os
import shlex
import sys
import time
from pathlib import Path
from typing import Any

TASK_CHOICES = ("scan", "approach", "pick-place", "occluded", "plan-only")


def add_parser(sub: Any) -> None:
    """Add ``arrc eval`` to the ``arrc`` parser's sub-parsers."""
    p = sub.add_parser("eval", help="evaluate tasks under conditions over many trials (arrc eval report DIR, "
                                    "arrc eval compare A B)",
                       description="Run the evaluation protocol: trials of a task on randomised scenes under each "
                                   "condition (paired: every condition on the same scenes and seeds).")
    p.add_argument("what", nargs="*", metavar="report DIR [DIR ...] | compare A B",
                   help="rebuild the report of eval folders (--readme: their tables in one block), or compare two")
    p.add_argument("--task", action="append", metavar="NAME",
                   help=f"repeatable: {', '.join(TASK_CHOICES)} or a task of --tasks FILE (default: pick-place)")
    p.add_argument("--scene", action="append", metavar="NAME",
                   help="scene name, a glob over config/scenes (e.g. 'cluttered*'), or 'all'; repeatable "
                        "(default: the task's scene; trials cycle through the scenes)")
    p.add_argument("--trials", type=int, metavar="N", help="trials per task and condition (default 10; plan-only: "
                                                           "the whole instruction set)")
    p.add_argument("--seed", type=int, default=0, help="first trial seed (trial i uses seed S+i; default 0)")
    p.add_argument("--condition", action="append", metavar="NAME",
                   help="repeatable: baseline, rag-off, no-vision-gating, no-arc-fallback, no-replan, "
                        "safety-caps-off, scripted, camera-dropout:RATE, gripper-slip:RATE, arm-fault:RATE "
                        "(default: baseline)")
    p.add_argument("--planner", default="offline", help="offline | anthropic | openai (default offline)")
    p.add_argument("--model", help="model name for a model planner")
    p.add_argument("--llm-url", metavar="URL", help="OpenAI-compatible endpoint")
    p.add_argument("--tasks", metavar="FILE", help="a task set of your own (default: arrc_bt/eval/tasks.yaml)")
    p.add_argument("--max-ticks", type=int, metavar="N", help="cut every run short after N ticks (smoke evals)")
    p.add_argument("--knowledge", metavar="DIR", help="knowledge folder (default: the shipped one)")
    p.add_argument("--chroma-url", metavar="URL", help="a shared Chroma server every worker retrieves from")
    p.add_argument("--out", metavar="DIR", help="eval folder (default: evals/<time>); an existing one resumes")
    p.add_argument("--workers", type=int, default=1, metavar="K", help="worker processes (default 1)")
    p.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                   help="run trials as Ray tasks: on the cluster at ADDRESS, or a local Ray when none is given")
    p.add_argument("--readme", metavar="FILE", help="also write the measured table into FILE between "
                                                    "<!-- eval:begin --> and <!-- eval:end -->")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--remeasure", action="store_true", help="with report: measure every row again from its run "
                                                            "record first (after the metrics changed; nothing reruns)")
    p.set_defaults(func=cmd_eval)


def cmd_eval(args: argparse.Namespace, cfg: Any) -> int:
    from arrc_bt.cli import UsageError

    if args.what:
        return _report_or_compare(args.what, args.readme, args.remeasure)
    if args.trials is not None and args.trials < 1:
        raise UsageError(f"--trials {args.trials}: give at least 1")
    if args.max_ticks is not None and args.max_ticks < 1:
        raise UsageError(f"--max-ticks {args.max_ticks}: give at least 1")
    if args.workers < 1:
        raise UsageError(f"--workers {args.workers}: give at least 1")
    specs, out = _specs(args, cfg)
    return _run(specs, out, args)


def _report_or_compare(what: list[str], readme: str | None, remeasure: bool = False) -> int:
    from arrc_bt.cli import UsageError
    from arrc_bt.eval import report, runners, trials

    if what[0] == "report" and len(what) >= 2:
        folders = [_eval_folder(w) for w in what[1:]]
        for folder in folders if remeasure else ():
            runners.rewrite_rows(folder, [trials.remeasure(r, folder) for r in runners.read_rows(folder)])
        for folder in folders:
            for path in report.build(folder, readme=Path(readme) if readme and folder == folders[0] else None,
                                     also=folders[1:]):
                print(path)
        return 0
    if what[0] == "compare" and len(what) == 3:
        print(report.compare(_eval_folder(what[1]), _eval_folder(what[2])))
        return 0
    raise UsageError(f"arrc eval {' '.join(what)}: expected 'report DIR [DIR ...]' or 'compare A B' (or options "
                     "only)")


def _eval_folder(path: str) -> Path:
    from arrc_bt.cli import UsageError
    from arrc_bt.eval.runners import RESULTS

    folder = Path(path)
    if not (folder / RESULTS).is_file():
        raise UsageError(f"{path}: not an eval folder (no {RESULTS})")
    return folder


def _scenes(cfg: Any, patterns: list[str] | None, task: Any) -> list[str]:
    from arrc_bt.cli import UsageError

    names = cfg.scene_names()
    out: list[str] = []
    for pat in patterns or [task.scene]:
        found = names if pat == "all" else [n for n in names if fnmatch.fnmatchcase(n, pat)]
        if not found:
            raise UsageError(f"--scene {pat}: no scene matches (scenes: {', '.join(names)})")
        out += [n for n in found if n not in out]
    return out


def _specs(args: argparse.Namespace, cfg: Any) -> tuple[list[Any], Path]:
    """Every trial of the eval, paired: trial i of a task has the same scene and seed under every condition."""
    from arrc_bt.cli import UsageError
    from arrc_bt.eval import conditions, tasks
    from arrc_bt.eval.plan_only import load_instructions
    from arrc_bt.eval.trials import TrialSpec

    try:
        conds = [conditions.parse(c) for c in (args.condition or ["baseline"])]
        defined = tasks.load_tasks(Path(args.tasks) if args.tasks else tasks.TASKS_FILE)
    except (conditions.ConditionError, tasks.TaskError) as exc:
        raise UsageError(str(exc)) from None
    out = Path(args.out) if args.out else Path("evals") / time.strftime("%Y%m%d-%H%M%S")
    # The config folder as the user named it (None: the shipped default), so each row's rerun command holds on
    # another machine or checkout; ARRC_CONFIG is written out for workers that do not share this environment.
    config_dir = args.config or os.environ.get("ARRC_CONFIG") or None
    common = {"out": str(out), "planner": args.planner, "config_dir": config_dir,
              "knowledge": args.knowledge, "chroma_url": args.chroma_url, "llm_url": args.llm_url, "model": args.model,
              "tasks_file": args.tasks, "max_ticks": args.max_ticks}
    specs: list[tuple[int, Any]] = []          # (trial index, spec): tasks interleaved, so a cut eval is balanced
    for name in args.task or ["pick-place"]:
        if name == tasks.PLAN_ONLY:
            if bad := [c.name for c in conds if not c.plan_only]:
                raise UsageError(f"--task plan-only: conditions {bad} need a cell (plan-only takes baseline, rag-off)")
            n_items = len(load_instructions())
            scene = (args.scene or ["default"])[0]
            _scenes(cfg, [scene], None)
            last = n_items if args.trials is None else min(n_items, args.seed + args.trials)
            specs += [(i - args.seed, TrialSpec(task=name, condition=c.name, scene=scene, seed=i, **common))
                      for i in range(args.seed, last) for c in conds]
            continue
        if name not in defined:
            raise UsageError(f"--task {name}: unknown (tasks: {', '.join([*defined, tasks.PLAN_ONLY])})")
        scenes = _scenes(cfg, args.scene, defined[name])
        specs += [(i, TrialSpec(task=name, condition=c.name, scene=scenes[i % len(scenes)], seed=args.seed + i,
                                **common)) for i in range(args.trials or 10) for c in conds]
    return [s for _, s in sorted(specs, key=lambda x: x[0])], out


def _progress(enabled: bool) -> Any:
    if not enabled:
        return None

    def bar(total: int) -> Any:
        from tqdm import tqdm

        # disable=False: the CLI sets TQDM_DISABLE to silence library bars; this one is wanted
        return tqdm(total=total, unit="trial", desc="arrc eval", disable=False, file=sys.stderr, dynamic_ncols=True)

    return bar


def _run(specs: list[Any], out: Path, args: argparse.Namespace) -> int:
    from arrc_bt.eval import report, runners

    out.mkdir(parents=True, exist_ok=True)
    with (out / report.COMMANDS).open("a", encoding="utf-8") as fh:      # what filled this folder, for the report
        fh.write(shlex.join(["arrc", *sys.argv[1:]]) + "\n")
    left = runners.pending(specs, out)
    print(f"eval {out}: {len(specs)} trials, {len(specs) - len(left)} already done", flush=True)
    ray = False if args.ray is None else args.ray
    runners.run_all(specs, out, workers=args.workers, ray_address=ray, progress=_progress(not args.no_progress))
    paths = report.build(out, readme=Path(args.readme) if args.readme else None)
    print(report.headline(out))
    for path in paths:
        print(path)
    rows = [r for r in runners.read_rows(out) if r.get("key") in {s.key for s in specs}]
    bad = [r for r in rows if r.get("status") == "ERROR" or r.get("condition_held") is False]
    for r in bad[:10]:
        print(f"  ! {r['key']}: {r.get('reason') or r.get('condition_problems')}", file=sys.stderr)
    return 1 if bad else 0
