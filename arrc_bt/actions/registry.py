"""The action registry: each action of the plan vocabulary declared once, as data plus a script.

An action module holds one :class:`ActionDef` (or several, in ``ACTIONS``): its name, what it does, its
parameters (:class:`Param`: kind, unit, the config key of its bound, its default), its script over the
cell executor, its risk check and the success condition it establishes. Everything else is generated from
the registry: the plan's JSON Schema and validator, the prompt's action list and plan-bound lines, the
``arrc actions`` listing. So a new action is one module plus its bound in ``config/robot.yaml``.

The registry checks what can be checked when an action is added (a duplicate name, a parameter without doc
or unit, a missing script where there are no variants to run instead, a hook without a docstring) and, when
it first meets a configuration, that every bound and default key resolves there and that no upper bound
exceeds the limit it sits under (naming the action, the parameter and the key). Which limit that is follows
from the parameter's unit (:data:`UNIT_LIMITS`) unless it names one, so a new speed parameter is held to the
speed cap without anyone remembering to say so; the review flags (:meth:`ActionDef.risks`) follow from the
same limit.

Example:
    >>> from arrc_bt.actions import REGISTRY
    >>> REGISTRY["WAIT"].params["duration_sec"].bound_key
    'plan_bounds.wait_sec'
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import math
import sys
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

from arrc_bt.config import Config, ConfigError, RobotConfig

if TYPE_CHECKING:
    from arrc_bt.plan import Step

#: Parameter kinds: scalars carry a bound; ``xyz``/``rpy`` a bound per axis; labels and enums none.
KINDS = ("number", "integer", "label", "enum", "xyz", "rpy")
#: Parameters every plan step has, whatever its action (added by :func:`common`).
COMMON = ("timeout_sec", "retries")

ScriptFn = Callable[[Any, Any], Any]                # (CellExecutor, Step) -> generator, one yield per tick
Risks = Callable[["Step", Config], list[str]]
SuccessHook = Callable[["Step", "str | None"], "dict[str, Any] | None"]
HoldsHook = Callable[["Step", "str | None"], "str | None"]


class RegistryError(ValueError):
    """An action definition is wrong (a programming error in an action module, caught when it is added)."""


#: The limit a scalar parameter's upper bound must not exceed, by its unit, when the parameter names none.
UNIT_LIMITS = {"mm/s": "limits.max_tcp_speed_mm_s", "deg/s": "limits.max_joint_speed_deg_s"}
#: What each limit a parameter may sit under bounds: speeds and forces get a review flag near their cap
#: (``review.speed_fraction`` / ``review.force_fraction``), and the offline planner lets the gentlest speed win.
LIMIT_KINDS = {"limits.max_tcp_speed_mm_s": "speed", "limits.max_joint_speed_deg_s": "speed",
               "limits.gripper_max_speed": "speed", "limits.gripper_max_force": "force"}
#: The ``review`` setting that says how near its cap a parameter of each kind may come unflagged.
REVIEW_FRACTION = {"speed": "speed_fraction", "force": "force_fraction"}


# ------------------------------------------------------------------------------------------ config keys

#: The sections of robot.yaml a key may start with (``action_modules`` is a list of files, not a section).
_ROBOT_SECTIONS = tuple(f.name for f in fields(RobotConfig) if f.name != "action_modules")


def resolve(cfg: Config, key: str) -> Any:
    """The value at a dotted config key (``plan_bounds.hover_mm``, ``limits.max_tcp_speed_mm_s``,
    ``gripper.max_width_mm``): robot.yaml sections by their name, then ``gripper.*`` and ``camera.*``.

    Raises:
        ConfigError: naming the file the key belongs in, the key and the part of it that does not resolve
            (a bound deleted from ``robot.yaml`` is a configuration error, not a crash).
    """
    head, *rest = key.split(".")
    if head in _ROBOT_SECTIONS:
        node: Any = getattr(cfg.robot, head)
    elif head in ("gripper", "camera"):
        node = getattr(cfg, head)
    else:
        raise ConfigError(_config_file(cfg, key), [(key, f"unknown section {head!r} (known: "
                                                         f"{', '.join(_ROBOT_SECTIONS)}, gripper, camera)")])
    for i, part in enumerate(rest):
        if isinstance(node, Mapping) and part in node:
            node = node[part]
        elif not isinstance(node, Mapping) and hasattr(node, part):
            node = getattr(node, part)
        else:
            raise ConfigError(_config_file(cfg, key), [(key, f"{'.'.join([head, *rest[:i + 1]])} is not in the "
                                                             "config (an action's parameter names it)")])
    return node


def _config_file(cfg: Config, key: str) -> Path:
    head = key.split(".")[0]
    if head == "gripper":
        return cfg.root / "gripper" / "gripper_config.yaml"
    return cfg.root / ("camera.yaml" if head == "camera" else "robot.yaml")


# ----------------------------------------------------------------------------------------------- Param


@dataclass(frozen=True)
class Param:
    """One parameter of an action.

    Attributes:
        kind: ``number``, ``integer``, ``label``, ``enum``, ``xyz`` or ``rpy``.
        doc: what it means, for the prompt and ``arrc actions``.
        unit: its unit (``mm``, ``mm/s``, ``s``, ``SDK units``); ``-`` for labels, enums and counts.
        bound_key: where its range comes from: one config key holding ``[lo, hi]``, or a ``(lo key, hi key)``
            pair of numbers (a speed: ``("plan_bounds.min_speed_mm_s", "limits.max_tcp_speed_mm_s")``);
            for ``xyz``/``rpy`` one ``[lo, hi]`` key per axis.
        required: a plan must give it.
        default: the value when a plan omits it (in bounds: never a clamp), or None.
        default_key: the config key of the default instead of a value.
        choices: the values of an ``enum``.
        limit: a ``limits.*`` key the upper bound must never exceed (checked when the config is met); when
            None, a scalar's unit names it (:data:`UNIT_LIMITS`: ``mm/s``, ``deg/s``). Give it for a
            parameter in SDK units (``limits.gripper_max_speed``, ``limits.gripper_max_force``).
    """

    kind: str
    doc: str
    unit: str = ""
    bound_key: str | tuple[str, ...] | None = None
    required: bool = False
    default: Any = None
    default_key: str | None = None
    choices: tuple[str, ...] = ()
    limit: str | None = None

    def bound(self, cfg: Config) -> tuple[float, float]:
        """The ``(lo, hi)`` range of a scalar parameter in ``cfg`` (``(-inf, inf)`` when it has none).

        Raises:
            ConfigError: a bound key is not in the config (see :func:`resolve`).
        """
        if self.bound_key is None or self.kind not in ("number", "integer"):
            return -math.inf, math.inf
        if isinstance(self.bound_key, str):
            lo, hi = resolve(cfg, self.bound_key)
            return lo, hi
        lo_key, hi_key = self.bound_key
        return resolve(cfg, lo_key), resolve(cfg, hi_key)

    def axis_bounds(self, cfg: Config) -> list[tuple[float, float]]:
        """Per-axis ``(lo, hi)`` of an ``xyz``/``rpy`` parameter."""
        keys = self.bound_key if isinstance(self.bound_key, tuple) else ()
        return [tuple(resolve(cfg, k)) for k in keys]  # type: ignore[misc]

    @property
    def limit_key(self) -> str | None:
        """The limit a scalar's upper bound must not exceed: the declared one, else the one its unit implies."""
        if self.kind not in ("number", "integer"):
            return None
        return self.limit or UNIT_LIMITS.get(self.unit)

    @property
    def limit_kind(self) -> str | None:
        """``speed`` or ``force`` when the limit is one (:data:`LIMIT_KINDS`), else None."""
        return LIMIT_KINDS.get(self.limit_key or "")

    @property
    def lo_key(self) -> str:
        """The config key of the lower end of a scalar bound."""
        return self.bound_key if isinstance(self.bound_key, str) else (self.bound_key or ("",))[0]

    @property
    def hi_key(self) -> str:
        """The config key of the upper end of a scalar bound."""
        return self.bound_key if isinstance(self.bound_key, str) else (self.bound_key or ("", ""))[-1]

    @property
    def bound_text(self) -> str:
        """The config key(s) of the bound, as ``arrc actions`` and plan errors quote them: one key, a scalar's
        two ends (``plan_bounds.min_speed_mm_s .. limits.max_tcp_speed_mm_s``), or each distinct axis key."""
        if self.bound_key is None or isinstance(self.bound_key, str):
            return self.bound_key or ""
        if self.kind in ("xyz", "rpy"):
            return ", ".join(dict.fromkeys(self.bound_key))
        return " .. ".join(self.bound_key)

    def default_value(self, cfg: Config) -> Any:
        """The default in ``cfg`` (None when the parameter has none)."""
        if self.default_key is not None:
            return resolve(cfg, self.default_key)
        return self.default

    def has_default(self) -> bool:
        return self.default is not None or self.default_key is not None


