"""Safety: a wheel drop, a cliff or an e-stop stops the robot for as long as it lasts.

(The runner's safety filter has already zeroed motion in the tick the hazard appeared; this
subtree keeps the tree from asking for motion until it is gone.)
"""

from __future__ import annotations

import py_trees
from py_trees.common import Status

from trees import keys
from trees.common import Halt


class IsHazard(py_trees.behaviour.Behaviour):
    def __init__(self, name: str = "IsHazard?") -> None:
        super().__init__(name)
        self.bb = keys.attach(self, read=(keys.FRAME, keys.ESTOP))

    def update(self) -> Status:
        frame = keys.get(self.bb, keys.FRAME, None)
        if keys.get(self.bb, keys.ESTOP, False):
            self.feedback_message = "e-stop"
            return Status.SUCCESS
        if frame is not None and (
            frame.base.cliff or frame.base.wheel_drop_left or frame.base.wheel_drop_right
        ):
            self.feedback_message = "cliff" if frame.base.cliff else "wheel drop"
            return Status.SUCCESS
        return Status.FAILURE


def create_safety() -> py_trees.composites.Sequence:
    root = py_trees.composites.Sequence("Safety", memory=False)
    root.add_children([IsHazard(), Halt("SafetyStop")])
    return root
