"""Intersection, tick by tick: when the junction is at hand, the path planned, the path driven, and
the route moved on; and a collision that preempts the manoeuvre loses none of it.

``Intersection = Sequence(memory)[PlanManoeuvre, DriveManoeuvre, CompleteJunction]``, guarded in
the delivery by ``IsJunctionAhead?``. The scripted pose is moved by each tick's command for 15 ms.
"""

from __future__ import annotations

import math
from typing import Any

import pytest
from py_trees.common import Status

from mailbot.messages import DriveCommand, MapPose
from mapping.planner import Action, Route, plan
from tests.trees.conftest import (
    DT,
    assert_statuses,
    assert_within_limits,
    board,
    command,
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
from trees.intersection import (
    CompleteJunction,
    DriveManoeuvre,
    IsJunctionAhead,
    PlanManoeuvre,
    create_intersection,
)
from trees.manoeuvres import EXIT_MARGIN_M, TURN_MARGIN_M, Manoeuvre
from trees.motion import drive_to, limit, wall_follow, wrap
from trees.root import create_root

HALLWAY = ("W", "J")


def entry_pose(ctx: TreeContext, along: float, heading: float = 0.0, dy: float = 0.0) -> MapPose:
    return map_pose(ctx.map, -10.0 + along, lane_y(ctx) + dy, heading, HALLWAY)


def mission(ctx: TreeContext, destination: str, max_speed: float = 0.35) -> tuple[Any, Route]:
    bb = board()
    route = plan(ctx.map, "W", destination)
    keys.reset(route, max_speed)
    return bb, route


def manoeuvre(bb: Any) -> Manoeuvre | None:
    return keys.get(bb, keys.MANOEUVRE)


# -------------------------------------------------------------------------------- IsJunctionAhead?


@pytest.mark.parametrize(
    ("along", "expected"),
    [
        (2.0, Status.FAILURE),
        (7.4, Status.FAILURE),  # the trigger: 10 m − 1 m (half the square) − 1.5 m approach = 7.5 m
        (7.5, Status.SUCCESS),
        (8.5, Status.SUCCESS),
    ],
)
def test_is_junction_ahead_by_distance(ctx: TreeContext, along: float, expected: Status) -> None:
    bb, _ = mission(ctx, "S")
    node = IsJunctionAhead(ctx)
    script(bb, pose=entry_pose(ctx, along))
    node.tick_once()
    assert node.status is expected


def test_is_junction_ahead_tick_by_tick_while_approaching(ctx: TreeContext) -> None:
    bb, _ = mission(ctx, "S")
    node = IsJunctionAhead(ctx)
    seen = []
    for i in range(0, 95, 5):
        script(bb, pose=entry_pose(ctx, i / 10))
        node.tick_once()
        seen.append((i / 10, node.status))
    first = next(along for along, status in seen if status is Status.SUCCESS)
    assert first == pytest.approx(7.5)
    assert all((status is Status.SUCCESS) == (along >= 7.5) for along, status in seen)


def test_is_junction_ahead_ignores_the_destination(ctx: TreeContext) -> None:
    """On the last leg (the action there is ``arrive``) the delivery's arrival branch takes it."""
    bb, _ = mission(ctx, "J")  # W → J: one step, ARRIVE at J
    node = IsJunctionAhead(ctx)
    script(bb, pose=entry_pose(ctx, 9.0))
    node.tick_once()
    assert node.status is Status.FAILURE


def test_is_junction_ahead_holds_while_a_manoeuvre_is_under_way(ctx: TreeContext) -> None:
    bb, _ = mission(ctx, "S")
    node = IsJunctionAhead(ctx)
    keys.put(bb, keys.MANOEUVRE, Manoeuvre("J", Action.RIGHT, ((0.0, 0.0),), 0.0))
    script(bb, pose=entry_pose(ctx, 2.0))  # far away: the manoeuvre is what counts
    node.tick_once()
    assert node.status is Status.SUCCESS


@pytest.mark.parametrize("missing", ["route", "pose"])
def test_is_junction_ahead_fails_without_route_or_pose(ctx: TreeContext, missing: str) -> None:
    bb = board()
    keys.reset(plan(ctx.map, "W", "S") if missing != "route" else None, 0.35)
    if missing != "pose":
        script(bb, pose=entry_pose(ctx, 9.0))
    node = IsJunctionAhead(ctx)
    node.tick_once()
    assert node.status is Status.FAILURE


# ---------------------------------------------------------------------------------- PlanManoeuvre


def expected_points(ctx: TreeContext, destination: str) -> tuple[tuple[tuple[float, float], ...], float]:
    lane = 1.0 - ctx.lane_offset_m  # the lane, this far from a hallway's centreline
    line = max(lane - TURN_MARGIN_M, 0.0)  # a turn leaves this far from the centreline
    out = ctx.geometry.square_m("J") / 2 + EXIT_MARGIN_M
    return {
        # Right, W → S: where y = −lane (entry lane) meets x = −line (exit line), then south.
        "S": (((-line, -lane), (-line, -out)), -math.pi / 2),
        # Left, W → N: across the junction to x = +line, then north.
        "N": (((line, -lane), (line, out)), math.pi / 2),
    }[destination]


@pytest.mark.parametrize(("destination", "action"), [("S", Action.RIGHT), ("N", Action.LEFT)])
def test_plan_manoeuvre_writes_the_legs_path(ctx: TreeContext, destination: str, action: Action) -> None:
    bb, route = mission(ctx, destination)
    assert route.steps[0].action is action
    node = PlanManoeuvre(ctx)
    node.tick_once()
    assert node.status is Status.SUCCESS
    m = manoeuvre(bb)
    assert m is not None
    points, heading = expected_points(ctx, destination)
    assert (m.junction, m.action, m.index, m.turning) == ("J", action, 0, True)
    assert len(m.points) == len(points)
    for got, want in zip(m.points, points, strict=True):
        assert got == pytest.approx(want, abs=1e-9)
    assert m.final_heading == pytest.approx(heading)
    assert keys.get(bb, keys.LEG) == 0  # planning does not move the route on


def test_plan_manoeuvre_straight_stays_on_the_lane(ctx: TreeContext) -> None:
    """W → E, equal widths: every point on the entry lane (y = −lane), eastwards, ending at the exit
    point beyond the square. (The points inside the square are being reworked: only that is pinned.)"""
    bb, route = mission(ctx, "E")
    assert route.steps[0].action is Action.STRAIGHT
    node = PlanManoeuvre(ctx)
    node.tick_once()
    assert node.status is Status.SUCCESS
    m = manoeuvre(bb)
    assert m is not None
    lane = 1.0 - ctx.lane_offset_m
    out = ctx.geometry.square_m("J") / 2 + EXIT_MARGIN_M
    assert (m.junction, m.action, m.index, m.turning) == ("J", Action.STRAIGHT, 0, True)
    assert len(m.points) >= 2
    assert all(y == pytest.approx(-lane, abs=1e-9) for _, y in m.points)
    xs = [x for x, _ in m.points]
    assert xs == sorted(xs) and len(set(xs)) == len(xs)
    assert -ctx.geometry.square_m("J") / 2 <= xs[0] <= 0.0  # the first point inside the square
    assert m.points[-1] == pytest.approx((out, -lane), abs=1e-9)
    assert m.final_heading == pytest.approx(0.0)


def test_right_turn_point_is_the_lane_corner_set_in(ctx: TreeContext) -> None:
    """Lane offset 0.17 + 0.15 = 0.32 m in 2 m hallways: the entry lane is y = −0.68; the exit
    line is the exit lane x = −0.68 set 0.4 m in, x = −0.28: the turn is taken 0.4 m later than
    the lanes' corner, and an early one by as much still clears the near corner."""
    bb, _ = mission(ctx, "S")
    PlanManoeuvre(ctx).tick_once()
    m = manoeuvre(bb)
    assert m is not None
    assert m.points[0] == pytest.approx((-0.28, -0.68), abs=1e-9)
    assert m.points[1] == pytest.approx((-0.28, -1.6), abs=1e-9)


def test_turn_margin_stops_at_the_centreline() -> None:
    """In a 0.6 m exit the lane (0.32 m in) is past the centreline already: no set-in at all."""
    from mapping.geometry import build_geometry
    from mapping.model import Junction, Side, TunnelMap
    from mapping.planner import Leg
    from trees.manoeuvres import plan as plan_path

    tmap = TunnelMap()
    for name, pos in (("W", (-10.0, 0.0)), ("J", (0.0, 0.0)), ("S", (0.0, -10.0))):
        tmap.add_junction(Junction(name, position=pos))
    tmap.link("J", Side.W, "W", width_m=2.0)
    tmap.link("J", Side.S, "S", width_m=0.6)
    narrow = TreeContext(tmap, build_geometry(tmap))
    assert narrow.lane_offset_m == pytest.approx(0.32)
    path = plan_path(narrow, Leg("W", "J", "S", Action.RIGHT))
    assert path.points[0] == pytest.approx((-(0.3 - 0.32), -0.68), abs=1e-9)


def test_plan_manoeuvre_keeps_a_resumed_manoeuvre(ctx: TreeContext) -> None:
    bb, _ = mission(ctx, "S")
    resumed = Manoeuvre("J", Action.RIGHT, ((1.0, 2.0), (3.0, 4.0)), 0.5, index=1, turning=False)
    keys.put(bb, keys.MANOEUVRE, resumed)
    node = PlanManoeuvre(ctx)
    node.tick_once()
    assert node.status is Status.SUCCESS
    assert manoeuvre(bb) is resumed


def test_plan_manoeuvre_fails_past_the_last_leg(ctx: TreeContext) -> None:
    bb, route = mission(ctx, "S")
    keys.put(bb, keys.LEG, len(route.steps))
    node = PlanManoeuvre(ctx)
    node.tick_once()
    assert node.status is Status.FAILURE
    assert manoeuvre(bb) is None


# -------------------------------------------------------------------------------- DriveManoeuvre


def drive_through(
    ctx: TreeContext, destination: str, start: MapPose, max_ticks: int = 3000
) -> tuple[list[tuple[str, int, int]], list[MapPose], Any, Any]:
    """Tick the Intersection subtree, moving the pose by each command, asserting every tick.

    Returns the phases (kind, point index, turn sign) run-length compressed, the pose at each
    change of point index, the blackboard and the tree.
    """
    bb, _ = mission(ctx, destination)
    tree = create_intersection(ctx)
    pose = start
    phases: list[tuple[str, int, int]] = []
    reached: list[MapPose] = []
    speed = min(ctx.junction_speed_mps, 0.35)
    for tick in range(max_ticks):
        before = manoeuvre(bb)
        script(bb, pose=pose)
        tree.tick_once()
        cmd = command(bb)
        assert_within_limits(cmd, speed)
        if tree.status is Status.SUCCESS:
            assert_statuses(
                tree,
                Intersection=Status.SUCCESS,
                PlanManoeuvre=Status.SUCCESS,
                DriveManoeuvre=Status.SUCCESS,
                CompleteJunction=Status.SUCCESS,
            )
            assert cmd == DriveCommand(0.0, 0.0)
            if before is not None and not before.done:
                reached.append(pose)  # the last point, reached on the very tick the turn ended
            return phases, reached, bb, tree
        assert_statuses(
            tree,
            Intersection=Status.RUNNING,
            PlanManoeuvre=Status.SUCCESS,
            DriveManoeuvre=Status.RUNNING,
            CompleteJunction=Status.INVALID,
        )
        m = manoeuvre(bb)
        assert m is not None, tick
        assert keys.get(bb, keys.LEG) == 0
        if before is not None and m.index != before.index:
            reached.append(pose)
        if m.done:
            kind, target = "final", m.final_heading
        else:
            x, y = m.points[m.index]
            kind, target = ("turn" if m.turning else "drive"), math.atan2(y - pose.y, x - pose.x)
        if kind in ("turn", "final"):
            # Turning in place, towards the point (or the exit heading).
            assert cmd.linear_mps == 0.0, (tick, cmd)
            assert sign(cmd.angular_radps) == sign(wrap(target - pose.heading)) != 0, (tick, cmd)
        else:
            assert 0.0 < cmd.linear_mps <= speed + 1e-9, (tick, cmd)
        entry = (kind, m.index, sign(cmd.angular_radps) if kind != "drive" else 0)
        if not phases or phases[-1] != entry:
            phases.append(entry)
        pose = moved(ctx.map, pose, cmd)
    raise AssertionError(f"no SUCCESS in {max_ticks} ticks; phases {phases}")


@pytest.mark.parametrize(("destination", "turn"), [("S", -1), ("N", +1)])
def test_drive_manoeuvre_turns_drives_turns_and_ends_on_the_exit_heading(
    ctx: TreeContext, destination: str, turn: int
) -> None:
    """Right (W→S) and left (W→N): start aimed a little the other way, so the first ticks must
    turn in place towards the corner; at the corner turn in place towards the exit."""
    start = entry_pose(ctx, 7.5, heading=-turn * 0.2)
    phases, reached, bb, _ = drive_through(ctx, destination, start)
    points, final = expected_points(ctx, destination)
    assert phases[:4] == [("turn", 0, turn), ("drive", 0, 0), ("turn", 1, turn), ("drive", 1, 0)], phases
    assert all(kind == "final" and index == 2 for kind, index, _ in phases[4:]), phases
    assert math.dist((reached[0].x, reached[0].y), points[0]) <= 0.05
    assert math.dist((reached[1].x, reached[1].y), points[1]) <= 0.05
    # Completed: the route moved on to the next leg, with the junction reported.
    pose = keys.get(bb, keys.POSE)  # the pose DriveManoeuvre judged done
    assert abs(wrap(pose.heading - final)) <= math.radians(2.0)
    assert keys.get(bb, keys.LEG) == 1
    assert manoeuvre(bb) is None
    assert keys.get(bb, keys.JUNCTIONS) == [
        {"junction": "J", "action": "right" if turn < 0 else "left", "ok": True}
    ]


def manoeuvre_points(ctx: TreeContext, destination: str) -> tuple[tuple[float, float], ...]:
    """The points PlanManoeuvre plans for W → ``destination`` (on a scratch blackboard)."""
    bb, _ = mission(ctx, destination)
    PlanManoeuvre(ctx, name="PlanScratch").tick_once()
    m = manoeuvre(bb)
    assert m is not None
    keys.put(bb, keys.MANOEUVRE, None)
    return m.points


def test_drive_manoeuvre_straight_has_no_turn_in_place(ctx: TreeContext) -> None:
    start = entry_pose(ctx, 7.5)
    points = manoeuvre_points(ctx, "E")
    phases, reached, bb, _ = drive_through(ctx, "E", start)
    assert phases == [("drive", i, 0) for i in range(len(points))]  # aimed along the lane throughout
    assert len(reached) == len(points)
    for pose, point in zip(reached, points, strict=True):
        assert math.dist((pose.x, pose.y), point) <= 0.05
        assert abs(pose.heading) < math.radians(1)
    assert keys.get(bb, keys.LEG) == 1


def test_drive_manoeuvre_fails_without_a_manoeuvre(ctx: TreeContext) -> None:
    bb, _ = mission(ctx, "S")
    script(bb, pose=entry_pose(ctx, 8.0))
    node = DriveManoeuvre(ctx)
    node.tick_once()
    assert node.status is Status.FAILURE


def pushed(ctx: TreeContext, heading_error_deg: float) -> tuple[Any, DriveManoeuvre]:
    """Driving to the corner (dead ahead, 1.32 m), the pose is turned ``heading_error_deg`` left."""
    bb, _ = mission(ctx, "S")
    points, final = expected_points(ctx, "S")
    keys.put(bb, keys.MANOEUVRE, Manoeuvre("J", Action.RIGHT, points, final, index=0, turning=False))
    node = DriveManoeuvre(ctx)
    script(bb, pose=entry_pose(ctx, 8.0, heading=math.radians(heading_error_deg)))
    node.tick_once()
    return bb, node


def test_drive_manoeuvre_re_aims_when_pushed_off_the_line(ctx: TreeContext) -> None:
    bb, node = pushed(ctx, 70.0)
    m = manoeuvre(bb)
    assert node.status is Status.RUNNING
    assert m is not None and (m.index, m.turning) == (0, True)
    cmd = command(bb)
    assert cmd.linear_mps == 0.0 and cmd.angular_radps < 0


@pytest.mark.parametrize("heading_error_deg", [100.0, 180.0])
def test_drive_manoeuvre_does_not_skip_a_point_it_faces_away_from(
    ctx: TreeContext, heading_error_deg: float
) -> None:
    bb, node = pushed(ctx, heading_error_deg)
    m = manoeuvre(bb)
    assert node.status is Status.RUNNING
    assert m is not None and m.index == 0, m
    cmd = command(bb)
    assert cmd.linear_mps == 0.0 and cmd.angular_radps < 0


def test_drive_manoeuvre_steers_off_a_wall_it_sees_too_close(ctx: TreeContext) -> None:
    """Driving to the corner on the map pose, tick by tick: while the estimate keeps the wall
    8 cm or more away the map path steers; closer, the wall-follow law does (away from it, even
    when the map pose says the path is clear); an angle it is unsure of counts as none."""
    bb, node = pushed(ctx, 0.0)
    points, _ = expected_points(ctx, "S")
    pose = entry_pose(ctx, 8.0)
    speed = ctx.junction_speed_mps
    on_path = limit(drive_to(pose, *points[0], speed)[0], speed, ctx.robot)
    for estimate, expected in [
        (wall(0.12, 0.05), on_path),
        (wall(0.06, 0.05), limit(wall_follow(0.06, 0.05, on_path.linear_mps, ctx.gains), speed, ctx.robot)),
        (wall(0.06, 0.05, visible=False), on_path),
        (
            wall(0.06, 0.05, angle_std_rad=math.radians(20)),
            limit(wall_follow(0.06, 0.0, on_path.linear_mps, ctx.gains), speed, ctx.robot),
        ),
        (wall(0.09, -0.05), on_path),
    ]:
        script(bb, pose=pose, state=perception(estimate))
        node.tick_once()
        assert node.status is Status.RUNNING
        cmd = command(bb)
        assert cmd == DriveCommand(pytest.approx(expected.linear_mps), pytest.approx(expected.angular_radps))
        if estimate.visible and estimate.distance_m < 0.08:
            assert cmd.angular_radps > 0  # away from the right wall


# ------------------------------------------------------------------------------ CompleteJunction


def test_complete_junction_moves_the_route_on(ctx: TreeContext) -> None:
    bb, _ = mission(ctx, "S")
    earlier = [{"junction": "X", "action": "left", "ok": True}]
    keys.put(bb, keys.JUNCTIONS, earlier)
    keys.put(bb, keys.MANOEUVRE, Manoeuvre("J", Action.RIGHT, ((0.0, 0.0),), 0.0, index=1))
    node = CompleteJunction()
    node.tick_once()
    assert node.status is Status.SUCCESS
    assert keys.get(bb, keys.LEG) == 1
    assert manoeuvre(bb) is None
    assert keys.get(bb, keys.JUNCTIONS) == [
        {"junction": "X", "action": "left", "ok": True},
        {"junction": "J", "action": "right", "ok": True},
    ]
    assert earlier == [{"junction": "X", "action": "left", "ok": True}]  # a new list, not mutated


# ------------------------------------------------------------------------------------ preemption


def test_collision_mid_manoeuvre_resumes_at_the_same_point(ctx: TreeContext) -> None:
    """Through the root: drive into the second segment of the right turn, bump, recover, resume."""
    bb, _ = mission(ctx, "S")
    root = create_root(ctx)
    pose, now = entry_pose(ctx, 7.5), 0.0

    def tick(**frame: Any) -> DriveCommand:
        nonlocal pose, now
        script(bb, frame=sensor_frame(now, **frame), state=perception(t=now), pose=pose, now=now)
        root.tick_once()
        cmd = command(bb)
        pose = moved(ctx.map, pose, cmd)
        now += DT
        return cmd

    driving = {
        "Safety": Status.FAILURE,
        "CollisionRecovery": Status.FAILURE,
        "Delivery": Status.RUNNING,
        "AtJunction": Status.RUNNING,
        "Intersection": Status.RUNNING,
        "DriveManoeuvre": Status.RUNNING,
        "WallFollow": Status.INVALID,
        "Idle": Status.INVALID,
    }
    # Approach and drive: until 60 ticks into the segment from the corner to the exit point.
    driven = 0
    for _ in range(2000):
        tick()
        assert root.status is Status.RUNNING
        assert_statuses(root, **driving)
        m = manoeuvre(bb)
        assert m is not None
        if m.index == 1 and not m.turning:
            driven += 1
            if driven == 60:
                break
    before, leg = manoeuvre(bb), keys.get(bb, keys.LEG)
    assert before is not None and (before.index, before.turning, leg) == (1, False, 0)
    at_bump = pose

    # The bump: recovery preempts the delivery; the manoeuvre's running leaf is stopped.
    cmd = tick(bump_left=True)
    assert_statuses(
        root,
        Safety=Status.FAILURE,
        CollisionRecovery=Status.RUNNING,
        Recover=Status.RUNNING,
        Delivery=Status.INVALID,
        AtJunction=Status.INVALID,
        Intersection=Status.INVALID,
        DriveManoeuvre=Status.INVALID,
        Idle=Status.INVALID,
    )
    assert cmd == DriveCommand(-0.1, 0.0)
    # Back off (the bumper opens as the robot leaves the obstacle): no turn-away mid-manoeuvre.
    for _ in range(200):
        cmd = tick()
        assert manoeuvre(bb) == before
        assert keys.get(bb, keys.LEG) == leg
        assert cmd.angular_radps == 0.0
        if root.status is Status.SUCCESS:
            assert_statuses(root, CollisionRecovery=Status.SUCCESS, Delivery=Status.INVALID)
            assert cmd == DriveCommand(0.0, 0.0)
            break
        assert_statuses(root, CollisionRecovery=Status.RUNNING, Delivery=Status.INVALID)
        assert cmd == DriveCommand(-0.1, 0.0)
    else:
        raise AssertionError("recovery did not finish")
    assert keys.get(bb, keys.RECOVERY) is None
    assert math.dist((pose.x, pose.y), (at_bump.x, at_bump.y)) == pytest.approx(0.12, abs=0.002)

    # Resume: the same manoeuvre, the same point, driving on towards it.
    cmd = tick()
    assert_statuses(root, **driving, PlanManoeuvre=Status.SUCCESS)
    resumed = manoeuvre(bb)
    assert resumed is not None
    assert (resumed.points, resumed.index) == (before.points, before.index)
    assert cmd.linear_mps > 0
    # ... and on to the junction's end.
    for _ in range(2000):
        tick()
        if keys.get(bb, keys.LEG) == 1:
            break
    assert keys.get(bb, keys.JUNCTIONS) == [{"junction": "J", "action": "right", "ok": True}]
    assert manoeuvre(bb) is None
