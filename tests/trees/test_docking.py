"""Docking and undocking, tick by tick; and whole deliveries to and from docks.

``Docking = Sequence[BeginDocking, DockPhase = Selector[OnDock = Sequence[IsOnDock?, Docked],
Staging = Sequence[IsStaging?, DriveToStaging, StagingReached], SeekDock]]``, in the delivery's
arrival branch when the destination has a dock; ``Undock = Sequence[IsUndocking?, BackOffDock,
PlanToLane, DriveToLane, Undocked]`` in the delivery before it. The map is ``tests.trees.docks``'s:
the dock at E stands at (6, 1) facing south, so a robot facing it heads north and the dock's left
(green) is east of its centre line.
"""

from __future__ import annotations

import math
from typing import Any

import pytest
from py_trees.common import Status

from mailbot.messages import DriveCommand, OiMode
from mailbot.sim import dock as sim_dock
from mailbot.sim.world import World
from mailbot.simulation import simulate
from mapping.geometry import dock_poses, dock_start
from mapping.planner import Action, plan
from mapping.store import load
from tests.trees.conftest import assert_statuses, sign
from tests.trees.docks import Rig, dock_context, hallway_pose, on_dock, sim_docks
from trees import docking as d
from trees import keys
from trees.context import TreeContext
from trees.docking import Docking, DockPhase, SeekDock, create_docking
from trees.motion import wrap
from trees.root import create_root
from trees.undock import UNDOCK_M, UNDOCK_SPEED_MPS

ZERO = DriveCommand(0.0, 0.0)
NORTH = math.pi / 2  # facing the dock at E
GREEN, RED, BOTH = 0xA0 | 0x04, 0xA0 | 0x08, 0xA0 | 0x0C
FF = 0x01


@pytest.fixture
def ctx() -> TreeContext:
    return dock_context()


def seeking(ctx: TreeContext, x: float, y: float, heading: float, *, centred: bool, **state: Any) -> Rig:
    """The root on a J → E delivery, the seek under way at (x, y) (a pose without error)."""
    rig = Rig(ctx, create_root(ctx), x, y, heading)
    keys.reset(plan(ctx.map, "J", "E"), 0.35)
    docking = Docking(
        "E", phase=DockPhase.SEEKING, seek_started_t=rig.now, centred_t=rig.now if centred else None, **state
    )
    keys.put(rig.bb, keys.DOCKING, docking)
    return rig


SEEKING = {
    "Battery": Status.FAILURE,
    "Delivery": Status.RUNNING,
    "AtDestination": Status.RUNNING,
    "ArriveAtDock": Status.RUNNING,
    "Docking": Status.RUNNING,
    "BeginDocking": Status.SUCCESS,
    "OnDock": Status.FAILURE,
    "Staging": Status.FAILURE,
    "SeekDock": Status.RUNNING,
    "ArriveAtStation": Status.INVALID,
    "WallFollow": Status.INVALID,
}


# ------------------------------------------------------------------------------ where docks are


def test_dock_poses_are_where_the_simulator_puts_its_docks(ctx: TreeContext) -> None:
    carleton = load("carleton").map
    for tmap in (ctx.map, carleton):
        world = World(tmap)
        poses = dock_poses(tmap, world.geometry)
        assert poses == {dk.junction: (dk.x, dk.y, dk.facing_rad) for dk in world.docks}
    assert set(dock_poses(carleton, World(carleton).geometry)) == {
        "UC",
        "Canal",
        "Mackenzie/Minto",
        "ResComms",
    }
    assert ctx.docks == {"N": pytest.approx((0.0, 11.0, -NORTH % (2 * math.pi))), "E": (6.0, 1.0, 3 * NORTH)}
    assert ctx.dock("S") is None and ctx.dock("E") == (6.0, 1.0, 3 * NORTH)


def test_green_is_the_docks_left_which_is_east_here(ctx: TreeContext) -> None:
    """The sign the seek's law rests on, from the simulator's dock model: facing the dock (north),
    east of its centre line is the robot's right and reads green."""
    dock = sim_docks(ctx)["E"]
    assert sim_dock.ir_character(dock, 6.3, 0.0) == GREEN  # east: the dock's left
    assert sim_dock.ir_character(dock, 5.7, 0.0) == RED  # west: its right
    assert sim_dock.ir_character(dock, 6.0, 0.0) == BOTH  # on the centre line
    assert sim_dock.ir_character(dock, 6.0, 0.6) == BOTH | FF
    # Facing north, the robot's right is east: to regain the line from green it must turn left (ω > 0).
    right_of_north = (math.cos(NORTH - math.pi / 2), math.sin(NORTH - math.pi / 2))
    assert right_of_north == pytest.approx((1.0, 0.0))


