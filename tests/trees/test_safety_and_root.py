"""The root's priorities, tick by tick: Safety over CollisionRecovery over Delivery over Idle.

``Mailbot = Selector[Safety, CollisionRecovery, Delivery, Idle]``;
``Delivery = Selector[MissionOver, AtDestination, AtJunction, WallFollow]``.
"""

from __future__ import annotations

from typing import Any

import pytest
from py_trees.common import Status

from mailbot.messages import DriveCommand, MapPose
from mapping.planner import plan
from tests.trees.conftest import (
    DT,
    assert_statuses,
    board,
    command,
    lane_y,
    map_pose,
    moved,
    perception,
    script,
    sensor_frame,
)
from trees import keys
from trees.collision import Recovery
from trees.context import TreeContext
from trees.root import create_root
from trees.safety import IsHazard, create_safety

ZERO = DriveCommand(0.0, 0.0)
CRUISE = 0.35
HAZARDS = [
    pytest.param({"cliff": True}, False, id="cliff"),
    pytest.param({"wheel_drop_left": True}, False, id="wheel-drop-left"),
    pytest.param({"wheel_drop_right": True}, False, id="wheel-drop-right"),
    pytest.param({}, True, id="estop"),
]
FOLLOWING = {
    "Safety": Status.FAILURE,
    "CollisionRecovery": Status.FAILURE,
    "Delivery": Status.RUNNING,
    "MissionOver": Status.FAILURE,
    "AtDestination": Status.FAILURE,
    "AtJunction": Status.FAILURE,
    "WallFollow": Status.RUNNING,
    "FollowWall": Status.RUNNING,
    "Idle": Status.INVALID,
}


class Rig:
    """The root tree on the T map, mid-way along W→J on a W→S delivery, wall in sight."""

    def __init__(self, ctx: TreeContext, *, mission: bool = True) -> None:
        self.ctx = ctx
        self.bb = board()
        keys.reset(plan(ctx.map, "W", "S") if mission else None, CRUISE)
        self.root = create_root(ctx)
        self.pose: MapPose = map_pose(ctx.map, -7.0, lane_y(ctx), 0.0, ("W", "J"))
        self.now = 10.0

    def tick(self, estop: bool = False, **frame: Any) -> DriveCommand:
        script(
            self.bb,
            frame=sensor_frame(self.now, **frame),
            state=perception(t=self.now),
            pose=self.pose,
            now=self.now,
            estop=estop,
        )
        self.root.tick_once()
        cmd = command(self.bb)
        self.pose = moved(self.ctx.map, self.pose, cmd)
        self.now += DT
        return cmd


# ---------------------------------------------------------------------------------------- IsHazard?


@pytest.mark.parametrize(("frame", "estop"), [*HAZARDS, pytest.param({}, False, id="none")])
def test_is_hazard(frame: dict[str, Any], estop: bool) -> None:
    bb = board()
    script(bb, frame=sensor_frame(**frame), estop=estop)
    node = IsHazard()
    node.tick_once()
    assert node.status is (Status.SUCCESS if frame or estop else Status.FAILURE)


def test_safety_subtree_holds_still_while_the_hazard_lasts() -> None:
    bb = board()
    tree = create_safety()
    for cliff, expected in [
        (False, Status.FAILURE),
        (True, Status.RUNNING),
        (True, Status.RUNNING),
        (False, Status.FAILURE),
    ]:
        keys.put(bb, keys.COMMAND, DriveCommand(0.3, 0.0))
        script(bb, frame=sensor_frame(cliff=cliff))
        tree.tick_once()
        assert tree.status is expected
        assert_statuses(tree, **{"IsHazard?": Status.SUCCESS if cliff else Status.FAILURE})
        assert command(bb) == (ZERO if cliff else DriveCommand(0.3, 0.0))


# ------------------------------------------------------------------------------------------- root


def test_root_follows_the_wall_when_nothing_is_wrong(ctx: TreeContext) -> None:
    rig = Rig(ctx)
    for _ in range(3):
        cmd = rig.tick()
        assert rig.root.status is Status.RUNNING
        assert_statuses(rig.root, **FOLLOWING)
        assert cmd.linear_mps == pytest.approx(CRUISE)


@pytest.mark.parametrize(("frame", "estop"), HAZARDS)
def test_safety_wins_over_a_bump(ctx: TreeContext, frame: dict[str, Any], estop: bool) -> None:
    rig = Rig(ctx)
    assert rig.tick().linear_mps > 0  # driving
    for _ in range(3):  # the hazard and a bump together, held
        cmd = rig.tick(estop=estop, bump_left=True, **frame)
        assert rig.root.status is Status.RUNNING
        assert_statuses(
            rig.root,
            Safety=Status.RUNNING,
            **{"IsHazard?": Status.SUCCESS},
            SafetyStop=Status.RUNNING,
            CollisionRecovery=Status.INVALID,
            Delivery=Status.INVALID,
            WallFollow=Status.INVALID,
            FollowWall=Status.INVALID,
            Idle=Status.INVALID,
        )
        assert cmd == ZERO
        assert keys.get(rig.bb, keys.RECOVERY) is None  # no recovery started under a hazard
        assert keys.get(rig.bb, keys.BUMPS) == []
    # The hazard clears, the bumper is still closed: now the recovery runs.
    cmd = rig.tick(bump_left=True)
    assert_statuses(
        rig.root, Safety=Status.FAILURE, CollisionRecovery=Status.RUNNING, Delivery=Status.INVALID
    )
    assert cmd == DriveCommand(-0.1, 0.0)


