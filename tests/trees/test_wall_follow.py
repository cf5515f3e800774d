"""Wall follow, tick by tick: which branch runs, and the command it writes.

The subtree is ``WallFollow = Selector[OnTheWall = Sequence[IsWallVisible?, FollowWall], SearchWall]``:
on the estimate while the wall is seen, on the map pose (the lane) when it is not.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import py_trees
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from py_trees.common import Status

from mailbot.config import RobotGeometry
from mailbot.messages import DriveCommand, MapPose
from tests.trees.conftest import (
    assert_statuses,
    assert_within_limits,
    board,
    command,
    context,
    lane_y,
    map_pose,
    moved,
    perception,
    script,
    sensor_frame,
    sign,
    wall,
)
from trees import keys
from trees.context import TreeContext
from trees.motion import limit
from trees.wall_follow import SEARCH_MAX_ERROR_M, FollowWall, IsWallVisible, create_wall_follow

CRUISE = 0.35
HALLWAY = ("W", "J")

ON_WALL = {
    "WallFollow": Status.RUNNING,
    "OnTheWall": Status.RUNNING,
    "IsWallVisible?": Status.SUCCESS,
    "FollowWall": Status.RUNNING,
    "SearchWall": Status.INVALID,
}
SEARCHING = {
    "WallFollow": Status.RUNNING,
    "OnTheWall": Status.FAILURE,
    "IsWallVisible?": Status.FAILURE,
    "FollowWall": Status.INVALID,
    "SearchWall": Status.RUNNING,
}


def expected_angular(ctx: TreeContext, speed: float, distance: float, angle: float) -> float:
    g = ctx.gains
    curvature = max(
        -g.max_curvature, min(g.max_curvature, -g.c_e * (distance - g.setpoint_m) + g.c_a * angle)
    )
    return speed * curvature


def far_pose(ctx: TreeContext, y: float | None = None, heading: float = 0.0, x: float = -8.0) -> MapPose:
    """On the W→J hallway, 2 m from W: 7 m short of J's square, outside the slow zone."""
    return map_pose(ctx.map, x, lane_y(ctx) if y is None else y, heading, HALLWAY)


def along_pose(ctx: TreeContext, along: float) -> MapPose:
    return map_pose(ctx.map, -10.0 + along, lane_y(ctx), 0.0, HALLWAY)


@pytest.fixture
def scripted(ctx: TreeContext) -> Any:
    bb = board()
    keys.put(bb, keys.MAX_SPEED, CRUISE)
    script(bb, frame=sensor_frame(), pose=far_pose(ctx), state=perception())
    return bb


# ----------------------------------------------------------------------------------- IsWallVisible?


@pytest.mark.parametrize(("visible", "expected"), [(True, Status.SUCCESS), (False, Status.FAILURE)])
def test_is_wall_visible_follows_the_estimates_flag(visible: bool, expected: Status) -> None:
    bb = board()
    node = IsWallVisible()
    # The numbers are the same either way: only the flag decides.
    script(bb, state=perception(wall(0.15, 0.0, visible=visible)))
    node.tick_once()
    assert node.status is expected


def test_is_wall_visible_fails_before_perception_has_run() -> None:
    node = IsWallVisible()
    node.tick_once()
    assert node.status is Status.FAILURE


def test_is_wall_visible_changes_tick_by_tick() -> None:
    bb = board()
    node = IsWallVisible()
    for visible, expected in [(True, Status.SUCCESS), (False, Status.FAILURE), (True, Status.SUCCESS)]:
        script(bb, state=perception(wall(visible=visible)))
        node.tick_once()
        assert node.status is expected


# -------------------------------------------------------------------------------------- FollowWall