# ----------------------------------------------------------------------------------- the seek law


@pytest.mark.parametrize(
    ("code", "turn", "speed"),
    [
        pytest.param(GREEN, +1, d.SEEK_SPEED_MPS, id="green-only: turn left, towards the line"),
        pytest.param(RED, -1, d.SEEK_SPEED_MPS, id="red-only: turn right"),
        pytest.param(BOTH, 0, d.SEEK_SPEED_MPS, id="both: straight on"),
        pytest.param(BOTH | FF, 0, d.FORCE_FIELD_SPEED_MPS, id="force field: slower"),
        pytest.param(GREEN | FF, +1, d.FORCE_FIELD_SPEED_MPS, id="green in the force field"),
        pytest.param(RED | FF, -1, d.FORCE_FIELD_SPEED_MPS, id="red in the force field"),
    ],
)
def test_seek_steers_by_the_dock_ir(ctx: TreeContext, code: int, turn: int, speed: float) -> None:
    """Facing the dock, having found its line once: each character's command, tick after tick."""
    rig = seeking(ctx, 6.0, 0.3, NORTH, centred=True)
    for _ in range(3):
        cmd = rig.tick(dock_ir=code, home_base=False)
        assert rig.tree.status is Status.RUNNING
        assert_statuses(rig.tree, **SEEKING)
        assert cmd.linear_mps == pytest.approx(speed)
        assert sign(cmd.angular_radps, 1e-3) == turn, cmd
        assert abs(cmd.angular_radps) <= d.MAX_TURN_RADPS
        assert keys.get(rig.bb, keys.MODE) is OiMode.FULL
    if turn:  # the aim is STEER_RAD off the dock's heading: the heading error shrinks towards it
        assert 0 < turn * wrap(rig.heading - NORTH) < d.STEER_RAD


def test_seek_crosses_to_the_line_before_it_has_found_it(ctx: TreeContext) -> None:
    """Green only, no line found yet: turn in place to run along the dock's wall towards the line
    (west), then drive along it at the crossing speed."""
    rig = seeking(ctx, 6.0, 0.3, NORTH, centred=False)
    cmd = rig.tick(dock_ir=GREEN, home_base=False)
    assert_statuses(rig.tree, **SEEKING)
    assert cmd.linear_mps == 0.0 and cmd.angular_radps == pytest.approx(d.MAX_TURN_RADPS)
    for _ in range(400):
        cmd = rig.tick(dock_ir=GREEN, home_base=False)
        if cmd.linear_mps > 0:
            break
        assert cmd.angular_radps > 0
    assert cmd.linear_mps == pytest.approx(d.CROSS_SPEED_MPS)
    assert abs(wrap(rig.heading - (NORTH + d.CROSS_RAD))) <= d.TURN_IN_PLACE_RAD


def test_seek_with_nothing_seen_arcs_slowly_towards_the_dock(ctx: TreeContext) -> None:
    rig = seeking(ctx, 6.0, 0.3, NORTH - 0.5, centred=True)  # turned right of the dock's bearing
    for _ in range(3):
        cmd = rig.tick(dock_ir=0, home_base=False)
        assert_statuses(rig.tree, **SEEKING)
        assert cmd == DriveCommand(d.SEARCH_SPEED_MPS, d.SEARCH_TURN_RADPS)  # left, towards it
    rig = seeking(ctx, 6.0, 0.3, NORTH + 0.5, centred=True)
    assert rig.tick(dock_ir=0, home_base=False) == DriveCommand(d.SEARCH_SPEED_MPS, -d.SEARCH_TURN_RADPS)


