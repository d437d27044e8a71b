"""One tree shape for the page, from a live py_trees tree or from a recorded snapshot.

The page draws both the same way, so the live view and the replay cannot disagree about what a node is.
A node is ``{"name", "kind", "status", "note", "children"}``; ``kind`` is ``selector``, ``sequence``,
``parallel``, ``decorator`` (a guard: its name carries its parameters, ``Timeout 10 s``, ``Retry ×1``) or
``leaf``. Snapshots are py_trees' unicode text (``arrc_bt.render.snapshot_text``); :func:`parse_snapshot`
reads it back.
"""

from __future__ import annotations

import re
from typing import Any

Node = dict[str, Any]

_GLYPHS = {"{-}": "sequence", "[-]": "sequence", "{o}": "selector", "[o]": "selector", "/_/": "parallel",
           "-^-": "decorator", "-->": "leaf"}
_MARKS = {"✓": "SUCCESS", "✕": "FAILURE", "-": "INVALID", "*": "RUNNING"}
_LINE = re.compile(r"^(?P<indent> *)(?P<glyph>\{-\}|\[-\]|\{o\}|\[o\]|/_/|-\^-|-->) (?P<rest>.*)$")
_STATUS = re.compile(r"^(?P<name>.*?) \[(?P<mark>[✓✕\-*])\](?: -- (?P<note>.*))?$")


def kind_of(node: Any) -> str:
    """The page's kind of a py_trees behaviour."""
    import py_trees

    if isinstance(node, py_trees.composites.Parallel):
        return "parallel"
    if isinstance(node, py_trees.decorators.Decorator):
        return "decorator"
    if isinstance(node, py_trees.composites.Sequence):
        return "sequence"
    if isinstance(node, py_trees.composites.Selector):
        return "selector"
    return "leaf"


def from_behaviour(node: Any) -> Node:
    """The page's tree of a live py_trees (sub)tree, statuses as they stand."""
    return {"name": node.name, "kind": kind_of(node), "status": node.status.value,
            "note": node.feedback_message or "", "children": [from_behaviour(c) for c in node.children]}


def statuses(tree: Node) -> list[str]:
    """Every node's status in pre-order (the order :func:`paths` names them)."""
    out = [tree["status"]]
    for c in tree["children"]:
        out += statuses(c)
    return out


def paths(tree: Node, prefix: str = "0") -> list[tuple[str, Node]]:
    """``(path, node)`` in pre-order; a path is the child indices from the root (``0.1.0``)."""
    out = [(prefix, tree)]
    for i, c in enumerate(tree["children"]):
        out += paths(c, f"{prefix}.{i}")
    return out


def parse_snapshot(text: str) -> Node:
    """The tree of one snapshot (its header line is skipped).

    Raises:
        ValueError: a line that is not a tree line, with its number.
    """
    stack: list[tuple[int, Node]] = []
    root: Node | None = None
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.startswith("--- tick"):
            continue
        m = _LINE.match(line)
        if m is None:
            if stack:                    # a multi-line feedback message continues the previous node's note
                stack[-1][1]["note"] += "\n" + line.strip()
                continue
            raise ValueError(f"snapshot line {n}: not a tree line: {line[:80]!r}")
        depth = len(m["indent"]) // 4
        s = _STATUS.match(m["rest"])
        name, status, note = (s["name"], _MARKS[s["mark"]], s["note"] or "") if s else (m["rest"], "INVALID", "")
        node: Node = {"name": name, "kind": _GLYPHS[m["glyph"]], "status": status, "note": note, "children": []}
        while stack and stack[-1][0] >= depth:
            stack.pop()
        if stack:
            stack[-1][1]["children"].append(node)
        elif root is None:
            root = node
        else:
            raise ValueError(f"snapshot line {n}: a second root: {line[:80]!r}")
        stack.append((depth, node))
    if root is None:
        raise ValueError("snapshot holds no tree")
    return root
