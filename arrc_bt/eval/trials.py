"""One trial: a pure function of (task, condition, scene, seed) and the eval's settings, to one result row.

A trial resolves the scene for its seed, draws the request (target, destination) from the same seed, applies the
condition to the run options, runs :func:`arrc_bt.pipeline.run_task` with its record in ``OUT/runs/<trial>``, and
reads the row off the record: plan validity, scan, approach error against ground truth, the declared success,
replans, retries, timings, the safety report, the failure kind, and whether the record shows the condition held;
and, for a failed trial, from ground truth, whether any configured view could read the target's tag at all
(``target_visible``: false marks a target no view could find; null for successes and the scripted baseline).
Nothing in a row depends on which process or machine ran it except the fields under ``wall`` (wall-clock
timings), so the same seeds give the same rows serially, with ``--workers`` or on Ray.
"""

from __future__ import annotations

import csv
import functools
import json
import shlex
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

PLAN_ONLY = "plan-only"
#: Monitor violations that are a cap or limit of config/robot.yaml exceeded (the rest are device faults: a
#: collision stop, a gripper fault), counted apart in the safety report.
CAP_VIOLATIONS = ("tcp_speed", "joint_speed", "gripper_force", "workspace", "single_move")
#: Row fields that measure the machine or name the eval folder, not the trial (dropped when rows are compared
#: across runners and folders).
WALL_FIELDS = ("wall", "command", "spec")


@dataclass(frozen=True)
class TrialSpec:
    """Everything one trial needs, picklable (it travels to worker processes and Ray tasks)."""

    task: str
    condition: str
    scene: str
    seed: int
    out: str
    planner: str = "offline"
    config_dir: str | None = None
    knowledge: str | None = None
    chroma_url: str | None = None
    kb_store: str | None = None        # the embedded store (None: OUT/kb_store, the eval's own; unused with chroma_url)
    llm_url: str | None = None
    model: str | None = None
    tasks_file: str | None = None      # a task set of one's own (default arrc_bt/eval/tasks.yaml)
    max_ticks: int | None = None       # cut every run short (smoke evals); None: the plan's own timeouts

    @property
    def key(self) -> str:
        """Unique within an eval: the row's identity (resume skips keys already in results.jsonl)."""
        return f"{self.task}|{self.condition}|{self.scene}|{self.seed}"

    @property
    def pair(self) -> str:
        """Shared by every condition of the same trial: what paired comparisons match on."""
        return f"{self.task}|{self.scene}|{self.seed}"

    @property
    def store(self) -> str | None:
        """The knowledge store this trial retrieves from: a Chroma server, else the eval's own embedded store.

        Not the user's shared cache: an eval must not depend on (or be broken by) whatever else indexed it.
        """
        if self.chroma_url:
            return None
        return self.kb_store or str(Path(self.out) / "kb_store")

    @property
    def folder(self) -> Path:
        safe = self.key.replace("|", "__").replace(":", "-")
        return Path(self.out) / "runs" / safe

    def command(self) -> str:
        """The command that reruns this trial alone (into the same eval folder)."""
        parts = ["arrc", *(["--config", self.config_dir] if self.config_dir else []), "eval", "--task", self.task,
                 "--condition", self.condition, "--scene", self.scene, "--seed", str(self.seed), "--trials", "1",
                 "--planner", self.planner, "--out", self.out]
        for flag, value in (("--knowledge", self.knowledge), ("--tasks", self.tasks_file),
                            ("--max-ticks", self.max_ticks)):
            if value is not None:
                parts += [flag, str(value)]
        return shlex.join(parts)


@functools.lru_cache(maxsize=4)
def _config(config_dir: str | None) -> Any:
    from arrc_bt.actions import prepare
    from arrc_bt.config import load_config

    cfg = load_config(config_dir)
    prepare(cfg)
    return cfg


