"""The per-condition judges and :func:`judge`, which dispatches a declaration to them.

Each judge measures the condition on the simulator's ground truth (or on the measured TCP) and returns a
:class:`~arrc_bt.success.verdicts.Verdict` with the numbers and the thresholds they were held against;
without ground truth a condition about objects is not judged (``ok`` None), never guessed.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from arrc_bt.success.conditions import TABLE, Declaration, thresholds
from arrc_bt.success.declarations import _require_valid
from arrc_bt.success.verdicts import _NO_TRUTH, JudgeInputs, TaskVerdict, Verdict, _r, _rs, _unjudged, _verdict

#: an aimed grasp whose tool axis leans more than this from the vertical is a pitched one: its hover is up that axis
_PITCHED_DEG = 5.0


def _missing(inputs: JudgeInputs, *labels: str) -> str | None:
    """Why ``labels`` cannot be looked at, or None."""
    here = set(inputs.truth.labels())
    gone = [f"'{label}'" for label in labels if label != TABLE and label not in here]
    return f"{', '.join(gone)} not in this scene" if gone else None


def _spec(inputs: JudgeInputs, label: str) -> Any:
    return inputs.truth.spec(label)


def _corners(spec: Any, T: np.ndarray) -> np.ndarray:
    """Every part's bounding-box corners, in the frame ``T`` maps the object frame to, (N, 3)."""
    local = np.concatenate([p.corners_mm() for p in spec.all_parts()])
    return local @ T[:3, :3].T + T[:3, 3]


def _apply(T: np.ndarray, p: Sequence[float]) -> np.ndarray:
    return (T @ np.append(np.asarray(p, float), 1.0))[:3]


def _tilt_deg(T: np.ndarray) -> float:
    return math.degrees(math.acos(max(-1.0, min(1.0, float(T[2, 2])))))


def _is_container(spec: Any) -> bool:
    return spec.container is not None or spec.role == "container"


def _contacts(inputs: JudgeInputs, label: str) -> list[str]:
    return sorted(inputs.truth.contacts(label))


def judge_inside(args: Mapping[str, Any], inputs: JudgeInputs, declared: str = "") -> Verdict:
    """Inside: centre of mass over the inner floor, lowest point below the walls' top, not held."""
    obj, box = args["object"], args["container"]
    cond = f"'{obj}' inside '{box}'"
    if inputs.truth is None:
        return _unjudged("inside", cond, _NO_TRUTH, declared)
    if why := _missing(inputs, obj, box) or (None if box != TABLE else "the table is not a container"):
        return _verdict("inside", cond, [(False, why)], {}, declared)
    spec, box_spec = _spec(inputs, obj), _spec(inputs, box)
    inner = box_spec.container
    if inner is None:
        return _verdict("inside", cond, [(False, f"'{box}' has no inner volume (not a container)")], {}, declared)
    T_box_obj = np.linalg.inv(inputs.truth.object_T(box)) @ inputs.truth.object_T(obj)
    centre = _apply(T_box_obj, spec.center_of_mass_mm())[:2]
    half = np.asarray(inner.inner_size_mm, float) / 2.0
    margin = float(np.min(half - np.abs(centre)))
    pts = _corners(spec, T_box_obj)
    lowest = float(pts[:, 2].min())
    footprint = float(np.min(half - np.abs(pts[:, :2])))
    contacts = _contacts(inputs, obj)
    held = "robot" in contacts
    measured = {"centre_in_container_mm": _rs(centre), "centre_margin_mm": _r(margin),
                "footprint_margin_mm": _r(footprint), "lowest_mm": _r(lowest), "floor_mm": _r(inner.floor_mm),
                "wall_top_mm": _r(inner.wall_height_mm), "tilt_deg": _r(_tilt_deg(T_box_obj)), "contacts": contacts,
                "held": held, "limits": {"margin_mm": args["margin_mm"]}}
    where = "inside" if margin >= 0 else "outside"
    need = args["margin_mm"]
    checks = [
        (margin >= need, f"centre of mass {abs(margin):.1f} mm {where} the inner edge"
         + (f" (needs {need:g} mm inside)" if need > 0 and margin < need else "")),
        (lowest <= inner.wall_height_mm, f"lowest point {lowest:.1f} mm up, walls {inner.wall_height_mm:g} mm"),
        (not held, "held by the robot" if held else "not held"),
    ]
    return _verdict("inside", cond, checks, measured, declared)


