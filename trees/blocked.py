"""A blocked way: ask to pass, then go round.

``trees.clearance`` holds the robot stopped while something stands in its path and notes since
when (``BLOCKED``). Stopped that long, the robot asks: :class:`ExcuseMe` plays a short song once
(the runner sends it to the Create's speaker). Still stopped after the configured wait, in a
hallway or in the junction at its end, :class:`GoRound` turns it back and drives the route round
the hallway (:func:`mapping.planner.plan_around`) where the map has another way; where it has
none, the robot waits on and the state reports it blocked. It never pushes: the stop is the
clearance rule's.

Two robots that meet head on each see the other as in the way. Each waits its own time before
going round (``TreeContext.go_round_after_s``: longer by ``give_way_s`` per give-way rank), so
the one of lower rank turns back to the junction it last passed and goes round, and the other,
its way clear before its own wait is over, drives on. Without that, both turned back at once
and met again on the way round, or stood face to face inside the junction they both reached.
"""

from __future__ import annotations

import math
from dataclasses import replace

import py_trees
from py_trees.common import Status

from mailbot.messages import EXCUSE_ME, DriveCommand
from mapping.errors import MapError
from mapping.planner import plan_around
from trees import keys
from trees.context import TreeContext
from trees.motion import turn_towards

#: A turn back is done within this of the hallway's reverse heading.
TURNED_BACK_RAD = math.radians(3.0)


class ExcuseMe(py_trees.behaviour.Behaviour):
    """Stopped by something for ``song_after_s``: play "excuse me", once a stop. Never takes over."""

    def __init__(self, ctx: TreeContext, name: str = "ExcuseMe") -> None:
        super().__init__(name)
        self.ctx = ctx
        self.bb = keys.attach(self, read=(keys.NOW,), write=(keys.BLOCKED, keys.SONG))

    def update(self) -> Status:
        blocked = keys.get(self.bb, keys.BLOCKED)
        now = keys.get(self.bb, keys.NOW, 0.0)
        if (
            blocked is not None
            and not blocked.sung
            and now - blocked.since_t >= self.ctx.clearance.song_after_s
        ):
            keys.put(self.bb, keys.SONG, EXCUSE_ME)
            keys.put(self.bb, keys.BLOCKED, replace(blocked, sung=True))
            self.feedback_message = "excuse me"
        return Status.FAILURE


class GoRound(py_trees.behaviour.Behaviour):
    """Stopped in a hallway, or in the junction it leads to, for ``go_round_after_s``: turn back
    onto a route round the hallway (leaving the junction's manoeuvre), or wait on."""

    def __init__(self, ctx: TreeContext, name: str = "GoRound") -> None:
        super().__init__(name)
        self.ctx = ctx
        self.bb = keys.attach(
            self,
            read=(keys.NOW, keys.POSE, keys.UNDOCK, keys.DOCKING),
            write=(keys.BLOCKED, keys.TURN_BACK, keys.ROUTE, keys.LEG, keys.COMMAND, keys.MANOEUVRE),
        )

    def update(self) -> Status:
        pose = keys.get(self.bb, keys.POSE, None)
        if pose is None:
            return Status.FAILURE
        heading = keys.get(self.bb, keys.TURN_BACK)
        if heading is None:
            heading = self._replan()
            if heading is None:
                return Status.FAILURE
        command, error = turn_towards(pose.heading, heading)
        if abs(error) <= TURNED_BACK_RAD:
            keys.put(self.bb, keys.TURN_BACK, None)
            command = DriveCommand()
        keys.put(self.bb, keys.COMMAND, command)
        return Status.RUNNING

    def _replan(self) -> float | None:
        """The heading to turn back to, with the route round written; None when it is not time,
        not a hallway, or there is no other way (noted in ``BLOCKED``)."""
        blocked = keys.get(self.bb, keys.BLOCKED)
        now = keys.get(self.bb, keys.NOW, 0.0)
        if blocked is None or blocked.no_way_round or now - blocked.since_t < self.ctx.go_round_after_s:
            return None
        if any(keys.get(self.bb, key) is not None for key in (keys.UNDOCK, keys.DOCKING)):
            return None  # at a dock: there is no hallway to leave by
        leg = keys.leg_ahead(self.bb)
        route = keys.get(self.bb, keys.ROUTE)
        if leg is None or route is None:
            return None
        try:
            around = plan_around(self.ctx.map, leg.previous, leg.junction, route.destination)
        except MapError as exc:
            keys.put(self.bb, keys.BLOCKED, replace(blocked, no_way_round=True))
            self.feedback_message = f"blocked, waiting: {exc}"
            return None
        keys.put(self.bb, keys.MANOEUVRE, None)  # a junction's, if it stood in one: left for the way back
        keys.put(self.bb, keys.ROUTE, around)
        keys.put(self.bb, keys.LEG, 0)
        keys.put(self.bb, keys.BLOCKED, None)
        heading = self.ctx.geometry.heading(leg.junction, leg.previous)
        keys.put(self.bb, keys.TURN_BACK, heading)
        self.feedback_message = f"{leg.previous}–{leg.junction} blocked: round by {' '.join(around.path)}"
        return heading