# --------------------------------------------------------------------------------------------- ActionDef


def no_risks(step: Step, cfg: Config) -> list[str]:
    """None of its own."""
    return []


def holds_unchanged(step: Step, held: str | None) -> str | None:
    """Whatever was held before."""
    return held


def establishes_nothing(step: Step, held: str | None) -> dict[str, Any] | None:
    """No condition of its own."""
    return None


def hook_doc(hook: Callable[..., Any] | None) -> str:
    """The summary of a hook's docstring (its first paragraph, on one line): what ``arrc actions`` prints."""
    doc = (inspect.getdoc(hook) or "").strip() if hook is not None else ""
    return " ".join(doc.split("\n\n")[0].split())


@dataclass(frozen=True)
class ActionDef:
    """One action: its contract with planners (name, doc, params) and with the cell (script, hooks).

    Attributes:
        name: the action's name in plans (upper case).
        doc: what it does, one sentence.
        params: its parameters (:func:`common` adds ``timeout_sec`` and ``retries``).
        script: ``script(executor, step)``, a generator run one control tick per ``yield``; None only for an
            action with ``variants`` (the compiler runs those instead).
        moves_arm: whether it moves the arm: ``arrc actions`` marks the actions that do not, and the derived
            success declaration drops an earlier TCP condition after a step that does.
        risk: ``risk(step, config) -> [reasons]``: why a person may want to confirm the step, besides the
            checks every action gets (any parameter over its review fraction of the speed or force limit
            it sits under).
        success: ``success(step, held) -> condition | None``: the success-declaration item the step
            establishes (``held`` is what is held before it).
        holds: ``holds(step, held) -> label | None``: what is held after the step.
        in_plan: False for the compiler's own kinds (scan variants, the emergency retreat), which plans
            cannot name.
        variants: ``variants(step) -> kinds``: when non-empty, the compiler builds a fallback of these kinds
            (each guarded on its own) instead of one leaf for the step.
        label: for a variant kind, the text its compiled leaf shows in place of the step's parameters; for an
            action with variants, the name of their fallback node (``{target}`` is the step's target).

    Every hook (``risk``, ``success``, ``holds``, ``variants``) has a one-line docstring: ``arrc actions``
    prints it as what the action checks and establishes.
    """

    name: str
    doc: str
    params: Mapping[str, Param] = field(default_factory=dict)
    script: ScriptFn | None = None
    moves_arm: bool = True
    risk: Risks = no_risks
    success: SuccessHook = establishes_nothing
    holds: HoldsHook = holds_unchanged
    in_plan: bool = True
    variants: Callable[[Step], tuple[str, ...]] | None = None
    label: str = ""

    def risks(self, step: Step, cfg: Config) -> list[str]:
        """Every reason to confirm ``step``: the shared checks, then the action's own."""
        return _shared_risks(self, step, cfg) + list(self.risk(step, cfg))