def test_seek_notes_where_it_found_the_line(ctx: TreeContext) -> None:
    """First both lobes: the seek's clock restarts and the pose's offset from the line is kept;
    first force field on the line: its distance out, less the force field's reach."""
    rig = seeking(ctx, 6.1, 0.2, NORTH, centred=False)
    started = rig.now
    rig.tick(dock_ir=BOTH, home_base=False)
    docking = keys.get(rig.bb, keys.DOCKING)
    assert docking.centred_t == pytest.approx(started) and not docking.near
    assert docking.shift == pytest.approx((0.1, 0.0))  # east of the line is the dock's left
    y = rig.y
    rig.tick(dock_ir=BOTH | FF, home_base=False)
    docking = keys.get(rig.bb, keys.DOCKING)
    assert docking.near
    assert docking.shift == pytest.approx((0.1, (1.0 - y) - d.FORCE_FIELD_M))  # out = 1 − y here
    # A retry stages there: on the line as the pose saw it, STAGING_M out from the force field's
    # edge less its reach.
    assert d.staging_point(ctx, "E", docking.shift) == pytest.approx((6.1, y - d.STAGING_M + d.FORCE_FIELD_M))


# ------------------------------------------------------------------------------------ on the dock


def test_on_the_contacts_passive_stopped_and_docked(ctx: TreeContext) -> None:
    rig = seeking(ctx, *on_dock(ctx, "E"), centred=True)
    cmd = rig.tick(dock_ir=BOTH | FF, home_base=True)
    assert rig.tree.status is Status.SUCCESS
    assert_statuses(
        rig.tree,
        Docking=Status.SUCCESS,
        OnDock=Status.SUCCESS,
        Docked=Status.SUCCESS,
        Staging=Status.INVALID,
        SeekDock=Status.INVALID,
    )
    assert cmd == ZERO
    assert keys.get(rig.bb, keys.MODE) is OiMode.PASSIVE  # the Create charges only in Passive
    assert keys.get(rig.bb, keys.OUTCOME) == keys.Outcome(True, keys.OutcomeReason.DOCKED)
    assert keys.get(rig.bb, keys.DOCKING) is None and keys.get(rig.bb, keys.MANOEUVRE) is None
    assert keys.get(rig.bb, keys.JUNCTIONS) == [{"junction": "E", "action": "arrive", "ok": True}]
    # And it stays there: the mission is over.
    cmd = rig.tick(dock_ir=BOTH | FF, home_base=True)
    assert_statuses(rig.tree, MissionOver=Status.RUNNING, Hold=Status.RUNNING, Undock=Status.INVALID)
    assert cmd == ZERO and keys.get(rig.bb, keys.MODE) is OiMode.PASSIVE


def test_a_charge_stop_docks_without_ending_the_mission(ctx: TreeContext) -> None:
    rig = seeking(ctx, *on_dock(ctx, "E"), centred=True)
    keys.put(rig.bb, keys.BATTERY_STOP, "E")
    keys.put(rig.bb, keys.DESTINATION, "S")
    rig.tick(dock_ir=BOTH | FF, home_base=True)
    assert_statuses(rig.tree, Docked=Status.SUCCESS)
    assert keys.get(rig.bb, keys.MODE) is OiMode.PASSIVE
    assert keys.get(rig.bb, keys.OUTCOME) is None
    assert keys.get(rig.bb, keys.JUNCTIONS) == []  # the battery's Charge reports the stop, once charged


# ------------------------------------------------------------------------------------ whole docking


def dock_from_the_hallway(
    ctx: TreeContext, pose_error: tuple[float, float] = (0.0, 0.0)
) -> tuple[Rig, list[str]]:
    """J → E from the lane 3 m before E's centre, through the root, to the contacts; asserting
    every tick. Returns the rig and the phases run-length compressed."""
    x, y, heading = hallway_pose(ctx, "J", "E", 3.0)
    rig = Rig(ctx, create_root(ctx), x - pose_error[0], y - pose_error[1], heading, pose_error=pose_error)
    keys.reset(plan(ctx.map, "J", "E"), 0.35)
    phases: list[str] = []
    for _ in range(6000):
        before = keys.get(rig.bb, keys.DOCKING)
        code = rig.ir()
        cmd = rig.tick()
        docking = keys.get(rig.bb, keys.DOCKING)
        assert keys.get(rig.bb, keys.BUMPS) == [], "bumped"
        if keys.get(rig.bb, keys.OUTCOME) is not None:
            assert_statuses(rig.tree, Docked=Status.SUCCESS)
            assert cmd == ZERO
            phases.append("docked")
            return rig, phases
        if before is None and docking is None:
            phase = "lane"
            assert_statuses(rig.tree, WallFollow=Status.RUNNING, Docking=Status.INVALID)
        elif before is None or before.phase is DockPhase.STAGING:
            phase = "staging"
            reached = docking is not None and docking.phase is DockPhase.SEEKING
            assert_statuses(
                rig.tree,
                DriveToStaging=Status.SUCCESS if reached else Status.RUNNING,
                StagingReached=Status.SUCCESS if reached else Status.INVALID,
                SeekDock=Status.INVALID,
            )
            if reached:  # facing the dock at the staging point
                assert cmd == ZERO
                assert abs(wrap(rig.heading - NORTH)) <= math.radians(2.5)
        else:
            phase = "seek"
            assert_statuses(rig.tree, **SEEKING)
            assert cmd.linear_mps in (
                0.0,
                d.SEEK_SPEED_MPS,
                d.FORCE_FIELD_SPEED_MPS,
                d.CROSS_SPEED_MPS,
                d.SEARCH_SPEED_MPS,
            )
            assert code & 0x0C, "the seek lost the beams"
        assert docking is None or docking.attempt == 1
        if not phases or phases[-1] != phase:
            phases.append(phase)
    raise AssertionError(f"not docked; phases {phases}")


