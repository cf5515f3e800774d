"""Leaving a station: off a Home Base's contacts, or out of a station the robot faces away from.

On the contacts at the start of a mission, or after a charge: Full (Safe on a powered dock trips
to Passive), reverse ``UNDOCK_M`` by the odometry pose, then drive the path driver to the first
hallway's lane just outside the square, facing down it, where wall follow takes over as from an
ordinary station start. A run that starts inside a station's square facing more than
``FACING_AWAY_RAD`` off its first hallway (the robot arrived there, at a dead end or from the way
it is now to leave by) takes the same path out without the reverse: across to the lane, then
down it. The progress lives in ``keys.UNDOCK``. (Docking is :mod:`trees.docking`.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import py_trees
from py_trees.common import Status

from mailbot.messages import DriveCommand, MapPose, OiMode
from mapping.planner import Action, Leg
from trees import keys
from trees.context import TreeContext
from trees.intersection import DriveManoeuvre, PlanManoeuvre
from trees.manoeuvres import Manoeuvre
from trees.motion import wrap

#: Reverse this far by odometry (at most UNDOCK_TIMEOUT_S), then out to this point of the first
#: hallway's lane beyond the square's edge.
UNDOCK_M = 0.5
UNDOCK_SPEED_MPS = 0.1
UNDOCK_TIMEOUT_S = 10.0
LANE_BEYOND_SQUARE_M = 0.3
#: Inside the start station's square and facing further than this off the first hallway, the
#: robot drives out to the lane before wall follow takes the leg.
FACING_AWAY_RAD = math.radians(45.0)


@dataclass(frozen=True, slots=True)
class Undocking:
    x: float  # where the reverse began
    y: float
    started_t: float
    reversing: bool = True


class IsUndocking(py_trees.behaviour.Behaviour):
    """An undock under way; or, with the mission to go on (no docking under way, no charge stop
    holding the robot, no outcome yet), on the contacts, or at the start station facing away from
    the first hallway (which begins an undock without the reverse)."""

    def __init__(self, ctx: TreeContext, name: str = "IsUndocking?") -> None:
        super().__init__(name)
        self.ctx = ctx
        self.bb = keys.attach(
            self,
            read=(
                keys.FRAME,
                keys.POSE,
                keys.NOW,
                keys.DOCKING,
                keys.OUTCOME,
                keys.BATTERY_STOP,
                keys.ROUTE,
                keys.LEG,
                keys.MANOEUVRE,
                keys.TURN_BACK,
            ),
            write=(keys.UNDOCK,),
        )

    def update(self) -> Status:
        if keys.get(self.bb, keys.UNDOCK) is not None:
            return Status.SUCCESS
        if not (
            keys.get(self.bb, keys.ROUTE) is not None
            and keys.get(self.bb, keys.DOCKING) is None
            and keys.get(self.bb, keys.OUTCOME) is None
            and keys.get(self.bb, keys.BATTERY_STOP) is None
        ):
            return Status.FAILURE
        frame = keys.get(self.bb, keys.FRAME, None)
        if frame is not None and frame.base.home_base:
            return Status.SUCCESS
        pose = keys.get(self.bb, keys.POSE, None)
        if pose is None or not self._facing_away(pose):
            return Status.FAILURE
        now = keys.get(self.bb, keys.NOW, 0.0)
        keys.put(self.bb, keys.UNDOCK, Undocking(pose.x, pose.y, now, reversing=False))
        self.feedback_message = "facing away from the first hallway: out to its lane"
        return Status.SUCCESS

    def _facing_away(self, pose: MapPose) -> bool:
        """At the run's start, inside the start station's square, facing off the first hallway."""
        if keys.get(self.bb, keys.LEG) != 0 or any(
            keys.get(self.bb, key) is not None for key in (keys.MANOEUVRE, keys.TURN_BACK)
        ):
            return False
        leg = keys.leg_ahead(self.bb)
        if leg is None or pose.hallway != (leg.previous, leg.junction):
            return False
        if pose.along_m > self.ctx.geometry.square_m(leg.previous) / 2:
            return False
        down = self.ctx.geometry.heading(leg.previous, leg.junction)
        return abs(wrap(pose.heading - down)) > FACING_AWAY_RAD


class BackOffDock(py_trees.behaviour.Behaviour):
    """Full mode, and reverse ``UNDOCK_M`` by the odometry pose."""

    def __init__(self, name: str = "BackOffDock") -> None:
        super().__init__(name)
        self.bb = keys.attach(
            self, read=(keys.POSE, keys.NOW, keys.UNDOCK), write=(keys.UNDOCK, keys.MODE, keys.COMMAND)
        )

    def update(self) -> Status:
        pose = keys.get(self.bb, keys.POSE, None)
        if pose is None:
            return Status.FAILURE
        now = keys.get(self.bb, keys.NOW, 0.0)
        undock = keys.get(self.bb, keys.UNDOCK)
        if undock is None:
            undock = Undocking(pose.x, pose.y, now)
            keys.put(self.bb, keys.UNDOCK, undock)
        if not undock.reversing:
            return Status.SUCCESS
        keys.put(self.bb, keys.MODE, OiMode.FULL)
        backed = math.hypot(pose.x - undock.x, pose.y - undock.y)
        if backed < UNDOCK_M and now - undock.started_t < UNDOCK_TIMEOUT_S:
            keys.put(self.bb, keys.COMMAND, DriveCommand(-UNDOCK_SPEED_MPS, 0.0))
            self.feedback_message = f"reversing off the dock: {backed:.2f} m"
            return Status.RUNNING
        keys.put(self.bb, keys.UNDOCK, replace(undock, reversing=False))
        keys.put(self.bb, keys.COMMAND, DriveCommand())
        return Status.SUCCESS


class PlanToLane(PlanManoeuvre):
    """The path from off the dock to the first hallway's lane just beyond the square, facing
    down the hallway (where a station start would put the robot)."""

    def __init__(self, ctx: TreeContext, name: str = "PlanToLane") -> None:
        super().__init__(ctx, name)

    def plan(self, leg: Leg) -> Manoeuvre:
        here, towards = leg.previous, leg.junction
        points = (
            self.ctx.lane_point(here, towards, 0.0),  # level with the centre: inside the square
            self.ctx.lane_point(here, towards, self.ctx.geometry.square_m(here) / 2 + LANE_BEYOND_SQUARE_M),
        )
        return Manoeuvre(here, Action.STRAIGHT, points, self.ctx.geometry.heading(here, towards))


class Undocked(py_trees.behaviour.Behaviour):
    """On the lane: the undock is over; wall follow takes the first leg from here."""

    def __init__(self, name: str = "Undocked") -> None:
        super().__init__(name)
        self.bb = keys.attach(self, write=(keys.UNDOCK, keys.MANOEUVRE, keys.COMMAND))

    def update(self) -> Status:
        keys.put(self.bb, keys.UNDOCK, None)
        keys.put(self.bb, keys.MANOEUVRE, None)
        keys.put(self.bb, keys.COMMAND, DriveCommand())
        return Status.SUCCESS


def create_undock(ctx: TreeContext) -> py_trees.composites.Sequence:
    """``Undock = Sequence[IsUndocking?, BackOffDock, PlanToLane, DriveToLane, Undocked]``."""
    root = py_trees.composites.Sequence("Undock", memory=False)
    root.add_children(
        [
            IsUndocking(ctx),
            BackOffDock(),
            PlanToLane(ctx),
            DriveManoeuvre(ctx, name="DriveToLane"),
            Undocked(),
        ]
    )
    return root