def test_hazard_mid_recovery_pauses_it_and_the_recovery_resumes(ctx: TreeContext) -> None:
    rig = Rig(ctx)
    rig.tick(bump_right=True)
    for _ in range(10):
        assert rig.tick() == DriveCommand(-0.1, 0.0)
    recovery = keys.get(rig.bb, keys.RECOVERY)
    assert isinstance(recovery, Recovery) and recovery.backing
    for _ in range(5):
        assert rig.tick(cliff=True) == ZERO
        assert_statuses(
            rig.root, Safety=Status.RUNNING, CollisionRecovery=Status.INVALID, Recover=Status.INVALID
        )
        assert keys.get(rig.bb, keys.RECOVERY) == recovery  # kept for when the hazard clears
    assert rig.tick() == DriveCommand(-0.1, 0.0)
    assert_statuses(rig.root, Safety=Status.FAILURE, CollisionRecovery=Status.RUNNING)
    assert len(keys.get(rig.bb, keys.BUMPS)) == 1  # the same collision, not a new one


def test_bump_preempts_the_delivery(ctx: TreeContext) -> None:
    rig = Rig(ctx)
    rig.tick()
    assert_statuses(rig.root, **FOLLOWING)
    cmd = rig.tick(bump_left=True)
    assert rig.root.status is Status.RUNNING
    assert_statuses(
        rig.root,
        Safety=Status.FAILURE,
        CollisionRecovery=Status.RUNNING,
        **{"IsCollision?": Status.SUCCESS},
        Recover=Status.RUNNING,
        Delivery=Status.INVALID,
        WallFollow=Status.INVALID,
        OnTheWall=Status.INVALID,
        FollowWall=Status.INVALID,
        Idle=Status.INVALID,
    )
    assert cmd == DriveCommand(-0.1, 0.0)
    # Recovered (back off, turn away), the delivery takes over again on the following tick.
    for _ in range(500):
        rig.tick()
        if rig.root.status is Status.SUCCESS:
            break
        assert_statuses(rig.root, CollisionRecovery=Status.RUNNING, Delivery=Status.INVALID)
    assert_statuses(rig.root, CollisionRecovery=Status.SUCCESS, Delivery=Status.INVALID)
    assert command(rig.bb) == ZERO
    cmd = rig.tick()
    assert_statuses(rig.root, **FOLLOWING)
    assert cmd.linear_mps > 0


@pytest.mark.parametrize(
    "outcome",
    [
        keys.Outcome(True, keys.OutcomeReason.DELIVERED),
        keys.Outcome(False, keys.OutcomeReason.STUCK, "7 collisions in 60 s"),
    ],
)
def test_mission_over_holds_still(ctx: TreeContext, outcome: keys.Outcome) -> None:
    rig = Rig(ctx)
    rig.tick()
    assert_statuses(rig.root, **FOLLOWING)
    keys.put(rig.bb, keys.OUTCOME, outcome)
    for _ in range(3):
        cmd = rig.tick()
        assert rig.root.status is Status.RUNNING
        assert_statuses(
            rig.root,
            Safety=Status.FAILURE,
            CollisionRecovery=Status.FAILURE,
            Delivery=Status.RUNNING,
            MissionOver=Status.RUNNING,
            **{"IsMissionOver?": Status.SUCCESS},
            Hold=Status.RUNNING,
            AtDestination=Status.INVALID,
            AtJunction=Status.INVALID,
            WallFollow=Status.INVALID,
            FollowWall=Status.INVALID,
            Idle=Status.INVALID,
        )
        assert cmd == ZERO
        assert keys.get(rig.bb, keys.OUTCOME) == outcome


def test_stuck_recovery_ends_in_mission_over(ctx: TreeContext) -> None:
    """The seventh bump: recovery fails, the root falls to the delivery, which holds still."""
    rig = Rig(ctx)
    keys.put(rig.bb, keys.BUMPS, [rig.now - 10.0 + i for i in range(6)])
    cmd = rig.tick(bump_left=True)
    assert_statuses(
        rig.root,
        CollisionRecovery=Status.FAILURE,
        Recover=Status.FAILURE,
        Delivery=Status.RUNNING,
        MissionOver=Status.RUNNING,
        Idle=Status.INVALID,
    )
    assert cmd == ZERO
    assert keys.get(rig.bb, keys.OUTCOME).delivered is False


def test_idle_is_not_reached_while_a_mission_runs(ctx: TreeContext) -> None:
    rig = Rig(ctx)
    for _ in range(20):
        rig.tick()
        assert statuses_idle(rig) is Status.INVALID


def statuses_idle(rig: Rig) -> Status:
    return next(node.status for node in rig.root.iterate() if node.name == "Idle")


def test_root_idles_with_no_mission(ctx: TreeContext) -> None:
    rig = Rig(ctx, mission=False)  # no route, no outcome, no hazard, no bump
    for _ in range(3):
        cmd = rig.tick()
        assert rig.root.status is Status.RUNNING
        assert_statuses(
            rig.root, Safety=Status.FAILURE, CollisionRecovery=Status.FAILURE, Idle=Status.RUNNING
        )
        assert cmd == ZERO