def test_docks_from_the_hallway(ctx: TreeContext) -> None:
    rig, phases = dock_from_the_hallway(ctx)
    assert phases == ["lane", "staging", "seek", "docked"]
    assert keys.get(rig.bb, keys.OUTCOME) == keys.Outcome(True, keys.OutcomeReason.DOCKED)
    assert keys.get(rig.bb, keys.MODE) is OiMode.PASSIVE
    assert rig.on_contacts()
    assert abs(rig.x - 6.0) <= sim_dock.CONTACT_LATERAL_M


@pytest.mark.slow
@pytest.mark.parametrize("error", [0.4, -0.4])
def test_docks_when_the_pose_is_off_along_the_wall(ctx: TreeContext, error: float) -> None:
    """The map pose 0.4 m east (west) of the truth: staging lands off the line, on the red (green)
    side, and the seek crosses to it first."""
    rig, phases = dock_from_the_hallway(ctx, pose_error=(error, 0.0))
    assert phases == ["lane", "staging", "seek", "docked"]
    assert rig.on_contacts()


@pytest.mark.parametrize(("code", "goes_on"), [(BOTH | FF, True), (BOTH, False)])
def test_homing_the_dock_ahead_is_the_dock_inside_its_force_field(
    ctx: TreeContext, code: int, goes_on: bool
) -> None:
    """0.3 m from the dock on its centre line, the map pose 0.35 m further out (beacons lost to
    people on the way): the light bumper sees the dock 0.13 m ahead, where the pose puts nothing.
    Inside the force field (the dock's own beam says so) the seek creeps on; outside it, a return
    nearer than the dock is something in the way."""
    dock = ctx.dock("E")
    assert dock is not None
    rig = seeking(ctx, dock[0], dock[1] - 0.3, NORTH, centred=True, near=True)
    rig.pose_error = (0.0, -0.35)
    ahead = 0.3 - ctx.body_radius_m
    cmd = rig.tick(dock_ir=code, light_m=(None, None, ahead, ahead, None, None))
    assert_statuses(rig.tree, **SEEKING)
    assert (cmd.linear_mps > 0) is goes_on
    assert (keys.get(rig.bb, keys.BLOCKED) is None) is goes_on


# ------------------------------------------------------------------------------------------ retries


def test_a_bump_during_the_seek_backs_off_then_stages_again(ctx: TreeContext) -> None:
    rig = seeking(ctx, 6.0, 0.6, NORTH, centred=True)
    rig.tick()
    cmd = rig.tick(bump_left=True, bump_right=True)
    assert_statuses(
        rig.tree, CollisionRecovery=Status.RUNNING, Recover=Status.RUNNING, Docking=Status.INVALID
    )
    assert cmd == DriveCommand(-0.1, 0.0)
    for _ in range(400):  # the recovery backs off (and turns away: no manoeuvre is under way)
        cmd = rig.tick()
        if rig.tree.status is Status.SUCCESS:
            assert_statuses(rig.tree, CollisionRecovery=Status.SUCCESS, Delivery=Status.INVALID)
            break
        assert keys.get(rig.bb, keys.DOCKING).attempt == 1
    else:
        raise AssertionError("the recovery did not finish")
    # The seek sees the bump: attempt 2, from the staging point, facing the dock.
    cmd = rig.tick()
    assert_statuses(rig.tree, **SEEKING)
    assert cmd == ZERO
    docking = keys.get(rig.bb, keys.DOCKING)
    assert (docking.attempt, docking.phase, docking.seek_started_t) == (2, DockPhase.STAGING, None)
    manoeuvre = keys.get(rig.bb, keys.MANOEUVRE)
    assert manoeuvre.points == (pytest.approx(d.staging_point(ctx, "E", docking.shift)),)
    assert manoeuvre.final_heading == pytest.approx(NORTH)
    cmd = rig.tick()
    assert_statuses(rig.tree, Staging=Status.RUNNING, DriveToStaging=Status.RUNNING, SeekDock=Status.INVALID)
    assert cmd.linear_mps == 0.0 and cmd.angular_radps != 0.0  # turning to face the staging point


