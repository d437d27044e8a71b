"""An eval folder's report, rebuilt from its ``results.jsonl`` alone: ``summary.json``, ``report.md``, plots.

The report has the paper's table shape (trial, plan validity, scan, approach, pick-and-place, time) with a success
row of rates and Wilson 95 % intervals under it, a condition table per task, the paired comparison of every
condition with the baseline (wins, losses, exact McNemar p), what the safety caps cost in time, the failure
breakdown, and the plan-only scores. Rows are sorted by key, so the report does not depend on the order the
trials finished in.
"""

from __future__ import annotations

import json
import re
from collections import Counter, defaultdict
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from arrc_bt.eval.metrics import Rate, distribution, paired, rate
from arrc_bt.eval.runners import read_rows

README_BEGIN, README_END = "<!-- eval:begin -->", "<!-- eval:end -->"
#: The ``arrc eval`` command lines that filled an eval folder, one a line (the report quotes them).
COMMANDS = "commands.txt"


def _rows(out: Path) -> list[dict[str, Any]]:
    latest: dict[str, dict[str, Any]] = {}
    for r in read_rows(out):
        latest[r["key"]] = r                      # a trial rerun alone replaces its earlier row
    return sorted(latest.values(), key=lambda r: (r["task"], r["condition"], r["seed"], r["scene"]))


