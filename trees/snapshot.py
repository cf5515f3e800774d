"""A behaviour tree as data, for anyone who watches it from outside: its shape once, its statuses
after every tick as one short string, and the tree rebuilt from the two for py_trees' own views.

The service publishes these (docs/mqtt.md, ``tree`` and ``tree_status``) and the recorder writes
them, so the dashboard shows a live robot, a simulated one and a replay the same way. The shape
lists the nodes depth first, as ``root.iterate()`` walks them in reverse, with each node's depth,
kind and name; the status string has one letter per node in that order.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterator, Sequence

import py_trees
from py_trees.common import Status

#: A node of the shape: (depth, kind, name).
Node = tuple[int, str, str]

KINDS = (
    "sequence",
    "sequence_with_memory",
    "selector",
    "selector_with_memory",
    "parallel",
    "decorator",
    "behaviour",
)
LETTERS = {Status.RUNNING: "R", Status.SUCCESS: "S", Status.FAILURE: "F", Status.INVALID: "-"}
STATUSES = {letter: status for status, letter in LETTERS.items()}


def _kind(node: py_trees.behaviour.Behaviour) -> str:
    if isinstance(node, py_trees.composites.Parallel):
        return "parallel"
    if isinstance(node, py_trees.decorators.Decorator):
        return "decorator"
    if isinstance(node, py_trees.composites.Sequence):
        return "sequence_with_memory" if node.memory else "sequence"
    if isinstance(node, py_trees.composites.Selector):
        return "selector_with_memory" if node.memory else "selector"
    return "behaviour"


def _walk(
    node: py_trees.behaviour.Behaviour, depth: int = 0
) -> Iterator[tuple[int, py_trees.behaviour.Behaviour]]:
    yield depth, node
    for child in node.children:
        yield from _walk(child, depth + 1)


def shape(root: py_trees.behaviour.Behaviour) -> list[Node]:
    """The tree's nodes, depth first: ``[(depth, kind, name), …]``."""
    return [(depth, _kind(node), node.name) for depth, node in _walk(root)]


def statuses(root: py_trees.behaviour.Behaviour) -> str:
    """One letter per node, in ``shape()``'s order: R running, S success, F failure, - not ticked."""
    return "".join(LETTERS[node.status] for _, node in _walk(root))


class ShapeError(ValueError):
    """A shape or status string that does not describe a tree."""


def rebuild(nodes: Sequence[Sequence[object]], status: str | None = None) -> py_trees.behaviour.Behaviour:
    """A tree of inert nodes with ``nodes``' shape and names, each holding its letter of ``status``
    (all ``-`` when None): enough for ``py_trees.display`` and ``tip()``. Raises ``ShapeError`` on a
    shape that is not a tree, or a status of the wrong length or letters."""
    entries = _checked(nodes)
    if status is not None and len(status) != len(entries):
        raise ShapeError(f"{len(status)} statuses for {len(entries)} nodes")
    if status is not None and set(status) - set(STATUSES):
        raise ShapeError(f"status letters must be R, S, F or -, not {status!r}"[:120])
    parents: list[int | None] = []
    open_at: list[int] = []  # the open ancestors of the node being read, by depth
    for i, (depth, _, _) in enumerate(entries):
        del open_at[depth:]
        parents.append(open_at[-1] if open_at else None)
        open_at.append(i)
    # Made bottom up: a decorator takes its child when it is made.
    children: list[list[py_trees.behaviour.Behaviour]] = [[] for _ in entries]
    root: py_trees.behaviour.Behaviour | None = None
    for i in range(len(entries) - 1, -1, -1):
        _, kind, name = entries[i]
        node = _make(kind, name, children[i], i)
        if status is not None:
            node.status = STATUSES[status[i]]
            if isinstance(node, py_trees.composites.Composite):
                # The last child ticked, as a ticking composite leaves it: what ``tip()`` follows.
                ticked = [c for c in node.children if c.status is not Status.INVALID]
                node.current_child = ticked[-1] if ticked else None
        parent = parents[i]
        if parent is None:
            root = node
        else:
            children[parent].insert(0, node)
    assert root is not None
    return root


def _checked(nodes: Sequence[Sequence[object]]) -> list[Node]:
    if not nodes:
        raise ShapeError("the tree has no nodes")
    entries: list[Node] = []
    for i, entry in enumerate(nodes):
        if not isinstance(entry, Sequence) or isinstance(entry, str) or len(entry) != 3:
            raise ShapeError(f"node {i}: must be [depth, kind, name]")
        depth, kind, name = entry
        if not isinstance(depth, int) or isinstance(depth, bool) or not isinstance(name, str):
            raise ShapeError(f"node {i}: depth must be an integer and name a string")
        if kind not in KINDS:
            raise ShapeError(f"node {i}: kind must be one of {', '.join(KINDS)}, not {kind!r}"[:160])
        previous = entries[-1][0] if entries else -1
        if (i == 0) != (depth == 0) or not 0 <= depth <= previous + 1:
            raise ShapeError(f"node {i}: depth {depth} cannot follow depth {previous}")
        entries.append((depth, str(kind), name))
    return entries


def _make(
    kind: str, name: str, children: list[py_trees.behaviour.Behaviour], i: int
) -> py_trees.behaviour.Behaviour:
    if kind == "behaviour":
        if children:
            raise ShapeError(f"node {i}: a behaviour has no children")
        return py_trees.behaviours.Dummy(name)
    if kind == "decorator":
        if len(children) != 1:
            raise ShapeError(f"node {i}: a decorator has one child, not {len(children)}")
        return py_trees.decorators.PassThrough(name=name, child=children[0])
    if kind == "parallel":
        return py_trees.composites.Parallel(name, py_trees.common.ParallelPolicy.SuccessOnAll(), children)
    memory = kind.endswith("_with_memory")
    if kind.startswith("sequence"):
        return py_trees.composites.Sequence(name, memory=memory, children=children)
    return py_trees.composites.Selector(name, memory=memory, children=children)


def view(root: py_trees.behaviour.Behaviour, *, only_ticked: bool = True) -> str:
    """py_trees' unicode view, with statuses; ``only_ticked`` leaves out what this tick did not reach.
    The tip (``root.tip()``) is in bold, as py_trees marks it (ANSI)."""
    ticked: dict[uuid.UUID, Status] = {
        node.id: node.status for _, node in _walk(root) if node.status is not Status.INVALID
    }
    return py_trees.display.unicode_tree(
        root, show_only_visited=only_ticked, show_status=not only_ticked, visited=ticked
    )


def tip_name(root: py_trees.behaviour.Behaviour) -> str | None:
    tip = root.tip()
    return tip.name if tip is not None else None
