"""Wall follow: keep the right wall at the setpoint, as fast as the situation allows.

On the wall estimate while the wall is seen; when it is not (a doorway, a wide junction, a
start away from the wall), on the map pose: the same law steers towards the lane a wall's
setpoint in from the map's right wall, which is the search pattern that finds it again.
Speed: the configured cruise on a clean straight wall; slower near a junction, when the estimate
is uncertain, and for light-bumper returns ahead (people, carts), stopping for close ones.
"""

from __future__ import annotations

import math

import py_trees
from py_trees.common import Status

from mailbot.messages import DriveCommand, MapPose, PerceptionState, WallEstimate
from trees import keys
from trees.context import TreeContext
from trees.motion import limit, wall_follow, wrap

#: The estimate's distance 1σ above which speed is cut in proportion.
CONFIDENT_STD_M = 0.01
#: An estimate whose angle is less certain than this steers by the map pose's angle instead
#: (started from clipped readings, the filter knows how close the wall is but not its angle).
CONFIDENT_ANGLE_STD_RAD = math.radians(3.0)
#: Steering on the map pose, the distance error counts for at most this much: from a hallway's
#: centreline (where turns leave a junction) the law would otherwise head for the wall at up to
#: 80°, too steep for the IR to find it before the bumper does. With the default gains the robot
#: closes at about 14°.
SEARCH_MAX_ERROR_M = 0.2


class IsWallVisible(py_trees.behaviour.Behaviour):
    """Does the wall estimate say the right wall is there?"""

    def __init__(self, name: str = "IsWallVisible?") -> None:
        super().__init__(name)
        self.bb = keys.attach(self, read=(keys.PERCEPTION,))

    def update(self) -> Status:
        state = keys.get(self.bb, keys.PERCEPTION, None)
        return Status.SUCCESS if state is not None and state.wall.visible else Status.FAILURE


class FollowWall(py_trees.behaviour.Behaviour):
    """The curvature law on the wall estimate (``on_map=False``) or on the map pose."""

    def __init__(self, ctx: TreeContext, *, on_map: bool, name: str | None = None) -> None:
        super().__init__(name or ("FollowLane" if on_map else "FollowWall"))
        self.ctx = ctx
        self.on_map = on_map
        self.bb = keys.attach(self, read=(keys.PERCEPTION, keys.POSE, keys.MAX_SPEED), write=(keys.COMMAND,))

    def update(self) -> Status:
        state = keys.get(self.bb, keys.PERCEPTION, None)
        pose = keys.get(self.bb, keys.POSE, None)
        if state is None or pose is None:
            keys.put(self.bb, keys.COMMAND, DriveCommand())
            return Status.RUNNING
        cruise = keys.get(self.bb, keys.MAX_SPEED)
        speed = _speed(self.ctx, state, pose, cruise)
        if self.on_map or not state.wall.visible:
            distance, angle = lane_error(self.ctx, pose)
            setpoint = self.ctx.gains.setpoint_m
            distance = setpoint + max(-SEARCH_MAX_ERROR_M, min(SEARCH_MAX_ERROR_M, distance - setpoint))
        else:
            distance, angle = state.wall.distance_m, state.wall.angle_rad
            if not angle_trusted(state.wall):
                angle = lane_error(self.ctx, pose)[1]
        command = wall_follow(distance, angle, max(speed, 0.0), self.ctx.gains)
        if speed <= 0.0:
            command = DriveCommand()
        keys.put(self.bb, keys.COMMAND, limit(command, cruise, self.ctx.robot))
        self.feedback_message = f"d={distance:.3f} a={math.degrees(angle):.1f}° v={speed:.2f}"
        return Status.RUNNING


def _speed(ctx: TreeContext, state: PerceptionState, pose: MapPose, cruise: float) -> float:
    """Cruise, slower near a junction and on an unsure wall (what is ahead is ``trees.clearance``'s)."""
    speed = cruise
    if pose.hallway is not None:
        to_square = pose.length_m - pose.along_m - ctx.geometry.square_m(pose.hallway[1]) / 2
        if to_square < ctx.slow_zone_m:
            speed = min(speed, max(ctx.junction_speed_mps, cruise * max(to_square, 0.0) / ctx.slow_zone_m))
    return confident_speed(state.wall, speed)


def angle_trusted(wall: WallEstimate) -> bool:
    """Is the estimate's angle good enough to steer by (see ``CONFIDENT_ANGLE_STD_RAD``)?"""
    return wall.angle_std_rad <= CONFIDENT_ANGLE_STD_RAD


def confident_speed(wall: WallEstimate, speed: float) -> float:
    """``speed``, cut in proportion while a seen wall's distance 1σ exceeds ``CONFIDENT_STD_M``."""
    if wall.visible and wall.distance_std_m > CONFIDENT_STD_M:
        return speed * max(0.4, CONFIDENT_STD_M / wall.distance_std_m)
    return speed


def lane_error(ctx: TreeContext, pose: MapPose) -> tuple[float, float]:
    """The wall distance and angle the map pose implies, for steering where no wall is seen."""
    if pose.hallway is None:
        return ctx.gains.setpoint_m, 0.0
    a, b = pose.hallway
    pa, pb = ctx.map.junctions[a].position, ctx.map.junctions[b].position
    assert pa is not None and pb is not None
    ux, uy = pb[0] - pa[0], pb[1] - pa[1]
    norm = math.hypot(ux, uy)
    ux, uy = ux / norm, uy / norm
    offset = (pose.x - pa[0]) * uy - (pose.y - pa[1]) * ux  # to the right of the centreline
    distance = ctx.geometry.width(a, b) / 2 - offset - ctx.body_radius_m
    angle = wrap(math.atan2(uy, ux) - pose.heading)
    return distance, angle


def create_wall_follow(ctx: TreeContext) -> py_trees.composites.Selector:
    """Follow the seen wall; else steer on the map to where the wall should be."""
    root = py_trees.composites.Selector("WallFollow", memory=False)
    seen = py_trees.composites.Sequence("OnTheWall", memory=False)
    seen.add_children([IsWallVisible(), FollowWall(ctx, on_map=False)])
    root.add_children([seen, FollowWall(ctx, on_map=True, name="SearchWall")])
    return root
