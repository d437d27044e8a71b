"""Strict reading of every JSON and YAML text the project takes in: files, plans, model replies, front matter.

A limit must not be raised by accident, and a hostile or broken input must fail with one line, not a
traceback. Python's parsers are lenient where that matters: a key written twice silently keeps its last
value (``max_tcp_speed_mm_s: 150`` then ``5000``), a deeply nested document exhausts the recursion limit,
a UTF-16 file fails with a decoder traceback, and a huge file is parsed before anything looks at its size.
Here, in this order:

1. **size** before anything is read or parsed (:func:`read_text`, and the ``max_bytes`` of the loaders);
2. **encoding**: UTF-8 only (a UTF-8 byte-order mark is dropped); UTF-16/32 are named as such;
3. **nesting depth**, measured without recursion before the real parser (recursive in both libraries) runs;
4. **duplicate keys**, refused with the key and its line (JSON and YAML alike);
5. for JSON, ``NaN``/``Infinity`` refused (a NaN compares false with every bound and would pass them).

Every problem is a :class:`StrictError` (a ``ValueError``) carrying where, line, key and reason; YAML
duplicates are raised as PyYAML ``ConstructorError`` s so that every existing ``yaml.YAMLError`` handler
reports them with their line.

The size and depth limits are parser safety limits, not cell limits: a plan of the longest allowed length is a
few kilobytes, a config file a few tens; the limits below are far above any real file and far below what
would take seconds to parse.
"""

from __future__ import annotations

import codecs
import json
import json.decoder
import json.scanner
import os
import re
from pathlib import Path
from typing import Any

import yaml

#: Largest config, scene or objects YAML file (bytes).
MAX_CONFIG_BYTES = 1 << 20
#: Largest plan: a plan file, a model's reply, the body of a model endpoint's answer (bytes).
MAX_PLAN_BYTES = 256 << 10
#: Largest HTTP body a model endpoint may answer with (bytes): a plan plus the API's envelope.
MAX_BODY_BYTES = 1 << 20
#: Deepest nesting of lists and mappings any of our documents needs (a plan needs about 6).
MAX_DEPTH = 64
#: Most YAML aliases a file may use (shared sections need a handful; an alias bomb needs dozens).
MAX_ALIASES = 64
#: Longest instruction (characters): a sentence or a paragraph, never a document.
MAX_INSTRUCTION_CHARS = 4000


class StrictError(ValueError):
    """An input refused before or while parsing.

    Attributes:
        where: the file (or a name for the text: ``"plan"``, ``"model reply"``).
        reason: what is wrong, in a person's words.
        line: 1-based line, when known.
        key: the key at fault, when there is one.
    """

    def __init__(self, where: str | Path, reason: str, line: int | None = None, key: str | None = None):
        self.where, self.reason, self.line, self.key = str(where), reason, line, key
        at = f"line {line}: " if line is not None else ""
        super().__init__(f"{self.where}: {at}{reason}")


# ------------------------------------------------------------------------------------------- bytes to text


_BOMS = ((codecs.BOM_UTF32_LE, "UTF-32"), (codecs.BOM_UTF32_BE, "UTF-32"),
         (codecs.BOM_UTF16_LE, "UTF-16"), (codecs.BOM_UTF16_BE, "UTF-16"))


def decode(raw: bytes, where: str | Path) -> str:
    """UTF-8 text from ``raw`` (a UTF-8 byte-order mark dropped); other encodings are named, not guessed."""
    for bom, name in _BOMS:
        if raw.startswith(bom):
            raise StrictError(where, f"the file is {name} text (it starts with a {name} byte-order mark): "
                                     "save it as UTF-8")
    if raw.startswith(codecs.BOM_UTF8):
        raw = raw[len(codecs.BOM_UTF8):]
    if b"\x00" in raw[:512]:
        raise StrictError(where, "the file holds NUL bytes (UTF-16 without a byte-order mark, or binary): "
                                 "save it as UTF-8 text")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise StrictError(where, f"not UTF-8 text: byte 0x{raw[exc.start]:02x} cannot be decoded", line) from None


