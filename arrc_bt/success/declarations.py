"""Success declarations as data: their schema, their checking, and which conditions a plan is judged by.

A declaration reaches a plan from a task template (:func:`instantiate` fills its roles) or from the plan's
own ``success`` key; the plan's steps establish conditions of their own (:func:`derive`, through each action's
success hook). :func:`for_plan` judges a plan by both: what it declares adds conditions or tightens those its
steps establish, and never replaces them, so a plan cannot grade itself. Every declaration is checked against
:data:`~arrc_bt.success.conditions.ARGS` and the ranges of ``config/success.yaml`` before it is used, so a
malformed one is reported with its item, condition and argument, never judged.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

from arrc_bt.config.success import SuccessSettings, Threshold
from arrc_bt.success.conditions import (
    ARGS,
    ROLES,
    TCP_CONDITIONS,
    Arg,
    Declaration,
    coordinate_bounds,
    max_labels,
    thresholds,
)


def _label_pattern() -> str:
    from arrc_bt.plan import LABEL_PATTERN  # lazily: plan.py builds its schema from this module

    return LABEL_PATTERN


# ------------------------------------------------------------------------------------------------ schema


def _arg_schema(arg: Arg, pattern: str, limit: Threshold | None, settings: SuccessSettings | None) -> dict[str, Any]:
    label = {"type": "string", "pattern": pattern}
    if arg.kind == "label":
        return {**label, "description": arg.doc}
    if arg.kind == "labels":
        return {"type": "array", "items": label, "minItems": 1, "maxItems": max_labels(settings),
                "uniqueItems": True, "description": arg.doc}
    if arg.kind == "xyz":
        lo, hi = coordinate_bounds(settings)
        return {"type": "array", "items": {"type": "number", "minimum": lo, "maximum": hi}, "minItems": 3,
                "maxItems": 3, "description": f"{arg.doc} [{arg.unit}]"}
    assert limit is not None                                   # thresholds() holds every number of ARGS
    default = {} if limit.default is None else {"default": limit.default}
    return {"type": "number", "minimum": limit.min, "maximum": limit.max, **default,
            "description": f"{arg.doc} [{arg.unit}]"}


def declaration_schema(settings: SuccessSettings | None = None) -> dict[str, Any]:
    """JSON Schema of one item of a plan's ``success`` list (labels only, numbers inside their ranges).

    Args:
        settings: the loaded ``config/success.yaml`` (default: the shipped file's values).

    Returns:
        A schema accepting exactly one known condition with its arguments; the plan schema uses it as the
        ``items`` of its optional ``success`` array.
    """
    pattern = _label_pattern()
    variants = {}
    for name, args in ARGS.items():
        limits = thresholds(name, settings)
        variants[name] = {
            "type": "object",
            "properties": {a: _arg_schema(arg, pattern, limits.get(a), settings) for a, arg in args.items()},
            "required": [a for a, arg in args.items() if arg.required],
            "additionalProperties": False,
        }
    return {"type": "object", "minProperties": 1, "maxProperties": 1, "properties": variants,
            "additionalProperties": False,
            "description": "one success condition, e.g. {\"placed\": {\"object\": \"screwdriver\", \"on\": \"tray\"}}; "
                           "it adds to or tightens the conditions the plan's steps establish"}


# ---------------------------------------------------------------------------------------------- checking


def _label_problem(value: Any, allow_roles: bool, pattern: str) -> str | None:
    if isinstance(value, str) and value.startswith("$"):
        if not allow_roles:
            return f"{value!r} is a template role: a plan names the object"
        return None if value in ROLES else f"unknown role {value!r} (known: {', '.join(ROLES)})"
    if not isinstance(value, str) or not re.fullmatch(pattern, value):
        return f"{value!r} is not an object label (a lower-case word matching {pattern})"
    return None


def _number_problem(value: Any, lo: float, hi: float, unit: str) -> str | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return f"must be a number, got {value!r}"
    if value < lo:
        return f"{value:g} {unit} is below the limit {lo:g} {unit}"
    if value > hi:
        return f"{value:g} {unit} is above the limit {hi:g} {unit}"
    return None


class _Checker:
    """The limits one check runs against: the label pattern and the settings' ranges."""

    def __init__(self, allow_roles: bool, settings: SuccessSettings | None):
        self.allow_roles, self.settings, self.pattern = allow_roles, settings, _label_pattern()

    def label(self, value: Any) -> str | None:
        return _label_problem(value, self.allow_roles, self.pattern)

    def arg(self, value: Any, arg: Arg, limit: Threshold | None) -> str | None:
        if arg.kind == "label":
            return self.label(value)
        if arg.kind == "labels":
            most = max_labels(self.settings)
            if not isinstance(value, (list, tuple)) or not value:
                return f"must be a non-empty list of object labels, got {value!r}"
            if len(value) > most:
                return f"lists {len(value)} objects (at most {most})"
            if len(set(map(str, value))) != len(value):
                return f"lists an object twice: {list(value)}"
            return next((f"[{i}]: {p}" for i, v in enumerate(value) if (p := self.label(v))), None)
        if arg.kind == "xyz":
            if not isinstance(value, (list, tuple)) or len(value) != 3:
                return f"must be [x, y, z] in {arg.unit}, got {value!r}"
            lo, hi = coordinate_bounds(self.settings)
            return next((f"[{i}]: {p}" for i, v in enumerate(value) if (p := _number_problem(v, lo, hi, arg.unit))),
                        None)
        assert limit is not None
        return _number_problem(value, limit.min, limit.max, arg.unit)

    def item(self, item: Any) -> list[str]:
        if not isinstance(item, Mapping) or len(item) != 1:
            keys = list(item) if isinstance(item, Mapping) else item
            return [f"a condition is a one-key mapping {{condition: {{arguments}}}}, got {keys!r}"]
        (name, args), = item.items()
        if name not in ARGS:
            return [f"unknown condition {name!r} (known: {', '.join(ARGS)})"]
        if args is None:
            args = {}
        if not isinstance(args, Mapping):
            return [f"{name!r}: arguments must be a mapping, got {args!r}"]
        spec, limits = ARGS[name], thresholds(name, self.settings)
        problems = [f"{name!r}: unknown argument {a!r} (known: {', '.join(spec)})"
                    + (": YAML reads a bare on/yes as true, quote it (\"on\")" if isinstance(a, bool) else "")
                    for a in args if a not in spec]
        problems += [f"{name!r}: missing argument {a!r} ({arg.doc})" for a, arg in spec.items()
                     if arg.required and a not in args]
        for a, value in args.items():
            if a in spec and (p := self.arg(value, spec[a], limits.get(a))):
                problems.append(f"{name!r} argument {a!r}: {p}")
        pair = {"inside": "container", "resting_on": "surface", "placed": "on"}.get(name)
        if pair and not problems and args["object"] == args[pair]:
            problems.append(f"{name!r}: the object and {pair!r} are the same ({args[pair]!r})")
        return problems


def check_declaration(raw: Any, allow_roles: bool = False, settings: SuccessSettings | None = None) -> list[str]:
    """Problems with a ``success`` declaration (a list of conditions), each naming the item, the condition,
    the argument and what is wrong.

    Args:
        raw: the declaration as read (JSON or YAML).
        allow_roles: accept ``$target`` / ``$destination`` / ``$held`` as labels (task templates).
        settings: the loaded ``config/success.yaml`` whose ranges bound the numbers (default: the shipped file's).

    Returns:
        Empty when it is well formed.
    """
    if not isinstance(raw, (list, tuple)):
        return [f"success: must be a list of conditions, got {type(raw).__name__} {raw!r}"]
    checker = _Checker(allow_roles, settings)
    return [f"success[{i}] {p}" if p.startswith("'") else f"success[{i}]: {p}"
            for i, item in enumerate(raw) for p in checker.item(item)]


def _require_valid(declarations: Sequence[Declaration], where: str, settings: SuccessSettings | None = None) -> None:
    problems = check_declaration(list(declarations), settings=settings)
    if problems:
        raise ValueError(f"{where}: invalid success declaration:\n" + "\n".join(f"  - {p}" for p in problems))


# --------------------------------------------------------------------------------- templates and plans


def instantiate(declarations: Sequence[Declaration], roles: Mapping[str, str | None]) -> list[dict[str, Any]]:
    """Replace ``$target``/``$destination``/``$held`` by labels (``roles = {"target": ..., ...}``).

    A task without the role (the scan template without a target, a place with nothing known to be held)
    cannot state that condition: a label left unknown drops the condition, a list keeps the labels it knows
    and is dropped when none are left. The plan is then judged by what its steps establish alone.

    Returns:
        New mappings; ``declarations`` is not changed.
    """
    known = {k.lstrip("$"): v for k, v in roles.items()}

    def fill(value: Any) -> Any:
        if isinstance(value, str) and value.startswith("$"):
            return known.get(value[1:])
        if isinstance(value, (list, tuple)):
            return [v for v in (fill(x) for x in value) if v is not None]
        return value

    out = []
    for item in declarations:
        (name, args), = item.items()
        filled = {a: fill(v) for a, v in (args or {}).items()}
        if any(v is None or v == [] for v in filled.values()):
            continue
        out.append({name: filled})
    return out


def _subjects(name: str, args: Mapping[str, Any]) -> list[str]:
    """What a condition is about, for "keep the last condition per object" (:func:`derive`)."""
    if name in TCP_CONDITIONS:
        return ["(tcp)"]
    if name == "seen":
        return list(args["objects"])
    if name == "released":
        return [args.get("object", "(gripper)")]
    return [args["object"]]


def _default_registry() -> Mapping[str, Any]:
    from arrc_bt.actions import REGISTRY  # lazily: the registry's actions import the plan, which imports us

    return REGISTRY


_Established = tuple[int, Any, Any, "dict[str, Any] | None", "str | None"]


def _established(plan: Any, registry: Mapping[str, Any] | None,
                 settings: SuccessSettings | None = None) -> Iterator[_Established]:
    """``(index, step, action, condition or None, held after)`` for every step, from the registry's hooks."""
    registry = _default_registry() if registry is None else registry
    held: str | None = None
    for i, step in enumerate(plan.steps):
        try:
            action = registry[step.action]
        except KeyError:
            raise ValueError(f"step {i + 1}: action {step.action!r} is not in the registry") from None
        item = action.success(step, held)
        if item:
            _require_valid([item], f"step {i + 1} {step.action}: its success hook", settings)
            (name, args), = item.items()
            item = {name: dict(args or {})}
        held = action.holds(step, held)
        yield i, step, action, item or None, held


def derive(plan: Any, registry: Mapping[str, Any] | None = None,
           settings: SuccessSettings | None = None) -> list[dict[str, Any]]:
    """The declaration implied by a plan's steps, from each action's declared success condition.

    Walks the steps with the registry's hooks: ``success(step, held)`` is the condition a step establishes,
    ``holds(step, held)`` what the gripper holds after it. The last condition per object wins (the place
    after the grasp), ``holding`` becomes ``released`` once the object is let go with nothing established in
    between (a release with no place: the object must come to rest on a support, never fall), and a TCP
    condition is undone by a
    later arm move that establishes none (a ``MOVE_TO_POSE`` followed by a retreat). ``seen`` conditions
    left over are merged into one.

    Args:
        plan: a validated :class:`arrc_bt.plan.Plan` (anything with ``steps`` of ``action``/``params``).
        registry: action name -> ActionDef (default: :data:`arrc_bt.actions.REGISTRY`).
        settings: the loaded ``config/success.yaml``, whose ranges the hooks' conditions must respect (default:
            the shipped file's).

    Raises:
        ValueError: a step's action is not in the registry, or its hook returned a malformed condition.
    """
    return _derived(list(_established(plan, registry, settings)))


def _derived(established: Sequence[_Established]) -> list[dict[str, Any]]:
    """:func:`derive` from the steps' conditions (:func:`_established`), walked once by their caller."""
    last: dict[str, tuple[int, str, dict[str, Any]]] = {}       # subject -> (step index, name, args)
    for i, _step, action, item, held in established:
        if item:
            (name, args), = item.items()
            for subject in _subjects(name, args):
                last[subject] = (i, name, dict(args))
        if getattr(action, "moves_arm", True) and (not item or next(iter(item)) not in TCP_CONDITIONS):
            last.pop("(tcp)", None)
        for subject, (j, name, args) in list(last.items()):
            if name == "holding" and args["object"] != held:     # let go: it must rest somewhere, not fall
                last[subject] = (j, "released", {"object": args["object"]})
    return _merge_seen(sorted(last.items(), key=lambda kv: kv[1][0]))


def _merge_seen(ordered: list[tuple[str, tuple[int, str, dict[str, Any]]]]) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    seen: list[str] = []
    for subject, (_, name, args) in ordered:
        if name != "seen":
            out.append({name: args})
            continue
        if not seen:        # the first one stands for all, in its place
            out.append({"seen": {**{k: v for k, v in args.items() if k != "objects"}, "objects": seen}})
        seen.append(subject)
    return out




# ------------------------------------------------------------------------------ a plan's conditions


Origin = str
"""Where a condition to judge comes from: ``"plan"`` (declared by the plan) or ``"derived"`` (its steps)."""


def _identity(name: str, args: Mapping[str, Any]) -> list[tuple[Any, ...]]:
    """What makes two conditions the same condition (thresholds aside): its name and the arguments that say what
    it is about (labels, positions, a hover height). A ``seen`` condition is one per object it lists."""
    spec = ARGS[name]

    def canon(v: Any) -> Any:
        if isinstance(v, (list, tuple)):
            return tuple(float(x) for x in v)
        return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v

    about = tuple(sorted((a, canon(v)) for a, v in args.items()
                         if spec[a].stricter is None and spec[a].kind != "labels"))
    if name == "seen":
        return [(name, label, about) for label in args["objects"]]
    return [(name, about)]


def _effective(name: str, arg: str, args: Mapping[str, Any], settings: SuccessSettings | None) -> float | None:
    if arg in args:
        return float(args[arg])
    if name == "placed" and arg == "margin_mm":
        # judged with the default of inside or of resting_on, unknown until judged: the stricter of the two
        return max(float(t.default) for t in (thresholds("inside", settings)["margin_mm"],
                                              thresholds("resting_on", settings)["margin_mm"]))
    default = thresholds(name, settings)[arg].default
    return None if default is None else float(default)


def _tighten(declared: dict[str, Any], name: str, established: Mapping[str, Any],
             settings: SuccessSettings | None) -> None:
    """Each threshold of ``declared`` becomes the stricter of its own and the one its steps established."""
    for arg, spec in ARGS[name].items():
        if spec.stricter is None:
            continue
        mine, theirs = _effective(name, arg, declared, settings), _effective(name, arg, established, settings)
        if mine is None or theirs is None:
            if theirs is not None:
                declared[arg] = theirs
            continue
        stricter = min(mine, theirs) if spec.stricter == "lower" else max(mine, theirs)
        if stricter != mine:
            declared[arg] = stricter


def _resolve_hover_heights(declared: list[dict[str, Any]], established: Sequence[_Established]) -> None:
    """A declared ``hovering`` without ``height_mm`` takes the height the plan's last step establishing a hover
    over that object declares, so a template need not repeat the affordance's hover height."""
    for item in declared:
        (name, args), = item.items()
        if name != "hovering" or "height_mm" in args:
            continue
        heights = [c["hovering"]["height_mm"] for _, _, _, c, _ in established
                   if c and "hovering" in c and c["hovering"]["object"] == args["object"]
                   and "height_mm" in c["hovering"]]
        if heights:
            args["height_mm"] = heights[-1]


def for_plan(plan: Any, registry: Mapping[str, Any] | None = None,
             settings: SuccessSettings | None = None) -> tuple[list[dict[str, Any]], tuple[Origin, ...]]:
    """The conditions to judge a plan by, and where each comes from.

    A plan's ``success`` (from its task template, or written by a model) adds to the conditions its steps
    establish (:func:`derive`) and may tighten them, never replace them: a model plan for "place it on the tray"
    that declares only ``released`` is still judged by ``placed`` on the tray. So the plan's declared conditions
    are judged, then every derived condition the plan did not declare itself (same condition about the same
    objects); where it did, the declared one is judged with the stricter value of each threshold. A declared
    ``hovering`` without ``height_mm`` takes the height of the plan's approach to that object.

    Args:
        plan: a validated :class:`arrc_bt.plan.Plan` (``steps``, optional ``success``).
        registry: action name -> ActionDef (default: :data:`arrc_bt.actions.REGISTRY`).
        settings: the loaded ``config/success.yaml`` (default: the shipped file's values).

    Returns:
        ``(declarations, origins)``: the declared conditions first, then the derived ones added, and for each
        ``"plan"`` or ``"derived"`` (what :func:`~arrc_bt.success.judge` takes as ``source``).
    """
    declared = [{name: dict(args or {})} for item in (getattr(plan, "success", None) or ())
                for name, args in item.items()]
    established = list(_established(plan, registry, settings))
    _resolve_hover_heights(declared, established)
    claimed: dict[tuple[Any, ...], dict[str, Any]] = {}
    for item in declared:
        (name, args), = item.items()
        for key in _identity(name, args):
            claimed.setdefault(key, args)
    added: list[dict[str, Any]] = []
    for item in _derived(established):
        (name, args), = item.items()
        keys = _identity(name, args)
        for key in keys:
            if key in claimed:
                _tighten(claimed[key], name, args, settings)
        free = [key for key in keys if key not in claimed]
        if name == "seen" and free:
            added.append({"seen": {**args, "objects": [key[1] for key in free]}})
        elif free:
            added.append({name: dict(args)})
    return declared + added, ("plan",) * len(declared) + ("derived",) * len(added)