def _top_face(inputs: JudgeInputs, surface: str) -> tuple[np.ndarray, np.ndarray, float]:
    """``(T_world_surface, (xmin, ymin, xmax, ymax), top_z)`` of the surface's top face in its own frame.

    The top face is the xy extent of the parts that reach the object's top (a bottle's cap, a box's lid).
    """
    if surface == TABLE:
        table = inputs.objects.table
        T = np.eye(4)
        T[:2, 3] = table.center_xy_mm
        sx, sy = table.size_mm[0] / 2.0, table.size_mm[1] / 2.0
        return T, np.array([-sx, -sy, sx, sy]), float(table.top_z_mm)
    spec = _spec(inputs, surface)
    top = spec.height_mm()
    tops = [c for c in (p.corners_mm() for p in spec.all_parts()) if c[:, 2].max() >= top - 1.0]
    xy = np.concatenate(tops)[:, :2]
    return inputs.truth.object_T(surface), np.r_[xy.min(axis=0), xy.max(axis=0)], top


def judge_resting_on(args: Mapping[str, Any], inputs: JudgeInputs, declared: str = "") -> Verdict:
    """On top: centre of mass over the top face, lowest point at the face, touching it, upright, not held.

    The centre of mass, not the footprint's centre, decides: the screwdriver's handle weighs it 38 mm from
    its footprint centre, and it balances on the box only with that point over the lid.
    """
    obj, surface = args["object"], args["surface"]
    cond = f"'{obj}' resting on '{surface}'"
    if inputs.truth is None:
        return _unjudged("resting_on", cond, _NO_TRUTH, declared)
    if why := _missing(inputs, obj, surface):
        return _verdict("resting_on", cond, [(False, why)], {}, declared)
    if surface == TABLE and inputs.objects is None:
        return _unjudged("resting_on", cond, "the table's specification (the object library) was not given", declared)
    spec, T_obj = _spec(inputs, obj), inputs.truth.object_T(obj)
    T_surf, face, top = _top_face(inputs, surface)
    T_surf_obj = np.linalg.inv(T_surf) @ T_obj
    centre = _apply(T_surf_obj, spec.center_of_mass_mm())[:2]
    margin = float(min(centre[0] - face[0], centre[1] - face[1], face[2] - centre[0], face[3] - centre[1]))
    lo, hi = spec.bounds_mm()
    foot = _apply(T_surf_obj, [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0, 0.0])[:2]
    gap = float(_corners(spec, T_surf_obj)[:, 2].min()) - top
    contacts = _contacts(inputs, obj)
    held, touching = "robot" in contacts, surface in contacts
    tilt, surf_tilt = _tilt_deg(T_obj), _tilt_deg(T_surf)
    face_centre = (face[:2] + face[2:]) / 2.0
    measured = {"centre_in_surface_mm": _rs(centre - face_centre), "centre_margin_mm": _r(margin),
                "footprint_centre_in_surface_mm": _rs(foot - face_centre),
                "top_face_mm": _rs(face[2:] - face[:2]), "lowest_above_top_mm": _r(gap), "touching": touching,
                "contacts": contacts, "held": held, "tilt_deg": _r(tilt), "surface_tilt_deg": _r(surf_tilt),
                "limits": {k: args[k] for k in ("gap_mm", "max_tilt_deg", "margin_mm")}}
    where = "inside" if margin >= 0 else "outside"
    side = "above" if gap >= 0 else "below"
    checks = [
        (margin >= args["margin_mm"], f"centre {abs(margin):.1f} mm {where} the top face"),
        (abs(gap) <= args["gap_mm"], f"{abs(gap):.1f} mm {side} it"
         + ("" if abs(gap) <= args["gap_mm"] else f" (allowed ±{args['gap_mm']:g} mm)")),
        (touching, "touching" if touching else f"not touching '{surface}' (contacts: {contacts or 'none'})"),
        (not held, "held by the robot" if held else "not held"),
        (max(tilt, surf_tilt) <= args["max_tilt_deg"], f"tilt {tilt:.1f}°/{surf_tilt:.1f}°"
         + ("" if max(tilt, surf_tilt) <= args["max_tilt_deg"] else f" (max {args['max_tilt_deg']:g}°)")),
    ]
    return _verdict("resting_on", cond, checks, measured, declared)


