"""Collision recovery: get free of what the bumper hit, then let the interrupted task resume.

Back off a measured distance (odometry), then turn away from the bumped side, unless a junction
manoeuvre was interrupted: its path driver re-aims from wherever the robot ends up, so a turn
there would only fight it. More than ``max_bumps`` collisions within ``window_s`` is a fault:
the robot stops, reports, and waits (the mission ends failed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import py_trees
from py_trees.common import Status

from mailbot.messages import DriveCommand, MapPose
from trees import keys
from trees.motion import turn_towards


@dataclass(frozen=True, slots=True)
class Recovery:
    started_t: float
    x: float
    y: float
    heading: float
    turn_rad: float  # signed; 0 when no turn follows the back-off
    backing: bool = True


@dataclass(frozen=True, slots=True)
class RecoveryParams:
    back_off_m: float = 0.12
    back_speed_mps: float = 0.1
    turn_away_rad: float = math.radians(25)
    max_bumps: int = 6
    window_s: float = 60.0
    timeout_s: float = 8.0


class IsCollision(py_trees.behaviour.Behaviour):
    """A bumper is pressed, or a recovery is under way."""

    def __init__(self, name: str = "IsCollision?") -> None:
        super().__init__(name)
        self.bb = keys.attach(self, read=(keys.FRAME, keys.RECOVERY))

    def update(self) -> Status:
        frame = keys.get(self.bb, keys.FRAME, None)
        busy = keys.get(self.bb, keys.RECOVERY) is not None
        return Status.SUCCESS if busy or (frame is not None and frame.base.bumped) else Status.FAILURE


class Recover(py_trees.behaviour.Behaviour):
    def __init__(self, params: RecoveryParams | None = None, name: str = "Recover") -> None:
        super().__init__(name)
        self.params = params or RecoveryParams()
        self.bb = keys.attach(
            self,
            read=(keys.FRAME, keys.POSE, keys.NOW, keys.MANOEUVRE),
            write=(keys.RECOVERY, keys.BUMPS, keys.COMMAND, keys.OUTCOME),
        )

    def _begin(self, now: float, pose: MapPose) -> Recovery | None:
        p = self.params
        bumps = [t for t in keys.get(self.bb, keys.BUMPS) if t > now - p.window_s] + [now]
        keys.put(self.bb, keys.BUMPS, bumps)
        if len(bumps) > p.max_bumps:
            stuck = keys.Outcome(
                False, keys.OutcomeReason.STUCK, f"{len(bumps)} collisions in {p.window_s:g} s"
            )
            keys.put(self.bb, keys.OUTCOME, stuck)
            return None
        base = keys.get(self.bb, keys.FRAME).base
        left, right = base.bump_left, base.bump_right
        turn = 0.0
        if keys.get(self.bb, keys.MANOEUVRE) is None:
            turn = -p.turn_away_rad if left and not right else p.turn_away_rad  # away from the bumped side
        return Recovery(now, pose.x, pose.y, pose.heading, turn)

    def update(self) -> Status:
        now = keys.get(self.bb, keys.NOW, 0.0)
        pose = keys.get(self.bb, keys.POSE, None)
        if pose is None:
            return Status.FAILURE
        recovery = keys.get(self.bb, keys.RECOVERY)
        if recovery is None:
            recovery = self._begin(now, pose)
            if recovery is None:
                keys.put(self.bb, keys.COMMAND, DriveCommand())
                return Status.FAILURE
            keys.put(self.bb, keys.RECOVERY, recovery)
        p = self.params
        if recovery.backing:
            if (
                math.hypot(pose.x - recovery.x, pose.y - recovery.y) < p.back_off_m
                and now - recovery.started_t < p.timeout_s
            ):
                keys.put(self.bb, keys.COMMAND, DriveCommand(-p.back_speed_mps, 0.0))
                self.feedback_message = "backing off"
                return Status.RUNNING
            recovery = replace(recovery, backing=False)
            keys.put(self.bb, keys.RECOVERY, recovery)
        if recovery.turn_rad:
            command, error = turn_towards(pose.heading, recovery.heading + recovery.turn_rad)
            if abs(error) > math.radians(2) and now - recovery.started_t < p.timeout_s:
                keys.put(self.bb, keys.COMMAND, command)
                self.feedback_message = "turning away"
                return Status.RUNNING
        keys.put(self.bb, keys.RECOVERY, None)
        keys.put(self.bb, keys.COMMAND, DriveCommand())
        return Status.SUCCESS


def create_collision_recovery(params: RecoveryParams | None = None) -> py_trees.composites.Sequence:
    root = py_trees.composites.Sequence("CollisionRecovery", memory=False)
    root.add_children([IsCollision(), Recover(params)])
    return root
