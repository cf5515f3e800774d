"""Paths through junctions keep the robot's body off the walls, on every map we ship."""

from __future__ import annotations

import math
from itertools import pairwise

import numpy as np
import pytest
from shapely.geometry import LineString, Point

from mapping.geometry import build_geometry, dock_start
from mapping.model import Junction, Side, TunnelMap
from mapping.planner import Action, Leg, route_along
from mapping.store import bundled_maps, load
from trees.context import TreeContext
from trees.manoeuvres import CORNER_CLEARANCE_M, DOCKED_ROBOT_GAP_M, plan


def _every_leg(tmap: TunnelMap) -> list[Leg]:
    legs = []
    for junction in tmap.junctions:
        neighbours = sorted(tmap.graph.neighbors(junction))
        for previous in neighbours:
            for following in neighbours:
                step = route_along(tmap, (previous, junction, following)).steps[0]
                legs.append(Leg(previous, junction, following, step.action))
    return legs


@pytest.mark.parametrize("fleet", [False, True])
@pytest.mark.parametrize("name", bundled_maps())
def test_every_manoeuvre_leaves_the_body_clear_of_the_walls(name: str, fleet: bool) -> None:
    """Each point is in the tunnels with the body ``CORNER_CLEARANCE_M`` clear, and each segment
    between points keeps the body off the walls. At Azrieli/Tory the left from TunnelJunction into
    Library (a hairpin) once turned at a corner 0.4 m beyond the square's side, and a u-turn at
    Loeb crossed to a point 0.07 m from a wall: both drove the robot into the wall."""
    tmap = load(name).map
    ctx = TreeContext(tmap, build_geometry(tmap), fleet=fleet)
    radius = ctx.body_radius_m
    for leg in _every_leg(tmap):
        if leg.action is Action.ARRIVE:
            continue
        points = np.array(plan(ctx, leg).points)
        clearance = ctx.geometry.free_clearances(points)
        assert (clearance >= radius + CORNER_CLEARANCE_M - 1e-9).all(), (leg, points, clearance)
        for a, b in pairwise(points):
            segment = LineString([a, b])
            assert ctx.geometry.free_space.contains(segment), (leg, a, b)
            assert ctx.geometry.walls.distance(segment) >= radius, (leg, a, b)


def test_a_hairpin_left_turns_on_the_entry_lane_inside_the_square() -> None:
    """Entering eastwards and leaving at 150° to the left: the lanes meet 2.9 m past the centre,
    beyond the 2 m square's far side. The turn is taken on the entry lane (y = −0.68) where the
    body is still 0.1 m clear of the far wall."""
    tmap = TunnelMap()
    far = (10 * math.cos(math.radians(150)), 10 * math.sin(math.radians(150)))
    for name, position in (("W", (-10.0, 0.0)), ("J", (0.0, 0.0)), ("N", far)):
        tmap.add_junction(Junction(name, position=position))
    tmap.link("J", Side.W, "W", width_m=2.0)
    tmap.link("J", Side.N, "N", width_m=2.0)
    ctx = TreeContext(tmap, build_geometry(tmap))
    step = route_along(tmap, ("W", "J", "N")).steps[0]
    assert step.action is Action.LEFT
    corner, exit_point = plan(ctx, Leg("W", "J", "N", step.action)).points
    assert corner[1] == pytest.approx(-0.68, abs=1e-9)
    clearance = ctx.geometry.free_clearances(np.array([corner]))[0]
    assert ctx.body_radius_m + CORNER_CLEARANCE_M <= clearance < ctx.body_radius_m + CORNER_CLEARANCE_M + 0.05
    assert exit_point[0] < corner[0]  # back the way it came, across the square