def _with_defaults(name: str, args: Mapping[str, Any], inputs: JudgeInputs) -> dict[str, Any]:
    """``args`` with every threshold it leaves out at its default from the settings."""
    full = {a: t.default for a, t in thresholds(name, inputs.settings).items() if t.default is not None}
    full.update(args or {})
    return full


def judge_placed(args: Mapping[str, Any], inputs: JudgeInputs) -> Verdict:
    """Inside a container, on top of anything else: decided by the object library, judged with the thresholds
    of the condition it is judged as (those the declaration sets win)."""
    obj, on = args["object"], args["on"]
    if inputs.truth is None:
        return _unjudged("placed", f"'{obj}' placed on '{on}'", _NO_TRUTH)
    if why := _missing(inputs, obj, on):
        return _verdict("placed", f"'{obj}' placed on '{on}'", [(False, why)], {})
    given = {k: args[k] for k in ("gap_mm", "max_tilt_deg", "margin_mm") if k in args}
    if on != TABLE and _is_container(_spec(inputs, on)):
        inner = {"object": obj, "container": on, **({"margin_mm": given["margin_mm"]} if "margin_mm" in given else {})}
        return judge_inside(_with_defaults("inside", inner, inputs), inputs, "placed")
    surface = {"object": obj, "surface": on, **given}
    return judge_resting_on(_with_defaults("resting_on", surface, inputs), inputs, "placed")


def judge_at_pose(args: Mapping[str, Any], inputs: JudgeInputs) -> Verdict:
    obj, xyz, tol = args["object"], np.asarray(args["xyz_mm"], float), args["tolerance_mm"]
    cond = f"'{obj}' at {_rs(xyz)} mm"
    if inputs.truth is None:
        return _unjudged("at_pose", cond, _NO_TRUTH)
    if why := _missing(inputs, obj):
        return _verdict("at_pose", cond, [(False, why)], {})
    at = inputs.truth.object_T(obj)[:3, 3]
    d = float(np.linalg.norm(at - xyz))
    held = "robot" in _contacts(inputs, obj)
    measured = {"position_mm": _rs(at), "distance_mm": _r(d), "held": held, "limits": {"tolerance_mm": tol}}
    return _verdict("at_pose", cond, [(d <= tol, f"{d:.1f} mm away (tolerance {tol:g} mm)")], measured)


def _seen_one(label: str, inputs: JudgeInputs, tol: float) -> tuple[bool, str, dict[str, Any]]:
    if why := _missing(inputs, label):
        return False, why, {}
    est = inputs.world.estimate(label, inputs.now) if inputs.world is not None else None
    if est is None:
        return False, f"'{label}' never seen", {"seen": False}
    try:
        true = inputs.truth.tag_world_pose(label)[:3, 3]
    except ValueError:
        return False, f"'{label}' has no tag to be seen by", {"seen": True}
    err = float(np.linalg.norm(est.position - true))
    row = {"seen": True, "estimate_mm": _rs(est.position), "tag_mm": _rs(true), "error_mm": _r(err),
           "stale": bool(est.stale)}
    return err <= tol, f"'{label}' {err:.1f} mm from its tag" + ("" if err <= tol else f" (max {tol:g} mm)"), row


