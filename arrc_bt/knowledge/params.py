"""An entry's parameter suggestions, read in the forms authors write and checked against the plan's bounds.

Structured ``params`` in an entry are values a planner may copy into a plan, so they are held to the same
bounds the plan validator uses (``arrc_bt.plan.ACTIONS`` with the loaded config): an entry can ask for a
gentler speed, never a faster one than the cell allows.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from arrc_bt.config import Config
from arrc_bt.plan import ACTIONS, is_label

if TYPE_CHECKING:
    from arrc_bt.actions.registry import Param

ROLES = ("target", "destination")
_PLACEHOLDER_RE = re.compile(r"^\$(" + "|".join(ROLES) + r")$")

#: A flat key that is no parameter name is read by what its name contains, so a speed is held to the speed cap.
_SUFFIX_RULES = (("speed_mm_s", "speed_mm_s"), ("_deg_s", "joint_speed_deg_s"), ("force", "force_sdk"),
                 ("hover", "hover_mm"), ("clearance", "clearance_mm"), ("timeout", "timeout_sec"))


def is_placeholder(value: Any) -> bool:
    """``$target`` or ``$destination``: a role a task template leaves for the instruction to fill."""
    return isinstance(value, str) and _PLACEHOLDER_RE.match(value) is not None


def _check_number(action: str, name: str, value: Any, p: Param, cfg: Config, where: str) -> list[str]:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return [f"{where}: {action}.{name} must be a finite number, got {value!r}"]
    if p.kind == "integer" and not isinstance(value, int):
        return [f"{where}: {action}.{name} must be an integer, got {value!r}"]
    lo, hi = p.bound(cfg)
    if value > hi:
        return [f"{where}: {action}.{name} = {value:g} is above the limit {hi:g} ({p.hi_key})"]
    if value < lo:
        return [f"{where}: {action}.{name} = {value:g} is below the minimum {lo:g} ({p.lo_key})"]
    return []


def _check_vector(action: str, name: str, value: Any, p: Param, cfg: Config, where: str) -> list[str]:
    if not (isinstance(value, list) and len(value) == 3 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        return [f"{where}: {action}.{name} must be a list of 3 numbers, got {value!r}"]
    keys = p.bound_key if isinstance(p.bound_key, tuple) else ()
    axes = "xyz" if p.kind == "xyz" else ("roll", "pitch", "yaw")
    for axis, v, (lo, hi), key in zip(axes, value, p.axis_bounds(cfg), keys):
        if not lo <= v <= hi:
            return [f"{where}: {action}.{name} {axis} = {v:g} is outside [{lo:g}, {hi:g}] ({key})"]
    return []


def check_value(action: str, name: str, value: Any, cfg: Config, where: str, allow_roles: bool) -> list[str]:
    """Problems with one parameter value, using the plan contract's own bounds for this config."""
    spec = ACTIONS[action]
    p = spec.params.get(name)
    if p is None:
        return [f"{where}: {action} has no parameter {name!r} (known: {', '.join(spec.params)})"]
    if p.kind in ("number", "integer"):
        return _check_number(action, name, value, p, cfg, where)
    if p.kind == "label":
        if allow_roles and is_placeholder(value):
            return []
        if not is_label(value):
            return [f"{where}: {action}.{name} must be an object label (or $target/$destination in a "
                    f"template), got {value!r}"]
        return []
    if p.kind == "enum":
        return [] if value in p.choices else [f"{where}: {action}.{name} must be one of {list(p.choices)}, "
                                              f"got {value!r}"]
    if p.kind in ("xyz", "rpy"):
        return _check_vector(action, name, value, p, cfg, where)
    return [f"{where}: unsupported parameter kind {p.kind}"]


