"""trees/clearance.py: returns placed against the path, the speed that can stop short of them, and
the KeepClear decorator over the wall follower and a junction manoeuvre, tick by tick."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import pytest
from py_trees.common import Status

from mailbot import light_bumper
from mailbot.config import ClearanceConfig
from mailbot.messages import DriveCommand, PerceptionState
from mapping.planner import Action, Leg
from tests.trees.conftest import (
    DT,
    WIDTH_M,
    board,
    command,
    lane_y,
    map_pose,
    moved,
    perception,
    script,
    wall,
)
from trees import keys
from trees.clearance import Blocked, KeepClear, keep_clear, off_the_map, place, speed_limit, stopping_speed
from trees.context import TreeContext
from trees.intersection import DriveManoeuvre
from trees.manoeuvres import plan
from trees.wall_follow import create_wall_follow

PARAMS = ClearanceConfig()
RADIUS = 0.17
HALLWAY = ("W", "J")
CHANNELS = range(6)


@pytest.fixture
def scripted() -> Any:
    """Every key at its start of a run (no route), and a client to script the runner's inputs."""
    keys.reset(None, 0.45)
    return board()


def seen(
    channel: int | None = None, gap: float = 0.1, others: float | None = None
) -> tuple[float | None, ...]:
    """Light-bumper gaps with ``channel`` seeing something ``gap`` beyond the bumper."""
    out = [others] * 6
    if channel is not None:
        out[channel] = gap
    return tuple(out)


def with_light(state: PerceptionState, light_m: tuple[float | None, ...]) -> PerceptionState:
    return replace(state, light_m=light_m)


# ------------------------------------------------------------------------------------ the geometry


def test_a_return_dead_ahead_is_on_the_path_at_its_gap() -> None:
    placed = place(0.2, 0.0, 0.0, RADIUS)
    assert placed is not None
    assert placed.free_m == pytest.approx(0.2)
    assert placed.beside_m == pytest.approx(-RADIUS)


def test_a_side_channel_is_beside_a_straight_path_and_on_a_turn_towards_it() -> None:
    left = light_bumper.CHANNEL_ANGLES_RAD[0]
    straight = place(0.1, left, 0.0, RADIUS)
    assert straight is not None and straight.beside_m > PARAMS.side_margin_m
    turning_left = place(0.1, left, 1 / 0.3, RADIUS)  # a 0.3 m radius towards it
    assert turning_left is not None and turning_left.beside_m < PARAMS.side_margin_m
    turning_right = place(0.1, left, -1 / 0.3, RADIUS)
    assert turning_right is not None and turning_right.beside_m > straight.beside_m


def test_stopping_speed_stops_with_the_gap_left() -> None:
    assert stopping_speed(PARAMS.stop_gap_m, PARAMS) == 0.0
    assert stopping_speed(0.05, PARAMS) == 0.0
    for free in (0.15, 0.2, 0.3, 1.0):
        v = stopping_speed(free, PARAMS)
        travelled = v * PARAMS.latency_s + v * v / (2 * PARAMS.brake_mps2)
        assert travelled == pytest.approx(free - PARAMS.stop_gap_m)
    assert stopping_speed(0.2, PARAMS) < stopping_speed(0.25, PARAMS) < stopping_speed(0.3, PARAMS)


def test_returns_on_a_wall_of_the_map_are_the_wall(ctx: TreeContext) -> None:
    """On the W → J lane (the right wall 0.32 m from the centre, the left one 1.68 m): the right
    channel's return at the wall is the wall; one 12 cm nearer (11 cm off the wall), or on the
    left, is not."""
    pose = map_pose(ctx.map, -8.0, lane_y(ctx), 0.0, HALLWAY)
    right = light_bumper.CHANNEL_ANGLES_RAD[5]
    wall_gap = -(-WIDTH_M / 2 - lane_y(ctx)) / math.sin(-right) - RADIUS
    assert off_the_map(seen(5, wall_gap), pose, ctx.walls, RADIUS) == seen()
    assert off_the_map(seen(5, wall_gap - 0.12), pose, ctx.walls, RADIUS) == seen(5, wall_gap - 0.12)
    assert off_the_map(seen(0, 0.1), pose, ctx.walls, RADIUS) == seen(0, 0.1)
    # Turned to face the right wall square on, the centre channels see it: the wall, not a person.
    facing = map_pose(ctx.map, -8.0, lane_y(ctx), -math.pi / 2, HALLWAY)
    square_on = WIDTH_M / 2 + lane_y(ctx) - RADIUS
    slant = square_on / math.cos(math.radians(12.0))
    light = (None, None, slant, slant, None, None)
    assert off_the_map(light, facing, ctx.walls, RADIUS) == seen()