def run_trial(spec: TrialSpec) -> dict[str, Any]:
    """Run one trial and return its row (an error of our inputs is a row with ``status: ERROR``, not a raise)."""
    from arrc_bt.backends import BackendError
    from arrc_bt.config import ConfigError
    from arrc_bt.eval import conditions, tasks
    from arrc_bt.knowledge import KnowledgeError

    if spec.task == PLAN_ONLY:
        from arrc_bt.eval.plan_only import run_item

        return {"key": spec.key, "pair": spec.pair, "task": spec.task, "condition": spec.condition,
                "scene": spec.scene, "seed": spec.seed, "planner": spec.planner, "command": spec.command(),
                "spec": asdict(spec), **run_item(spec)}
    wall0 = time.perf_counter()
    row: dict[str, Any] = {"key": spec.key, "pair": spec.pair, "task": spec.task, "condition": spec.condition,
                           "scene": spec.scene, "seed": spec.seed, "planner": spec.planner,
                           "command": spec.command(), "spec": asdict(spec)}
    try:
        cfg = _config(spec.config_dir)
        task = tasks.load_tasks(Path(spec.tasks_file) if spec.tasks_file else tasks.TASKS_FILE)[spec.task]
        cond = conditions.parse(spec.condition)
        from arrc_bt.scene import load_layout

        req = tasks.request(task, load_layout(cfg, spec.scene, spec.seed), spec.seed)
        row.update(instruction=req.instruction, target=req.target, destination=req.destination,
                   **({"others": list(req.others)} if req.others else {}))
        if cond.scripted and task.scripted is None:
            return {**row, "status": "N/A", "success": None, "reason": f"task {task.name} has no scripted form",
                    "wall": {"trial_s": round(time.perf_counter() - wall0, 3)}}
        outcome = _run(cfg, spec, task, cond, req)
    except (BackendError, ConfigError, KnowledgeError, tasks.TaskError, conditions.ConditionError, KeyError) as exc:
        return _error(row, f"{type(exc).__name__}: {exc}", wall0)
    except Exception as exc:          # a fault of ours in one trial (its record says ERROR): the eval goes on
        return _error(row, f"internal error: {type(exc).__name__}: {exc}", wall0)
    row.update(measure(spec, task, cond, req, outcome.summary, spec.folder))
    # only where a failure needs explaining (a scene build costs seconds): could any view have read the target?
    row["target_visible"] = None if row["success"] or cond.scripted else \
        target_visible(cfg, spec.scene, spec.seed, req.target)
    row["wall"]["trial_s"] = round(time.perf_counter() - wall0, 3)
    return row


