"""The tree as data: shape and statuses from a live tree, and the tree rebuilt from them."""

from __future__ import annotations

import py_trees
import pytest
from py_trees.common import Status

from mailbot.config import Config
from mailbot.stack import new_tree, tree_context
from mapping import store
from trees import snapshot


def small_tree() -> py_trees.behaviour.Behaviour:
    root = py_trees.composites.Selector("Root", memory=False)
    safety = py_trees.composites.Sequence("Safety", memory=False)
    safety.add_children([py_trees.behaviours.Failure("IsHazard?"), py_trees.behaviours.Success("Stop")])
    inverted = py_trees.decorators.Inverter("NotIt", py_trees.behaviours.Failure("It"))
    drive = py_trees.composites.Sequence("Drive", memory=True)
    drive.add_children([inverted, py_trees.behaviours.Running("Follow")])
    root.add_children([safety, drive, py_trees.behaviours.Success("Idle")])
    return root


def test_shape_and_statuses_follow_a_ticking_tree() -> None:
    root = small_tree()
    nodes = snapshot.shape(root)
    assert nodes == [
        (0, "selector", "Root"),
        (1, "sequence", "Safety"),
        (2, "behaviour", "IsHazard?"),
        (2, "behaviour", "Stop"),
        (1, "sequence_with_memory", "Drive"),
        (2, "decorator", "NotIt"),
        (3, "behaviour", "It"),
        (2, "behaviour", "Follow"),
        (1, "behaviour", "Idle"),
    ]
    assert snapshot.statuses(root) == "---------"
    root.tick_once()
    # Safety fails at its first child, Drive runs: Idle is not reached.
    assert snapshot.statuses(root) == "RFF-RSFR-"


def test_rebuild_gives_back_the_shape_statuses_and_tip() -> None:
    root = small_tree()
    root.tick_once()
    copy = snapshot.rebuild(snapshot.shape(root), snapshot.statuses(root))
    assert snapshot.shape(copy) == snapshot.shape(root)
    assert snapshot.statuses(copy) == snapshot.statuses(root)
    assert snapshot.tip_name(copy) == snapshot.tip_name(root) == "Follow"
    view = snapshot.view(copy)
    assert "Follow [*]" in view and "IsHazard? [✕]" in view
    assert "--> Idle\n" in view  # not ticked: no status
    assert "Idle [-]" in snapshot.view(copy, only_ticked=False)


def test_the_robots_own_tree_round_trips() -> None:
    tree = new_tree(tree_context(store.load("carleton").map, Config()))
    nodes = snapshot.shape(tree.root)
    assert len(nodes) == len(list(tree.root.iterate()))
    assert snapshot.shape(snapshot.rebuild(nodes)) == nodes
    py_trees.blackboard.Blackboard.clear()


@pytest.mark.parametrize(
    ("nodes", "status", "message"),
    [
        ([], None, "no nodes"),
        ([(1, "behaviour", "A")], None, "depth 1 cannot follow"),
        ([(0, "selector", "R"), (2, "behaviour", "A")], None, "depth 2 cannot follow depth 0"),
        ([(0, "selector", "R"), (0, "behaviour", "A")], None, "depth 0"),
        ([(0, "gizmo", "R")], None, "kind must be one of"),
        ([(0, "behaviour", "R"), (1, "behaviour", "A")], None, "a behaviour has no children"),
        ([(0, "decorator", "D")], None, "a decorator has one child, not 0"),
        ([(0, "selector", "R")], "RR", "2 statuses for 1 nodes"),
        ([(0, "selector", "R")], "X", "letters must be"),
        ([("0", "selector", "R")], None, "depth must be an integer"),
        ([[0, "selector"]], None, "must be \\[depth, kind, name\\]"),
    ],
)
def test_rebuild_refuses_what_is_not_a_tree(
    nodes: list[tuple[object, ...]], status: str | None, message: str
) -> None:
    with pytest.raises(snapshot.ShapeError, match=message):
        snapshot.rebuild(nodes, status)


def test_statuses_letters() -> None:
    assert {snapshot.LETTERS[s] for s in Status} == {"R", "S", "F", "-"}