def _near_cap(p: Param, cfg: Config) -> tuple[float, float] | None:
    """``(fraction, cap)`` above which a value of ``p`` is flagged for review, or None (no speed/force limit)."""
    if p.limit_kind is None or p.limit_key is None:
        return None
    return getattr(cfg.robot.review, REVIEW_FRACTION[p.limit_kind]), float(resolve(cfg, p.limit_key))


def _shared_risks(defn: ActionDef, step: Step, cfg: Config) -> list[str]:
    """Any parameter of ``step`` over its review fraction of the speed or force limit it sits under."""
    out = []
    for name, p in defn.params.items():
        value, near = step.params.get(name), _near_cap(p, cfg)
        if near is None or isinstance(value, bool) or not isinstance(value, (int, float)):
            continue
        fraction, cap = near
        if value > fraction * cap:
            unit = f" {p.unit}" if p.unit not in ("", "-") else ""
            out.append(f"{name} {value:g}{unit} is over {fraction:.0%} of the {cap:g}{unit} cap ({p.limit_key})")
    return out


#: The two parameters every step has; their bounds and defaults come from config.
TIMEOUT = Param("number", "seconds before the step is cancelled and fails", "s", "plan_bounds.timeout_sec",
                default_key="defaults.step_timeout_s")
RETRIES = Param("integer", "extra attempts after a failure", "attempts", "plan_bounds.retries",
                default_key="defaults.retries")


