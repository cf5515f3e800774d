"""Docking at a Home Base (the route's destination has a dock, :attr:`TreeContext.docks`).

1. *Staging*: drive, with the junction path driver, to a point ``STAGING_M`` in front of the dock
   on its centre line (by way of the lane just inside the square, clear of the hallway's corner)
   and turn in place to face the dock (heading ``facing + π``).
2. *Seek*: creep forward (``SEEK_SPEED_MPS``, ``FORCE_FIELD_SPEED_MPS`` inside the force field)
   steered by the omni receiver's dock character (``frame.base.dock_ir``; the dock's model is in
   docs/simulator.md). The green lobe lies on the dock's left, which is the robot's right as it
   faces the dock: seeing green only, the robot is right of the centre line and turns left
   (counter-clockwise, ω > 0) to cross back; red only, it turns right; both (on the centre
   line), it drives straight on, holding the dock's heading (by the odometry pose). A turn aims
   off the dock's heading, towards the line: by ``CROSS_RAD`` (along the dock's wall, at
   ``CROSS_SPEED_MPS``) until the robot has first been on the line in this attempt (the map
   pose may put the staging point a metre along the wall from it), by ``STEER_RAD`` after (small
   corrections); further than ``TURN_IN_PLACE_RAD`` from the aim it turns in place first.
   Nothing seen: a slow search arc towards where the map puts the dock.
3. *On the contacts* (``frame.base.home_base``): Passive (the Create charges only in Passive),
   stopped; the mission ends ``docked`` unless this dock is a charge stop (the battery subtree
   then charges and sends the robot on).

A seek that bumps (the collision recovery above has backed off first; the seek sees the bump's
time in ``keys.BUMPS``), that finds no centre line within ``SEEK_TIMEOUT_S`` of its start, or no
contact within ``SEEK_TIMEOUT_S`` of finding the line, goes back to staging for another attempt;
after ``MAX_ATTEMPTS`` the mission fails, ``could not dock``. The map pose can be a metre out
along the hallway by the time it reaches a dock (the lineage robot's wheel slip), so the seek
notes where the IR put the dock as the pose sees it (the centre line on first seeing both lobes,
the force field's edge on it) and a retry stages there. The attempt, its phase and those notes
live in ``keys.DOCKING``, so a preemption loses none of them.

Undocking is :mod:`trees.undock`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import StrEnum

import py_trees
from py_trees.blackboard import Client
from py_trees.common import Status

from mailbot.messages import DriveCommand, MapPose, OiMode, dock_beams
from mapping.planner import Action
from trees import keys
from trees.common import report_junction
from trees.context import TreeContext
from trees.intersection import DriveManoeuvre
from trees.manoeuvres import Manoeuvre
from trees.motion import limit, wrap

#: The staging point: this far in front of the dock, on its centre line.
STAGING_M = 0.8
#: The staging path enters the square on the lane, this far inside its edge.
ENTRY_INSIDE_M = 0.3
SEEK_SPEED_MPS = 0.08
FORCE_FIELD_SPEED_MPS = 0.06
#: Off the centre line (one lobe only), aim this far off the dock's heading, towards the line:
#: CROSS_RAD (along the dock's wall) until the line has been found in this attempt, STEER_RAD
#: after; crossing, at CROSS_SPEED_MPS.
CROSS_RAD = math.radians(90.0)
CROSS_SPEED_MPS = 0.12
STEER_RAD = math.radians(15.0)
STEER_GAIN = 3.0  # rad/s per rad of heading error
MAX_TURN_RADPS = 0.8
#: Further than this from the aim, turn in place rather than drive.
TURN_IN_PLACE_RAD = math.radians(20.0)
#: Nothing seen: creep this fast, turning this fast towards where the map puts the dock.
SEARCH_SPEED_MPS = 0.03
SEARCH_TURN_RADPS = 0.3
#: No centre line within this long of the seek's start, or no contact within this long of
#: finding it: a failed attempt.
SEEK_TIMEOUT_S = 25.0
#: The Home Base's force field reaches about this far (the simulator's 0.6 m, docs/simulator.md).
FORCE_FIELD_M = 0.6
MAX_ATTEMPTS = 3


class DockPhase(StrEnum):
    STAGING = "staging"
    SEEKING = "seeking"


@dataclass(frozen=True, slots=True)
class Docking:
    junction: str
    attempt: int = 1  # 1-based: the attempt under way
    phase: DockPhase = DockPhase.STAGING
    seek_started_t: float | None = None
    centred_t: float | None = None  # when both lobes were first seen in this attempt's seek
    near: bool = False  # the force field seen since, in this attempt
    #: Where the IR put the dock as the map pose sees it, (left, out) of where the map has it:
    #: the pose's offset from the centre line on first seeing both lobes, and its distance out
    #: less FORCE_FIELD_M on first seeing the force field after. Kept across attempts, so a
    #: retry stages where the dock was found rather than where the pose expected it.
    shift: tuple[float, float] = (0.0, 0.0)

    @property
    def centred(self) -> bool:
        return self.centred_t is not None


def dock_heading(ctx: TreeContext, junction: str) -> float:
    """The heading that faces the dock at ``junction`` (its facing, turned round)."""
    pose = ctx.dock(junction)
    assert pose is not None
    return wrap(pose[2] + math.pi)


def dock_frame(ctx: TreeContext, junction: str, x: float, y: float) -> tuple[float, float]:
    """(left, out) of the point (x, y) in the frame of the dock at ``junction``: to the dock's
    left of its centre line, and out from its face along the line."""
    pose = ctx.dock(junction)
    assert pose is not None
    dx, dy, facing = pose
    c, s = math.cos(facing), math.sin(facing)
    return -(x - dx) * s + (y - dy) * c, (x - dx) * c + (y - dy) * s


def from_dock_frame(ctx: TreeContext, junction: str, left: float, out: float) -> tuple[float, float]:
    pose = ctx.dock(junction)
    assert pose is not None
    dx, dy, facing = pose
    c, s = math.cos(facing), math.sin(facing)
    return dx + out * c - left * s, dy + out * s + left * c


def staging_point(
    ctx: TreeContext, junction: str, shift: tuple[float, float] = (0.0, 0.0)
) -> tuple[float, float]:
    """``STAGING_M`` out on the dock's centre line (the dock moved by ``shift``, (left, out))."""
    return from_dock_frame(ctx, junction, shift[0], STAGING_M + shift[1])