def read_text(path: str | Path, max_bytes: int, what: str = "file") -> str:
    """The UTF-8 text of ``path``, refused before reading when it is larger than ``max_bytes``.

    Raises:
        StrictError: missing, unreadable, too large, or not UTF-8 (naming the file).
    """
    path = Path(path)
    try:
        size = os.stat(path).st_size
        if size > max_bytes:
            raise StrictError(path, f"{size} bytes is more than the {max_bytes}-byte limit for a {what}")
        with path.open("rb") as f:
            raw = f.read(max_bytes + 1)
    except FileNotFoundError:
        raise StrictError(path, "file not found") from None
    except IsADirectoryError:
        raise StrictError(path, f"is a folder, not a {what}") from None
    except OSError as exc:
        raise StrictError(path, f"cannot read: {exc.strerror or exc}") from None
    if len(raw) > max_bytes:                       # grew while we looked
        raise StrictError(path, f"more than the {max_bytes}-byte limit for a {what}")
    return decode(raw, path)


def check_size(text: str, where: str | Path, max_bytes: int, what: str) -> None:
    """Refuse ``text`` longer than ``max_bytes`` (as UTF-8; counted cheaply from the character count first)."""
    if len(text) > max_bytes or (len(text) * 4 > max_bytes and len(text.encode("utf-8", "replace")) > max_bytes):
        raise StrictError(where, f"{len(text)} characters is more than the {max_bytes}-byte limit for a {what}")


# ------------------------------------------------------------------------------------------------- JSON


_JSON_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.S)
_BRACKETS = re.compile(r"[\[\]{}]")


def json_depth_problem(text: str, max_depth: int = MAX_DEPTH) -> tuple[int, int] | None:
    """``(depth, line)`` where nesting first exceeds ``max_depth``, else None; linear, no recursion."""
    if text.count("[") + text.count("{") <= max_depth:
        return None
    bare = _JSON_STRING.sub(lambda m: "\n" * m.group(0).count("\n"), text)
    depth = 0
    for m in _BRACKETS.finditer(bare):
        depth += 1 if m.group(0) in "[{" else -1
        if depth > max_depth:
            return depth, bare.count("\n", 0, m.start()) + 1
    return None


def _line_of(text: str, pos: int) -> int:
    return text.count("\n", 0, pos) + 1


def _duplicate_line(text: str, start: int, end: int, key: str) -> int | None:
    """The line of the second ``"key":`` inside ``text[start:end]`` (the object that repeats it)."""
    pattern = re.compile(re.escape(json.dumps(key)) + r"\s*:")
    hits = list(pattern.finditer(text, start, end))
    return _line_of(text, hits[1].start()) if len(hits) > 1 else _line_of(text, start)


def _strict_decoder(where: str, allow_constants: bool) -> json.JSONDecoder:
    """A JSON decoder whose objects refuse repeated keys (with their line) and, unless allowed, NaN/Infinity.

    The pure-Python scanner is used because it calls ``parse_object`` with the object's position (the C
    scanner does not); the depth check beforehand keeps its recursion shallow.
    """
    def parse_constant(name: str) -> Any:
        if allow_constants:
            return float(name)
        raise StrictError(where, f"{name} is not a finite number; plans and replies use finite numbers only")

    decoder = json.JSONDecoder(parse_constant=parse_constant)

    def parse_object(s_and_end: tuple[str, int], strict: bool, scan_once: Any, object_hook: Any,
                     object_pairs_hook: Any, memo: Any = None) -> tuple[dict[str, Any], int]:
        s, start = s_and_end
        pairs, end = json.decoder.JSONObject(s_and_end, strict, scan_once, None, lambda p: p, memo)
        out: dict[str, Any] = {}
        for key, value in pairs:
            if key in out:
                raise StrictError(where, f"key {key!r} appears twice in one object (a repeated key would "
                                         "silently replace the first value)", _duplicate_line(s, start - 1, end, key),
                                  key)
            out[key] = value
        return out, end

    decoder.parse_object = parse_object          # type: ignore[assignment]
    decoder.scan_once = json.scanner.py_make_scanner(decoder)
    return decoder