def common(**params: Param) -> dict[str, Param]:
    """An action's own parameters plus the ones every step has (``timeout_sec``, ``retries``)."""
    return {**params, "timeout_sec": TIMEOUT, "retries": RETRIES}


def _definition_problems(defn: ActionDef) -> list[str]:
    problems = []
    if not defn.name or not defn.name.replace("_", "").isalnum() or defn.name.upper() != defn.name:
        problems.append(f"name {defn.name!r} must be UPPER_CASE letters, digits and underscores")
    if not defn.doc.strip():
        problems.append("has no doc")
    if defn.script is None and defn.variants is None:
        problems.append("has no script (ActionDef(script=...): a generator function (executor, step)) and no "
                        "variants to run instead")
    elif defn.script is not None and not callable(defn.script):
        problems.append(f"its script {defn.script!r} is not callable (a generator function (executor, step))")
    for hook in ("risk", "success", "holds", "variants"):
        fn = getattr(defn, hook)
        if fn is not None and not hook_doc(fn):
            problems.append(f"its {hook} hook {getattr(fn, '__name__', fn)!r} has no docstring (arrc actions "
                            "prints its first line)")
    for name, p in defn.params.items():
        where = f"parameter {name!r}"
        if p.kind not in KINDS:
            problems.append(f"{where}: unknown kind {p.kind!r} (known: {', '.join(KINDS)})")
        if not p.doc.strip():
            problems.append(f"{where} has no doc")
        if not p.unit.strip():
            problems.append(f"{where} has no unit (use '-' for labels, enums and plain counts)")
        if p.kind in ("number", "integer", "xyz", "rpy") and p.bound_key is None:
            problems.append(f"{where} ({p.kind}) has no bound_key: every number is bounded by config")
        if p.kind == "enum" and not p.choices:
            problems.append(f"{where} is an enum without choices")
        if p.required and p.has_default():
            problems.append(f"{where} is required and has a default")
    return problems


# ---------------------------------------------------------------------------------------------- Registry


