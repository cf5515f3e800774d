"""The tree drawn in docs/autonomy.md is the tree ``create_root`` builds."""

from __future__ import annotations

import re
from pathlib import Path

import py_trees

from trees.context import TreeContext
from trees.root import create_root

DOC = Path(__file__).resolve().parents[2] / "docs" / "autonomy.md"


def documented_drawing() -> str:
    found = re.search(
        r"<!-- tree-drawing -->\n```\n(.*?)\n```\n<!-- /tree-drawing -->", DOC.read_text(), re.S
    )
    assert found is not None, f"{DOC}: no tree-drawing block"
    return found.group(1)


def test_the_documented_tree_is_the_tree_built(ctx: TreeContext) -> None:
    drawn = py_trees.display.unicode_tree(create_root(ctx), show_status=False).rstrip("\n")
    assert drawn == documented_drawing(), (
        f"docs/autonomy.md's tree drawing is stale; the tree now is:\n{drawn}"
    )


def test_the_drawing_check_can_fail(ctx: TreeContext) -> None:
    """A tree with one more node does not match the drawing."""
    root = create_root(ctx)
    root.add_child(py_trees.behaviours.Success("Extra"))
    assert py_trees.display.unicode_tree(root, show_status=False).rstrip("\n") != documented_drawing()
