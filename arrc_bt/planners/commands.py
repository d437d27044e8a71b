"""The ``arrc kb …`` and ``arrc plan …`` pieces: argument definitions, the commands, their text output.

``arrc_bt/cli.py`` owns the command line; it calls :func:`add_kb_parser` / :func:`add_plan_arguments` to
declare the options and :func:`main_kb` / :func:`plan_from_args` + :func:`format_outcome` to run them, so the
flags and their meaning live next to the code they drive.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterable, Mapping
from typing import Any, TextIO

from arrc_bt.config import Config, ConfigError, load_config
from arrc_bt.knowledge import KINDS, Hit, KnowledgeError, kb_index, kb_list, kb_query
from arrc_bt.planners import PLANNERS, PlannerError, PlanOutcome, plan_instruction


def add_store_arguments(p: argparse.ArgumentParser) -> None:
    """Where the knowledge comes from and where its vectors live (shared by ``kb`` and ``plan``)."""
    p.add_argument("--knowledge", metavar="DIR", help="knowledge folder (default: knowledge/, $ARRC_KNOWLEDGE)")
    p.add_argument("--kb-store", metavar="DIR", help="embedded Chroma store (default: per-user cache, "
                                                     "$ARRC_KB_STORE)")
    p.add_argument("--chroma-url", metavar="URL", help="a Chroma server, e.g. http://127.0.0.1:8000")


def add_kb_parser(subparsers: Any) -> argparse.ArgumentParser:
    """``arrc kb index | query "…" [-k 5] [--kind …] [--objects a,b] | list [--kind …]``."""
    from arrc_bt.cli import count_arg
    kb = subparsers.add_parser("kb", help="index, query and list the knowledge base")
    sub = kb.add_subparsers(dest="kb_command", required=True)
    idx = sub.add_parser("index", help="embed new and edited entries, drop deleted ones")
    q = sub.add_parser("query", help="retrieve entries for a text")
    q.add_argument("text")
    q.add_argument("-k", type=count_arg(1), default=5, help="number of hits (default 5)")
    q.add_argument("--kind", choices=KINDS, help="only entries of this kind")
    q.add_argument("--objects", metavar="A,B", help="only entries about one of these labels")
    q.add_argument("--no-hybrid", action="store_true", help="plain cosine ranking, no lexical re-ranking")
    ls = sub.add_parser("list", help="list the indexed entries")
    ls.add_argument("--kind", choices=KINDS)
    for p in (idx, q, ls):
        add_store_arguments(p)
        p.add_argument("--json", action="store_true", help="machine-readable output")
    return kb


def format_hits(hits: Iterable[Hit], text: bool = True) -> str:
    """Ids, scores and (optionally) the entries' text, for ``arrc kb query`` and ``arrc plan``."""
    out = []
    for i, h in enumerate(hits, 1):
        objs = ",".join(h.objects) or "-"
        out.append(f"{i:2d}. {h.score:6.3f}  {h.id}  [{h.kind}; {objs}]")
        if text:
            out += ["      " + line for line in h.text.strip().splitlines()]
    return "\n".join(out)


def main_kb(args: argparse.Namespace, out: TextIO | None = None, err: TextIO | None = None,
            config: Config | None = None) -> int:
    """Run ``arrc kb …``; returns the exit code (2 for bad knowledge or config, with file and reason).

    ``config`` is the one ``arrc --config DIR`` loaded; without it the default config folder is read.
    ``out``/``err`` default to the streams of the moment (not of import time: the CLI wraps them).
    """
    out = out if out is not None else sys.stdout
    err = err if err is not None else sys.stderr
    try:
        cfg = config or load_config(getattr(args, "config", None))
        where = {"store": args.kb_store, "chroma_url": args.chroma_url, "knowledge": args.knowledge}
        if args.kb_command == "index":
            report = kb_index(cfg, **where)
            if args.json:
                out.write(json.dumps({"added": report.added, "updated": report.updated, "deleted": report.deleted,
                                      "unchanged": report.unchanged, "total": report.total,
                                      "seconds": round(report.seconds, 3), "collection": report.collection,
                                      "location": report.location, "warnings": report.warnings,
                                      "refreshed": report.refreshed,
                                      "repaired": report.repaired}) + "\n")
            else:
                out.write(report.summary() + "\n")
        elif args.kb_command == "query":
            objects = [o.strip() for o in args.objects.split(",") if o.strip()] if args.objects else None
            hits = kb_query(args.text, k=args.k, kind=args.kind, objects=objects, cfg=cfg,
                            hybrid=not args.no_hybrid, **where)
            out.write((json.dumps([dict(h.to_json(), text=h.text) for h in hits]) if args.json
                       else format_hits(hits)) + "\n")
        else:
            hits = kb_list(kind=args.kind, cfg=cfg, **where)
            if args.json:
                out.write(json.dumps([h.to_json() for h in hits]) + "\n")
            else:
                out.write("\n".join(f"{h.kind:10s} {h.id:40s} {','.join(h.objects) or '-'}" for h in hits) + "\n")
                out.write(f"{len(hits)} entries\n")
    except (KnowledgeError, ConfigError) as exc:
        err.write(f"error: {exc}\n")
        return 2
    except ValueError as exc:
        err.write(f"error: {exc}\n")
        return 2
    return 0