def judge_seen(args: Mapping[str, Any], inputs: JudgeInputs) -> Verdict:
    labels, tol = list(args["objects"]), args["tolerance_mm"]
    cond = f"{', '.join(repr(x) for x in labels)} seen"
    if inputs.truth is None:
        known = {x: inputs.world is not None and inputs.world.estimate(x, inputs.now) is not None for x in labels}
        return _unjudged("seen", cond, f"{_NO_TRUTH} (estimates for {[x for x, k in known.items() if k]})",
                         estimated=known)
    rows = {x: _seen_one(x, inputs, tol) for x in labels}
    measured = {"objects": {x: r[2] for x, r in rows.items()}, "limits": {"tolerance_mm": tol}}
    return _verdict("seen", cond, [(ok, text) for ok, text, _ in rows.values()], measured)


def _xyz(p: Any) -> np.ndarray:
    a = np.asarray(p, float)
    return a[:3, 3] if a.shape == (4, 4) else a[:3]


def _longest_within(samples: Sequence[tuple[float, np.ndarray]], target: np.ndarray, tol: float) -> float:
    """The longest time (s) the samples stayed within ``tol`` of ``target``."""
    best, start = 0.0, None
    for t, p in samples:
        if np.linalg.norm(p - target) <= tol:
            start = t if start is None else start
            best = max(best, t - start)
        else:
            start = None
    return best


def judge_hovering(args: Mapping[str, Any], inputs: JudgeInputs) -> Verdict:
    """The TCP held above the grasp point: the closest stay over the trace (or the final TCP without one).

    The grasp point is the one the executor aimed at when the object's shape admits it (``inputs.aimed``): a
    screwdriver is graspable anywhere along its shaft, and hovering over the declared point instead of the one
    whose descent clears the neighbours would be the worse behaviour, not the better. The hover lies up the aimed
    grasp's tool axis (straight up for a top-down grasp; tilted for one pitched away from a shelf's plate), and
    straight up from a declared point."""
    obj, tol = args["object"], args["tolerance_mm"]
    height = args.get("height_mm")
    cond = f"hovering {height:g} mm above '{obj}'" if height is not None else f"hovering above '{obj}'"
    if inputs.truth is None:
        return _unjudged("hovering", cond, _NO_TRUTH)
    if why := _missing(inputs, obj):
        return _verdict("hovering", cond, [(False, why)], {})
    if height is None:
        return _unjudged("hovering", cond, "no hover height: declare height_mm or approach the object in the plan")
    spec = _spec(inputs, obj)
    if spec.grasp is None or spec.tag is None:
        return _verdict("hovering", cond, [(False, f"'{obj}' has no grasp point to hover over")], {})
    aimed = inputs.aimed.get(obj)
    grasp = spec.grasp_in_object() if aimed is None else np.asarray(aimed, dtype=float)
    G = inputs.truth.object_T(obj) @ grasp
    pitched = aimed is not None and float(-G[2, 2]) < math.cos(math.radians(_PITCHED_DEG))
    target = G[:3, 3] + (-height * G[:3, 2] if pitched else np.array([0.0, 0.0, height]))
    samples = [(float(t), _xyz(p)) for t, p in inputs.tcp_trace]
    if inputs.tcp is not None:
        samples.append((float(inputs.now), _xyz(inputs.tcp)))
    if not samples:
        return _unjudged("hovering", cond, "no TCP measurement")
    dists = [float(np.linalg.norm(p - target)) for _, p in samples]
    k = int(np.argmin(dists))
    off = samples[k][1] - target
    held_s = _longest_within(samples, target, tol) if inputs.tcp_trace else None
    measured = {"hover_point_mm": _rs(target), "grasp_in_object_mm": _rs(grasp[:3, 3]),
                "grasp": "aimed" if obj in inputs.aimed else "declared",
                "closest_mm": _r(dists[k]), "closest_at_s": _r(samples[k][0]),
                "horizontal_mm": _r(math.hypot(off[0], off[1])), "vertical_mm": _r(off[2]),
                "final_mm": _r(dists[-1]), "within_s": None if held_s is None else round(held_s, 2),
                "from": "trace" if inputs.tcp_trace else "final TCP only",
                "limits": {"tolerance_mm": tol, "dwell_s": args["dwell_s"]}}
    checks = [(dists[k] <= tol, f"closest {dists[k]:.1f} mm from the hover point at t={samples[k][0]:.1f} s "
                                f"(tolerance {tol:g} mm)")]
    if held_s is not None:
        checks.append((held_s >= args["dwell_s"], f"within it for {held_s:.2f} s (needs {args['dwell_s']:g} s)"))
    return _verdict("hovering", cond, checks, measured)