@pytest.mark.parametrize(
    ("distance", "angle", "turn"),
    [
        (0.25, 0.0, -1),  # too far from the wall: curve right, towards it
        (0.05, 0.0, +1),  # too near: curve left, away
        (0.15, 0.2, +1),  # on the setpoint but heading towards the wall: left
        (0.15, -0.2, -1),  # heading away from the wall: right
        (0.15, 0.0, 0),  # on the setpoint, parallel: straight on
    ],
)
def test_follow_wall_steers_on_the_estimate_at_cruise(
    ctx: TreeContext, scripted: Any, distance: float, angle: float, turn: int
) -> None:
    tree = create_wall_follow(ctx)
    script(scripted, state=perception(wall(distance, angle)))
    tree.tick_once()
    assert_statuses(tree, **ON_WALL)
    cmd = command(scripted)
    assert cmd.linear_mps == pytest.approx(CRUISE)
    assert sign(cmd.angular_radps) == turn
    assert cmd.angular_radps == pytest.approx(expected_angular(ctx, CRUISE, distance, angle))


def test_an_estimate_unsure_of_its_angle_steers_by_the_map_poses(ctx: TreeContext, scripted: Any) -> None:
    """Too near (clipped beams): the estimate's distance is used, its angle (σ 20°) is not; the
    map pose heading 10° into the wall supplies it, tick by tick as it changes."""
    tree = create_wall_follow(ctx)
    for heading_deg in (-10.0, -5.0, 0.0):
        heading = math.radians(heading_deg)
        script(
            scripted,
            pose=far_pose(ctx, heading=heading),
            state=perception(wall(0.08, math.radians(-3), angle_std_rad=math.radians(20))),
        )
        tree.tick_once()
        assert_statuses(tree, **ON_WALL)
        assert command(scripted).angular_radps == pytest.approx(expected_angular(ctx, CRUISE, 0.08, -heading))


def test_too_far_commands_the_exact_law(ctx: TreeContext, scripted: Any) -> None:
    """0.10 m beyond the setpoint: κ = −6 · 0.10 = −0.6 /m, ω = 0.35 · −0.6 = −0.21 rad/s."""
    tree = create_wall_follow(ctx)
    script(scripted, state=perception(wall(0.25, 0.0)))
    tree.tick_once()
    assert command(scripted) == DriveCommand(pytest.approx(0.35), pytest.approx(-0.21))


def test_follow_wall_curvature_is_clamped(ctx: TreeContext, scripted: Any) -> None:
    tree = create_wall_follow(ctx)
    script(scripted, state=perception(wall(1.5, 0.0)))  # κ would be −8.1 /m
    tree.tick_once()
    cmd = command(scripted)
    assert cmd.angular_radps / cmd.linear_mps == pytest.approx(-ctx.gains.max_curvature)


def test_seen_lost_and_found_switches_branches_tick_by_tick(ctx: TreeContext, scripted: Any) -> None:
    """Lost: the stale estimate (too near: would say left) is ignored and the map pose steers."""
    tree = create_wall_follow(ctx)
    left_of_lane = far_pose(ctx, y=lane_y(ctx) + 0.3)  # 0.3 m left of the lane
    ticks = [
        # (estimate, pose, expected branch, expected turn)
        (wall(0.25, 0.0), far_pose(ctx), ON_WALL, -1),
        (wall(0.25, 0.0), far_pose(ctx), ON_WALL, -1),
        (wall(0.05, 0.0, visible=False), left_of_lane, SEARCHING, -1),
        (wall(0.05, 0.0, visible=False), left_of_lane, SEARCHING, -1),
        (wall(0.05, 0.0), left_of_lane, ON_WALL, +1),
    ]
    for i, (estimate, pose, branch, turn) in enumerate(ticks):
        script(scripted, state=perception(estimate), pose=pose)
        tree.tick_once()
        assert_statuses(tree, **branch)
        cmd = command(scripted)
        assert cmd.linear_mps == pytest.approx(CRUISE), i
        assert sign(cmd.angular_radps) == turn, (i, cmd)


def test_follow_wall_on_its_own_ignores_an_estimate_that_is_not_visible(
    ctx: TreeContext, scripted: Any
) -> None:
    """Outside its guard, the estimate leaf still steers on the map when the wall is not seen."""
    node = FollowWall(ctx, on_map=False)
    # The stale estimate says "too near, turn left"; the pose is 0.3 m left of the lane: turn right.
    script(
        scripted, state=perception(wall(0.05, 0.0, visible=False)), pose=far_pose(ctx, y=lane_y(ctx) + 0.3)
    )
    node.tick_once()
    assert node.status is Status.RUNNING
    cmd = command(scripted)
    assert cmd.linear_mps == pytest.approx(CRUISE)
    # 0.30 m beyond the setpoint on the map, which the search counts as its 0.2 m at most.
    assert cmd.angular_radps == pytest.approx(expected_angular(ctx, CRUISE, 0.15 + SEARCH_MAX_ERROR_M, 0.0))
    assert cmd.angular_radps < 0


