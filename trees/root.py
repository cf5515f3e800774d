"""The root: priorities from safety down to idle (the tree is drawn in docs/autonomy.md).

Safety (wheel drop, cliff, e-stop) above collision recovery above the battery (the charge held
against the route; a charge stop on a dock) above the delivery above idle.
"""

from __future__ import annotations

import py_trees

from trees.battery import create_battery
from trees.collision import RecoveryParams, create_collision_recovery
from trees.common import Halt
from trees.context import TreeContext
from trees.delivery import create_delivery
from trees.safety import create_safety


def create_root(ctx: TreeContext, recovery: RecoveryParams | None = None) -> py_trees.composites.Selector:
    root = py_trees.composites.Selector("Mailbot", memory=False)
    root.add_children(
        [
            create_safety(),
            create_collision_recovery(recovery),
            create_battery(ctx),
            create_delivery(ctx),
            Halt("Idle"),
        ]
    )
    return root