def test_turning_in_place_and_reversing_pass_unchanged() -> None:
    everything = seen(others=0.0)
    for cmd in (DriveCommand(0.0, 1.6), DriveCommand(-0.1, 0.0), DriveCommand()):
        assert keep_clear(cmd, everything, PARAMS, RADIUS) == cmd


def test_slowing_keeps_the_path() -> None:
    cmd = DriveCommand(0.4, 0.8)
    out = keep_clear(cmd, seen(2, 0.2), PARAMS, RADIUS)
    assert 0 < out.linear_mps < cmd.linear_mps
    assert out.angular_radps / out.linear_mps == pytest.approx(cmd.angular_radps / cmd.linear_mps)


# ----------------------------------------------------------------------- the wall follower, by tick


def cruising(ctx: TreeContext, scripted: Any, distance: float = 0.15) -> Any:
    """Following the wall estimate; the map pose mid-hallway, both walls beyond the bumper's reach
    (so that no return here is explained by the map)."""
    tree = KeepClear(create_wall_follow(ctx), ctx)
    keys.put(scripted, keys.MAX_SPEED, 0.45)
    script(scripted, state=perception(wall(distance, 0.0)), pose=map_pose(ctx.map, -8.0, -0.3, 0.0, HALLWAY))
    return tree


@pytest.mark.parametrize("channel", CHANNELS)
@pytest.mark.parametrize("distance", [0.15, 0.25], ids=["straight", "curving"])
def test_a_person_at_any_channel_slows_the_wall_follower_in_the_same_tick(
    ctx: TreeContext, scripted: Any, channel: int, distance: float
) -> None:
    """At cruise on the lane (straight), and curving back to it from 0.1 m out (a right turn)."""
    tree = cruising(ctx, scripted, distance)
    state = perception(wall(distance, 0.0))
    tree.tick_once()
    clear = command(scripted)
    assert clear.linear_mps == pytest.approx(0.45)
    assert keys.get(scripted, keys.BLOCKED) is None
    script(scripted, state=with_light(state, seen(channel, 0.1)))
    tree.tick_once()
    slowed = command(scripted)
    assert tree.status is Status.RUNNING
    assert slowed.linear_mps < clear.linear_mps - 0.05, channel
    if distance == 0.25 and slowed.linear_mps > 0:
        assert slowed.angular_radps < 0  # still curving right, on the same arc
        assert slowed.angular_radps / slowed.linear_mps == pytest.approx(
            clear.angular_radps / clear.linear_mps
        )


@pytest.mark.parametrize("channel", [2, 3])
def test_close_ahead_stops_and_the_stop_ends_when_the_person_leaves(
    ctx: TreeContext, scripted: Any, channel: int
) -> None:
    tree = cruising(ctx, scripted)
    state = perception(wall(0.15, 0.0))
    speeds = []
    for tick, gap in enumerate((0.3, 0.25, 0.2, 0.15, 0.1, 0.1, None, None)):
        script(scripted, state=with_light(state, seen(channel, gap) if gap else seen()), now=tick * DT)
        tree.tick_once()
        speeds.append(command(scripted).linear_mps)
        blocked = keys.get(scripted, keys.BLOCKED)
        if gap is not None and gap <= PARAMS.stop_gap_m:
            assert command(scripted) == DriveCommand(), (tick, gap)
            assert blocked == Blocked(since_t=4 * DT), tick  # since the first stopped tick
        else:
            assert blocked is None, tick
    assert speeds[-1] == pytest.approx(0.45)  # gone: on at cruise in the very next tick
    moving = speeds[:4]
    assert moving == sorted(moving, reverse=True)  # falling as the person nears
    assert speeds[4] == speeds[5] == 0.0