@pytest.mark.parametrize("centred", [False, True])
def test_no_contact_in_time_is_a_failed_attempt(ctx: TreeContext, centred: bool) -> None:
    """No contact within SEEK_TIMEOUT_S of finding the line, or no line within SEEK_TIMEOUT_S of
    the seek's start (one lobe only all along): attempt 2, from staging."""
    code = BOTH if centred else GREEN
    rig = seeking(ctx, 6.0, 0.5, NORTH, centred=centred)
    rig.now += d.SEEK_TIMEOUT_S - 0.1
    rig.tick(dock_ir=code, home_base=False)
    assert keys.get(rig.bb, keys.DOCKING).attempt == 1
    rig.now += 0.2
    cmd = rig.tick(dock_ir=code, home_base=False)
    assert_statuses(rig.tree, SeekDock=Status.RUNNING)
    assert cmd == ZERO
    assert keys.get(rig.bb, keys.DOCKING) == Docking(
        "E", attempt=2, shift=keys.get(rig.bb, keys.DOCKING).shift
    )


def test_three_failed_attempts_fail_the_mission(ctx: TreeContext) -> None:
    rig = seeking(ctx, 6.0, 0.5, NORTH, centred=True, attempt=3)
    rig.tick(bump_left=True)
    for _ in range(400):
        rig.tick()
        if keys.get(rig.bb, keys.RECOVERY) is None:
            break
    cmd = rig.tick()
    assert rig.tree.status is Status.RUNNING
    assert_statuses(  # held still this tick: no fall-through to the station's path or wall follow
        rig.tree,
        SeekDock=Status.RUNNING,
        ArriveAtStation=Status.INVALID,
        Arrive=Status.INVALID,
        WallFollow=Status.INVALID,
    )
    assert cmd == ZERO
    assert keys.get(rig.bb, keys.OUTCOME) == keys.Outcome(False, keys.OutcomeReason.COULD_NOT_DOCK)
    assert keys.get(rig.bb, keys.DOCKING) is None and keys.get(rig.bb, keys.MANOEUVRE) is None
    rig.tick()
    assert_statuses(rig.tree, MissionOver=Status.RUNNING, Hold=Status.RUNNING)


def test_seek_outside_a_seek_fails(ctx: TreeContext) -> None:
    rig = seeking(ctx, 6.0, 0.5, NORTH, centred=True)
    keys.put(rig.bb, keys.DOCKING, Docking("E"))  # staging
    node = SeekDock(ctx, name="LoneSeek")
    node.tick_once()
    assert node.status is Status.FAILURE


def test_a_destination_without_a_dock_arrives_at_the_station(ctx: TreeContext) -> None:
    rig = Rig(ctx, create_root(ctx), *hallway_pose(ctx, "J", "S", 7.6))
    keys.reset(plan(ctx.map, "J", "S"), 0.35)
    rig.tick()
    assert_statuses(
        rig.tree,
        ArriveAtDock=Status.FAILURE,
        ArriveAtStation=Status.RUNNING,
        Arrive=Status.RUNNING,
        Docking=Status.INVALID,
    )
    assert keys.get(rig.bb, keys.DOCKING) is None


def test_a_run_told_not_to_dock_arrives_at_a_dock_stations_square_and_stops(ctx: TreeContext) -> None:
    """A fleet order's stop at a station with a dock, whose dock is not the robot's to take
    (``dock_at_end`` false): it stops at the station like any other, and never seeks the dock."""
    rig = Rig(ctx, create_root(ctx), *hallway_pose(ctx, "J", "E", 3.0))
    keys.reset(plan(ctx.map, "J", "E"), 0.35, dock_at_end=False)
    arriving = False
    for tick in range(3000):
        cmd = rig.tick()
        assert keys.get(rig.bb, keys.DOCKING) is None, tick
        assert not rig.on_contacts(), tick
        outcome = keys.get(rig.bb, keys.OUTCOME)
        if outcome is not None:
            break
        statuses = {node.name: node.status for node in rig.tree.iterate()}
        assert statuses["ArriveAtDock"] in (Status.INVALID, Status.FAILURE), tick
        assert statuses["Docking"] is Status.INVALID, tick
        arriving = arriving or statuses["ArriveAtStation"] is Status.RUNNING
    else:
        raise AssertionError("never arrived")
    assert arriving  # by the station's own path
    assert outcome == keys.Outcome(True, keys.OutcomeReason.DELIVERED)
    assert cmd == ZERO
    assert keys.get(rig.bb, keys.MODE) is OiMode.FULL
    assert math.hypot(rig.x - 6.0, rig.y - 0.0) < 1.0  # in E's square, short of the dock at (6, 1)


