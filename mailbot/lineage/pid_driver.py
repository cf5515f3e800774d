"""The 2022–23 robot: PID wall following and its junction states (Em-kale
``intersection-integration-build``: preceptions/IRDistanceCalc.py, control/robotDriver.py,
control/actionTranslator.py).

The IR node's timer is 0.07 s. Each call reads channel 0, sleeps 30 ms, reads channel 1, sleeps
30 ms, so it takes about 76 ms and the next call follows at once. A valid reading updates
``PID(1.1, 0, 0)`` on ``e = 0.15 − dist`` and goes out as ``"out:dist:angle"``; a lost one as
``"-1"``. The driver's state machine turns each into an action string, and the translator turns
that into ``cmd_vel``: ``"lin:ang"`` as it is, the three-field PID form as ``linear 0.2,
angular 2·out``, anything else as a zero Twist (a stop).

Kept as written, among others:
- the driver starts in FindWall, and FindWall on a lost wall arcs right at ``0.2:-0.15`` (its
  ``0.2:-0.05`` branch is dead: it is reached only with valid data);
- after a junction the robot never returns to WallFollowing: the turn's states go on handling
  every later lost wall the same way;
- StraightWallLost answers a second lost reading with ``"0.2,0"`` (a comma, so a stop) and
  FindWall;
- CollisionHandling publishes nothing (create_autonomy's latch stops the robot) until the next
  collision event sends it to FindWall.
The dock and beacon handling are left out: no bench here reaches them.
"""

from __future__ import annotations

from enum import StrEnum

from mailbot.lineage.harness import ADC_READ_S, BumperNode, LostWall, RobotIO
from mailbot.lineage.ir import IrNode2022
from mailbot.lineage.pid import LineagePid
from mailbot.messages import DriveCommand

TIMER_S = 0.07
READ_SLEEP_S = 0.03
SETPOINT_M = 0.15
FORWARD_X_SPEED = 0.2


class State(StrEnum):
    FIND_WALL = "FindWall"
    WALL_FOLLOWING = "WallFollowing"
    STRAIGHT_FOLLOWING = "IntersectionReachedStraightWallFollowing"
    STRAIGHT_LOST = "IntersectionReachedStraightWallLost"
    RIGHT_FOLLOWING = "IntersectionReachedRightWallFollowing"
    RIGHT_LOST = "IntersectionReachedRightWallLost"
    LEFT_FOLLOWING = "IntersectionReachedLeftWallFollowing"
    LEFT_LOST = "IntersectionReachedLeftWallLost"
    COLLISION = "CollisionHandling"


#: On a valid reading: (next state, whether the reading is published as the action).
_ON_DISTANCE: dict[State, tuple[State, bool]] = {
    State.FIND_WALL: (State.WALL_FOLLOWING, False),
    State.WALL_FOLLOWING: (State.WALL_FOLLOWING, True),
    State.STRAIGHT_FOLLOWING: (State.STRAIGHT_FOLLOWING, True),
    State.STRAIGHT_LOST: (State.STRAIGHT_FOLLOWING, False),
    State.RIGHT_FOLLOWING: (State.RIGHT_FOLLOWING, True),
    State.RIGHT_LOST: (State.RIGHT_FOLLOWING, False),
    State.LEFT_FOLLOWING: (State.LEFT_FOLLOWING, True),
    State.LEFT_LOST: (State.LEFT_FOLLOWING, False),
    State.COLLISION: (State.COLLISION, False),
}
#: On a lost reading: (next state, the action published or None).
_ON_LOST: dict[State, tuple[State, str | None]] = {
    State.FIND_WALL: (State.FIND_WALL, "0.2:-0.15"),
    State.WALL_FOLLOWING: (State.FIND_WALL, None),
    State.STRAIGHT_FOLLOWING: (State.STRAIGHT_LOST, "0.2:0"),
    State.STRAIGHT_LOST: (State.FIND_WALL, "0.2,0"),
    State.RIGHT_FOLLOWING: (State.RIGHT_LOST, "0:0"),
    State.RIGHT_LOST: (State.RIGHT_LOST, "0.2:-1.0"),
    State.LEFT_FOLLOWING: (State.LEFT_LOST, None),
    State.LEFT_LOST: (State.LEFT_LOST, "0.2:0.3"),
    State.COLLISION: (State.COLLISION, None),
}
#: On a collision event: (next state, the action published or None).
_ON_COLLISION: dict[State, tuple[State, str | None]] = {
    State.FIND_WALL: (State.COLLISION, None),
    State.WALL_FOLLOWING: (State.COLLISION, None),
    State.STRAIGHT_LOST: (State.COLLISION, None),
    State.LEFT_LOST: (State.LEFT_LOST, "-1:0"),
    State.COLLISION: (State.FIND_WALL, None),
}
_ON_REACHED = {
    "straight": State.STRAIGHT_FOLLOWING,
    "right": State.RIGHT_FOLLOWING,
    "left": State.LEFT_FOLLOWING,
}