def judge_holding(args: Mapping[str, Any], inputs: JudgeInputs) -> Verdict:
    """In the hand and off the table: the robot touches it, the table does not, it is lifted."""
    obj = args["object"]
    cond = f"holding '{obj}'"
    if inputs.truth is None:
        return _unjudged("holding", cond, _NO_TRUTH)
    if why := _missing(inputs, obj):
        return _verdict("holding", cond, [(False, why)], {})
    contacts = _contacts(inputs, obj)
    measured: dict[str, Any] = {"contacts": contacts, "limits": {"min_lift_mm": args["min_lift_mm"]}}
    checks = [("robot" in contacts, "in the gripper" if "robot" in contacts else "the robot does not touch it"),
              ("table" not in contacts, "touching the table" if "table" in contacts else "off the table")]
    if inputs.objects is not None:
        lowest = float(_corners(_spec(inputs, obj), inputs.truth.object_T(obj))[:, 2].min())
        lift = lowest - float(inputs.objects.table.top_z_mm)
        measured["lowest_above_table_mm"] = _r(lift)
        checks.append((lift >= args["min_lift_mm"], f"{lift:.1f} mm above the table (min {args['min_lift_mm']:g} mm)"))
    return _verdict("holding", cond, checks, measured)


def judge_released(args: Mapping[str, Any], inputs: JudgeInputs) -> Verdict:
    """Let go: the robot touches nothing (or not that object); a named object must also have come to rest on
    a support (the table, a container, a surface: :mod:`arrc_bt.safety.support`), not fallen past them."""
    obj = args.get("object")
    cond = f"'{obj}' released" if obj else "gripper empty"
    if inputs.truth is None:
        return _unjudged("released", cond, _NO_TRUTH)
    if obj and (why := _missing(inputs, obj)):
        return _verdict("released", cond, [(False, why)], {})
    labels = [obj] if obj else inputs.truth.labels()
    touching = [x for x in labels if "robot" in inputs.truth.contacts(x)]
    text = f"the robot touches {touching}" if touching else "the robot touches nothing" if not obj else "let go"
    checks, measured = [(not touching, text)], {"touching_robot": touching}
    if obj and inputs.objects is not None:
        rests, why, at_rest = _at_rest(obj, inputs)
        checks.append((rests, why))
        measured.update(at_rest)
    return _verdict("released", cond, checks, measured)


def _at_rest(obj: str, inputs: JudgeInputs) -> tuple[bool, str, dict[str, Any]]:
    """Whether ``obj`` rests on a support: the highest face under its centre of mass, within the resting gap."""
    from arrc_bt.safety.support import landing, object_support, table_support

    spec, T = _spec(inputs, obj), inputs.truth.object_T(obj)
    supports = [table_support(inputs.objects.table)] + [
        object_support(o, _spec(inputs, o), inputs.truth.object_T(o)) for o in inputs.truth.labels() if o != obj]
    gap = float(thresholds("resting_on", inputs.settings)["gap_mm"].default)
    lowest = float(_corners(spec, T)[:, 2].min())
    land = landing(_apply(T, spec.center_of_mass_mm()), lowest, supports, reach_mm=gap)
    measured = {"resting_on": None if land.support is None else land.support.name, "lowest_mm": _r(lowest),
                "limits": {"gap_mm": gap}}
    if land.support is None:
        return False, (f"fell: its centre of mass ({land.com_xy[0]:.0f}, {land.com_xy[1]:.0f}) mm is over no support, "
                       f"lowest point at z {lowest:.0f} mm"), measured
    measured["above_support_mm"] = _r(land.drop_mm)
    if land.drop_mm > gap:
        return False, f"{land.drop_mm:.1f} mm above the {land.support.name}: not at rest", measured
    return True, f"at rest on the {land.support.name}", measured


