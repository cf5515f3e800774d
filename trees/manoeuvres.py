"""Paths through junctions, from the map: where to turn, by how much, and where to hand back.

A robot following the right wall runs in a *lane* a fixed distance from that wall. Every
junction action is a short polyline from the entry lane to the exit lane, driven point to point
with turns in place between segments, by the odometry pose: so left turns and u-turns cross open
floor without needing to see a wall, which is where the lineage's robots failed.

* right / left: to where the entry lane meets the exit lane set in by ``TURN_MARGIN_M`` (earlier
  along the entry where that point is too near a wall: a hairpin's), turn, drive out of the
  junction (wall follow brings the robot back to the lane);
* straight: across to the exit lane beyond the junction;
* u-turn: into the junction, turn left, cross to the opposite lane, turn left again;
* arrive: to the lane point level with the junction's centre, or short of a robot on its dock.

In a fleet (``TreeContext.fleet``) a dock may hold a robot, and the entry lane along a dock's
side of the square passes it 0.04 m away or through it: there the points on the entry lane move
left of it, as little as clears the docked robot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from shapely.geometry import LineString, Point

from mapping.geometry import on_dock
from mapping.planner import Action, Leg
from trees.context import TreeContext

#: The exit point lies this far beyond the junction's square, inside the exit hallway.
EXIT_MARGIN_M = 0.6
#: A turn leaves on a line this much further from the exit's right wall than the lane (never past
#: the centreline). Where along the entry a turn is taken is the pose's along error, a few tenths
#: of a metre after a long hallway, and it becomes the robot's offset across the exit. On the lane,
#: 0.15 m of a late turn put the robot on the corner where a narrower hallway meets the square
#: (Nicol), and with the turn set 0.25 m in, 0.47 m still did. On the centreline the exit's walls
#: are furthest either way, but the robot then needs metres to find the right wall again, which
#: a short exit hallway does not leave before the next approach.
TURN_MARGIN_M = 0.4
#: A turn's corner leaves the body at least this clear of the walls. Where the entry lane meets
#: the exit line beyond them (a hairpin, or an entry lane that runs into the side of a square set
#: at an angle, as at Azrieli/Tory), the turn is taken this far clear, earlier along the lane.
CORNER_CLEARANCE_M = 0.1
#: The entry lane is searched back from the corner in steps of this.
CORNER_STEP_M = 0.05
#: An arrival at a station with a dock (a delivery that does not dock) stops this far short of a
#: robot sitting on the dock, body to body, and a fleet's manoeuvres pass this far from one.
#: In a fleet the docks hold idle robots, and on carleton the point level with the centre was
#: 0.04 m from one (UC from Steacie, Canal from Nicol) or inside it (Mackenzie/Minto from Nicol);
#: nine manoeuvres along those entry lanes passed as near, or through one.
DOCKED_ROBOT_GAP_M = 0.3


@dataclass(frozen=True, slots=True)
class Manoeuvre:
    junction: str
    action: Action
    points: tuple[tuple[float, float], ...]
    final_heading: float
    index: int = 0  # the point being driven to
    turning: bool = True  # turning in place towards it (else driving)

    @property
    def done(self) -> bool:
        return self.index >= len(self.points)

    def advanced(self) -> Manoeuvre:
        return replace(self, index=self.index + 1, turning=True)


def _unit(a: tuple[float, float], b: tuple[float, float]) -> np.ndarray:
    v = np.array(b, dtype=float) - np.array(a, dtype=float)
    unit: np.ndarray = v / np.linalg.norm(v)
    return unit


def _right(u: np.ndarray) -> np.ndarray:
    return np.array([u[1], -u[0]])


def _intersect(p: np.ndarray, u: np.ndarray, q: np.ndarray, v: np.ndarray) -> np.ndarray | None:
    m = np.column_stack([u, -v])
    if abs(np.linalg.det(m)) < math.sin(math.radians(20)):
        return None
    t = np.linalg.solve(m, q - p)
    point: np.ndarray = p + u * t[0]
    return point


def plan(ctx: TreeContext, leg: Leg) -> Manoeuvre:
    """The path through the junction ``leg`` leads to, for the robot in its lane
    (``ctx.lane_offset_m`` from the right wall), coming from ``leg.previous`` and going on to
    ``leg.following``."""
    tmap, geometry, lane_offset_m = ctx.map, ctx.geometry, ctx.lane_offset_m
    previous, junction, following, action = leg.previous, leg.junction, leg.following, leg.action
    centre = np.array(tmap.junctions[junction].position)
    prev_pos = tmap.junctions[previous].position
    assert prev_pos is not None
    u_in = _unit(prev_pos, tuple(centre))
    w_in = geometry.width(previous, junction)
    lane_in = centre + _right(u_in) * (w_in / 2 - lane_offset_m)
    half = geometry.square_m(junction) / 2
    if action is Action.ARRIVE or following is None:
        arrival = _short_of_the_dock(ctx, junction, lane_in, u_in)
        return Manoeuvre(junction, Action.ARRIVE, (tuple(arrival),), math.atan2(u_in[1], u_in[0]))
    if action is Action.U_TURN:
        across = w_in - 2 * lane_offset_m
        into = max(half - lane_offset_m - 0.25, 0.0)
        turn_at = lane_in + u_in * into
        back = turn_at - _right(u_in) * across
        u_out = -u_in
        points = _set_back(ctx, np.array([turn_at, back, back + u_out * 0.3]), u_in, into + half)
        on_lane = 1  # where it turns to cross
    else:
        next_pos = tmap.junctions[following].position
        assert next_pos is not None
        u_out = _unit(tuple(centre), next_pos)
        w_out = geometry.width(junction, following)
        lane_out = centre + _right(u_out) * (w_out / 2 - lane_offset_m)
        if _intersect(lane_in, u_in, lane_out, u_out) is None:
            # Straight on, or nearly: shift to the exit lane inside the square (the lanes are
            # offset where the widths differ), then out along it, clear of the narrower hallway's
            # corner.
            shift = min(0.3, half / 2)
            exit_point = lane_out + u_out * (half + EXIT_MARGIN_M)
            points = np.array([lane_in - u_in * shift, lane_out + u_out * shift, exit_point])
            on_lane = 2  # both inside the square
        else:
            # Any bend (a "straight" through a junction whose hallways meet at an angle too): turn
            # where the entry lane meets the exit line, the exit lane set in by the turn margin.
            line_out = lane_out - _right(u_out) * min(TURN_MARGIN_M, max(w_out / 2 - lane_offset_m, 0.0))
            corner = _intersect(lane_in, u_in, line_out, u_out)
            assert corner is not None  # the same directions as the lanes'
            along = float(np.dot(corner - lane_in, u_in))
            corner = _set_back(ctx, corner[None, :], u_in, along + half)[0]
            points = np.array([corner, line_out + u_out * (half + EXIT_MARGIN_M)])
            on_lane = 1  # the corner
    if ctx.fleet:
        start = lane_in - u_in * (half + ctx.approach_m)
        points = _past_the_dock(
            ctx,
            junction,
            start=start,
            points=points,
            on_lane=on_lane,
            u_in=u_in,
            most_m=w_in / 2 - lane_offset_m,
        )
    return Manoeuvre(junction, action, tuple(map(tuple, points)), math.atan2(u_out[1], u_out[0]))


def _set_back(ctx: TreeContext, points: np.ndarray, u_in: np.ndarray, most_m: float) -> np.ndarray:
    """``points``, or all of them moved back along the entry (``u_in``) by the least multiple of
    ``CORNER_STEP_M`` (``most_m`` at the most) that leaves the body ``CORNER_CLEARANCE_M`` clear
    of the walls at each."""
    back = np.arange(0.0, max(most_m, 0.0) + CORNER_STEP_M, CORNER_STEP_M)
    shifted = points[None, :, :] - back[:, None, None] * u_in
    clearance = ctx.geometry.free_clearances(shifted.reshape(-1, 2)).reshape(len(back), len(points))
    clear = np.all(clearance >= ctx.body_radius_m + CORNER_CLEARANCE_M, axis=1)
    if clear[0] or not clear.any():
        return points
    moved: np.ndarray = shifted[int(np.argmax(clear))]
    return moved


def _past_the_dock(
    ctx: TreeContext,
    junction: str,
    *,
    start: np.ndarray,
    points: np.ndarray,
    on_lane: int,
    u_in: np.ndarray,
    most_m: float,
) -> np.ndarray:
    """``points``, or the first ``on_lane`` of them (those on the entry lane inside the square)
    moved left of it by the least multiple of ``CORNER_STEP_M`` (``most_m`` at the most: the
    centreline) that leaves ``DOCKED_ROBOT_GAP_M`` between the body and a robot on ``junction``'s
    dock, all the way from where the manoeuvre starts (``start``); failing that (a u-turn headed
    for the dock), all of them moved back along the entry by the least such multiple. The body is
    kept ``CORNER_CLEARANCE_M`` clear of the walls at each point moved."""
    dock = ctx.dock(junction)
    if dock is None:
        return points
    docked = Point(on_dock(dock)[:2])
    reach = 2 * ctx.body_radius_m + DOCKED_ROBOT_GAP_M
    left = -_right(u_in)
    half = ctx.geometry.square_m(junction) / 2

    def clear(moved: np.ndarray) -> bool:
        return bool(LineString([start, *moved]).distance(docked) >= reach)

    for step in np.arange(0.0, max(most_m, 0.0) + CORNER_STEP_M, CORNER_STEP_M):
        moved = points.copy()
        moved[:on_lane] += left * step
        if clear(moved):
            return moved if _off_the_walls(ctx, moved[:on_lane]) else points
    # Headed for the dock (a u-turn into the square from the side facing it): turn earlier.
    for step in np.arange(CORNER_STEP_M, half + CORNER_STEP_M, CORNER_STEP_M):
        moved = points - u_in * step
        if clear(moved):
            return moved if _off_the_walls(ctx, moved) else points
    return points


def _off_the_walls(ctx: TreeContext, points: np.ndarray) -> bool:
    return bool((ctx.geometry.free_clearances(points) >= ctx.body_radius_m + CORNER_CLEARANCE_M).all())


def _short_of_the_dock(ctx: TreeContext, junction: str, point: np.ndarray, u_in: np.ndarray) -> np.ndarray:
    """``point``, or the nearest point behind it along the entry (``u_in``) that leaves
    ``DOCKED_ROBOT_GAP_M`` between the body and a robot on ``junction``'s dock."""
    dock = ctx.dock(junction)
    if dock is None:
        return point
    docked = np.array(on_dock(dock)[:2])
    reach = 2 * ctx.body_radius_m + DOCKED_ROBOT_GAP_M
    v = point - docked
    gap2 = float(np.dot(v, v)) - reach * reach
    if gap2 >= 0.0:
        return point
    along = float(np.dot(v, u_in))
    back = along + math.sqrt(along * along - gap2)  # the positive root of |v − s·u| = reach
    moved: np.ndarray = point - back * u_in
    return moved