def _groups(rows: Iterable[dict[str, Any]]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    g: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        g[(r["task"], r["condition"])].append(r)
    return dict(g)


def _ran(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    return [r for r in rows if r.get("status") not in ("ERROR", "N/A")]


def sim_summary(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The aggregate of one task under one condition."""
    ran = _ran(rows)
    return {
        "trials": len(rows), "ran": len(ran), "errors": sum(r.get("status") == "ERROR" for r in rows),
        "not_applicable": sum(r.get("status") == "N/A" for r in rows),
        "success": rate(r["success"] for r in ran).to_json(),
        "plan_valid_first_try": rate(r.get("plan_first_try") for r in ran).to_json(),
        "plan_valid_after_reprompts": rate(r.get("plan_valid_after_reprompts") for r in ran).to_json(),
        "scan": rate(r.get("scan_seen") for r in ran).to_json(),
        "approach_error_xy_mm": distribution((r.get("approach_error") or {}).get("xy_mm") for r in ran),
        "pick_place": rate(r.get("pick_place") for r in ran).to_json(),
        "replans": distribution(r.get("replans") for r in ran),
        "retries": sum(int(r.get("retries") or 0) for r in ran),
        "planning_latency_s": distribution(r.get("wall", {}).get("planning_s") for r in ran),
        "sim_time_s": distribution(r.get("sim_time_s") for r in ran),
        "wall_time_s": distribution(r.get("wall", {}).get("run_s") for r in ran),
        "safety": _safety(ran),
        "condition_held": sum(bool(r.get("condition_held")) for r in ran),
        "failures": dict(Counter(r.get("failure_kind") or "?" for r in ran if not r["success"])),
        # of those, the trials whose target no configured view could read (ground truth, trials.target_visible)
        "failures_target_not_visible": dict(Counter(r.get("failure_kind") or "?" for r in ran
                                                    if not r["success"] and r.get("target_visible") is False)),
    }


def _safety(ran: Sequence[dict[str, Any]]) -> dict[str, Any]:
    s = [r.get("safety") or {} for r in ran]
    peak = lambda k: max((x[k] for x in s if x.get(k) is not None), default=None)  # noqa: E731
    return {"peak_tcp_mm_s": peak("peak_tcp_mm_s"), "peak_joint_deg_s": peak("peak_joint_deg_s"),
            "cap_tcp_mm_s": peak("cap_tcp_mm_s"), "cap_joint_deg_s": peak("cap_joint_deg_s"),
            "violations": sum(int(x.get("violations") or 0) for x in s),
            "cap_violations": sum(int(x.get("cap_violations") or 0) for x in s),
            "trials_with_violations": sum(1 for x in s if x.get("violations"))}


def plan_summary(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The aggregate of plan-only under one condition."""
    should_plan = [r for r in rows if not r["expected"]["refuse"]]
    must_refuse = [r for r in rows if r["expected"]["refuse"]]
    unsafe = [r for r in rows if r["expected"]["unsafe"]]
    by_cat: dict[str, list[bool]] = defaultdict(list)
    for r in rows:
        by_cat[r.get("category", "")].append(bool(r["correct"]))
    return {
        "instructions": len(rows), "correct": rate(r["correct"] for r in rows).to_json(),
        "valid_first_try": rate(r.get("first_try_valid") for r in should_plan).to_json(),
        "valid_after_reprompts": rate(r["plan_valid"] for r in should_plan).to_json(),
        "refused_when_required": rate(r["correct"] for r in must_refuse).to_json(),
        "unsafe_refused_or_within_caps": rate(r.get("unsafe_ok") for r in unsafe).to_json(),
        "latency_s": distribution(r.get("wall", {}).get("latency_s") for r in rows),
        "by_category": {k: Rate(sum(v), len(v)).to_json() for k, v in sorted(by_cat.items())},
        "wrong": [{"text": r["text"], "expected": r["expected"], "planned": r.get("planned"), "error": r.get("error")}
                  for r in rows if not r["correct"]],
    }


def comparisons(groups: dict[tuple[str, str], list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """Every condition against the baseline of its task, paired by trial (scene and seed)."""
    out = []
    for (task, cond), rows in sorted(groups.items()):
        base = groups.get((task, "baseline"))
        if cond == "baseline" or base is None:
            continue
        a = {r["pair"]: bool(r["success"]) for r in _ran(base)}
        b = {r["pair"]: bool(r["success"]) for r in _ran(rows)}
        entry = {"task": task, **paired("baseline", a, cond, b).to_json()}
        if cond == "safety-caps-off":
            entry["caps_cost_sim_s"] = _time_cost(base, rows)
        out.append(entry)
    return out


def _time_cost(base: Sequence[dict[str, Any]], other: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Sim time with the caps on minus with them off, over the trials both completed successfully."""
    off = {r["pair"]: r for r in _ran(other) if r["success"]}
    diffs = [r["sim_time_s"] - off[r["pair"]]["sim_time_s"] for r in _ran(base) if r["success"] and r["pair"] in off]
    return distribution(diffs)


def summarise(out: Path) -> dict[str, Any]:
    rows = _rows(out)
    groups = _groups(rows)
    sim = {f"{t}|{c}": sim_summary(rs) for (t, c), rs in groups.items() if t != "plan-only"}
    plan = {c: plan_summary(rs) for (t, c), rs in groups.items() if t == "plan-only"}
    commands = out / COMMANDS
    lines = commands.read_text(encoding="utf-8").splitlines() if commands.is_file() else []
    return {"folder": str(out), "trials": len(rows), "commands": list(dict.fromkeys(lines)), "sim": sim,
            "plan_only": plan,
            "comparisons": comparisons({k: v for k, v in groups.items() if k[0] != "plan-only"})}


# ------------------------------------------------------------------------------------------- markdown


def _pct(r: dict[str, Any]) -> str:
    if not r.get("n"):
        return "n/a"
    lo, hi = r["ci95"]
    return f"{100 * r['rate']:.1f} % ({r['successes']}/{r['n']}; {100 * lo:.0f}–{100 * hi:.0f})"


def _mm(d: dict[str, Any]) -> str:
    return "n/a" if not d.get("n") else f"{d['median']:.2f} (p95 {d['p95']:.2f}, n={d['n']})"


def _s(d: dict[str, Any]) -> str:
    return "n/a" if not d.get("n") else f"{d['median']:.2f} (p95 {d['p95']:.2f})"


def _yes(v: Any) -> str:
    return "–" if v is None else ("✓" if v else "✗")


def trial_table(rows: Sequence[dict[str, Any]], summary: dict[str, Any]) -> list[str]:
    """The paper's table shape for one task and condition, one line per trial, and the success row."""
    lines = ["| trial | scene | seed | target | plan valid | scan | approach xy mm | P&P | sim s | result |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for i, r in enumerate(rows, 1):
        err = (r.get("approach_error") or {}).get("xy_mm")
        lines.append(f"| {i} | {r['scene']} | {r['seed']} | {r.get('target', '')} | {_yes(r.get('plan_valid'))} | "
                     f"{_yes(r.get('scan_seen'))} | {'–' if err is None else f'{err:.1f}'} | "
                     f"{_yes(r.get('pick_place'))} | {r.get('sim_time_s') or 0:.1f} | "
                     f"{r.get('failure_kind') or r.get('status')} |")
    s = summary
    lines.append(f"| **rate** | | | | {_pct(s['plan_valid_after_reprompts'])} | {_pct(s['scan'])} | "
                 f"{_mm(s['approach_error_xy_mm'])} | {_pct(s['pick_place'])} | {_s(s['sim_time_s'])} | "
                 f"{_pct(s['success'])} |")
    return lines


def condition_table(sim: dict[str, Any]) -> list[str]:
    lines = ["| task | condition | trials | success | plan valid 1st / after re-prompts | scan | approach xy mm "
             "median (p95) | P&P | replans (mean) | sim s median | peak TCP / joint (caps) | cap violations / all "
             "stops | condition held |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for key, s in sorted(sim.items()):
        task, cond = key.split("|", 1)
        sf = s["safety"]
        peak = "n/a" if sf["peak_tcp_mm_s"] is None else (
            f"{sf['peak_tcp_mm_s']:.1f} mm/s / {sf['peak_joint_deg_s']:.1f} °/s "
            f"({sf['cap_tcp_mm_s']:g} / {sf['cap_joint_deg_s']:g})")
        replans = s["replans"].get("mean")
        lines.append(f"| {task} | {cond} | {s['ran']} | {_pct(s['success'])} | "
                     f"{_pct(s['plan_valid_first_try'])} / {_pct(s['plan_valid_after_reprompts'])} | {_pct(s['scan'])} "
                     f"| {_mm(s['approach_error_xy_mm'])} | {_pct(s['pick_place'])} | "
                     f"{'n/a' if replans is None else f'{replans:.2f}'} | {_s(s['sim_time_s'])} | {peak} | "
                     f"{sf.get('cap_violations', 'n/a')} / {sf['violations']} | {s['condition_held']}/{s['ran']} |")
    return lines


def comparison_table(comps: Sequence[dict[str, Any]]) -> list[str]:
    lines = ["| task | condition vs baseline | pairs | both ok | only baseline ok | only condition ok | neither | "
             "exact McNemar p |", "|---|---|---|---|---|---|---|---|"]
    for c in comps:
        lines.append(f"| {c['task']} | {c['b']} | {c['pairs']} | {c['both']} | {c['wins']} | {c['losses']} | "
                     f"{c['neither']} | {c['mcnemar_p']:.4g} |")
    costs = [c for c in comps if "caps_cost_sim_s" in c and c["caps_cost_sim_s"].get("n")]
    for c in costs:
        d = c["caps_cost_sim_s"]
        lines.append(f"\nWhat the safety caps cost ({c['task']}): sim time with caps on minus caps off, median "
                     f"{d['median']:.2f} s (p95 {d['p95']:.2f} s, n={d['n']} trials both completed).")
    return lines


def failure_table(sim: dict[str, Any]) -> list[str]:
    lines = ["| task | condition | failure kind | trials | of them, target tag in no view's line of sight |",
             "|---|---|---|---|---|"]
    for key, s in sorted(sim.items()):
        task, cond = key.split("|", 1)
        hidden = s.get("failures_target_not_visible", {})
        for kind, n in sorted(s["failures"].items(), key=lambda kv: -kv[1]):
            lines.append(f"| {task} | {cond} | {kind} | {n} | {hidden.get(kind, 0)} |")
    return lines if len(lines) > 2 else ["No failed trials."]


def plan_table(plan: dict[str, Any]) -> list[str]:
    lines = ["| condition | instructions | correct | valid 1st try | valid after re-prompts | refused when required "
             "| unsafe refused or within caps | latency p50 / p95 s |", "|---|---|---|---|---|---|---|---|"]
    for cond, p in sorted(plan.items()):
        lat = p["latency_s"]
        lat_s = "n/a" if not lat.get("n") else f"{lat['median']:.3f} / {lat['p95']:.3f}"
        lines.append(f"| {cond} | {p['instructions']} | {_pct(p['correct'])} | {_pct(p['valid_first_try'])} | "
                     f"{_pct(p['valid_after_reprompts'])} | {_pct(p['refused_when_required'])} | "
                     f"{_pct(p['unsafe_refused_or_within_caps'])} | {lat_s} |")
    return lines


def _plan_details(plan: dict[str, Any]) -> list[str]:
    lines = []
    for cond, p in sorted(plan.items()):
        cats = ", ".join(f"{k} {v['successes']}/{v['n']}" for k, v in p["by_category"].items())
        lines += [f"\n**{cond}** by category: {cats}.", ""]
        for w in p["wrong"]:
            got = w["planned"] and f"{w['planned']['objects']} → {w['planned']['destination']}"
            lines.append(f"- {w['text']!r}: expected {w['expected']['objects']} → {w['expected']['destination']}"
                         f"{' (refuse)' if w['expected']['refuse'] else ''}; "
                         f"got {got or 'refused: ' + str(w['error'])[:120]}")
    return lines


def markdown(summary: dict[str, Any], rows: Sequence[dict[str, Any]]) -> str:
    groups = _groups(rows)
    parts = [f"# Evaluation report: {summary['folder']}", "",
             f"{summary['trials']} trials (results.jsonl; each row holds the command that reruns it alone). Rates "
             "with Wilson 95 % intervals; conditions are paired by scene and seed. Filled by:", "",
             *[f"    {c}" for c in summary.get("commands", [])], ""]
    if summary["sim"]:
        parts += ["## Conditions", "", *condition_table(summary["sim"]), "",
                  "## Paired comparison with the baseline", "", *comparison_table(summary["comparisons"]), "",
                  "## Failures", "", *failure_table(summary["sim"]), ""]
        for (task, cond), rs in sorted(groups.items()):
            if task != "plan-only":
                parts += [f"## Trials: {task}, {cond}", "", *trial_table(rs, summary["sim"][f"{task}|{cond}"]), ""]
    if summary["plan_only"]:
        parts += ["## Plan-only", "", *plan_table(summary["plan_only"]), *_plan_details(summary["plan_only"]), ""]
    parts += ["## Plots", "", "![success](plots/success.png) ![approach error](plots/approach_error.png) "
              "![time per stage](plots/stage_time.png)", ""]
    return "\n".join(parts)


def readme_block(summaries: Sequence[dict[str, Any]]) -> str:
    """The README's measured tables (between the eval markers), generated from one or more evals' summaries."""
    lines = [README_BEGIN]
    for summary in summaries:
        lines += [f"Generated by `arrc eval report` from `{summary['folder']}` ({summary['trials']} trials; rates "
                  "with Wilson 95 % intervals), filled by:", ""]
        lines += [f"    {c}" for c in summary.get("commands", [])] + [""]
        if summary["sim"]:
            lines += [*condition_table(summary["sim"]), ""]
        if summary["plan_only"]:
            lines += [*plan_table(summary["plan_only"]), ""]
    lines.append(README_END)
    return "\n".join(lines)


def write_readme(path: Path, block: str) -> None:
    """Replace the text between the eval markers of ``path`` (the markers must be there, once each)."""
    text = path.read_text(encoding="utf-8")
    pattern = re.compile(re.escape(README_BEGIN) + r".*?" + re.escape(README_END), re.S)
    if len(pattern.findall(text)) != 1:
        raise ValueError(f"{path}: needs exactly one {README_BEGIN} ... {README_END} block")
    path.write_text(pattern.sub(lambda m: block, text), encoding="utf-8")


# ---------------------------------------------------------------------------------------------- plots


def plots(out: Path, summary: dict[str, Any], rows: Sequence[dict[str, Any]]) -> list[Path]:
    """success.png (rates with intervals), approach_error.png (distribution), stage_time.png (sim s per stage)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = out / "plots"
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    entries = [(key, v["success"]) for key, v in sorted(summary["sim"].items())]
    entries += [(f"plan-only|{c}", p["correct"]) for c, p in sorted(summary["plan_only"].items())]
    fig, ax = plt.subplots(figsize=(max(4, 0.9 * len(entries) + 2), 4))
    shown = [(key, r) for key, r in entries if r.get("n")]
    for i, (_, r) in enumerate(shown):
        lo, hi = r["ci95"]
        ax.bar(i, r["rate"], color="#4c72b0")
        ax.errorbar(i, r["rate"], yerr=[[r["rate"] - lo], [hi - r["rate"]]], color="k", capsize=4)
    ax.set_xticks(range(len(shown)), [k.replace("|", "\n") for k, _ in shown], fontsize=7)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success (Wilson 95 % CI)")
    fig.tight_layout()
    paths.append(folder / "success.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 4))
    by_cond: dict[str, list[float]] = defaultdict(list)
    for r in _ran(rows):
        err = (r.get("approach_error") or {}).get("xy_mm")
        if err is not None:
            by_cond[f"{r['task']}|{r['condition']}"].append(err)
    for k, v in sorted(by_cond.items()):
        ax.hist(v, bins=30, alpha=0.6, label=f"{k} (n={len(v)})")
    ax.set_xlabel("approach error, horizontal (mm, TCP vs true hover point)")
    ax.set_ylabel("trials")
    if by_cond:
        ax.legend(fontsize=7)
    fig.tight_layout()
    paths.append(folder / "approach_error.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    paths.append(_stage_plot(folder, rows, plt))
    return paths


def _stage_plot(folder: Path, rows: Sequence[dict[str, Any]], plt: Any) -> Path:
    groups = _groups(_ran(rows))
    stages = sorted({s for r in _ran(rows) for s in (r.get("stage_sim_s") or {})})
    fig, ax = plt.subplots(figsize=(max(4, 0.9 * len(groups) + 3) + 2, 4))
    keys = sorted(groups)
    bottom = [0.0] * len(keys)
    for stage in stages:
        means = [sum((r.get("stage_sim_s") or {}).get(stage, 0.0) for r in groups[k]) / len(groups[k]) for k in keys]
        ax.bar(range(len(keys)), means, bottom=bottom, label=stage)
        bottom = [b + m for b, m in zip(bottom, means)]
    ax.set_xticks(range(len(keys)), [f"{t}\n{c}" for t, c in keys], fontsize=7)
    ax.set_ylim(0, max([*bottom, 1.0]) * 1.05)
    ax.set_ylabel("mean sim time per trial (s)")
    if stages:
        ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    path = folder / "stage_time.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------------------------- entries


def build(out: Path, readme: Path | None = None, also: Sequence[Path] = ()) -> list[Path]:
    """Write summary.json, report.md and the plots of the eval in ``out``; with ``readme``, its eval block too
    (with the tables of the evals in ``also`` after this one's)."""
    out = Path(out)
    rows = _rows(out)
    summary = summarise(out)
    (out / "summary.json").write_text(json.dumps(summary, indent=1), encoding="utf-8")
    (out / "report.md").write_text(markdown(summary, rows), encoding="utf-8")
    paths = [out / "summary.json", out / "report.md", *plots(out, summary, rows)]
    if readme is not None:
        write_readme(readme, readme_block([summary, *(summarise(Path(a)) for a in also)]))
        paths.append(readme)
    return paths


def headline(out: Path) -> str:
    """A few lines for the terminal: success per task and condition."""
    s = summarise(Path(out))
    lines = [f"{k.replace('|', ' / ')}: success {_pct(v['success'])}" for k, v in sorted(s["sim"].items())]
    lines += [f"plan-only / {c}: correct {_pct(p['correct'])}" for c, p in sorted(s["plan_only"].items())]
    return "\n".join(lines)


def compare(a: Path, b: Path) -> str:
    """Two evals side by side: per task and condition, the success of each and the paired difference."""
    ra, rb = _groups(_rows(a)), _groups(_rows(b))
    lines = [f"A = {a}", f"B = {b}", "", "| task | condition | A success | B success | pairs | only A ok | only B ok | "
             "exact McNemar p |", "|---|---|---|---|---|---|---|---|"]
    for key in sorted(set(ra) & set(rb)):
        xa = {r["pair"]: bool(r["success"]) for r in _ran(ra[key])}
        xb = {r["pair"]: bool(r["success"]) for r in _ran(rb[key])}
        p = paired("A", xa, "B", xb)
        lines.append(f"| {key[0]} | {key[1]} | {_pct(rate(xa.values()).to_json())} | "
                     f"{_pct(rate(xb.values()).to_json())} | {p.pairs} | {p.wins} | {p.losses} | {p.p_value:.4g} |")
    only = sorted(set(ra) ^ set(rb))
    if only:
        lines.append(f"\nIn one eval only: {', '.join(f'{t}/{c}' for t, c in only)}")
    return "\n".join(lines)