@pytest.mark.parametrize("channel", [1, 4])
def test_a_return_at_the_front_corners_stops_only_when_the_body_would_reach_it(
    ctx: TreeContext, scripted: Any, channel: int
) -> None:
    tree = cruising(ctx, scripted)
    state = perception(wall(0.15, 0.0))
    script(scripted, state=with_light(state, seen(channel, 0.1)))
    tree.tick_once()
    assert 0 < command(scripted).linear_mps < 0.45  # it would graze: slower, still going
    script(scripted, state=with_light(state, seen(channel, 0.02)))
    tree.tick_once()
    assert command(scripted) == DriveCommand()


def test_a_far_left_return_beside_the_lane_only_slows_to_passing(ctx: TreeContext, scripted: Any) -> None:
    tree = cruising(ctx, scripted)
    script(scripted, state=with_light(perception(wall(0.15, 0.0)), seen(0, 0.15)))
    tree.tick_once()
    v = command(scripted).linear_mps
    assert PARAMS.passing_speed_mps <= v < 0.45


# --------------------------------------------------------------------------- inside a junction turn


def turning_left(ctx: TreeContext, scripted: Any) -> tuple[KeepClear, Any]:
    """A left turn at J (W → J → N) under way: turned at the corner, driving the exit segment."""
    manoeuvre = plan(ctx, Leg("W", "J", "N", Action.LEFT))
    corner, exit_point = manoeuvre.points
    pose = map_pose(ctx.map, corner[0], corner[1], math.pi / 2, HALLWAY)
    keys.put(scripted, keys.MANOEUVRE, replace(manoeuvre, index=1, turning=False))
    keys.put(scripted, keys.MAX_SPEED, 0.45)
    script(scripted, state=perception(wall(visible=False)), pose=pose)
    assert exit_point[1] > corner[1]  # the exit is ahead, northwards
    return KeepClear(DriveManoeuvre(ctx), ctx), pose


@pytest.mark.parametrize("channel", CHANNELS)
def test_a_person_at_any_channel_slows_a_turn_in_the_same_tick(
    ctx: TreeContext, scripted: Any, channel: int
) -> None:
    tree, _ = turning_left(ctx, scripted)
    tree.tick_once()
    clear = command(scripted)
    assert clear.linear_mps > 0.2
    script(scripted, state=with_light(perception(wall(visible=False)), seen(channel, 0.05)))
    tree.tick_once()
    assert command(scripted).linear_mps < clear.linear_mps - 0.02, channel


def test_a_turn_stops_for_a_person_ahead_and_goes_on_when_they_leave(ctx: TreeContext, scripted: Any) -> None:
    tree, pose = turning_left(ctx, scripted)
    state = perception(wall(visible=False))
    for tick in range(40):
        present = 5 <= tick < 25
        script(
            scripted, state=with_light(state, seen(2, 0.1) if present else seen()), pose=pose, now=tick * DT
        )
        tree.tick_once()
        cmd = command(scripted)
        if present:
            assert cmd == DriveCommand(), tick
        else:
            assert cmd.linear_mps > 0, tick
        pose = moved(ctx.map, pose, cmd)
    assert keys.get(scripted, keys.MANOEUVRE) is not None  # the turn resumed, not abandoned


def test_homing_on_a_dock_the_dock_is_known_and_anything_nearer_is_not() -> None:
    """On the final approach the dock and its wall fill the view: returns at the dock's distance
    (``known_beyond_m``) do not stop the robot; a person between it and the dock does."""
    dock_ahead = seen(2, 0.05, others=None)
    assert speed_limit(dock_ahead, 0.0, 0.1, PARAMS, RADIUS, known_beyond_m=0.05) == 0.1
    assert speed_limit(dock_ahead, 0.0, 0.1, PARAMS, RADIUS, known_beyond_m=0.15) == 0.0
    assert speed_limit(dock_ahead, 0.0, 0.1, PARAMS, RADIUS) == 0.0