def loads_json(text: str | bytes, where: str | Path = "JSON", max_bytes: int = MAX_PLAN_BYTES,
               max_depth: int = MAX_DEPTH, allow_constants: bool = False) -> Any:
    """Parse JSON strictly: size, encoding, depth, duplicate keys and non-finite numbers checked.

    Raises:
        StrictError: one problem, with line (and key) where it has one; syntax errors keep the decoder's
            line and column.
    """
    where = str(where)
    if isinstance(text, (bytes, bytearray)):
        if len(text) > max_bytes:
            raise StrictError(where, f"{len(text)} bytes is more than the {max_bytes}-byte limit")
        text = decode(bytes(text), where)
    check_size(text, where, max_bytes, "JSON document")
    deep = json_depth_problem(text, max_depth)
    if deep is not None:
        raise StrictError(where, f"nested more than {max_depth} levels deep (lists and objects)", deep[1])
    try:
        return _strict_decoder(where, allow_constants).decode(text)
    except json.JSONDecodeError as exc:
        raise StrictError(where, f"not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}",
                          exc.lineno) from None
    except RecursionError:                         # not reachable past the depth check; kept as a guard
        raise StrictError(where, "nested too deeply to parse") from None


def check_json_value(value: Any, where: str | Path, max_depth: int = MAX_DEPTH) -> None:
    """Refuse already-parsed data nested deeper than ``max_depth`` (iteratively: safe on any depth)."""
    stack = [(value, 1)]
    while stack:
        node, depth = stack.pop()
        if isinstance(node, (dict, list, tuple)):
            if depth > max_depth:
                raise StrictError(str(where), f"nested more than {max_depth} levels deep (lists and objects)")
            children = node.values() if isinstance(node, dict) else node
            stack.extend((c, depth + 1) for c in children)


# ------------------------------------------------------------------------------------------------- YAML


class _NoDuplicates:
    """Mixin for a PyYAML loader: a mapping that repeats a key is a ConstructorError at the repeat's line."""

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        if isinstance(node, yaml.MappingNode):
            seen: dict[Any, Any] = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)  # type: ignore[attr-defined]
                try:
                    first = seen.setdefault(key, key_node)
                except TypeError:                 # an unhashable key: the base class reports it
                    continue
                if first is not key_node:
                    raise yaml.constructor.ConstructorError(
                        "while constructing a mapping", node.start_mark,
                        f"duplicate key {key!r} (first at line {first.start_mark.line + 1}): a repeated key "
                        "would silently replace the first value", key_node.start_mark)
        return super().construct_mapping(node, deep=deep)  # type: ignore[misc]


class StrictSafeLoader(_NoDuplicates, yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses duplicate keys."""


_STRICT_LOADERS: dict[type, type] = {yaml.SafeLoader: StrictSafeLoader}


def strict_loader(base: type) -> type:
    """``base`` (a SafeLoader subclass) with duplicate keys refused."""
    if base not in _STRICT_LOADERS:
        _STRICT_LOADERS[base] = type(f"Strict{base.__name__}", (_NoDuplicates, base), {})
    return _STRICT_LOADERS[base]


def yaml_shape_problem(text: str, loader: type, max_depth: int = MAX_DEPTH,
                       max_aliases: int = MAX_ALIASES) -> tuple[str, int] | None:
    """``(reason, line)`` when the YAML nests deeper than ``max_depth`` or uses too many aliases.

    Walks the parser's event stream, which is not recursive, so it is safe where composing would overflow.
    """
    depth = aliases = 0
    for event in yaml.parse(text, Loader=loader):
        if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
            depth += 1
            if depth > max_depth:
                return f"nested more than {max_depth} levels deep", event.start_mark.line + 1
        elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
            depth -= 1
        elif isinstance(event, yaml.AliasEvent):
            aliases += 1
            if aliases > max_aliases:
                return (f"more than {max_aliases} aliases (*name): refused, since each may expand a whole "
                        "section"), event.start_mark.line + 1
    return None


def load_yaml(text: str, where: str | Path = "YAML", loader: type = yaml.SafeLoader,
              max_bytes: int = MAX_CONFIG_BYTES, max_depth: int = MAX_DEPTH) -> Any:
    """Parse YAML with ``loader`` (a SafeLoader subclass), refusing duplicate keys, deep nesting, size.

    Raises:
        yaml.YAMLError: syntax errors and duplicate keys, with their marks (as every caller already handles).
        StrictError: too large, too deep, too many aliases.
    """
    check_size(text, where, max_bytes, "YAML document")
    if loader is yaml.SafeLoader:              # libyaml's parser when present: the same checks, ~9x less CPU
        loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    problem = yaml_shape_problem(text, loader, max_depth)
    if problem is not None:
        raise StrictError(where, problem[0], problem[1])
    return yaml.load(text, Loader=strict_loader(loader))