@dataclass
class ExpandedParams:
    """Params by action, where each flat key came from, and what reading them found."""

    by_action: dict[str, dict[str, Any]] = field(default_factory=dict)
    origin: dict[tuple[str, str], str] = field(default_factory=dict)    # (action, param) -> key as written
    problems: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def resolve_flat(name: str, aliases: Mapping[str, str]) -> tuple[list[tuple[str, str]], str]:
    """Where a flat key applies: [(action, param)], and how it was read ("" = by its own name)."""
    direct = [(a, name) for a, spec in ACTIONS.items() if name in spec.params]
    if direct:
        return direct, ""
    target = aliases.get(name)
    how = f"lexicon param_aliases -> {target}"
    if target is None:     # a key that names a speed, force or height is still checked against that limit
        target = next((param for key, param in _SUFFIX_RULES if key in name), None)
        how = f"read as {target} from its name"
    if target is None:
        return [], ""
    if "." in target:
        action, param = target.split(".", 1)
        ok = action in ACTIONS and param in ACTIONS[action].params
        return ([(action, param)] if ok else []), how
    return [(a, target) for a, spec in ACTIONS.items() if target in spec.params], how


def _expand_flat(raw: Mapping[Any, Any], aliases: Mapping[str, str], out: ExpandedParams) -> None:
    for key, value in raw.items():
        name = str(key)
        if name in ACTIONS:
            continue
        if name.isupper():
            out.problems.append(f"params: unknown action {name!r} (known: {', '.join(ACTIONS)})")
            continue
        where, how = resolve_flat(name, aliases)
        if not where:
            out.warnings.append(f"params: {name!r} is no parameter of any action; ignored")
            continue
        if how:
            out.warnings.append(f"params: {name!r} {how}")
        for action, param in where:
            out.by_action.setdefault(action, {})[param] = value
            out.origin[(action, param)] = name


def expand_params(raw: Any, aliases: Mapping[str, str] | None = None) -> ExpandedParams:
    """Params by action, from either form an author may write.

    ``{DESCEND_TO_GRASP: {speed_mm_s: 20}}`` sets one action's parameter; a flat ``{speed_mm_s: 20}`` sets
    that parameter for every action that has it (a per-object speed limit, say). Per-action values win
    over flat ones. A flat key that is no parameter name is looked up in the lexicon's ``param_aliases``
    (``max_speed_mm_s: speed_mm_s``, ``descent_speed_mm_s: DESCEND_TO_GRASP.speed_mm_s``), then read from
    its name (``..speed_mm_s``, ``..force..``, ``..hover..``) so that a value meant as a speed is always held
    to the speed cap; anything else is ignored with a warning. An unknown action name is an error.
    """
    out = ExpandedParams()
    if raw is None:
        return out
    if not isinstance(raw, dict):
        out.problems.append(f"params must map action names (or parameter names) to values, got {raw!r}")
        return out
    _expand_flat(raw, aliases or {}, out)
    for key, values in raw.items():
        action = str(key)
        if action not in ACTIONS:
            continue
        if not isinstance(values, dict):
            out.problems.append(f"params.{action} must be a mapping of parameters, got {values!r}")
            continue
        for k, v in values.items():
            out.by_action.setdefault(action, {})[str(k)] = v
            out.origin.pop((action, str(k)), None)
    return out


def check_params(raw: Any, cfg: Config, where: str, allow_roles: bool = False,
                 aliases: Mapping[str, str] | None = None) -> tuple[list[str], list[str]]:
    """(problems, warnings) of a params mapping; values are checked with the plan contract's bounds.

    A problem with a value written under a flat key names that key, so the author finds the line.
    """
    params = expand_params(raw, aliases)
    out, seen = list(params.problems), set()
    for action, values in params.by_action.items():
        for name, value in values.items():
            for msg in check_value(action, name, value, cfg, where, allow_roles):
                flat = params.origin.get((action, name))
                if flat is not None:
                    msg = msg.replace(f"{action}.{name}", flat)
                if msg not in seen:
                    seen.add(msg)
                    out.append(msg)
    return out, params.warnings