class Registry(Mapping[str, ActionDef]):
    """The actions by name, in the order they were added (the order of the schema and the prompt)."""

    def __init__(self) -> None:
        self._actions: dict[str, ActionDef] = {}
        self._origin: dict[str, str] = {}
        self._checked: dict[int, Config] = {}
        self.version = 0                      # bumped on every change: caches built from the registry compare it

    def __getitem__(self, name: str) -> ActionDef:
        return self._actions[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._actions)

    def __len__(self) -> int:
        return len(self._actions)

    def add(self, defn: ActionDef, origin: str = "") -> ActionDef:
        """Add one action; a wrong definition raises :class:`RegistryError` naming the action and the problem."""
        if not isinstance(defn, ActionDef):
            raise RegistryError(f"{origin or '?'}: {defn!r} is not an ActionDef")
        if defn.name in self._actions:
            raise RegistryError(f"duplicate action {defn.name!r}: defined in {self._origin[defn.name]} and in "
                                f"{origin or '?'}")
        problems = _definition_problems(defn)
        if problems:
            raise RegistryError(f"action {defn.name!r} ({origin or '?'}): " + "; ".join(problems))
        self._actions[defn.name] = defn
        self._origin[defn.name] = origin or "?"
        self._changed()
        return defn

    def remove(self, name: str) -> None:
        """Take an action out again (tests that register a toy action clean up after themselves)."""
        self._actions.pop(name)
        self._origin.pop(name)
        self._changed()

    def _changed(self) -> None:
        self._checked.clear()
        self.version += 1

    def origin(self, name: str) -> str:
        return self._origin[name]

    def vocabulary(self) -> dict[str, ActionDef]:
        """The actions a plan may name (not the compiler's own kinds)."""
        return {n: a for n, a in self._actions.items() if a.in_plan}

    def add_module(self, module: ModuleType) -> list[ActionDef]:
        """Add the ``ACTION`` (or every item of ``ACTIONS``) a module defines."""
        found = list(getattr(module, "ACTIONS", ()))
        if hasattr(module, "ACTION"):
            found.insert(0, module.ACTION)
        if not found:
            raise RegistryError(f"{module.__name__} ({getattr(module, '__file__', '?')}) defines no ACTION "
                                "(or ACTIONS): nothing to register")
        where = getattr(module, "__file__", None) or module.__name__
        return [self.add(defn, str(where)) for defn in found]

    def register_module(self, name_or_path: str | Path) -> list[ActionDef]:
        """Import a module by dotted name or by file path and add its actions (user and test actions)."""
        path = Path(name_or_path)
        if str(name_or_path).endswith(".py") or path.is_file():
            if not path.is_file():
                raise RegistryError(f"{path}: no such action module")
            mod_name = f"arrc_user_actions.{path.stem}"
            spec = importlib.util.spec_from_file_location(mod_name, path)
            if spec is None or spec.loader is None:
                raise RegistryError(f"{path}: cannot be imported as a module")
            module = importlib.util.module_from_spec(spec)
            sys.modules[mod_name] = module
            spec.loader.exec_module(module)
        else:
            module = importlib.import_module(str(name_or_path))
        return self.add_module(module)

    def check(self, cfg: Config) -> None:
        """Check every action's bound, limit and default keys against ``cfg`` (once per config): each resolves,
        each default lies in its bound, and no upper bound exceeds its limit (declared, or implied by the unit).

        Raises:
            ConfigError: naming the config file and key, the action and the parameter, for every problem in
                the first file that has any.
        """
        if self._checked.get(id(cfg)) is cfg:
            return
        problems: dict[Path, list[tuple[str, str]]] = {}
        for defn in self._actions.values():
            for name, p in defn.params.items():
                for key, reason in _param_config_problems(p, cfg):
                    problems.setdefault(_config_file(cfg, key), []).append(
                        (key, f"{reason} (action {defn.name}, parameter {name})"))
        if problems:
            file, found = next(iter(problems.items()))
            raise ConfigError(file, found)
        self._checked[id(cfg)] = cfg


