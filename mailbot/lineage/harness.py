"""Running a lineage controller on the simulated Create 2, with the lineage's timing.

A lineage robot was a few ROS 2 nodes on timers: the IR node reading the ADS1115, the bumper node,
the driver's state machine, the action translator and ``create_autonomy``, which drives the
Create in Full mode. Here each controller keeps its own timers and is ticked every 15 ms frame of
the simulator (the Create's stream period); a node's step runs at the first frame at or after its
time, so timing is good to one frame. What the nodes touch is ``RobotIO``:

- ``adc(channel)``: a single-shot ADS1115 conversion (gain 2) of that sensor's output voltage now;
- ``bumper()``: the bumper state as the bumper node named it;
- ``cmd_vel(command)``: the command, which ``create_autonomy`` sends at once. When no command has
  come for its ``latch_cmd_duration`` (0.2 s by default) it stops the robot. Frames are 15 ms apart,
  so the latch here allows one frame more: a 0.2 s timer would otherwise trip it on rounding.

Nothing here steers: the controller is the lineage's, the robot, sensors and seeds are the
simulator's, the same ones ours runs on.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from mailbot.clock import SimClock
from mailbot.config import Config
from mailbot.ir import counts
from mailbot.messages import DriveCommand, OiMode, SensorFrame
from mailbot.sim.robot import STEP_S, SensorNoise, SimRobot, TruePose
from mailbot.sim.world import World

#: create_autonomy's ``latch_cmd_duration`` default.
LATCH_S = 0.2
#: Adafruit_ADS1x15's single-shot read at its default 128 samples/s: one conversion and 0.1 ms.
ADC_READ_S = 1 / 128 + 0.0001
#: create_driver's loop rate (``loop_hz``), at which it publishes the bumper state.
BUMPER_PERIOD_S = 0.1


class RobotIO:
    """The robot as the lineage's nodes see it."""

    def __init__(self, robot: SimRobot) -> None:
        self._robot = robot
        self.frame: SensorFrame | None = None
        self.now = 0.0
        self.last_command_t = -math.inf
        self.commands = 0

    def adc(self, channel: int) -> int:
        return counts(self._robot.ir_profile, self._robot.ir_volts[channel])

    def bumper(self) -> str:
        base = self.frame.base if self.frame is not None else None
        left, right = (base.bump_left, base.bump_right) if base is not None else (False, False)
        if left and right:
            return "Cpressed"
        return "Lpressed" if left else "Rpressed" if right else "unpressed"

    def cmd_vel(self, command: DriveCommand) -> None:
        self._robot.drive(command)
        self.last_command_t = self.now
        self.commands += 1


class BumperNode:
    """The bumper node (both years): it reads create_driver's bumper topic at ``BUMPER_PERIOD_S``
    and publishes the state when it changes, or again after 30 unchanged messages."""

    REPEAT_AFTER = 30

    def __init__(self) -> None:
        self._next = 0.0
        self._last = ""
        self._count = 0

    def poll(self, now: float, io: RobotIO) -> str | None:
        """The event published this frame, if any."""
        if now + 1e-9 < self._next:
            return None
        self._next += BUMPER_PERIOD_S
        state = io.bumper()
        event = None
        if state != self._last or self._count > self.REPEAT_AFTER:
            self._last, self._count, event = state, 0, state
        self._count += 1
        return event


@dataclass(slots=True)
class LostWall:
    """Counts the wall being lost: a reading reported lost after one that was not. Readings
    before the first valid one (a controller's start-up) are not counted."""

    events: int = 0
    times: list[float] = field(default_factory=list)
    _seen: bool = False
    _valid: bool = False

    def reading(self, valid: bool, now: float) -> None:
        if self._seen and self._valid and not valid:
            self.events += 1
            self.times.append(now)
        self._seen = self._seen or valid
        self._valid = valid


class Controller(Protocol):
    name: str
    lost: LostWall

    def tick(self, now: float, io: RobotIO) -> None: ...

    def reached(self, turn: str, now: float, io: RobotIO) -> None:
        """The captain's message that a junction is reached and which way to go."""


@dataclass(slots=True)
class Drive:
    """What a run gave: the true pose every frame, contacts, and the lost-wall count."""

    t: list[float] = field(default_factory=list)
    poses: list[TruePose] = field(default_factory=list)
    collisions: int = 0
    lost: LostWall = field(default_factory=LostWall)
    stopped_by_latch: int = 0


def drive(
    controller: Controller,
    world: World,
    start: TruePose,
    *,
    seed: int,
    duration_s: float,
    noise: SensorNoise = SensorNoise.LINEAGE,
    config: Config | None = None,
    captain: Callable[[float, TruePose], str | None] | None = None,
    until: Callable[[float, TruePose], bool] | None = None,
) -> Drive:
    """Run ``controller`` from ``start`` for ``duration_s`` simulated seconds, or until
    ``until(t, pose)`` is true. ``captain(t, pose)``, asked every frame, gives the captain's
    message due then (a turn), if any. The robot's random numbers come from ``seed``."""
    clock = SimClock()
    robot = SimRobot(world, clock, np.random.default_rng(seed), start=start, config=config, noise=noise)
    robot.set_mode(OiMode.FULL)  # create_autonomy drives in Full mode
    io = RobotIO(robot)
    result = Drive(lost=controller.lost)
    stopped = False
    while clock.now() < duration_s - 1e-9:
        clock.advance(STEP_S)
        io.frame = robot.read()
        io.now = now = io.frame.t
        message = captain(now, robot.truth) if captain is not None else None
        if message is not None:
            controller.reached(message, now, io)
        controller.tick(now, io)
        if io.commands and now - io.last_command_t > LATCH_S + STEP_S + 1e-9:
            if not stopped:
                robot.drive(DriveCommand())
                result.stopped_by_latch += 1
            stopped = True
        else:
            stopped = False
        pose = robot.truth
        result.t.append(now)
        result.poses.append(pose)
        if until is not None and until(now, pose):
            break
    result.collisions = robot.collisions
    return result