def staging_manoeuvre(
    ctx: TreeContext, junction: str, came_from: str | None = None, shift: tuple[float, float] = (0.0, 0.0)
) -> Manoeuvre:
    """The path to the staging point, facing the dock: from hallway ``came_from`` → ``junction``
    by way of its lane just inside the square; else (a retry, from near the dock) straight there."""
    points = [staging_point(ctx, junction, shift)]
    if came_from is not None:
        pa, pb = ctx.map.junctions[came_from].position, ctx.map.junctions[junction].position
        assert pa is not None and pb is not None
        edge = math.dist(pa, pb) - ctx.geometry.square_m(junction) / 2 + ENTRY_INSIDE_M
        points.insert(0, ctx.lane_point(came_from, junction, edge))
    return Manoeuvre(junction, Action.ARRIVE, tuple(points), dock_heading(ctx, junction))


def seek_command(
    code: int, heading: float, towards_dock: float, bearing_to_dock: float, *, centred: bool = True
) -> DriveCommand:
    """The seek's motion for dock character ``code`` at ``heading`` (the module's law).

    ``towards_dock`` is the heading that faces the dock (``facing + π``); ``bearing_to_dock`` the
    map direction from the robot to the dock (for the search arc); ``centred`` whether the robot
    has been on the centre line in this attempt (small corrections) or not yet (cross to it).
    """
    red, green, force_field = dock_beams(code)
    if not (red or green):
        error = wrap(bearing_to_dock - heading)
        turn = math.copysign(SEARCH_TURN_RADPS, error) if abs(error) > math.radians(1) else SEARCH_TURN_RADPS
        return DriveCommand(SEARCH_SPEED_MPS, turn)
    aim = STEER_RAD if centred else CROSS_RAD
    offset = 0.0 if red == green else (aim if green else -aim)
    error = wrap(towards_dock + offset - heading)
    turn = max(-MAX_TURN_RADPS, min(MAX_TURN_RADPS, STEER_GAIN * error))
    if abs(error) > TURN_IN_PLACE_RAD:
        return DriveCommand(0.0, turn)
    if force_field:
        return DriveCommand(FORCE_FIELD_SPEED_MPS, turn)
    return DriveCommand(SEEK_SPEED_MPS if centred or red == green else CROSS_SPEED_MPS, turn)


def _destination(bb: Client) -> str | None:
    route = keys.get(bb, keys.ROUTE)
    return route.destination if route is not None else None


# ------------------------------------------------------------------------------------- docking


class IsDockDestination(py_trees.behaviour.Behaviour):
    """Does the route end on a dock? It does where its end has a dock and the run docks there
    (``DOCK_AT_END``), or the end is a charge stop. (A dock junction the map gives no dock pose
    arrives plainly.)"""

    def __init__(self, ctx: TreeContext, name: str = "IsDockDestination?") -> None:
        super().__init__(name)
        self.ctx = ctx
        self.bb = keys.attach(self, read=(keys.ROUTE, keys.DOCK_AT_END, keys.BATTERY_STOP))

    def update(self) -> Status:
        destination = _destination(self.bb)
        if destination is None or destination not in self.ctx.docks:
            return Status.FAILURE
        docks = keys.get(self.bb, keys.DOCK_AT_END) or keys.get(self.bb, keys.BATTERY_STOP) == destination
        return Status.SUCCESS if docks else Status.FAILURE


