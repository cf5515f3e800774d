"""Small behaviours every subtree uses."""

from __future__ import annotations

from typing import Any

import py_trees
from py_trees.common import Status

from mailbot.messages import DriveCommand
from trees import keys


def report_junction(bb: Any, junction: str | None, action: str) -> None:
    """Add one line to the run's junction reports (``keys.JUNCTIONS``); ``bb`` must write it."""
    reports = list(keys.get(bb, keys.JUNCTIONS, []))
    reports.append({"junction": junction, "action": action, "ok": True})
    keys.put(bb, keys.JUNCTIONS, reports)


class Halt(py_trees.behaviour.Behaviour):
    """Hold still: the zero command, every tick, for as long as it is ticked."""

    def __init__(self, name: str = "Halt") -> None:
        super().__init__(name)
        self.bb = keys.client(name, write=(keys.COMMAND,))

    def update(self) -> Status:
        keys.put(self.bb, keys.COMMAND, DriveCommand())
        return Status.RUNNING