def test_a_charge_stop_docks_even_where_the_run_was_told_not_to(ctx: TreeContext) -> None:
    rig = Rig(ctx, create_root(ctx), *hallway_pose(ctx, "J", "E", 3.0))
    keys.reset(plan(ctx.map, "J", "E"), 0.35, dock_at_end=False)
    keys.put(rig.bb, keys.BATTERY_STOP, "E")
    keys.put(rig.bb, keys.DESTINATION, "S")
    for _ in range(3000):
        rig.tick()
        if keys.get(rig.bb, keys.DOCKING) is not None:
            break
        assert keys.get(rig.bb, keys.OUTCOME) is None
    assert_statuses(rig.tree, ArriveAtDock=Status.RUNNING, BeginDocking=Status.SUCCESS)


def test_the_docking_subtree_alone_plans_staging_by_the_lane(ctx: TreeContext) -> None:
    rig = Rig(ctx, create_docking(ctx), *hallway_pose(ctx, "J", "E", 3.6))
    keys.reset(plan(ctx.map, "J", "E"), 0.35)
    rig.tick()
    manoeuvre = keys.get(rig.bb, keys.MANOEUVRE)
    entry_x = 6.0 - 1.0 + d.ENTRY_INSIDE_M
    assert manoeuvre.points == (
        pytest.approx((entry_x, -1.0 + ctx.lane_offset_m)),  # on the lane just inside the square
        pytest.approx((6.0, 1.0 - d.STAGING_M)),
    )
    assert (manoeuvre.junction, manoeuvre.action) == ("E", Action.ARRIVE)


# ----------------------------------------------------------------------------------------- undock


def test_undock_full_mode_then_reverse_half_a_metre_then_out_to_the_lane(ctx: TreeContext) -> None:
    """On E's contacts with a delivery E → W: Full, reverse 0.5 m by the pose, then the path out to
    E → J's lane (north side, heading west), and wall follow from there."""
    rig = Rig(ctx, create_root(ctx), *on_dock(ctx, "E"))
    keys.reset(plan(ctx.map, "E", "W"), 0.35)
    keys.put(rig.bb, keys.MODE, OiMode.PASSIVE)  # as it was left, charging
    assert rig.on_contacts()
    x0, y0 = rig.x, rig.y
    backing = {
        "Undock": Status.RUNNING,
        "IsUndocking?": Status.SUCCESS,
        "BackOffDock": Status.RUNNING,
        "PlanToLane": Status.INVALID,
        "AtDestination": Status.INVALID,
        "WallFollow": Status.INVALID,
    }
    ticks = 0
    while math.hypot(rig.x - x0, rig.y - y0) < UNDOCK_M - 1e-9:
        cmd = rig.tick()
        ticks += 1
        assert_statuses(rig.tree, **backing)
        assert keys.get(rig.bb, keys.MODE) is OiMode.FULL  # Safe on a powered dock would trip to Passive
        assert cmd == DriveCommand(-UNDOCK_SPEED_MPS, 0.0)
        assert keys.get(rig.bb, keys.UNDOCK) is not None
    assert ticks == pytest.approx(UNDOCK_M / UNDOCK_SPEED_MPS / 0.015, abs=2)
    assert not rig.on_contacts()
    assert math.hypot(rig.x - x0, rig.y - y0) == pytest.approx(UNDOCK_M, abs=0.002)
    # Backed off: the path to the lane, driven by the path driver.
    cmd = rig.tick()
    assert_statuses(
        rig.tree, BackOffDock=Status.SUCCESS, PlanToLane=Status.SUCCESS, DriveToLane=Status.RUNNING
    )
    assert cmd.linear_mps > 0 and cmd.angular_radps == pytest.approx(0.0, abs=1e-6)  # the lane is dead ahead
    lane_y = 1.0 - ctx.lane_offset_m
    manoeuvre = keys.get(rig.bb, keys.MANOEUVRE)
    assert manoeuvre.points == (pytest.approx((6.0, lane_y)), pytest.approx((6.0 - 1.0 - 0.3, lane_y)))
    assert manoeuvre.final_heading == pytest.approx(math.pi)
    for _ in range(3000):
        cmd = rig.tick()
        if keys.get(rig.bb, keys.UNDOCK) is None:
            break
        assert_statuses(rig.tree, DriveToLane=Status.RUNNING, WallFollow=Status.INVALID)
    assert_statuses(rig.tree, Undocked=Status.SUCCESS)
    assert cmd == ZERO and keys.get(rig.bb, keys.MANOEUVRE) is None
    assert (rig.x, rig.y) == (pytest.approx(4.7, abs=0.05), pytest.approx(lane_y, abs=0.05))
    assert abs(wrap(rig.heading - math.pi)) <= math.radians(2)
    # Wall follow takes the first leg on.
    cmd = rig.tick()
    assert_statuses(rig.tree, Undock=Status.FAILURE, WallFollow=Status.RUNNING)
    assert cmd.linear_mps > 0


