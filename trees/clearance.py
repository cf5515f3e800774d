"""Keep clear: hold every forward motion the delivery asks for to what can stop short of a return.

The light bumper's six channels (perception turns their signals into gaps, ``light_m``) are
weighed by where the robot is going: the command's curvature gives the arc the body will sweep,
and each return is placed against that arc.

* On the arc (within ``side_margin_m`` of the swept body): the speed is the most that can still
  stop ``stop_gap_m`` short of it, braking at ``brake_mps2`` after ``latency_s``. So speed falls
  smoothly as the return nears, and is zero inside the stopping distance plus the gap.
* Beside the arc (within ``beside_m``): the speed is held to ``passing_speed_mps`` at the swept
  edge, rising to cruise at ``beside_m``: people beside the path can step into it.
* A return the map explains (it lies on a wall of the map, seen from the map pose) is a wall,
  not something in the way: the robot's paths keep off the walls already, and the bumper is the
  last line. Homing onto a dock, returns as far as the dock (where the IR put it) are the dock;
  anything nearer still counts, until the dock's own beams say the robot is on its centre line
  inside its force field (0.6 m): there, what is ahead is the dock, whatever the pose says.

Turning in place sweeps nothing new (the Create is round), and the bumper looks only forward,
so a command that does not drive forward passes unchanged. :class:`KeepClear` decorates the
delivery, so the wall follower, every junction manoeuvre, the undock and the docking approaches
obey the same rule; it also keeps ``BLOCKED``: since when a return has held the robot stopped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import py_trees
from py_trees.common import Status

from mailbot import light_bumper
from mailbot.config import ClearanceConfig
from mailbot.messages import DriveCommand, MapPose, dock_beams
from mapping.segments import NearWalls
from trees import keys
from trees.context import TreeContext
from trees.docking import DockPhase, from_dock_frame

#: A return this close to a wall of the map, placed from the map pose, is that wall (the pose's
#: few centimetres of error, and the signal curve's).
WALL_MATCH_M = 0.1
#: Homing onto a dock, a return within this of the dock's distance (or beyond) is the dock.
DOCK_MATCH_M = 0.1
#: Curvatures below this are driven as straight lines.
STRAIGHT_CURVATURE = 1e-3
#: A speed limit below this is a stop: the last millimetres to the gap are not crept.
CREEP_MPS = 0.03


@dataclass(frozen=True, slots=True)
class Blocked:
    """A return has held the robot stopped since ``since_t``; ``sung``: "excuse me" was played;
    ``no_way_round``: a replan found no other way, so the robot waits on."""

    since_t: float
    sung: bool = False
    no_way_round: bool = False


@dataclass(frozen=True, slots=True)
class Placed:
    """A return placed against the path: how far the body travels before it reaches it
    (``free_m``, on the path) and how far beside the swept body it is (``beside_m``, < 0 on it)."""

    free_m: float
    beside_m: float


def place(gap_m: float, channel_rad: float, curvature: float, radius_m: float) -> Placed | None:
    """Where a return ``gap_m`` beyond the bumper on the channel at ``channel_rad`` lies against
    the arc of ``curvature`` (1/m, counter-clockwise positive) the centre drives; None when it is
    behind (more than half a turn round the arc)."""
    rho = radius_m + gap_m
    px, py = rho * math.cos(channel_rad), rho * math.sin(channel_rad)
    if abs(curvature) < STRAIGHT_CURVATURE:
        along, lateral = px, abs(py)
    else:
        r = 1.0 / curvature  # the turning centre is at (0, r)
        lateral = abs(math.hypot(px, py - r) - abs(r))
        robot_angle = math.atan2(-r, 0.0)
        point_angle = math.atan2(py - r, px)
        swept = (point_angle - robot_angle) if curvature > 0 else (robot_angle - point_angle)
        swept %= 2 * math.pi
        if swept > math.pi:
            return None
        along = abs(r) * swept
    front = math.sqrt(radius_m**2 - lateral**2) if lateral < radius_m else 0.0
    return Placed(along - front, lateral - radius_m)


def stopping_speed(free_m: float, params: ClearanceConfig) -> float:
    """The most speed that still stops ``params.stop_gap_m`` short of something ``free_m`` ahead:
    v·latency + v²/(2·brake) = free − gap."""
    room = free_m - params.stop_gap_m
    if room <= 0:
        return 0.0
    a, lag = params.brake_mps2, params.latency_s
    return a * (-lag + math.sqrt(lag * lag + 2 * room / a))


def off_the_map(
    light_m: tuple[float | None, ...], pose: MapPose, walls: NearWalls, radius_m: float
) -> tuple[float | None, ...]:
    """``light_m`` less the returns the map explains: each placed from ``pose`` in the map frame,
    dropped when it lies within ``WALL_MATCH_M`` of a wall."""
    out: list[float | None] = []
    for gap, channel in zip(light_m, light_bumper.CHANNEL_ANGLES_RAD, strict=True):
        kept = gap
        if gap is not None:
            rho, bearing = radius_m + gap, pose.heading + channel
            x, y = pose.x + rho * math.cos(bearing), pose.y + rho * math.sin(bearing)
            if walls.nearest(x, y, around=(pose.x, pose.y))[0] <= WALL_MATCH_M:
                kept = None
        out.append(kept)
    return tuple(out)


def speed_limit(
    light_m: tuple[float | None, ...],
    curvature: float,
    cruise: float,
    params: ClearanceConfig,
    radius_m: float,
    *,
    known_beyond_m: float = math.inf,
) -> float:
    """The speed the returns allow on the arc of ``curvature``: ``cruise`` when none is near.
    Returns at ``known_beyond_m`` or further are a known surface (the dock being homed on)."""
    limit = cruise
    for gap, channel in zip(light_m, light_bumper.CHANNEL_ANGLES_RAD, strict=True):
        if gap is None or gap >= known_beyond_m:
            continue
        placed = place(gap, channel, curvature, radius_m)
        if placed is None:
            continue
        if placed.beside_m < params.side_margin_m:
            limit = min(limit, stopping_speed(placed.free_m, params))
        elif placed.beside_m < params.side_margin_m + params.beside_m:
            share = (placed.beside_m - params.side_margin_m) / params.beside_m
            passing = min(params.passing_speed_mps, cruise)
            limit = min(limit, passing + (cruise - passing) * share)
    return max(limit, 0.0)


def keep_clear(
    command: DriveCommand,
    light_m: tuple[float | None, ...],
    params: ClearanceConfig,
    radius_m: float,
    *,
    known_beyond_m: float = math.inf,
) -> DriveCommand:
    """``command`` slowed along its own arc to :func:`speed_limit` (turn rate scaled with the
    speed, so the path is the same); unchanged when it does not drive forward."""
    v = command.linear_mps
    if v <= 0.0:
        return command
    curvature = command.angular_radps / v
    limit = speed_limit(light_m, curvature, v, params, radius_m, known_beyond_m=known_beyond_m)
    if limit >= v:
        return command
    if limit < CREEP_MPS:
        return DriveCommand()
    return DriveCommand(limit, command.angular_radps * limit / v)


class KeepClear(py_trees.decorators.Decorator):
    """Tick the child, then hold the command it wrote to :func:`keep_clear`; keep ``BLOCKED``."""

    def __init__(self, child: py_trees.behaviour.Behaviour, ctx: TreeContext) -> None:
        super().__init__(name="KeepClear", child=child)
        self.ctx = ctx
        self.bb = keys.attach(
            self,
            read=(keys.PERCEPTION, keys.NOW, keys.POSE, keys.DOCKING, keys.FRAME),
            write=(keys.COMMAND, keys.BLOCKED),
        )

    def update(self) -> Status:
        state = keys.get(self.bb, keys.PERCEPTION, None)
        pose = keys.get(self.bb, keys.POSE, None)
        wanted = keys.get(self.bb, keys.COMMAND)
        command = wanted
        # Only forward motion is held (keep_clear passes the rest unchanged): no returns to place
        # in a tick that turns in place, reverses or stands.
        if wanted.linear_mps > 0.0 and state is not None and pose is not None:
            radius = self.ctx.body_radius_m
            seen = off_the_map(state.light_m, pose, self.ctx.walls, radius)
            command = keep_clear(
                wanted, seen, self.ctx.clearance, radius, known_beyond_m=self._dock_gap() - DOCK_MATCH_M
            )
        keys.put(self.bb, keys.COMMAND, command)
        if wanted.linear_mps > 0.0 and command.linear_mps <= 0.0:
            if keys.get(self.bb, keys.BLOCKED) is None:
                keys.put(self.bb, keys.BLOCKED, Blocked(keys.get(self.bb, keys.NOW, 0.0)))
            self.feedback_message = "stopped: something in the way"
            return self.decorated.status
        # Moving again, or not asking to: whatever held the robot is no longer holding it.
        if keys.get(self.bb, keys.BLOCKED) is not None:
            keys.put(self.bb, keys.BLOCKED, None)
        slowed = command.linear_mps < wanted.linear_mps
        self.feedback_message = f"slowed to {command.linear_mps:.2f} m/s" if slowed else ""
        return self.decorated.status

    def _dock_gap(self) -> float:
        """Homing onto a dock: the gap from the bumper to the dock, where the IR put it; none on
        its centre line inside its force field (the pose can be a third of a metre out by then,
        where beacons were lost to people; the dock's beams are not)."""
        docking = keys.get(self.bb, keys.DOCKING)
        pose = keys.get(self.bb, keys.POSE, None)
        if docking is None or docking.phase is not DockPhase.SEEKING or pose is None:
            return math.inf
        frame = keys.get(self.bb, keys.FRAME, None)
        red, green, force_field = dock_beams(frame.base.dock_ir if frame is not None else 0)
        if red and green and force_field:
            return 0.0
        x, y = from_dock_frame(self.ctx, docking.junction, *docking.shift)
        return math.hypot(x - pose.x, y - pose.y) - self.ctx.body_radius_m
