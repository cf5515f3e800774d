"""Small behaviours every subtree uses."""

from __future__ import annotations

import py_trees
from py_trees.blackboard import Client
from py_trees.common import Status

from mailbot.messages import DriveCommand
from trees import keys


def report_junction(bb: Client, junction: str | None, action: str) -> None:
    """Add one line to the run's junction reports (``keys.JUNCTIONS``); ``bb`` must write it."""
    reports = keys.get(bb, keys.JUNCTIONS)
    keys.put(bb, keys.JUNCTIONS, [*reports, {"junction": junction, "action": action, "ok": True}])


class Halt(py_trees.behaviour.Behaviour):
    """Hold still: the zero command, every tick, for as long as it is ticked."""

    def __init__(self, name: str = "Halt") -> None:
        super().__init__(name)
        self.bb = keys.attach(self, write=(keys.COMMAND,))

    def update(self) -> Status:
        keys.put(self.bb, keys.COMMAND, DriveCommand())
        return Status.RUNNING
