"""The strict loader every config file of the project goes through.

A typo in a config file must not silently turn a limit off, so a file is read into a frozen dataclass
with nothing left to chance: every key must be a field, every field without a default must be present,
every value must have the annotated type, and each dataclass's ``check()`` adds the value problems
(``min > max``, a negative speed). All problems are collected and raised together as one
:class:`ConfigError` naming the file and, for each, the dotted key and the reason.

Dataclass annotations are strings here (``from __future__ import annotations``) and are resolved with
:func:`typing.get_type_hints`, so a dataclass given to :func:`load_dataclass` must name its field types in
its own module's globals.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

from arrc_bt import strict

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration file is missing, malformed or holds an impossible value.

    Attributes:
        file: the file at fault.
        problems: ``(key, reason)`` pairs, the key as a dotted path inside the file.
    """

    def __init__(self, file: str | Path, problems: list[tuple[str, str]]):
        self.file = str(file)
        self.problems = problems
        lines = [f"{self.file}: {key or '<top>'}: {reason}" for key, reason in problems]
        super().__init__("\n".join(lines))



def read_yaml(path: str | Path) -> Any:
    """Parse a YAML file strictly (:mod:`arrc_bt.strict`: size, UTF-8, depth, duplicate keys), turning I/O
    and syntax errors into :class:`ConfigError`."""
    path = Path(path)
    try:
        return strict.load_yaml(strict.read_text(path, strict.MAX_CONFIG_BYTES, "config file"), path)
    except strict.StrictError as exc:
        at = f"line {exc.line}: " if exc.line is not None else ""
        raise ConfigError(path, [("", f"{at}{exc.reason}")]) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        raise ConfigError(path, [("", f"not valid YAML: {where}{getattr(exc, 'problem', exc)}")]) from None


def load_dataclass(cls: type[T], path: str | Path, data: Any = None) -> T:
    """Build the frozen dataclass ``cls`` from a YAML file (or from ``data`` read from it).

    Every key must be a field of the dataclass, every field without a default must be present, values
    must have the annotated type (ints are accepted for floats; lists for tuples), and each dataclass's
    ``check()`` may add value problems. All problems are collected before raising.
    """
    if data is None:
        data = read_yaml(path)
    problems: list[tuple[str, str]] = []
    value = _build(cls, data, "", problems)
    if problems:
        raise ConfigError(path, problems)
    return value


def _join(prefix: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{prefix}[{key}]"
    return f"{prefix}.{key}" if prefix else key


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp).replace("typing.", ""))


def _build(tp: Any, data: Any, key: str, problems: list[tuple[str, str]]) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        return _build_dataclass(tp, data, key, problems)
    if origin in (typing.Union, types.UnionType):
        if data is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _build(inner[0], data, key, problems)
    if tp is Any:
        return data
    if tp is float:
        if isinstance(data, bool) or not isinstance(data, (int, float)):
            problems.append((key, f"expected a number, got {data!r}"))
            return math.nan
        if not math.isfinite(data):
            problems.append((key, f"must be finite, got {data!r}"))
        return float(data)
    if tp is int:
        if isinstance(data, bool) or not isinstance(data, int):
            problems.append((key, f"expected an integer, got {data!r}"))
            return 0
        return data
    if tp is bool:
        if not isinstance(data, bool):
            problems.append((key, f"expected true or false, got {data!r}"))
        return bool(data)
    if tp is str:
        if not isinstance(data, str):
            problems.append((key, f"expected a string, got {data!r}"))
            return ""
        return data
    if origin is tuple:
        if not isinstance(data, (list, tuple)):
            problems.append((key, f"expected a list, got {data!r}"))
            return ()
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_build(args[0], v, _join(key, i), problems) for i, v in enumerate(data))
        if len(data) != len(args):
            problems.append((key, f"expected {len(args)} values, got {len(data)}"))
            return ()
        return tuple(_build(a, v, _join(key, i), problems) for i, (a, v) in enumerate(zip(args, data)))
    if origin in (dict, Mapping) or tp is dict:
        if not isinstance(data, dict):
            problems.append((key, f"expected a mapping, got {data!r}"))
            return types.MappingProxyType({})
        vt = args[1] if args else Any
        return types.MappingProxyType({str(k): _build(vt, v, _join(key, str(k)), problems) for k, v in data.items()})
    raise TypeError(f"unsupported config type {tp!r} at {key}")  # a programming error, not a user's


def _build_dataclass(cls: Any, data: Any, key: str, problems: list[tuple[str, str]]) -> Any:
    if not isinstance(data, dict):
        problems.append((key, f"expected a mapping for {_type_name(cls)}, got {data!r}"))
        return None
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for unknown in sorted(set(data) - set(fields)):
        known = ", ".join(fields)
        problems.append((_join(key, str(unknown)), f"unknown key (known keys: {known})"))
    kwargs: dict[str, Any] = {}
    before = len(problems)
    for name, field in fields.items():
        if name in data:
            kwargs[name] = _build(hints[name], data[name], _join(key, name), problems)
        elif field.default is dataclasses.MISSING and field.default_factory is dataclasses.MISSING:
            problems.append((_join(key, name), "missing"))
    if len(problems) > before:
        return None
    value = cls(**kwargs)
    check = getattr(value, "check", None)
    if check is not None:
        for sub, reason in check():
            problems.append((_join(key, sub), reason))
    return value


def _positive(obj: Any, *names: str) -> list[tuple[str, str]]:
    return [(n, f"must be > 0, got {getattr(obj, n)}") for n in names if not getattr(obj, n) > 0]


def _non_negative(obj: Any, *names: str) -> list[tuple[str, str]]:
    return [(n, f"must be >= 0, got {getattr(obj, n)}") for n in names if not getattr(obj, n) >= 0]   # NaN too



def _load_complete(cls: type[T], path: Path) -> T:
    """:func:`load_dataclass`, also requiring the keys that have code defaults.

    The defaults of the perception and world options serve library callers; a run takes every value from
    the file, so that the values in force are the ones a reviewer reads there.
    """
    data = read_yaml(path)
    value = load_dataclass(cls, path, data)
    hints = typing.get_type_hints(cls)
    problems = [(f"{name}.{f.name}", "missing") for name, section in data.items()
                for f in dataclasses.fields(hints[name]) if f.name not in section]
    if problems:
        raise ConfigError(path, problems)
    return value
