"""trees/blocked.py in the whole tree, tick by tick: a person standing in a 1 m hallway stops the
robot short, it says "excuse me" once, and after the wait turns back onto the way round (a robot
of a higher give-way rank waits longer; stopped inside the junction ahead it goes round too);
where there is none it waits on, blocked, and goes on when the person leaves. Stopped inside the
destination station's square (trees/delivery.py), it has arrived once it has asked."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import pytest

from mailbot.messages import EXCUSE_ME, DriveCommand, MapPose
from mapping.model import Junction, Side, TunnelMap
from mapping.planner import plan
from tests.trees.conftest import (
    DT,
    board,
    command,
    context,
    map_pose,
    moved,
    perception,
    script,
    sensor_frame,
)
from trees import keys
from trees.context import TreeContext
from trees.root import create_root

WIDTH_M = 1.0
CRUISE = 0.45


def loop_map(*, closed: bool = True) -> TunnelMap:
    """A (0, 0) ─E─ B (10, 0) ─N─ C (10, 10) ─W─ D (0, 12) ─S─ A: 1 m hallways round a loop,
    A–B–C the shorter way (``closed=False`` leaves D–A out, so that it is the only way)."""
    tmap = TunnelMap()
    for jid, position in (("A", (0.0, 0.0)), ("B", (10.0, 0.0)), ("C", (10.0, 10.0)), ("D", (0.0, 12.0))):
        tmap.add_junction(Junction(jid, position=position))
    tmap.link("A", Side.E, "B", length_m=10.0, width_m=WIDTH_M)
    tmap.link("B", Side.N, "C", length_m=10.0, width_m=WIDTH_M)
    tmap.link("C", Side.W, "D", length_m=math.hypot(10.0, 2.0), width_m=WIDTH_M)
    if closed:
        tmap.link("D", Side.S, "A", length_m=12.0, width_m=WIDTH_M)
    return tmap


class Rig:
    """The root tree on an A → C delivery, the robot mid-way along A→B on its lane."""

    def __init__(self, ctx: TreeContext) -> None:
        self.ctx = ctx
        self.bb = board()
        keys.reset(plan(ctx.map, "A", "C"), CRUISE)
        self.root = create_root(ctx)
        lane = -(WIDTH_M / 2 - ctx.lane_offset_m)
        self.pose: MapPose = map_pose(ctx.map, 4.0, lane, 0.0, ("A", "B"))
        self.now = 0.0
        self.songs: list[tuple[float, Any]] = []

    def tick(self, light_m: tuple[float | None, ...] = (None,) * 6) -> DriveCommand:
        route = keys.get(self.bb, keys.ROUTE)
        leg = route.leg(keys.get(self.bb, keys.LEG)) if route is not None else None
        hallway = (leg.previous, leg.junction) if leg is not None else self.pose.hallway
        self.pose = map_pose(self.ctx.map, self.pose.x, self.pose.y, self.pose.heading, hallway)
        state = replace(perception(t=self.now), light_m=light_m)
        script(self.bb, frame=sensor_frame(self.now), state=state, pose=self.pose, now=self.now, estop=False)
        self.root.tick_once()
        song = keys.get(self.bb, keys.SONG)
        if song is not None:  # as the runner does: send it, clear it
            self.songs.append((self.now, song))
            keys.put(self.bb, keys.SONG, None)
        cmd = command(self.bb)
        self.pose = moved(self.ctx.map, self.pose, cmd)
        self.now = round(self.now + DT, 6)
        return cmd


def person_ahead(rig: Rig, person_x: float) -> tuple[float | None, ...]:
    """What the centre channels see of a person (a 0.25 m disc) standing in the lane at ``person_x``
    while the robot faces +x; nothing once it faces away."""
    if math.cos(rig.pose.heading) < 0.5:
        return (None,) * 6
    gap = person_x - 0.25 - rig.pose.x - rig.ctx.body_radius_m
    return (None, None, gap, gap, None, None) if gap <= 0.3 else (None,) * 6


def test_stops_short_sings_once_then_turns_back_onto_the_way_round() -> None:
    ctx = context(loop_map())
    rig = Rig(ctx)
    person_x = 5.0
    params = ctx.clearance
    stopped_at = None
    while rig.now < params.replan_after_s + 5.0:
        cmd = rig.tick(person_ahead(rig, person_x))
        gap = person_x - 0.25 - rig.pose.x - ctx.body_radius_m
        assert gap > 0.1, rig.now  # never closer than 0.1 m: it never pushes
        if cmd == DriveCommand() and stopped_at is None:
            stopped_at = rig.now
        if stopped_at is not None and keys.get(rig.bb, keys.TURN_BACK) is None:
            assert cmd == DriveCommand(), rig.now  # stopped it stays, until it turns back
        if keys.get(rig.bb, keys.TURN_BACK) is not None:
            break
    assert stopped_at is not None
    assert person_x - 0.25 - rig.pose.x >= 0.3  # the robot's centre 0.3 m short of the person
    # "Excuse me" once, song_after_s into the stop.
    assert [song for _, song in rig.songs] == [EXCUSE_ME]
    assert rig.songs[0][0] == pytest.approx(stopped_at + params.song_after_s, abs=2 * DT)
    # Replanned round by D, after the wait.
    assert rig.now == pytest.approx(stopped_at + params.replan_after_s, abs=2 * DT)
    assert keys.get(rig.bb, keys.ROUTE).path == ("B", "A", "D", "C")
    assert keys.get(rig.bb, keys.LEG) == 0
    # Turning in place to face A, then driving off towards it.
    turned = False
    for _ in range(400):
        cmd = rig.tick(person_ahead(rig, person_x))
        if keys.get(rig.bb, keys.TURN_BACK) is not None:
            assert cmd.linear_mps == 0.0 and cmd.angular_radps != 0.0
        elif not turned:
            turned = True
            assert math.cos(rig.pose.heading) < -0.99  # facing back along the hallway
        else:
            assert cmd.linear_mps > 0
    assert turned
    assert rig.pose.x < 4.9  # on its way back to A
    assert keys.get(rig.bb, keys.BLOCKED) is None
    assert len(rig.songs) == 1


def stopped_for(rig: Rig, person_x: float, until_s: float) -> float:
    """Tick with a person at ``person_x`` until the robot turns back or ``until_s``; when it
    stopped (it is stopped from then on)."""
    stopped_at = None
    while rig.now < until_s and keys.get(rig.bb, keys.TURN_BACK) is None:
        cmd = rig.tick(person_ahead(rig, person_x))
        if cmd == DriveCommand() and stopped_at is None:
            stopped_at = rig.now
        if stopped_at is not None and keys.get(rig.bb, keys.TURN_BACK) is None:
            assert cmd == DriveCommand(), rig.now
    assert stopped_at is not None
    return stopped_at


def test_a_robot_of_a_higher_give_way_rank_waits_longer_before_going_round() -> None:
    """Of two robots face to face, the one of rank 0 turns back first: rank 1 waits give_way_s
    more, time for the other to turn and clear its path."""
    ctx = replace(context(loop_map()), give_way_rank=1)
    rig = Rig(ctx)
    params = ctx.clearance
    assert ctx.go_round_after_s == params.replan_after_s + params.give_way_s
    stopped_at = stopped_for(rig, 5.0, params.replan_after_s + params.give_way_s + 5.0)
    assert rig.now == pytest.approx(stopped_at + params.replan_after_s + params.give_way_s, abs=2 * DT)
    assert keys.get(rig.bb, keys.ROUTE).path == ("B", "A", "D", "C")
    assert [song for _, song in rig.songs] == [EXCUSE_ME]  # asked at song_after_s all the same


def test_stopped_inside_the_junction_ahead_it_leaves_the_manoeuvre_and_goes_round() -> None:
    """Held inside B's square on its turn there (a robot coming the other way, or a person, in
    the square), it turns back out of the manoeuvre onto the way round, as in the hallway. Before,
    two robots that met inside a junction stood face to face until their time ran out."""
    ctx = context(loop_map())
    rig = Rig(ctx)
    person_x = 10.0  # in B's square, whose edge is at 9.5
    params = ctx.clearance
    seen_in_manoeuvre = False
    stopped_at = None
    while rig.now < params.replan_after_s + 30.0 and keys.get(rig.bb, keys.TURN_BACK) is None:
        cmd = rig.tick(person_ahead(rig, person_x))
        if cmd == DriveCommand() and stopped_at is None:
            stopped_at = rig.now
            manoeuvre = keys.get(rig.bb, keys.MANOEUVRE)
            assert manoeuvre is not None and manoeuvre.junction == "B"  # stopped mid-manoeuvre
            seen_in_manoeuvre = True
    assert seen_in_manoeuvre and stopped_at is not None
    assert rig.now == pytest.approx(stopped_at + params.replan_after_s, abs=2 * DT)
    assert keys.get(rig.bb, keys.MANOEUVRE) is None
    assert keys.get(rig.bb, keys.ROUTE).path == ("B", "A", "D", "C")
    turned = False
    for _ in range(600):
        cmd = rig.tick(person_ahead(rig, person_x))
        if keys.get(rig.bb, keys.TURN_BACK) is None and not turned:
            turned = True
            assert math.cos(rig.pose.heading) < -0.99  # facing back towards A
        elif turned:
            assert cmd.linear_mps > 0
    assert turned and rig.pose.x < 9.0  # driving back along A–B
    assert keys.get(rig.bb, keys.MANOEUVRE) is None  # not back into B's turn


def test_with_no_way_round_it_waits_on_blocked_and_goes_on_when_the_person_leaves() -> None:
    ctx = context(loop_map(closed=False))
    rig = Rig(ctx)
    person_x = 5.0
    leave_at = ctx.clearance.replan_after_s + 5.0
    while rig.now < leave_at:
        cmd = rig.tick(person_ahead(rig, person_x))
    assert cmd == DriveCommand()
    blocked = keys.get(rig.bb, keys.BLOCKED)
    assert blocked is not None and blocked.sung and blocked.no_way_round
    assert keys.get(rig.bb, keys.ROUTE).path == ("A", "B", "C")  # the plan kept
    assert keys.get(rig.bb, keys.TURN_BACK) is None
    assert len(rig.songs) == 1
    cmd = rig.tick()  # the person has gone
    assert cmd.linear_mps > 0
    assert keys.get(rig.bb, keys.BLOCKED) is None
    for _ in range(20):
        assert rig.tick().linear_mps > 0


def test_a_stop_shorter_than_the_song_wait_is_silent() -> None:
    ctx = context(loop_map())
    rig = Rig(ctx)
    person_x = 5.0
    while rig.now < 3.0:
        rig.tick(person_ahead(rig, person_x))
    assert keys.get(rig.bb, keys.BLOCKED) is not None
    person_gone_at = rig.now
    while rig.now < person_gone_at + ctx.clearance.replan_after_s:
        assert rig.tick().linear_mps > 0  # gone before the wait: no song, no replan
    assert rig.songs == [] or rig.songs[0][0] < person_gone_at
    assert keys.get(rig.bb, keys.ROUTE).path == ("A", "B", "C")


def dead_end_map() -> TunnelMap:
    """A (0, 0) ─E─ B (10, 0): B a station at a dead end of a 1 m hallway, with no dock."""
    tmap = TunnelMap()
    tmap.add_junction(Junction("A", position=(0.0, 0.0), station=True))
    tmap.add_junction(Junction("B", position=(10.0, 0.0), station=True))
    tmap.link("A", Side.E, "B", length_m=10.0, width_m=WIDTH_M)
    return tmap


def arrival_rig(ctx: TreeContext, start_x: float) -> Rig:
    rig = Rig.__new__(Rig)
    rig.ctx, rig.bb, rig.now, rig.songs = ctx, board(), 0.0, []
    keys.reset(plan(ctx.map, "A", "B"), CRUISE)
    rig.root = create_root(ctx)
    rig.pose = map_pose(ctx.map, start_x, -(WIDTH_M / 2 - ctx.lane_offset_m), 0.0, ("A", "B"))
    return rig


def wall_ahead(rig: Rig, wall_x: float) -> tuple[float | None, ...]:
    """The centre channels' return off a wall across the hallway at ``wall_x`` (the map's end of
    the dead end is at 10.5: this one is nearer, as it is when the pose is out along the hallway)."""
    gap = wall_x - rig.pose.x - rig.ctx.body_radius_m
    return (None, None, gap, gap, None, None) if gap <= 0.3 else (None,) * 6


def test_stopped_inside_the_station_square_it_says_excuse_me_and_has_arrived() -> None:
    ctx = context(dead_end_map())
    rig = arrival_rig(ctx, 7.0)
    wall_x = 10.2  # the robot's centre can come no nearer than about 9.9: short of B's 10.0
    stopped_at = None
    for _ in range(2000):
        cmd = rig.tick(wall_ahead(rig, wall_x))
        assert wall_x - rig.pose.x - ctx.body_radius_m > 0.05, rig.now  # it never pushes
        outcome = keys.get(rig.bb, keys.OUTCOME)
        if outcome is not None:
            break
        if cmd == DriveCommand() and stopped_at is None and keys.get(rig.bb, keys.BLOCKED) is not None:
            stopped_at = rig.now
        if stopped_at is not None:
            assert cmd == DriveCommand(), rig.now  # it waits where it stopped until it has arrived
    assert stopped_at is not None and 9.5 <= rig.pose.x < 10.0 - 0.04  # inside B's square, short of it
    assert outcome == keys.Outcome(True, keys.OutcomeReason.DELIVERED)
    # Arrived as it said "excuse me", song_after_s into the stop: not waiting on for a way round.
    assert [song for _, song in rig.songs] == [EXCUSE_ME]
    assert rig.now == pytest.approx(stopped_at + ctx.clearance.song_after_s, abs=3 * DT)
    assert keys.get(rig.bb, keys.JUNCTIONS)[-1]["junction"] == "B"
    assert rig.tick(wall_ahead(rig, wall_x)) == DriveCommand()  # and holds still, delivered


def test_stopped_short_of_the_station_square_it_waits_on_and_does_not_arrive() -> None:
    ctx = context(dead_end_map())
    rig = arrival_rig(ctx, 6.0)
    person_x = 9.0  # standing in the hallway before B's square (which starts at 9.5)
    while rig.now < ctx.clearance.replan_after_s + 5.0:
        cmd = rig.tick(person_ahead(rig, person_x))
    assert cmd == DriveCommand() and rig.pose.x < 9.5 - ctx.body_radius_m
    assert keys.get(rig.bb, keys.OUTCOME) is None  # not delivered from outside the station
    blocked = keys.get(rig.bb, keys.BLOCKED)
    assert blocked is not None and blocked.sung  # asked once, and waits on
    assert len(rig.songs) == 1
    cmd = rig.tick()  # the person has gone: on to the station
    assert cmd.linear_mps > 0 and keys.get(rig.bb, keys.BLOCKED) is None