class BeginDocking(py_trees.behaviour.Behaviour):
    """Start the docking (attempt 1, staging) once, and plan the staging path when staging."""

    def __init__(self, ctx: TreeContext, name: str = "BeginDocking") -> None:
        super().__init__(name)
        self.ctx = ctx
        self.bb = keys.attach(
            self,
            read=(keys.ROUTE, keys.LEG, keys.DOCKING, keys.MANOEUVRE),
            write=(keys.DOCKING, keys.MANOEUVRE),
        )

    def update(self) -> Status:
        junction = _destination(self.bb)
        if junction is None or junction not in self.ctx.docks:
            return Status.FAILURE
        docking = keys.get(self.bb, keys.DOCKING)
        came_from: str | None = None
        if docking is None or docking.junction != junction:
            docking = Docking(junction)
            keys.put(self.bb, keys.DOCKING, docking)
            leg = keys.leg_ahead(self.bb)
            came_from = leg.previous if leg is not None else None
        manoeuvre = keys.get(self.bb, keys.MANOEUVRE)
        if docking.phase is DockPhase.STAGING and (manoeuvre is None or manoeuvre.junction != junction):
            keys.put(self.bb, keys.MANOEUVRE, staging_manoeuvre(self.ctx, junction, came_from))
        self.feedback_message = f"attempt {docking.attempt}, {docking.phase}"
        return Status.SUCCESS


class IsStaging(py_trees.behaviour.Behaviour):
    def __init__(self, name: str = "IsStaging?") -> None:
        super().__init__(name)
        self.bb = keys.attach(self, read=(keys.DOCKING,))

    def update(self) -> Status:
        docking = keys.get(self.bb, keys.DOCKING)
        return (
            Status.SUCCESS if docking is not None and docking.phase is DockPhase.STAGING else Status.FAILURE
        )


class StagingReached(py_trees.behaviour.Behaviour):
    """At the staging point facing the dock: begin the seek (its clock starts now)."""

    def __init__(self, name: str = "StagingReached") -> None:
        super().__init__(name)
        self.bb = keys.attach(
            self, read=(keys.DOCKING, keys.NOW), write=(keys.DOCKING, keys.MANOEUVRE, keys.COMMAND)
        )

    def update(self) -> Status:
        docking = keys.get(self.bb, keys.DOCKING)
        if docking is None:
            return Status.FAILURE
        now = keys.get(self.bb, keys.NOW, 0.0)
        keys.put(self.bb, keys.DOCKING, replace(docking, phase=DockPhase.SEEKING, seek_started_t=now))
        keys.put(self.bb, keys.MANOEUVRE, None)
        keys.put(self.bb, keys.COMMAND, DriveCommand())
        return Status.SUCCESS


class IsOnDock(py_trees.behaviour.Behaviour):
    """On a dock's charging contacts (packet 34 bit 1)?"""

    def __init__(self, name: str = "IsOnDock?") -> None:
        super().__init__(name)
        self.bb = keys.attach(self, read=(keys.FRAME,))

    def update(self) -> Status:
        frame = keys.get(self.bb, keys.FRAME, None)
        return Status.SUCCESS if frame is not None and frame.base.home_base else Status.FAILURE


class Docked(py_trees.behaviour.Behaviour):
    """On the contacts: Passive to charge, stopped; the mission ends ``docked`` unless the dock is
    a charge stop on the way."""

    def __init__(self, name: str = "Docked") -> None:
        super().__init__(name)
        self.bb = keys.attach(
            self,
            read=(keys.ROUTE, keys.DOCKING, keys.BATTERY_STOP, keys.JUNCTIONS),
            write=(keys.MODE, keys.COMMAND, keys.DOCKING, keys.MANOEUVRE, keys.OUTCOME, keys.JUNCTIONS),
        )

    def update(self) -> Status:
        docking = keys.get(self.bb, keys.DOCKING)
        junction = docking.junction if docking is not None else _destination(self.bb)
        keys.put(self.bb, keys.MODE, OiMode.PASSIVE)
        keys.put(self.bb, keys.COMMAND, DriveCommand())
        keys.put(self.bb, keys.DOCKING, None)
        keys.put(self.bb, keys.MANOEUVRE, None)
        charge_stop = junction is not None and keys.get(self.bb, keys.BATTERY_STOP) == junction
        if not charge_stop:  # (a charge stop is reported by the battery's Charge, once charged)
            report_junction(self.bb, junction, "arrive")
            keys.put(self.bb, keys.OUTCOME, keys.Outcome(True, keys.OutcomeReason.DOCKED))
        self.feedback_message = f"docked at {junction}" + (" to charge" if charge_stop else "")
        return Status.SUCCESS