def test_a_run_that_starts_facing_into_a_dead_end_station_turns_out_to_the_lane(ctx: TreeContext) -> None:
    """Arrived at S (a dead end without a dock) from J, level with its centre and facing south: a
    run S → W first crosses to S → J's lane and faces north, with no reverse, and the leg is still
    the first. Wall followed from where it stood, it drove on south into the dead end."""
    x0, y0, heading0 = hallway_pose(ctx, "J", "S", 10.0)
    assert heading0 == pytest.approx(-NORTH)
    rig = Rig(ctx, create_root(ctx), x0, y0, heading0)
    keys.reset(plan(ctx.map, "S", "W"), 0.35)
    lane_x = 1.0 - ctx.lane_offset_m  # S → J's lane, east of the centreline
    cmd = rig.tick()
    assert_statuses(
        rig.tree,
        **{"IsUndocking?": Status.SUCCESS},
        BackOffDock=Status.SUCCESS,
        PlanToLane=Status.SUCCESS,
        DriveToLane=Status.RUNNING,
        WallFollow=Status.INVALID,
    )
    undock = keys.get(rig.bb, keys.UNDOCK)
    assert undock is not None and not undock.reversing
    assert cmd.linear_mps == 0 and cmd.angular_radps > 0  # turning left in place, towards the lane
    manoeuvre = keys.get(rig.bb, keys.MANOEUVRE)
    assert manoeuvre.points == (pytest.approx((lane_x, -10.0)), pytest.approx((lane_x, -10.0 + 1.0 + 0.3)))
    assert manoeuvre.final_heading == pytest.approx(NORTH)
    for _ in range(3000):
        cmd = rig.tick()
        assert cmd.linear_mps >= 0  # it never backs
        assert keys.get(rig.bb, keys.LEG) == 0
        if keys.get(rig.bb, keys.UNDOCK) is None:
            break
        assert_statuses(rig.tree, DriveToLane=Status.RUNNING, WallFollow=Status.INVALID)
    assert_statuses(rig.tree, Undocked=Status.SUCCESS)
    assert (rig.x, rig.y) == (pytest.approx(lane_x, abs=0.05), pytest.approx(-8.7, abs=0.05))
    assert abs(wrap(rig.heading - NORTH)) <= math.radians(2)
    cmd = rig.tick()
    assert_statuses(rig.tree, Undock=Status.FAILURE, WallFollow=Status.RUNNING)
    assert cmd.linear_mps > 0 and keys.get(rig.bb, keys.UNDOCK) is None


