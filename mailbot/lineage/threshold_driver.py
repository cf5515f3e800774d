"""The 2021–22 robot: threshold wall following (SteveWick ``carleton-mail-delivery-robot`` main:
preceptions/IRDistanceCalc.py, control/robotDriver.py, control/actionTranslator.py, with the
defaults in robotDriver.py and the speeds in actionTranslator.py).

The IR node reads both channels every 0.2 s and publishes ``"b,angle"`` (or "-1"). A valid
reading sets four flags: too far (b > 20 cm), too close (b < 10), tight angle (< 60°), wide angle
(> 120°), and steps the state machine. The driver's own 0.2 s timer runs the state's action.
In the wall-following states that is ``sright`` (0.05 m/s, −0.5 rad/s) when too far or wide,
``sleft`` when too close or tight, else ``forward`` (0.2 m/s); each counter test is
``counter % 5 == 0`` and ``forward`` resets the counter, so a correction alternates with a tick
of ``forward``.

Kept as written, among others:
- the driver starts in RightTurnApproach, and there "too far" starts a right turn: three ticks
  at −3.5 rad/s on the spot, then forward;
- RightTurnArrived's counter is never reset, so a second right turn is a stop and straight on;
- the captain only ever sends ``rturn``, and WallFollow only enters RightTurnApproach, so the
  pass-through and left-turn states cannot be reached: this robot only turns right;
- Graze sets ``backward`` and overwrites it with ``sleft`` in the same tick.
Assumed: the driver's timer runs half a period after the IR node's (the code does not fix it).
Left out: the dock and the unreachable states.
"""

from __future__ import annotations

from enum import StrEnum

from mailbot.lineage.harness import ADC_READ_S, BumperNode, LostWall, RobotIO
from mailbot.lineage.ir import IrNode2021
from mailbot.messages import DriveCommand

TIMER_S = 0.2
DRIVER_PHASE_S = 0.1
MAX_TARGET_WALL_DISTANCE = 20.0
MIN_TARGET_WALL_DISTANCE = 10.0
MAX_TARGET_WALL_ANGLE = 120.0
MIN_TARGET_WALL_ANGLE = 60.0
TICKS = {
    "RIGHT_TURN": 3,
    "RIGHT_TURN_PRE_FORWARD": 0,
    "RIGHT_TURN_POST_FORWARD": 5,
    "COLLISION_BACK": 2,
    "COLLISION_LEFT": 5,
    "COLLISION_RETURN_MIN": 6,
    "COLLISION_WALL_FOLLOW": 40,
    "COLLISION_RETURN_RIGHT": 2,
    "COLLISION_RETURN_FORWARD": 4,
    "COLLISION_RETURN_WALL_FOLLOW": 30,
    "GRAZE_SLEFT": 3,
    "GRAZE_WALL_FOLLOW": 3,
}
#: actionTranslator's speeds: (linear m/s, angular rad/s); any other action is a zero Twist.
ACTIONS: dict[str, tuple[float, float]] = {
    "forward": (0.2, 0.0),
    "slowForward": (0.1, 0.0),
    "creepForward": (0.05, 0.0),
    "backward": (-0.2, 0.0),
    "left": (0.0, 3.5),
    "right": (0.0, -3.5),
    "sleft": (0.05, 0.5),
    "sright": (0.05, -0.5),
    "stop": (0.0, 0.0),
}


class State(StrEnum):
    WALL_FOLLOW = "WallFollow"
    RIGHT_TURN_APPROACH = "RightTurnApproach"
    RIGHT_TURN_ARRIVED = "rightTurnArrived"
    HEAD_ON_INITIAL = "HeadOnCollisionInitial"
    HEAD_ON_AVOIDED = "HeadOnCollisionAvoided"
    GRAZE = "Graze"


def translate(action: str) -> DriveCommand:
    return DriveCommand(*ACTIONS.get(action, (0.0, 0.0)))