def _tcp_verdict(name: str, cond: str, goal: Any, inputs: JudgeInputs, tol: float) -> Verdict:
    if inputs.tcp is None:
        return _unjudged(name, cond, "no TCP measurement")
    if goal is None:
        return _unjudged(name, cond, "the home pose was not given to the judge")
    at, want = _xyz(inputs.tcp), _xyz(goal)
    d = float(np.linalg.norm(at - want))
    measured = {"tcp_mm": _rs(at), "goal_mm": _rs(want), "distance_mm": _r(d), "limits": {"tolerance_mm": tol}}
    return _verdict(name, cond, [(d <= tol, f"TCP {d:.1f} mm away (tolerance {tol:g} mm)")], measured)


def judge_at_home(args: Mapping[str, Any], inputs: JudgeInputs) -> Verdict:
    return _tcp_verdict("at_home", "arm at home", inputs.home_tcp, inputs, args["tolerance_mm"])


def judge_tcp_at(args: Mapping[str, Any], inputs: JudgeInputs) -> Verdict:
    xyz = args["xyz_mm"]
    return _tcp_verdict("tcp_at", f"TCP at {_rs(xyz)} mm", xyz, inputs, args["tolerance_mm"])


_JUDGES: dict[str, Callable[[Mapping[str, Any], JudgeInputs], Verdict]] = {
    "inside": judge_inside,
    "resting_on": judge_resting_on,
    "placed": judge_placed,
    "at_pose": judge_at_pose,
    "seen": judge_seen,
    "hovering": judge_hovering,
    "holding": judge_holding,
    "released": judge_released,
    "at_home": judge_at_home,
    "tcp_at": judge_tcp_at,
}


def judge(declarations: Sequence[Declaration], inputs: JudgeInputs,
          source: str | Sequence[str] = "plan") -> TaskVerdict:
    """Judge every condition; the task succeeds when all hold.

    Thresholds a condition leaves out are the defaults of ``inputs.settings`` (``config/success.yaml``), and
    those it sets must lie inside that file's ranges.

    Args:
        declarations: the conditions, e.g. from :func:`~arrc_bt.success.for_plan`.
        inputs: what the judges look at.
        source: where the conditions come from: one origin for all (``"plan"`` or ``"derived"``), or one per
            condition (the origins :func:`~arrc_bt.success.for_plan` returns).

    Raises:
        ValueError: a declaration is malformed (plans are validated before they run, so this is a bug), or
            ``source`` does not give one origin per condition.
    """
    origins = [source] * len(declarations) if isinstance(source, str) else list(source)
    if len(origins) != len(declarations) or not set(origins) <= {"plan", "derived"}:
        raise ValueError(f"judge: source must be 'plan' or 'derived', or one of them per condition "
                         f"({len(declarations)}), got {source!r}")
    _require_valid(declarations, "judge", inputs.settings)
    verdicts = []
    for item, origin in zip(declarations, origins):
        (name, args), = item.items()
        verdict = _JUDGES[name](_with_defaults(name, args, inputs), inputs)
        verdicts.append(dataclasses.replace(verdict, origin=origin))
    oks = [v.ok for v in verdicts]
    ok = None if not verdicts else False if False in oks else None if None in oks else True
    kinds = set(origins) or {source if isinstance(source, str) else "plan"}
    overall = kinds.pop() if len(kinds) == 1 else "plan+derived"
    return TaskVerdict(ok=ok, verdicts=tuple(verdicts), source=overall)