# ------------------------------------------------------------------------------ SearchWall (the map)


@pytest.mark.parametrize(
    ("y_from_lane", "heading", "turn"),
    [
        (+0.5, 0.0, -1),  # left of the lane (away from the right wall): turn right, towards it
        (-0.2, 0.0, +1),  # right of the lane, near the wall: turn left
        (0.0, 0.0, 0),  # on the lane, along the hallway: straight
        (0.0, +0.3, -1),  # on the lane, heading left of the hallway: back right
        (0.0, -0.3, +1),  # heading right, into the wall: back left
    ],
)
def test_search_wall_steers_on_the_map_pose(
    ctx: TreeContext, scripted: Any, y_from_lane: float, heading: float, turn: int
) -> None:
    tree = create_wall_follow(ctx)
    pose = far_pose(ctx, y=lane_y(ctx) + y_from_lane, heading=heading)
    script(scripted, state=perception(wall(visible=False)), pose=pose)
    tree.tick_once()
    assert_statuses(tree, **SEARCHING)
    cmd = command(scripted)
    assert cmd.linear_mps == pytest.approx(CRUISE)
    assert sign(cmd.angular_radps, 1e-6) == turn, cmd
    # The lane error the map implies: the wall 1 m right of the centreline, less the body; no more
    # than SEARCH_MAX_ERROR_M of it counts.
    distance = 1.0 - (-pose.y) - ctx.body_radius_m
    distance = ctx.gains.setpoint_m + max(-SEARCH_MAX_ERROR_M, min(SEARCH_MAX_ERROR_M, distance - 0.15))
    assert cmd.angular_radps == pytest.approx(expected_angular(ctx, CRUISE, distance, -heading), abs=1e-9)


def test_search_wall_converges_onto_the_lane(ctx: TreeContext, scripted: Any) -> None:
    """Driven by its own commands from the centreline (where turns leave a junction), the map law
    brings the robot to the lane, closing on the wall at no more than about 14°."""
    tree = create_wall_follow(ctx)
    pose = far_pose(ctx, y=0.0, x=-9.9)
    offsets, headings = [], []
    for _ in range(1000):  # 15 s, 5.25 m
        script(scripted, state=perception(wall(visible=False)), pose=pose)
        tree.tick_once()
        assert_statuses(tree, **SEARCHING)
        pose = moved(ctx.map, pose, command(scripted))
        offsets.append(abs(pose.y - lane_y(ctx)))
        headings.append(pose.heading)
    assert offsets[0] > 0.6
    assert offsets[-1] < 0.05
    assert abs(pose.heading) < math.radians(5)
    assert min(headings) > -math.radians(16)


# -------------------------------------------------------------------------------------------- speed


@pytest.mark.parametrize(
    ("max_speed", "along", "speed"),
    [
        (0.35, 2.0, 0.35),  # 7 m short of the square: cruise
        (0.35, 6.0, 0.35),  # 3 m: the edge of the slow zone
        (0.45, 6.5, 0.45 * 2.5 / 3.0),  # 2.5 m: in proportion
        (0.45, 8.5, 0.35),  # 0.5 m: floored at the junction speed
        (0.45, 9.5, 0.35),  # inside the square
    ],
)
def test_slows_near_the_junction_square(
    ctx: TreeContext, scripted: Any, max_speed: float, along: float, speed: float
) -> None:
    tree = create_wall_follow(ctx)
    keys.put(scripted, keys.MAX_SPEED, max_speed)
    script(scripted, pose=along_pose(ctx, along))
    tree.tick_once()
    assert_statuses(tree, **ON_WALL)
    assert command(scripted).linear_mps == pytest.approx(speed)