class SeekDock(py_trees.behaviour.Behaviour):
    """Creep onto the dock by its IR; back to staging after a bump or a timeout (a retry)."""

    def __init__(self, ctx: TreeContext, name: str = "SeekDock") -> None:
        super().__init__(name)
        self.ctx = ctx
        self.bb = keys.attach(
            self,
            read=(keys.FRAME, keys.POSE, keys.NOW, keys.BUMPS, keys.DOCKING, keys.MAX_SPEED),
            write=(keys.COMMAND, keys.DOCKING, keys.MANOEUVRE, keys.OUTCOME),
        )

    def update(self) -> Status:
        docking = keys.get(self.bb, keys.DOCKING)
        frame = keys.get(self.bb, keys.FRAME, None)
        pose = keys.get(self.bb, keys.POSE, None)
        if docking is None or docking.phase is not DockPhase.SEEKING or frame is None or pose is None:
            return Status.FAILURE
        now = keys.get(self.bb, keys.NOW, 0.0)
        started = docking.seek_started_t if docking.seek_started_t is not None else now
        bumped = any(t >= started for t in keys.get(self.bb, keys.BUMPS))
        if bumped:
            return self._retry(docking, "bumped")
        if now - (docking.centred_t if docking.centred_t is not None else started) > SEEK_TIMEOUT_S:
            return self._retry(docking, "no contact" if docking.centred else "no centre line")
        docking = self._landmarks(docking, frame.base.dock_ir, pose, now)
        x, y = from_dock_frame(self.ctx, docking.junction, *docking.shift)
        command = seek_command(
            frame.base.dock_ir,
            pose.heading,
            dock_heading(self.ctx, docking.junction),
            math.atan2(y - pose.y, x - pose.x),
            centred=docking.centred,
        )
        keys.put(self.bb, keys.COMMAND, limit(command, keys.get(self.bb, keys.MAX_SPEED), self.ctx.robot))
        self.feedback_message = f"attempt {docking.attempt}: dock IR {frame.base.dock_ir}"
        return Status.RUNNING

    def _landmarks(self, docking: Docking, code: int, pose: MapPose, now: float) -> Docking:
        """Note where the pose is on first finding the centre line, and the force field on it."""
        red, green, force_field = dock_beams(code)
        left, out = dock_frame(self.ctx, docking.junction, pose.x, pose.y)
        if red and green and not docking.centred:
            # Already in the force field: its edge was crossed off the line, no landmark there.
            docking = replace(docking, centred_t=now, near=force_field, shift=(left, docking.shift[1]))
        elif docking.centred and force_field and not docking.near:
            docking = replace(docking, near=True, shift=(docking.shift[0], out - FORCE_FIELD_M))
        else:
            return docking
        keys.put(self.bb, keys.DOCKING, docking)
        return docking

    def _retry(self, docking: Docking, why: str) -> Status:
        keys.put(self.bb, keys.COMMAND, DriveCommand())
        if docking.attempt >= MAX_ATTEMPTS:
            keys.put(self.bb, keys.DOCKING, None)
            keys.put(self.bb, keys.MANOEUVRE, None)
            keys.put(self.bb, keys.OUTCOME, keys.Outcome(False, keys.OutcomeReason.COULD_NOT_DOCK))
            self.feedback_message = f"could not dock in {docking.attempt} attempts ({why})"
            # Still, this tick (not FAILURE: the delivery would fall through to wall follow); from
            # the next, the delivery's MissionOver holds the robot.
            return Status.RUNNING
        keys.put(self.bb, keys.DOCKING, Docking(docking.junction, docking.attempt + 1, shift=docking.shift))
        keys.put(self.bb, keys.MANOEUVRE, staging_manoeuvre(self.ctx, docking.junction, shift=docking.shift))
        self.feedback_message = f"attempt {docking.attempt} failed ({why}): back to staging"
        return Status.RUNNING


def create_docking(ctx: TreeContext) -> py_trees.composites.Sequence:
    """``Docking = Sequence[BeginDocking, Selector[OnDock, Staging, SeekDock]]`` (no memory: the
    phase is on the blackboard)."""
    root = py_trees.composites.Sequence("Docking", memory=False)
    phase = py_trees.composites.Selector("DockPhase", memory=False)
    on_dock = py_trees.composites.Sequence("OnDock", memory=False)
    on_dock.add_children([IsOnDock(), Docked()])
    staging = py_trees.composites.Sequence("Staging", memory=False)
    staging.add_children([IsStaging(), DriveManoeuvre(ctx, name="DriveToStaging"), StagingReached()])
    phase.add_children([on_dock, staging, SeekDock(ctx)])
    root.add_children([BeginDocking(ctx), phase])
    return root