def translate(action: str) -> DriveCommand:
    """The 2022–23 action translator: an action string to the Twist it published."""
    fields = action.split(":")
    try:
        if len(fields) == 2:
            return DriveCommand(float(fields[0]), float(fields[1]))
        if len(fields) == 3:
            return DriveCommand(FORWARD_X_SPEED, float(fields[0]) * 2)
    except ValueError:
        pass  # the original raised here and the node died; no action it sends does this
    return DriveCommand()


class PidController:
    """The 2022–23 nodes together: IR node, bumper node, driver and translator."""

    name = "lineage PID 2022–23"

    def __init__(self, now: float = 0.0) -> None:
        self.ir = IrNode2022()
        self.pid = LineagePid(1.1, 0.0, 0.0, now, setpoint=SETPOINT_M, sample_time=TIMER_S)
        self.state = State.FIND_WALL
        self.lost = LostWall()
        self.bumper = BumperNode()
        self.readings = 0  # the IR node's calls completed
        self._call_t = now  # when the IR node's current call began
        self._raw0: int | None = None
        self._raw1: int | None = None

    def reached(self, turn: str, now: float, io: RobotIO) -> None:
        if self.state is State.WALL_FOLLOWING and turn in _ON_REACHED:
            self.state = _ON_REACHED[turn]

    def tick(self, now: float, io: RobotIO) -> None:
        event = self.bumper.poll(now, io)
        if event is not None and event != "unpressed":
            self.state, action = _ON_COLLISION.get(self.state, (self.state, None))
            self._publish(action, io)
        t0 = self._call_t
        first = t0 + ADC_READ_S
        second = first + READ_SLEEP_S + ADC_READ_S
        done = second + READ_SLEEP_S
        if self._raw0 is None and now + 1e-9 >= first:
            self._raw0 = io.adc(0)
        if self._raw0 is not None and self._raw1 is None and now + 1e-9 >= second:
            self._raw1 = io.adc(1)
        if self._raw0 is not None and self._raw1 is not None and now + 1e-9 >= done:
            self._reading(self.ir.calculate(self._raw0, self._raw1), now, io)
            self.readings += 1
            self._raw0 = self._raw1 = None
            self._call_t = max(t0 + TIMER_S, done)

    def _reading(self, reading: tuple[float, float] | None, now: float, io: RobotIO) -> None:
        self.lost.reading(reading is not None, now)
        if reading is None:
            self.state, action = _ON_LOST[self.state]
            self._publish(action, io)
            return
        dist, angle = reading
        self.pid.update(dist, now)
        self.state, publish = _ON_DISTANCE[self.state]
        if publish:
            self._publish(f"{self.pid.output}:{dist}:{angle}", io)

    @staticmethod
    def _publish(action: str | None, io: RobotIO) -> None:
        if action is not None:
            io.cmd_vel(translate(action))