def test_speed_never_rises_while_nearing_the_junction(ctx: TreeContext, scripted: Any) -> None:
    tree = create_wall_follow(ctx)
    keys.put(scripted, keys.MAX_SPEED, 0.45)
    speeds = []
    for i in range(91):
        script(scripted, pose=along_pose(ctx, i * 0.1))
        tree.tick_once()
        assert_statuses(tree, **ON_WALL)
        speeds.append(command(scripted).linear_mps)
    assert speeds[0] == pytest.approx(0.45)
    assert speeds[-1] == pytest.approx(ctx.junction_speed_mps)
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(speeds))


@pytest.mark.parametrize(("std", "factor"), [(0.005, 1.0), (0.02, 0.5), (0.1, 0.4)])
def test_uncertain_estimate_cuts_speed(ctx: TreeContext, scripted: Any, std: float, factor: float) -> None:
    tree = create_wall_follow(ctx)
    script(scripted, state=perception(wall(0.15, 0.0, std_m=std)))
    tree.tick_once()
    assert command(scripted).linear_mps == pytest.approx(CRUISE * factor)


def test_no_perception_yet_commands_zero_and_keeps_running(ctx: TreeContext) -> None:
    bb = board()
    tree = create_wall_follow(ctx)
    tree.tick_once()  # no PERCEPTION: IsWallVisible? fails, SearchWall holds still
    assert_statuses(tree, **SEARCHING)
    assert command(bb) == DriveCommand(0.0, 0.0)


# -------------------------------------------------------------------------------------------- limits


@pytest.mark.slow
@settings(max_examples=150, deadline=None)
@given(
    distance=st.floats(-0.5, 2.0),
    angle=st.floats(-1.5, 1.5),
    visible=st.booleans(),
    max_speed=st.floats(0.05, 0.8),
    along=st.floats(0.0, 10.0),
    y_from_lane=st.floats(-0.3, 0.6),
    heading=st.floats(-1.0, 1.0),
)
def test_commands_stay_within_limits(
    *,
    distance: float,
    angle: float,
    visible: bool,
    max_speed: float,
    along: float,
    y_from_lane: float,
    heading: float,
) -> None:
    py_trees.blackboard.Blackboard.clear()  # hypothesis runs many examples in one test
    ctx = context()
    bb = board()
    tree = create_wall_follow(ctx)
    keys.put(bb, keys.MAX_SPEED, max_speed)
    pose = map_pose(ctx.map, -10.0 + along, lane_y(ctx) + y_from_lane, heading, HALLWAY)
    script(
        bb,
        state=perception(wall(distance, angle, visible=visible)),
        pose=pose,
    )
    tree.tick_once()
    assert tree.status is Status.RUNNING
    cmd = command(bb)
    assert cmd.linear_mps >= 0.0  # wall follow never reverses
    assert_within_limits(cmd, max_speed)
    if cmd.linear_mps > 0:
        assert abs(cmd.angular_radps / cmd.linear_mps) <= ctx.gains.max_curvature + 1e-9


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(v=st.floats(-2.0, 2.0), w=st.floats(-10.0, 10.0), max_speed=st.floats(0.05, 1.0))
@example(v=1.22e-9, w=6.0, max_speed=1.0)  # scaled below the sign's 1e-9 tolerance, still positive
def test_limit_contract(v: float, w: float, max_speed: float) -> None:
    out = limit(DriveCommand(v, w), max_speed, RobotGeometry())
    assert_within_limits(out, max_speed)
    clamped = max(-max_speed, min(max_speed, v))
    # Only scaled down, never reversed or amplified, and the turn sense kept.
    assert abs(out.linear_mps) <= abs(clamped) + 1e-12
    assert abs(out.angular_radps) <= abs(w) + 1e-12
    # Scaling multiplies by a positive factor, so the signs hold exactly (no tolerance: a tiny speed
    # scaled down is still a forward one).
    assert sign(out.linear_mps, eps=0.0) == sign(clamped, eps=0.0)
    assert sign(out.angular_radps, eps=0.0) == sign(w, eps=0.0)
    if abs(clamped) > 1e-6 and abs(out.linear_mps) > 1e-9:  # the wheel scaling keeps the path's curvature
        assert out.angular_radps / out.linear_mps == pytest.approx(w / clamped, rel=1e-9, abs=1e-9)