def _param_config_problems(p: Param, cfg: Config) -> list[tuple[str, str]]:
    keys = [p.bound_key] if isinstance(p.bound_key, str) else list(p.bound_key or ())
    keys += [k for k in (p.default_key, p.limit_key) if k]
    missing = []
    for key in keys:
        try:
            resolve(cfg, key)
        except ConfigError as err:
            missing.append((key, f"bound or default key missing from the config: {err.problems[0][1]}"))
    if missing:
        return missing
    if p.kind in ("xyz", "rpy"):
        return [(k, "expected [lo, hi]") for k in keys if not _is_range(resolve(cfg, k))]
    if p.kind not in ("number", "integer"):
        return []
    if isinstance(p.bound_key, str) and not _is_range(resolve(cfg, p.bound_key)):
        return [(p.bound_key, f"expected [lo, hi], got {resolve(cfg, p.bound_key)!r}")]
    lo, hi = p.bound(cfg)
    out = []
    if lo > hi:
        out.append((p.lo_key, f"the bound {lo:g}..{hi:g} ({p.bound_text}) is empty"))
    if p.limit_key and hi > resolve(cfg, p.limit_key):
        out.append((p.hi_key, f"the bound's upper end {hi:g} ({p.hi_key}) exceeds {p.limit_key} "
                              f"{resolve(cfg, p.limit_key):g}: a plan could ask for more than the cell allows"))
    d = p.default_value(cfg)
    if d is not None and not lo <= d <= hi:
        out.append((p.default_key or p.hi_key,
                    f"the default {d:g} is outside the bound {lo:g}..{hi:g} ({p.bound_text})"))
    return out


def _is_range(v: Any) -> bool:
    return isinstance(v, (tuple, list)) and len(v) == 2 and all(isinstance(x, (int, float)) for x in v)


# --------------------------------------------------------------------------------------------- listing


def format_value(v: Any) -> str:
    """A parameter value as plans, trees and listings show it (``20``, ``0.5``, ``[300, 0, 350]``)."""
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(format_value(x) for x in v) + "]"
    return str(v)


def param_line(name: str, p: Param, cfg: Config) -> str:
    """One parameter as ``arrc actions`` lists it: unit, range and its key, default, required."""
    bits = [f"{p.kind}"] + ([p.unit] if p.unit and p.unit != "-" else [])
    if p.kind in ("number", "integer"):
        lo, hi = p.bound(cfg)
        bits.append(f"range {format_value(lo)}..{format_value(hi)} ({p.bound_text})")
    elif p.kind in ("xyz", "rpy"):
        axes = "; ".join(f"{format_value(lo)}..{format_value(hi)}" for lo, hi in p.axis_bounds(cfg))
        bits.append(f"range {axes} ({p.bound_text})")
    elif p.kind == "enum":
        bits.append("one of " + "|".join(p.choices))
    if p.required:
        bits.append("required")
    elif p.has_default():
        bits.append(f"default {format_value(p.default_value(cfg))}" + (f" ({p.default_key})" if p.default_key else ""))
    return f"    {name}: {p.doc} [{', '.join(bits)}]"


def risk_text(defn: ActionDef, cfg: Config) -> str:
    """What the review flags in a step of ``defn``: the shared checks on its parameters, then its own."""
    shared = []
    for name, p in defn.params.items():
        near = _near_cap(p, cfg)
        if near is not None:
            shared.append(f"{name} over {near[0]:.0%} of {p.limit_key}")
    own = "" if defn.risk is no_risks else hook_doc(defn.risk)
    return ". ".join(part for part in ("; ".join(shared), own) if part) or "none"


def catalogue_text(registry: Registry, cfg: Config) -> str:
    """The ``arrc actions`` listing: each plan action, what it does, its parameters resolved against ``cfg``,
    what the review flags in it and the success condition it establishes (its hooks' docstrings)."""
    registry.check(cfg)
    blocks = []
    for defn in registry.vocabulary().values():
        head = f"{defn.name}{'' if defn.moves_arm else '  (does not move the arm)'}\n  {defn.doc}"
        hooks = [f"  risk: {risk_text(defn, cfg)}", f"  success: {hook_doc(defn.success)}"]
        blocks.append("\n".join([head, *(param_line(n, p, cfg) for n, p in defn.params.items()), *hooks]))
    return "\n\n".join(blocks) + "\n"