def add_plan_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``arrc plan`` (and of the planning part of ``arrc run``)."""
    from arrc_bt.cli import count_arg, positive_seconds
    p.add_argument("--planner", choices=PLANNERS, default="offline", help="default: offline (no key, no network)")
    p.add_argument("--no-rag", action="store_true", help="ablation: plan without retrieval")
    p.add_argument("-k", type=count_arg(1), default=None, help="entries to retrieve (default: retrieval.k in "
                                                       "config/planning.yaml)")
    p.add_argument("--model", help="model name for --planner anthropic|openai")
    p.add_argument("--llm-url", metavar="URL", help="OpenAI-compatible endpoint, e.g. http://127.0.0.1:11434/v1")
    p.add_argument("--timeout", type=positive_seconds, metavar="S",
                   help="a model planner's deadline for one plan: every request, retry and re-prompt")
    p.add_argument("--max-reprompts", type=count_arg(0), metavar="N", help="override defaults.max_reprompts")
    p.add_argument("--show-prompt", action="store_true", help="print the prompt a model planner gets")
    add_store_arguments(p)


def planner_options(args: argparse.Namespace) -> dict[str, Any]:
    """Planner keyword options from the parsed flags (only those given)."""
    opts: dict[str, Any] = {}
    if getattr(args, "model", None):
        opts["model"] = args.model
    if getattr(args, "timeout", None):
        opts["timeout_s"] = args.timeout
    if getattr(args, "max_reprompts", None) is not None:
        opts["max_reprompts"] = args.max_reprompts
    if getattr(args, "llm_url", None) and args.planner == "openai":
        opts["llm_url"] = args.llm_url
    return opts


def plan_from_args(args: argparse.Namespace, config: Config | None = None,
                   world: Iterable[Mapping[str, Any]] | None = None) -> PlanOutcome:
    """Plan ``args.instruction`` as the flags say. Raises PlannerError / KnowledgeError / ConfigError."""
    cfg = config or load_config(getattr(args, "config", None))
    return plan_instruction(args.instruction, cfg, args.planner, world=world, use_rag=not args.no_rag, k=args.k,
                            store=args.kb_store, chroma_url=args.chroma_url, knowledge=args.knowledge,
                            **planner_options(args))


def format_outcome(outcome: PlanOutcome, show_prompt: bool = False) -> str:
    """The human-readable part of ``arrc plan``: prompt (optional), retrieved ids, validity and steps."""
    lines = []
    if show_prompt:
        lines += [outcome.prompt.rstrip(), ""]
    if outcome.request.use_rag:
        lines += ["retrieved:", format_hits(outcome.hits, text=False), ""]
    else:
        lines += ["retrieved: (retrieval off)", ""]
    r = outcome.result
    if r is not None:
        lines.append(f"planner: {r.planner}; valid at first try: {r.first_try_valid}; re-prompts: {r.reprompts}")
        for a in r.attempts:
            if not a.valid:
                lines.append(f"  attempt {a.number} rejected:")
                lines += [f"    - {e}" for e in a.errors]
    lines.append(f"goal: {outcome.plan.goal}")
    if outcome.plan.reasoning:
        lines.append(f"reasoning: {outcome.plan.reasoning}")
    for s in outcome.plan.steps:
        risk = f"   ! {'; '.join(s.risks)}" if s.risks else ""
        lines.append(f"{s.number:3d}. {s.describe()}{risk}")
    return "\n".join(lines)


def main_plan(args: argparse.Namespace, out: TextIO = sys.stdout, err: TextIO = sys.stderr,
              world: Iterable[Mapping[str, Any]] | None = None) -> int:
    """A complete ``arrc plan`` without the compiled tree (the CLI adds it); returns the exit code."""
    try:
        outcome = plan_from_args(args, world=world)
    except (PlannerError, KnowledgeError, ConfigError) as exc:
        err.write(f"error: {exc}\n")
        return 1 if isinstance(exc, PlannerError) else 2
    if getattr(args, "json", False):
        out.write(json.dumps(outcome.to_json(), indent=2) + "\n")
    else:
        out.write(format_outcome(outcome, getattr(args, "show_prompt", False)) + "\n")
    return 0
