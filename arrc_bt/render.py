"""Text views of a compiled tree: for review before anything moves, and for per-tick snapshots.

The review view is the tree a person reads before running a plan: every guard shows its parameters
(``Timeout 8 s``, ``Retry ×2``, ``Replan ≤2``), every leaf its step number, action and parameters.
Snapshots add each node's status at one tick and mark the nodes that tick visited.
"""

from __future__ import annotations

import uuid

import py_trees
from py_trees.common import Status

from arrc_bt.plan import Plan


def tree_text(root: py_trees.behaviour.Behaviour, ascii_only: bool = False,
              visited: dict[uuid.UUID, Status] | None = None, show_status: bool = False) -> str:
    """The tree as text; unicode box drawing by default, ``ascii_only`` for plain terminals and logs."""
    show = py_trees.display.ascii_tree if ascii_only else py_trees.display.unicode_tree
    return show(root, show_status=show_status, visited=visited or {}, previously_visited={})


def review_text(root: py_trees.behaviour.Behaviour, plan: Plan, ascii_only: bool = False) -> str:
    """The tree plus the steps a person may want to confirm, and why."""
    out = [tree_text(root, ascii_only).rstrip()]
    risky = [s for s in plan.steps if s.risks]
    if risky:
        out.append("")
        out.append("Steps to review:")
        out += [f"  [{s.number}] {s.action}: {'; '.join(s.risks)}" for s in risky]
    return "\n".join(out) + "\n"


def snapshot_text(root: py_trees.behaviour.Behaviour, tick: int, t: float,
                  visited: dict[uuid.UUID, Status]) -> str:
    """One snapshot: a header with the tick and clock time, then the tree with statuses."""
    body = py_trees.display.unicode_tree(root, show_status=True, visited=visited, previously_visited={})
    return f"--- tick {tick} t={t:.3f}s status={root.status.value}\n{body.rstrip()}\n"


def dot_text(root: py_trees.behaviour.Behaviour) -> str:
    """Graphviz dot of the tree (render it with ``dot -Tpng``)."""
    return py_trees.display.dot_tree(root).to_string()
