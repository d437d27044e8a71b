"""The plan's action vocabulary: one module per action, gathered into :data:`REGISTRY` on import.

Every module of this package except :mod:`~arrc_bt.actions.registry` and private (``_``) helpers defines
``ACTION`` (or ``ACTIONS``), an :class:`~arrc_bt.actions.registry.ActionDef`. Importing the package imports
each of them, in alphabetical order, and adds it; :func:`register_module` adds the actions of a module
outside the package (yours), after which schema, validator, prompt and ``arrc actions`` know them.

:func:`prepare` is the one step between loading a config and using the vocabulary with it (the CLI, a run
session and the planning layer call it): it registers the modules the config lists (``action_modules`` in
``robot.yaml``, so an installed package gains an action from a file next to the config, with no Python
call), checks every action's keys against the config, and checks the offline planner's generic skeletons
(``planning.yaml``) name only actions that exist.

Example:
    >>> from arrc_bt.actions import REGISTRY
    >>> "PLACE_ON" in REGISTRY.vocabulary(), "SCAN_ARC" in REGISTRY.vocabulary()
    (True, False)
"""

from __future__ import annotations

import importlib
import pkgutil
from pathlib import Path

from arrc_bt.actions._params import GRIP_FORCE, GRIP_SPEED, HOVER, SPEED, WIDTH
from arrc_bt.actions.registry import (
    ActionDef,
    Param,
    Registry,
    RegistryError,
    common,
    resolve,
)
from arrc_bt.actions.registry import catalogue_text as _catalogue_text
from arrc_bt.config import Config, ConfigError

__all__ = ["GRIP_FORCE", "GRIP_SPEED", "HOVER", "REGISTRY", "SPEED", "WIDTH", "ActionDef", "Param", "Registry",
           "RegistryError", "catalogue_text", "check_generic_plans", "common", "discover", "prepare",
           "register_module", "resolve"]

_SKIP = {"registry"}
#: The order the vocabulary is listed in (schema, prompt, ``arrc actions``): a task's usual order. Modules not
#: named here follow, alphabetically, so a new action needs no edit here.
_READING_ORDER = ("scan_area", "approach_object", "descend_to_grasp", "close_gripper", "open_gripper", "retreat_z",
                  "move_to_pose", "place_on", "go_home", "wait")


def _order(name: str) -> tuple[int, str]:
    return (_READING_ORDER.index(name) if name in _READING_ORDER else len(_READING_ORDER), name)


def discover(registry: Registry) -> Registry:
    """Import every action module of this package and add its actions to ``registry``."""
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: _order(m.name)):
        if info.name in _SKIP or info.name.startswith("_"):
            continue
        registry.add_module(importlib.import_module(f"{__name__}.{info.name}"))
    return registry


#: Every action: the plan vocabulary and the compiler's own kinds (``REGISTRY.vocabulary()`` for plans).
REGISTRY: Registry = discover(Registry())


def register_module(name_or_path: str | Path) -> list[ActionDef]:
    """Add the actions of a module outside this package (a dotted name or a ``.py`` file) to :data:`REGISTRY`."""
    return REGISTRY.register_module(name_or_path)


def catalogue_text(config: Config) -> str:
    """The ``arrc actions`` listing for ``config``: name, doc, each parameter's unit, range, key and default."""
    return _catalogue_text(REGISTRY, config)


def prepare(config: Config) -> Registry:
    """Make :data:`REGISTRY` ready for ``config``: register its action modules, then check it against them.

    Idempotent: a module whose actions are already registered from the same file (by an earlier call, for
    this or another config, or by :func:`register_module`) is not imported again; the key checks are cached
    per config.

    Raises:
        ConfigError: a listed module is missing, fails to import or defines a wrong action (``robot.yaml``,
            ``action_modules[i]``); a bound, default or limit key an action names is missing or out of its
            limit (the file that should hold it); an ``offline.generic`` skeleton names an action that is not
            in the plan vocabulary (``planning.yaml``); the actions' working values (``manipulation.yaml``)
            are wrong.
    """
    from arrc_bt.manipulation import manipulation

    _register_config_modules(config)
    REGISTRY.check(config)
    check_generic_plans(config)
    manipulation(config)            # read now, so a mistake in it stops the run before anything moves
    return REGISTRY


def _register_config_modules(config: Config) -> None:
    problems = []
    registered = {_resolved(REGISTRY.origin(name)) for name in REGISTRY}
    for i, entry in enumerate(config.robot.action_modules):
        path = Path(entry).expanduser()
        path = (path if path.is_absolute() else config.root / path).resolve()
        if path in registered:
            continue
        if not path.is_file():
            problems.append((f"action_modules[{i}]", f"{entry}: no such file ({path})"))
            continue
        try:
            REGISTRY.register_module(path)
        except Exception as err:           # a user's module may fail on import in any way: say which and how
            problems.append((f"action_modules[{i}]", f"{entry}: {type(err).__name__}: {err}"))
            continue
        registered.add(path)
    if problems:
        raise ConfigError(config.root / "robot.yaml", problems)


def _resolved(origin: str) -> Path | None:
    """The file an action was registered from (None for the package's own and unknown origins)."""
    return Path(origin).resolve() if origin.endswith(".py") else None


def check_generic_plans(config: Config) -> None:
    """The offline planner's generic skeletons (``planning.yaml`` ``offline.generic``) name plan actions only.

    Raises:
        ConfigError: naming ``planning.yaml``, the task's key and the unknown actions.
    """
    vocabulary = REGISTRY.vocabulary()
    problems = []
    for task, sequence in config.planning.offline.generic.items():
        unknown = [a for a in sequence if a not in vocabulary]
        if unknown:
            problems.append((f"offline.generic.{task}", f"unknown action(s) {unknown} (plan actions: "
                             f"{', '.join(vocabulary)})"))
    if problems:
        raise ConfigError(config.root / "planning.yaml", problems)