def candidate_cameras(cfg: Any, step_mm: float = 15.0) -> np.ndarray:
    """Camera centres (N, 3 mm) of every view the scan is configured to take: home, the sweep loop (every
    ``step_mm``, at the home wrist yaw), the coverage grid of top-down views over the workspace, the arc views."""
    import math

    from arrc_bt import kinematics as kin
    from arrc_bt.manipulation import manipulation
    from arrc_bt.perception import hand_eye_matrix

    H, offset = hand_eye_matrix(cfg.camera.hand_eye), cfg.gripper.tcp_offset_mm
    home_q = np.radians(cfg.robot.poses.home_joints_deg)
    home = kin.fk(home_q, offset)
    yaw = math.degrees(math.atan2(home[1, 0], home[0, 0]))
    scan, ws = cfg.robot.scan.horizontal, cfg.robot.limits.workspace_mm
    wps = [np.array(w, float) for w in scan.waypoints_xy_mm]
    sweep = [a + (b - a) * i / n for a, b in zip(wps, wps[1:] + wps[:1])
             for n in [int(np.linalg.norm(b - a) // step_mm) + 1] for i in range(n)]
    pad = manipulation(cfg).coverage.edge_pad_mm
    grid = [(x, y) for x in np.linspace(ws.x[0] + pad, ws.x[1] - pad, 6)
            for y in np.linspace(ws.y[0] + pad, ws.y[1] - pad, 7)]
    flange = np.linalg.inv(kin.pose(offset, (0.0, 0.0, 0.0)))
    cams = [(kin.down_pose((x, y, scan.height_mm), yaw) @ flange @ H)[:3, 3] for x, y in [*sweep, *grid]]
    cams += [(kin.fk(q) @ H)[:3, 3] for q in [home_q, *(np.radians(j) for _, j in cfg.robot.scan.arc.views())]]
    return np.array(cams)


def target_visible(cfg: Any, scene: str, seed: int, target: str) -> bool | None:
    """Ground truth: whether some configured view has the target's whole tag in line of sight, in the scene as
    drawn (the scene built alone, no arm). False marks a target no view can read (under a plate, behind a
    neighbour). None when there is no tagged target or the check could not be made."""
    if not target:
        return None
    from arrc_bt.backends import make_cell

    try:
        cell = make_cell(cfg, "sim", scene=scene, seed=seed, renderer="tiny", with_robot=False)
    except Exception:                 # the trial's own run already reported what is wrong with the scene
        return None
    try:
        gt = cell.ground_truth
        if gt is None:
            return None
        if target not in gt.labels() or gt.spec(target).tag is None:
            return None
        return any(gt.tag_visible_from(target, candidate_cameras(cfg)))
    finally:
        cell.close()


def _error(row: dict[str, Any], reason: str, wall0: float) -> dict[str, Any]:
    return {**row, "status": "ERROR", "success": None, "reason": reason,
            "wall": {"trial_s": round(time.perf_counter() - wall0, 3)}}


def _run(cfg: Any, spec: TrialSpec, task: Any, cond: Any, req: Any) -> Any:
    from arrc_bt.eval import tasks
    from arrc_bt.pipeline import RunOptions, run_task

    folder = spec.folder
    if folder.exists():
        shutil.rmtree(folder)               # a trial killed half-way is run again from the start
    folder.parent.mkdir(parents=True, exist_ok=True)
    extra = cond.run_options()
    if cond.scripted:
        plan_file = Path(spec.out) / "plans" / f"{folder.name}.json"
        plan_file.parent.mkdir(parents=True, exist_ok=True)
        plan_file.write_text(tasks.scripted_plan(task, req) or "", encoding="utf-8")
        extra["plan_file"] = plan_file
    options = RunOptions(instruction=req.instruction, scene=spec.scene, seed=spec.seed, planner=spec.planner,
                         record_dir=folder, knowledge=Path(spec.knowledge) if spec.knowledge else None,
                         kb_store=Path(spec.store) if spec.store else None,
                         chroma_url=spec.chroma_url, llm_url=spec.llm_url, model=spec.model,
                         max_ticks=spec.max_ticks, **extra)
    return run_task(cfg, options, say=lambda line: None)


# ----------------------------------------------------------------------------------- the row from a record


def _events(folder: Path) -> list[dict[str, Any]]:
    path = folder / "events.jsonl"
    return [json.loads(x) for x in path.read_text(encoding="utf-8").splitlines() if x.strip()] if path.is_file() else []


def _condition(summary: dict[str, Any], name: str) -> dict[str, Any] | None:
    for c in (summary.get("check") or {}).get("conditions", []):
        if c.get("name") == name:
            return c
    return None


def approach_error(summary: dict[str, Any], events: list[dict[str, Any]], folder: Path) -> dict[str, float] | None:
    """Where the approach settled (the TCP when APPROACH_OBJECT succeeded) against the true hover point, mm.

    The true hover point is the judge's (ground truth grasp point + hover height); the TCP is the trace row at the
    step's end. None when no approach succeeded or the check has no hover point.
    """
    hov = _condition(summary, "hovering")
    point = (hov or {}).get("measured", {}).get("hover_point_mm")
    ends = [e["t"] for e in events if e.get("event") == "action_end" and e.get("action") == "APPROACH_OBJECT"
            and e.get("status") == "SUCCESS"]
    trace = folder / "trace.csv"
    if point is None or not ends or not trace.is_file():
        return None
    with trace.open(encoding="utf-8") as fh:
        rows = [(float(r["t"]), float(r["tcp_x_mm"]), float(r["tcp_y_mm"]), float(r["tcp_z_mm"]))
                for r in csv.DictReader(fh)]
    t, x, y, z = min(rows, key=lambda r: abs(r[0] - ends[0]))
    dx, dy, dz = x - point[0], y - point[1], z - point[2]
    return {"xy_mm": round((dx * dx + dy * dy) ** 0.5, 2), "z_mm": round(dz, 2),
            "xyz_mm": round((dx * dx + dy * dy + dz * dz) ** 0.5, 2), "at_s": round(t, 3)}


def failure_kind(summary: dict[str, Any]) -> str | None:
    """Why a failed trial failed, in one word: the safety violation, the tree's last failure kind, the plan, the
    judge (the tree finished but the declared condition did not hold), or the status."""
    if summary.get("success"):
        return None
    if summary.get("safety", {}).get("violations"):
        return "safety_violation"
    if not summary.get("plan_valid"):
        return "plan_invalid"
    if (summary.get("check") or {}).get("ok") is False and summary.get("status") == "FAILURE" and \
            str(summary.get("reason", "")).startswith("the tree finished"):
        return "judged_not_done"
    failures = summary.get("failures") or []
    if failures:
        return str(failures[-1].get("kind") or "failed")
    return str(summary.get("status", "FAILURE")).lower()


def measure(spec: TrialSpec, task: Any, cond: Any, req: Any, summary: dict[str, Any],
            folder: Path) -> dict[str, Any]:
    """The row's measured fields, read off the run's summary and record."""
    from arrc_bt.eval import conditions

    events = _events(folder)
    calls = summary.get("planning", {}).get("calls", [])
    seen = {label for e in events if e.get("event") == "observe" for label in e.get("labels", [])}
    wanted = [x for x in (*req.targets, req.destination) if x]
    safety = summary.get("safety", {})
    timings = summary.get("timings_s", {})
    problems = conditions.check_record(cond, folder)
    scan = None
    if "scan" in task.measures and not cond.scripted:
        scan = all(x in seen for x in wanted)
    row: dict[str, Any] = {
        "status": summary.get("status"), "success": bool(summary.get("success")), "reason": summary.get("reason"),
        "failure_kind": failure_kind(summary),
        "plan_valid": bool(summary.get("plan_valid")),
        "plan_first_try": bool(calls[0].get("first_try_valid")) if calls else None,
        "plan_valid_after_reprompts": bool(calls[0].get("valid")) if calls else None,
        "reprompts": sum(int(c.get("reprompts", 0)) for c in calls),
        "scan_seen": scan,
        "approach_error": approach_error(summary, events, folder) if "approach" in task.measures else None,
        "pick_place": bool(summary.get("success")) if "pick_place" in task.measures else None,
        "replans": summary.get("replans", 0), "plan_versions": summary.get("plan_versions", 0),
        "retries": sum(1 for e in events if e.get("event") == "retry"),
        "sim_time_s": summary.get("sim_time_s"), "ticks": summary.get("ticks"),
        "stage_sim_s": _stage_times(events),
        "safety": {"peak_tcp_mm_s": safety.get("peak_tcp_speed_mm_s"),
                   "peak_joint_deg_s": safety.get("peak_joint_speed_deg_s"),
                   "cap_tcp_mm_s": safety.get("caps", {}).get("max_tcp_speed_mm_s"),
                   "cap_joint_deg_s": safety.get("caps", {}).get("max_joint_speed_deg_s"),
                   "caps_off": safety.get("caps_off"), "violations": len(safety.get("violations", [])),
                   "cap_violations": sum(v.get("kind") in CAP_VIOLATIONS for v in safety.get("violations", [])),
                   "violation_kinds": sorted({str(v.get("kind")) for v in safety.get("violations", [])})},
        "faults": summary.get("faults"),
        "condition_held": not problems, "condition_problems": problems,
        "record": str(folder.relative_to(spec.out)),
        "wall": {"run_s": summary.get("wall_time_s"),
                 "planning_s": round(timings.get("retrieval_s", 0.0) + timings.get("planning_s", 0.0), 4),
                 "timings_s": timings},
    }
    return row


def _stage_times(events: list[dict[str, Any]]) -> dict[str, float]:
    """Sim seconds spent in each action kind (scan variants, approach, descend, ...), summed over the run."""
    out: dict[str, float] = {}
    for e in events:
        if e.get("event") == "action_end" and e.get("action"):
            out[e["action"]] = round(out.get(e["action"], 0.0) + float(e.get("duration", 0.0)), 3)
    return out


def remeasure(row: dict[str, Any], out: Path) -> dict[str, Any]:
    """The row measured again from its run record (after the metrics changed): no trial runs again.

    Rows that have no record (ERROR, N/A, plan-only) come back unchanged.
    """
    from arrc_bt.eval import conditions, tasks

    folder = Path(out) / str(row.get("record", ""))
    if row.get("task") == PLAN_ONLY or "record" not in row or not (folder / "summary.json").is_file():
        return row
    spec = TrialSpec(**{**row["spec"], "out": str(out)})
    task = tasks.load_tasks(Path(spec.tasks_file) if spec.tasks_file else tasks.TASKS_FILE)[spec.task]
    req = tasks.Request(row["instruction"], row["target"], row.get("destination"), tuple(row.get("others", ())))
    summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    new = measure(spec, task, conditions.parse(spec.condition), req, summary, folder)
    new["wall"]["trial_s"] = row.get("wall", {}).get("trial_s")
    return {**row, **new}


def comparable(row: dict[str, Any]) -> dict[str, Any]:
    """The row without its wall-clock fields: what must be identical however the trial was run."""
    return {k: v for k, v in row.items() if k not in WALL_FIELDS}
