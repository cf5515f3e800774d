"""Collision recovery, tick by tick: back off a measured distance, turn away from the bumped side
(not mid-manoeuvre), and give up, stopped, after too many collisions.

``CollisionRecovery = Sequence[IsCollision?, Recover]``; the scripted pose is moved by each tick's
command for 15 ms, and the clock by 15 ms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import pytest
from py_trees.common import Status

from mailbot.messages import DriveCommand, MapPose
from mapping.planner import Action
from tests.trees.conftest import (
    DT,
    assert_statuses,
    board,
    command,
    lane_y,
    map_pose,
    moved,
    script,
    sensor_frame,
    sign,
)
from trees import keys
from trees.collision import IsCollision, Recovery, RecoveryParams, create_collision_recovery
from trees.context import TreeContext
from trees.manoeuvres import Manoeuvre
from trees.motion import wrap

BACK = DriveCommand(-0.1, 0.0)
TURN_AWAY = math.radians(25)


@dataclass
class Run:
    """A scripted robot under the CollisionRecovery subtree."""

    ctx: TreeContext
    bb: Any
    tree: Any
    pose: MapPose
    now: float = 100.0
    log: list[tuple[MapPose, DriveCommand]] = field(default_factory=list)  # (pose ticked on, command)

    def tick(self, **frame: Any) -> DriveCommand:
        script(self.bb, frame=sensor_frame(self.now, **frame), pose=self.pose, now=self.now)
        self.tree.tick_once()
        cmd = command(self.bb)
        self.log.append((self.pose, cmd))
        self.pose = moved(self.ctx.map, self.pose, cmd)
        self.now += DT
        return cmd


def make_run(ctx: TreeContext, params: RecoveryParams | None = None, heading: float = 0.3) -> Run:
    bb = board()
    keys.reset(None, 0.35)  # (recovery reads no route)
    pose = map_pose(ctx.map, -5.0, lane_y(ctx), heading, ("W", "J"))
    return Run(ctx, bb, create_collision_recovery(params), pose)


def recover(run: Run, max_ticks: int = 1000, **bump: Any) -> tuple[list[str], MapPose]:
    """Bump on the first tick, then (bumper open) tick to the end, asserting each tick.

    Returns the phases ("back", "turn", "done") one per tick and the pose where the bump was.
    """
    start = run.pose
    phases: list[str] = []
    for i in range(max_ticks):
        cmd = run.tick(**(bump if i == 0 else {}))
        recovery = keys.get(run.bb, keys.RECOVERY)
        if run.tree.status is Status.SUCCESS:
            assert_statuses(
                run.tree,
                CollisionRecovery=Status.SUCCESS,
                **{"IsCollision?": Status.SUCCESS},
                Recover=Status.SUCCESS,
            )
            assert cmd == DriveCommand(0.0, 0.0)
            assert recovery is None
            phases.append("done")
            return phases, start
        assert_statuses(
            run.tree,
            CollisionRecovery=Status.RUNNING,
            **{"IsCollision?": Status.SUCCESS},
            Recover=Status.RUNNING,
        )
        assert recovery is not None
        assert (recovery.x, recovery.y, recovery.heading) == (start.x, start.y, start.heading)
        if recovery.backing:
            assert cmd == BACK, (i, cmd)
            phases.append("back")
        else:
            assert cmd.linear_mps == 0.0 and cmd.angular_radps != 0.0, (i, cmd)
            phases.append("turn")
    raise AssertionError(f"no SUCCESS in {max_ticks} ticks")


def runs(phases: list[str]) -> list[str]:
    out: list[str] = []
    for phase in phases:
        if not out or out[-1] != phase:
            out.append(phase)
    return out


# ------------------------------------------------------------------------------------- IsCollision?


@pytest.mark.parametrize(
    ("bump", "recovering", "expected"),
    [
        ({}, False, Status.FAILURE),
        ({"bump_left": True}, False, Status.SUCCESS),
        ({"bump_right": True}, False, Status.SUCCESS),
        ({"bump_left": True, "bump_right": True}, False, Status.SUCCESS),
        ({}, True, Status.SUCCESS),  # a recovery under way holds the branch with the bumper open
        ({"light_bumper": (4095,) * 6}, False, Status.FAILURE),  # the light bumper is not a bump
    ],
)
def test_is_collision(bump: dict[str, Any], recovering: bool, expected: Status) -> None:
    bb = board()
    keys.reset(None, 0.35)
    if recovering:
        keys.put(bb, keys.RECOVERY, Recovery(0.0, 0.0, 0.0, 0.0, 0.0))
    script(bb, frame=sensor_frame(**bump))
    node = IsCollision()
    node.tick_once()
    assert node.status is expected


def test_is_collision_fails_before_the_first_frame() -> None:
    keys.reset(None, 0.35)
    node = IsCollision()
    node.tick_once()
    assert node.status is Status.FAILURE


def test_no_bump_leaves_the_command_alone(ctx: TreeContext) -> None:
    run = make_run(ctx)
    keys.put(run.bb, keys.COMMAND, DriveCommand(0.3, 0.1))
    script(run.bb, frame=sensor_frame(), pose=run.pose, now=run.now)
    run.tree.tick_once()
    assert_statuses(run.tree, CollisionRecovery=Status.FAILURE, Recover=Status.INVALID)
    assert command(run.bb) == DriveCommand(0.3, 0.1)
    assert keys.get(run.bb, keys.BUMPS) == []


# ----------------------------------------------------------------------------------------- Recover


@pytest.mark.parametrize(("bump", "turn"), [({"bump_left": True}, -1), ({"bump_right": True}, +1)])
def test_backs_off_then_turns_away_from_the_bumped_side(
    ctx: TreeContext, bump: dict[str, Any], turn: int
) -> None:
    run = make_run(ctx)
    t0 = run.now
    phases, start = recover(run, **bump)
    assert runs(phases) == ["back", "turn", "done"]
    # Backed straight off (0.1 m/s × 15 ms = 1.5 mm a tick), then turned one way only.
    assert 75 <= phases.count("back") <= 85
    assert keys.get(run.bb, keys.BUMPS) == [t0]
    turns = [cmd for _, cmd in run.log if cmd.linear_mps == 0.0 and cmd.angular_radps != 0.0]
    assert turns and all(sign(cmd.angular_radps) == turn for cmd in turns)
    # Turned away by 25° from the heading at the bump, to within the 2° tolerance.
    assert wrap(run.pose.heading - start.heading) == pytest.approx(turn * TURN_AWAY, abs=math.radians(2.5))


def test_back_off_distance_is_measured_on_the_pose(ctx: TreeContext) -> None:
    """Reverse while the pose is less than 0.12 m from where the bump was; stop reversing once it is."""
    run = make_run(ctx)
    _, start = recover(run, bump_left=True)
    for pose, cmd in run.log:
        behind = math.dist((pose.x, pose.y), (start.x, start.y))
        if cmd == BACK:
            assert behind < 0.12
        else:
            assert behind >= 0.12
    last_back = max(i for i, (_, cmd) in enumerate(run.log) if cmd == BACK)
    pose = run.log[last_back + 1][0]
    assert math.dist((pose.x, pose.y), (start.x, start.y)) == pytest.approx(0.12, abs=0.1 * DT)
    # Straight back along the heading at the bump.
    assert math.atan2(start.y - pose.y, start.x - pose.x) == pytest.approx(start.heading, abs=1e-6)


def test_both_bumpers_turn_by_the_full_angle(ctx: TreeContext) -> None:
    run = make_run(ctx)
    phases, start = recover(run, bump_left=True, bump_right=True)
    assert runs(phases) == ["back", "turn", "done"]
    assert abs(wrap(run.pose.heading - start.heading)) == pytest.approx(TURN_AWAY, abs=math.radians(2.5))


def test_mid_manoeuvre_backs_off_without_turning(ctx: TreeContext) -> None:
    run = make_run(ctx)
    m = Manoeuvre("J", Action.LEFT, ((0.68, -0.68), (0.68, 1.6)), math.pi / 2, index=1, turning=False)
    keys.put(run.bb, keys.MANOEUVRE, m)
    phases, start = recover(run, bump_left=True)
    assert runs(phases) == ["back", "done"]
    assert all(cmd.angular_radps == 0.0 for _, cmd in run.log)
    assert run.pose.heading == pytest.approx(start.heading)
    assert keys.get(run.bb, keys.MANOEUVRE) is m  # recovery never touches the manoeuvre


def test_bumper_held_closed_still_backs_off(ctx: TreeContext) -> None:
    """The bumper stays closed for the first ticks of the back-off: one collision, not many."""
    run = make_run(ctx)
    for i in range(10):
        cmd = run.tick(bump_left=True)
        assert run.tree.status is Status.RUNNING
        assert cmd == BACK, i
    assert len(keys.get(run.bb, keys.BUMPS)) == 1


def test_backing_off_gives_up_after_the_timeout(ctx: TreeContext) -> None:
    """Wedged (the pose does not move): reverse until the 8 s timeout, then finish, no turn."""
    run = make_run(ctx)
    t0 = run.now
    stuck = run.pose
    ticks = 0
    while True:
        run.pose = stuck
        cmd = run.tick(**({"bump_left": True} if ticks == 0 else {}))
        ticks += 1
        if run.tree.status is Status.SUCCESS:
            assert cmd == DriveCommand(0.0, 0.0)
            break
        assert run.tree.status is Status.RUNNING
        assert cmd == BACK
        assert ticks < 1000
    assert run.now - DT - t0 == pytest.approx(8.0, abs=DT + 1e-9)
    assert keys.get(run.bb, keys.RECOVERY) is None


# ------------------------------------------------------------------------------------------- stuck


def test_more_than_max_bumps_in_the_window_ends_the_mission(ctx: TreeContext) -> None:
    """Six collisions are recovered from; the seventh within 60 s stops the robot for good."""
    run = make_run(ctx)
    for n in range(1, 7):
        phases, _ = recover(run, bump_left=True)
        assert phases[-1] == "done", n
        assert len(keys.get(run.bb, keys.BUMPS)) == n
        assert keys.get(run.bb, keys.OUTCOME, None) is None
        run.now += 1.0
    cmd = run.tick(bump_left=True)
    assert_statuses(
        run.tree, CollisionRecovery=Status.FAILURE, **{"IsCollision?": Status.SUCCESS}, Recover=Status.FAILURE
    )
    assert cmd == DriveCommand(0.0, 0.0)
    outcome = keys.get(run.bb, keys.OUTCOME)
    assert isinstance(outcome, keys.Outcome)
    assert outcome.delivered is False
    assert outcome.reason is keys.OutcomeReason.STUCK
    assert outcome.text == "stuck: 7 collisions in 60 s"
    assert keys.get(run.bb, keys.RECOVERY) is None
    # Still bumped on the next tick: still stopped, still failed.
    cmd = run.tick(bump_left=True)
    assert run.tree.status is Status.FAILURE
    assert cmd == DriveCommand(0.0, 0.0)
    assert keys.get(run.bb, keys.OUTCOME).delivered is False


@pytest.mark.parametrize(("previous", "stuck"), [(5, False), (6, True)])
def test_max_bumps_boundary(ctx: TreeContext, previous: int, stuck: bool) -> None:
    run = make_run(ctx)
    keys.put(run.bb, keys.BUMPS, [run.now - 50.0 + i for i in range(previous)])
    cmd = run.tick(bump_right=True)
    assert (keys.get(run.bb, keys.OUTCOME, None) is not None) is stuck
    assert run.tree.status is (Status.FAILURE if stuck else Status.RUNNING)
    assert cmd == (DriveCommand(0.0, 0.0) if stuck else BACK)


def test_bumps_older_than_the_window_are_forgotten(ctx: TreeContext) -> None:
    run = make_run(ctx)
    old = [run.now - 61.0 - i for i in range(10)]
    keys.put(run.bb, keys.BUMPS, [*old, run.now - 30.0])
    phases, _ = recover(run, bump_left=True)
    assert runs(phases) == ["back", "turn", "done"]
    assert keys.get(run.bb, keys.OUTCOME, None) is None
    assert keys.get(run.bb, keys.BUMPS) == [pytest.approx(100.0 - 30.0), pytest.approx(100.0)]


def test_smaller_limits_from_the_params(ctx: TreeContext) -> None:
    run = make_run(ctx, RecoveryParams(max_bumps=1, window_s=10.0))
    phases, _ = recover(run, bump_left=True)
    assert phases[-1] == "done"
    run.now += 5.0
    cmd = run.tick(bump_left=True)
    assert run.tree.status is Status.FAILURE
    assert cmd == DriveCommand(0.0, 0.0)
    assert keys.get(run.bb, keys.OUTCOME) == keys.Outcome(
        False, keys.OutcomeReason.STUCK, "2 collisions in 10 s"
    )
