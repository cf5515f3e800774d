"""Route tracking, tick by tick: beacon passes held against the plan, replanning from a surprise;
and the legs of a route the subtrees drive by (``Route.leg``)."""

from __future__ import annotations

import math
from typing import Any

from py_trees.common import Status

from mailbot.messages import BeaconEvent, BeaconEventKind, MapPose, PerceptionState, Pose
from mapping.geometry import build_geometry
from mapping.model import Exit, Junction, Side
from mapping.planner import Action, Leg, plan, replan
from tests.trees.conftest import HALLWAY_M, junction_map, wall
from trees import keys
from trees.context import TreeContext
from trees.route import Relocation, TrackRoute


def beacon_map() -> TreeContext:
    """The cross junction with a beacon at every junction (each named after its junction)."""
    tmap = junction_map()
    for junction in list(tmap.junctions.values()):
        for side, other in junction.neighbours():
            tmap.update_junction(tmap.junctions[junction.id].with_exit(side, Exit(other, other)))
    for i, jid in enumerate(tmap.junctions):
        tmap.beacons[jid] = f"aa:bb:cc:dd:ee:{i:02x}"
    return TreeContext(tmap, build_geometry(tmap))


def heard(beacon: str, kind: BeaconEventKind = BeaconEventKind.CLOSEST, t: float = 10.0) -> PerceptionState:
    return PerceptionState(t, Pose(), wall(), (), (BeaconEvent(t, beacon, kind, -70.0, t - 1.0),))


def tick(behaviour: TrackRoute, bb: Any, state: PerceptionState) -> Status:
    keys.put(bb, keys.PERCEPTION, state)
    behaviour.tick_once()
    return behaviour.status


def test_expected_beacons_change_nothing(bb: Any) -> None:
    ctx = beacon_map()
    route = plan(ctx.map, "W", "N")  # W → J (left) → N
    keys.reset(route, 0.35)
    keys.put(bb, keys.RELOCATE, None)
    track = TrackRoute(ctx)
    for beacon in ("J", "W", "J"):
        assert tick(track, bb, heard(beacon)) is Status.SUCCESS
        assert keys.get(bb, keys.ROUTE) is route
        assert keys.get(bb, keys.LEG) == 0
        assert keys.get(bb, keys.RELOCATE) is None


def test_an_unexpected_beacon_replans_from_where_the_robot_is(bb: Any) -> None:
    ctx = beacon_map()
    route = plan(ctx.map, "W", "N")
    keys.reset(route, 0.35)
    keys.put(bb, keys.LEG, 1)  # past J: on the leg J → N …
    keys.put(bb, keys.RELOCATE, None)
    track = TrackRoute(ctx)
    # … but the beacon heard is S's: the robot turned right at J instead of left.
    assert tick(track, bb, heard("S")) is Status.SUCCESS
    mended = keys.get(bb, keys.ROUTE)
    assert mended.path == ("J", "S", "J", "N")
    assert [s.junction for s in mended.steps] == ["S", "J", "N"]
    assert mended.steps[0].action is Action.U_TURN  # S is a dead end: turn round
    assert keys.get(bb, keys.LEG) == 0 and keys.get(bb, keys.MANOEUVRE) is None
    assert keys.get(bb, keys.RELOCATE) == Relocation("J", "S", 9.0)


def test_a_side_branch_beacon_passed_from_the_crossing_is_no_surprise(bb: Any) -> None:
    """Through a crossing, the beacon at the end of a side branch is at its closest too (and
    under the lineage's noise heard as if much nearer): it moves the robot only once the pose
    has driven far enough from the junction behind to be there."""
    ctx = beacon_map()
    route = plan(ctx.map, "W", "N")
    keys.reset(route, 0.35)
    keys.put(bb, keys.LEG, 1)  # past J, on J → N
    keys.put(bb, keys.RELOCATE, None)
    track = TrackRoute(ctx)
    keys.put(bb, keys.POSE, MapPose(0.0, 1.6, math.pi / 2, ("J", "N"), 1.6, HALLWAY_M))
    assert tick(track, bb, heard("S")) is Status.SUCCESS
    assert keys.get(bb, keys.ROUTE) is route and keys.get(bb, keys.LEG) == 1
    assert keys.get(bb, keys.RELOCATE) is None
    assert "not there yet" in track.feedback_message
    # Driven more than half of J–S's 10 m: a wrong turn is possible, and the pass is believed.
    keys.put(bb, keys.POSE, MapPose(0.0, 5.5, math.pi / 2, ("J", "N"), 5.5, HALLWAY_M))
    assert tick(track, bb, heard("S", t=20.0)) is Status.SUCCESS
    assert keys.get(bb, keys.ROUTE).path == ("J", "S", "J", "N")
    assert keys.get(bb, keys.RELOCATE) == Relocation("J", "S", 19.0)


def test_leaving_and_approaching_events_do_not_replan(bb: Any) -> None:
    ctx = beacon_map()
    route = plan(ctx.map, "W", "N")
    keys.reset(route, 0.35)
    keys.put(bb, keys.RELOCATE, None)
    track = TrackRoute(ctx)
    for kind in (BeaconEventKind.APPROACHING, BeaconEventKind.LEAVING, BeaconEventKind.LOST):
        assert tick(track, bb, heard("E", kind)) is Status.SUCCESS
        assert keys.get(bb, keys.ROUTE) is route


def test_a_beacon_not_next_to_the_junction_behind_waits_for_another(bb: Any) -> None:
    ctx = beacon_map()
    route = plan(ctx.map, "W", "N")
    keys.reset(route, 0.35)
    keys.put(bb, keys.LEG, 1)  # behind: J, ahead: N
    keys.put(bb, keys.RELOCATE, None)
    ctx.map.add_junction(Junction("Far", position=(10.0, 10.0)))
    ctx.map.link("N", Side.E, "Far", beacon="Far")  # next to N, not to J
    ctx.map.beacons["Far"] = "aa:bb:cc:dd:ee:99"
    track = TrackRoute(ctx)
    assert tick(track, bb, heard("Far")) is Status.SUCCESS
    assert keys.get(bb, keys.ROUTE) is route
    assert keys.get(bb, keys.RELOCATE) is None


def test_a_late_pass_of_a_junction_left_behind_does_not_move_the_robot_back(bb: Any) -> None:
    ctx = beacon_map()
    route = plan(ctx.map, "W", "N")
    keys.reset(route, 0.35)
    keys.put(bb, keys.LEG, 1)  # past J, on J → N: W is two junctions behind
    keys.put(bb, keys.RELOCATE, None)
    track = TrackRoute(ctx)
    assert tick(track, bb, heard("W")) is Status.SUCCESS
    assert keys.get(bb, keys.ROUTE) is route and keys.get(bb, keys.LEG) == 1
    assert keys.get(bb, keys.RELOCATE) is None


def test_route_legs() -> None:
    tmap = junction_map()
    route = plan(tmap, "W", "S")  # W → J (right) → S (arrive)
    assert [route.leg(i) for i in range(3)] == [
        Leg("W", "J", "S", Action.RIGHT),
        Leg("J", "S", None, Action.ARRIVE),
        None,
    ]
    # A replanned route's first step is at its own origin: no hallway leads to it on the path.
    assert replan(tmap, "J", Side.W, "E").leg(0) is None