def test_a_run_that_leaves_a_station_at_a_right_angle_turns_into_the_hallway_first(ctx: TreeContext) -> None:
    """Arrived at J from W (level with its centre, facing east), a run J → N turns left into N's
    lane inside the square and leaves facing north, rather than following a wall east."""
    x0, y0, heading0 = hallway_pose(ctx, "W", "J", 10.0)
    rig = Rig(ctx, create_root(ctx), x0, y0, heading0)
    keys.reset(plan(ctx.map, "J", "N"), 0.35)
    cmd = rig.tick()
    assert_statuses(rig.tree, DriveToLane=Status.RUNNING)
    assert cmd.linear_mps == 0 and cmd.angular_radps > 0
    lane_x = 1.0 - ctx.lane_offset_m  # J → N's lane, east of its centreline
    manoeuvre = keys.get(rig.bb, keys.MANOEUVRE)
    assert manoeuvre.points == (pytest.approx((lane_x, 0.0)), pytest.approx((lane_x, 1.3)))
    for _ in range(3000):
        rig.tick()
        if keys.get(rig.bb, keys.UNDOCK) is None:
            break
    assert (rig.x, rig.y) == (pytest.approx(lane_x, abs=0.05), pytest.approx(1.3, abs=0.05))
    assert abs(wrap(rig.heading - NORTH)) <= math.radians(2)
    assert keys.get(rig.bb, keys.LEG) == 0


@pytest.mark.parametrize(
    ("along", "heading"),
    [
        pytest.param(1.0 + 0.3, NORTH, id="a station start: past the square, facing down the hallway"),
        pytest.param(0.0, NORTH + math.radians(40), id="in the square, facing nearly down it"),
        pytest.param(3.0, -NORTH, id="out of the square, facing back"),
    ],
)
def test_no_departure_path_where_the_robot_already_faces_its_way_or_has_left(
    ctx: TreeContext, along: float, heading: float
) -> None:
    x, y, _ = hallway_pose(ctx, "S", "J", along)
    rig = Rig(ctx, create_root(ctx), x, y, heading)
    keys.reset(plan(ctx.map, "S", "W"), 0.35)
    rig.tick()
    assert keys.get(rig.bb, keys.UNDOCK) is None
    assert_statuses(rig.tree, **{"IsUndocking?": Status.FAILURE})


@pytest.mark.parametrize("state", ["outcome", "charge stop", "docking"])
def test_no_undock_while_the_robot_is_meant_to_stay(ctx: TreeContext, state: str) -> None:
    rig = Rig(ctx, create_root(ctx), *on_dock(ctx, "E"))
    keys.reset(plan(ctx.map, "E", "W"), 0.35)
    key, value = {
        "outcome": (keys.OUTCOME, keys.Outcome(True, keys.OutcomeReason.DOCKED)),
        "charge stop": (keys.BATTERY_STOP, "E"),
        "docking": (keys.DOCKING, Docking("E", phase=DockPhase.SEEKING, seek_started_t=rig.now)),
    }[state]
    keys.put(rig.bb, key, value)
    cmd = rig.tick(home_base=True)
    assert keys.get(rig.bb, keys.UNDOCK) is None
    assert cmd != DriveCommand(-UNDOCK_SPEED_MPS, 0.0)
    expected = {
        "outcome": {"MissionOver": Status.RUNNING, "Undock": Status.INVALID},
        "charge stop": {"Charge": Status.RUNNING, "Delivery": Status.INVALID},  # charging, above
        "docking": {"IsUndocking?": Status.FAILURE},
    }[state]
    assert_statuses(rig.tree, **expected)


# ----------------------------------------------------------------------------- whole simulations
# (UC → Canal, to a dock station, is `mailbot sim`'s own check in tests/test_sim_cli.py: it ends
# "docked", on the contacts, without a collision.)


@pytest.mark.slow
def test_simulated_delivery_to_a_dock_at_the_side_of_a_square() -> None:
    summary = simulate(load("carleton").map, "Frontenac", "Mackenzie/Minto", seed=0)
    assert (summary.outcome, summary.reason) == ("delivered", "docked"), summary
    assert summary.docked is True
    assert summary.collisions == 0
    assert list(summary.junctions) == [{"junction": "Mackenzie/Minto", "action": "arrive", "ok": True}]


@pytest.mark.slow
def test_simulated_delivery_from_a_dock_undocks_and_delivers() -> None:
    tmap = load("carleton").map
    world = World(tmap)
    start = dock_start(tmap, world.geometry, "Canal")
    assert start is not None
    [dock] = [dk for dk in world.docks if dk.junction == "Canal"]
    assert sim_dock.on_contacts(dock, start.x, start.y, start.heading, BODY_RADIUS)
    summary = simulate(tmap, "Canal", "UC", seed=0)
    assert (summary.outcome, summary.reason) == ("delivered", "docked"), summary  # UC has a dock too
    assert summary.docked is True
    assert summary.collisions == 0
    assert summary.path == ("Canal", "UC")
    assert summary.distance_m > 75  # it left the dock at Canal and drove the hallway


BODY_RADIUS = 0.17