class ThresholdController:
    """The 2021–22 nodes together: IR node, bumper node, driver and translator."""

    name = "lineage thresholds 2021–22"

    def __init__(self, now: float = 0.0) -> None:
        self.ir = IrNode2021()
        self.state = State.RIGHT_TURN_APPROACH
        self.counters = dict.fromkeys(State, 0)
        self.flags = {"too_far": False, "too_close": False, "tight": False, "wide": False}
        self.captain = ""
        self.bumper_state = "unpressed"
        self.lost = LostWall()
        self.bumper = BumperNode()
        self.readings = 0  # the IR node's readings completed
        self._read_t = now
        self._driver_t = now + DRIVER_PHASE_S
        self._raw0: int | None = None

    def reached(self, turn: str, now: float, io: RobotIO) -> None:
        if turn == "right":  # the captain's only message
            self.captain = "rturn"
            self._next()

    def tick(self, now: float, io: RobotIO) -> None:
        event = self.bumper.poll(now, io)
        if event is not None:
            self.bumper_state = event
            self._next()
        if self._raw0 is None and now + 1e-9 >= self._read_t + ADC_READ_S:
            self._raw0 = io.adc(0)
        if self._raw0 is not None and now + 1e-9 >= self._read_t + 2 * ADC_READ_S:
            reading = self.ir.calculate(self._raw0, io.adc(1))
            self._raw0 = None
            self.readings += 1
            self._read_t += TIMER_S
            self.lost.reading(reading is not None, now)
            if reading is not None:
                b, angle = reading
                self.flags = {
                    "too_far": b > MAX_TARGET_WALL_DISTANCE,
                    "too_close": b < MIN_TARGET_WALL_DISTANCE,
                    "tight": angle < MIN_TARGET_WALL_ANGLE,
                    "wide": angle > MAX_TARGET_WALL_ANGLE,
                }
                self._next()
        if now + 1e-9 >= self._driver_t:
            self._driver_t += TIMER_S
            io.cmd_vel(translate(self._run()))

    # ------------------------------------------------------------------ run(): the action

    def _run(self) -> str:
        state, c, f = self.state, self.counters[self.state], self.flags
        if state in (State.WALL_FOLLOW, State.RIGHT_TURN_APPROACH):
            if (f["too_far"] or f["wide"]) and c % 5 == 0:
                self.counters[state] += 1
                return "sright"
            if (f["too_close"] or f["tight"]) and c % 5 == 0:
                self.counters[state] += 1
                return "sleft"
            self.counters[state] = 0
            return "forward"
        self.counters[state] += 1
        if state is State.RIGHT_TURN_ARRIVED:
            pre = TICKS["RIGHT_TURN_PRE_FORWARD"]
            if c < pre:
                return "forward"
            if c < TICKS["RIGHT_TURN"] + pre:
                return "right"
            return "forward" if c < TICKS["RIGHT_TURN_POST_FORWARD"] + pre else ""
        if state is State.HEAD_ON_INITIAL:
            if c < TICKS["COLLISION_BACK"]:
                return "backward"
            return "left" if c < TICKS["COLLISION_LEFT"] else "creepForward"
        if state is State.HEAD_ON_AVOIDED:
            if c < TICKS["COLLISION_RETURN_RIGHT"]:
                return "right"
            if c < TICKS["COLLISION_RETURN_FORWARD"]:
                return "forward"
            return "sright" if c % 3 == 0 else "forward"
        return "sleft" if c < TICKS["GRAZE_SLEFT"] else ""  # Graze

    # ------------------------------------------------------------------ next(): the transition

    def _next(self) -> None:
        state, c, bump = self.state, self.counters[self.state], self.bumper_state
        if state is State.WALL_FOLLOW:
            if bump == "Cpressed":
                self.state = State.HEAD_ON_INITIAL
            elif bump == "Rpressed":
                self.state = State.GRAZE
            elif self.captain == "rturn":
                self.state = State.RIGHT_TURN_APPROACH
        elif state is State.RIGHT_TURN_APPROACH:
            if self.flags["too_far"]:
                self.state = State.RIGHT_TURN_ARRIVED
        elif state is State.RIGHT_TURN_ARRIVED:
            if c > TICKS["RIGHT_TURN_POST_FORWARD"] + TICKS["RIGHT_TURN_PRE_FORWARD"]:
                self.state = State.WALL_FOLLOW
        elif state is State.HEAD_ON_INITIAL:
            if c > TICKS["COLLISION_RETURN_MIN"] and self.flags["too_far"]:
                self.counters[state] = 0
                self.state = State.HEAD_ON_AVOIDED
            elif bump == "Rpressed":
                self.state = State.GRAZE
            elif c > TICKS["COLLISION_WALL_FOLLOW"]:
                self.counters[state] = 0
                self.state = State.WALL_FOLLOW
        elif state is State.HEAD_ON_AVOIDED:
            if bump == "Rpressed":
                self.state = State.GRAZE
            elif c > TICKS["COLLISION_RETURN_WALL_FOLLOW"]:
                self.counters[state] = 0
                self.state = State.WALL_FOLLOW
        elif c > TICKS["GRAZE_WALL_FOLLOW"]:  # Graze
            self.counters[state] = 0
            self.state = State.WALL_FOLLOW