def test_an_arrival_at_a_dock_station_stops_short_of_a_robot_on_the_dock() -> None:
    """In a fleet the docks hold idle robots, and a delivery that does not dock arrives beside
    one. Entered from one side, carleton's arrival point was 0.04 m from a robot on the dock at UC
    and Canal, and inside it at Mackenzie/Minto. Elsewhere it stays level with the centre."""
    tmap = load("carleton").map
    ctx = TreeContext(tmap, build_geometry(tmap))
    reach = 2 * ctx.body_radius_m + DOCKED_ROBOT_GAP_M
    moved = 0
    for junction in ctx.docks:
        docked = dock_start(tmap, ctx.geometry, junction)
        assert docked is not None
        for previous in sorted(tmap.graph.neighbors(junction)):
            (point,) = plan(ctx, Leg(previous, junction, None, Action.ARRIVE)).points
            a, b = tmap.junctions[previous].position, tmap.junctions[junction].position
            assert a is not None and b is not None
            level = ctx.lane_point(previous, junction, math.dist(a, b))
            gap = math.hypot(point[0] - docked.x, point[1] - docked.y)
            assert gap >= reach - 1e-9, (previous, junction, gap)
            if gap > reach + 1e-6:
                assert point == pytest.approx(level, abs=1e-9)
            else:
                moved += 1
    assert moved == 3  # UC from Steacie, Canal from Nicol, Mackenzie/Minto from Nicol


def _docked_gap(ctx: TreeContext, leg: Leg) -> float:
    """Body to body, the least gap between a robot driving ``leg``'s manoeuvre (from where it
    starts, ``approach_m`` before the square, on the entry lane) and a robot on the junction's dock."""
    tmap = ctx.map
    docked = dock_start(tmap, ctx.geometry, leg.junction)
    assert docked is not None
    a, b = tmap.junctions[leg.previous].position, tmap.junctions[leg.junction].position
    assert a is not None and b is not None
    half = ctx.geometry.square_m(leg.junction) / 2
    start = ctx.lane_point(leg.previous, leg.junction, math.dist(a, b) - half - ctx.approach_m)
    path = LineString([start, *plan(ctx, leg).points])
    return float(path.distance(Point(docked.x, docked.y))) - 2 * ctx.body_radius_m


def test_in_a_fleet_every_pass_keeps_clear_of_a_robot_on_the_dock() -> None:
    """Idle robots stand on the docks. On the entry lane along a dock's side of the square, nine
    of carleton's manoeuvres went 0.04 m from one or through it: the passing robot stopped, and
    after its wait turned back to go round. In a fleet their points on the entry lane move left of
    it (a u-turn headed for the dock turns earlier instead); a robot alone keeps its lane."""
    tmap = load("carleton").map
    geometry = build_geometry(tmap)
    alone, fleet = TreeContext(tmap, geometry), TreeContext(tmap, geometry, fleet=True)
    moved = []
    for leg in _every_leg(tmap):
        if leg.action is Action.ARRIVE or leg.junction not in fleet.docks:
            continue
        assert _docked_gap(fleet, leg) >= DOCKED_ROBOT_GAP_M - 1e-9, leg
        lane, clear = plan(alone, leg).points, plan(fleet, leg).points
        if clear == lane:
            continue
        moved.append((leg.previous, leg.junction, leg.following, leg.action.value))
        assert _docked_gap(alone, leg) < DOCKED_ROBOT_GAP_M, leg
        if leg.action is not Action.U_TURN:
            assert clear[-1] == lane[-1]  # back on the exit's line by the exit point
            across = np.array(clear[0]) - np.array(lane[0])
            a, b = tmap.junctions[leg.previous].position, tmap.junctions[leg.junction].position
            assert a is not None and b is not None
            u_in = (np.array(b) - np.array(a)) / math.dist(a, b)
            assert abs(float(np.dot(across, u_in))) < 1e-9  # moved across the lane, not along it
    assert sorted(moved) == [
        ("Azrieli/Tory", "UC", "Azrieli/Tory", "u-turn"),
        ("Frontenac", "ResComms", "Frontenac", "u-turn"),
        ("Nicol", "Canal", "Nicol", "u-turn"),
        ("Nicol", "Canal", "UC", "straight"),
        ("Nicol", "Mackenzie/Minto", "Frontenac", "straight"),
        ("Nicol", "Mackenzie/Minto", "Nicol", "u-turn"),
        ("Steacie", "UC", "Azrieli/Tory", "left"),
        ("Steacie", "UC", "Canal", "straight"),
        ("Steacie", "UC", "Steacie", "u-turn"),
    ]
