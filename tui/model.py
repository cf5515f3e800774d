"""What the dashboard knows of each robot, built only from what the robots publish (docs/mqtt.md).

A source (MQTT, an in-process simulated service, a replay) hands over ``Incoming`` messages: a
robot id, the topic's last segment and the decoded payload. ``Fleet.apply`` files each into that
robot's ``RobotView``. Nothing here does I/O or reads a clock but the ``received`` time it is given,
so the views are tested message by message. A payload that does not have the documented shape is
counted and dropped, never raised: a robot with a bug must not take the dashboard down with it.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from trees import snapshot

#: Samples kept for each sparkline (telemetry arrives a few times a second: about a minute).
HISTORY = 240
#: Lines kept in the event log.
LOG_LINES = 500
TOPICS = ("connection", "state", "telemetry", "events", "tree", "tree_status")


@dataclass(frozen=True, slots=True)
class Incoming:
    """One message from a robot. ``robot`` None is the source's own news (topic ``link``:
    ``{"online": bool, "detail": str}``)."""

    robot: str | None
    topic: str
    payload: Mapping[str, Any]
    received: float


@dataclass(frozen=True, slots=True)
class LogLine:
    t: float
    kind: str
    text: str
    level: str = "info"  # info, good, warning, error


@dataclass
class RobotView:
    robot: str
    online: bool | None = None  # None: never heard its connection topic
    last_heard: float = -math.inf
    state: Mapping[str, Any] = field(default_factory=dict)
    telemetry: Mapping[str, Any] = field(default_factory=dict)
    tree_nodes: list[Any] = field(default_factory=list)
    tree_status: str | None = None
    tip: str | None = None
    path: list[str] = field(default_factory=list)  # the route of the job being driven, when told
    ir_front: deque[float] = field(default_factory=lambda: deque(maxlen=HISTORY))
    ir_rear: deque[float] = field(default_factory=lambda: deque(maxlen=HISTORY))
    wall: deque[float] = field(default_factory=lambda: deque(maxlen=HISTORY))
    beacons: dict[str, deque[float]] = field(default_factory=dict)
    log: deque[LogLine] = field(default_factory=lambda: deque(maxlen=LOG_LINES))
    answers: dict[str, LogLine] = field(default_factory=dict)  # by request id
    jobs: dict[int, Mapping[str, Any]] = field(default_factory=dict)  # every job heard of, by id
    logged: int = 0  # lines ever logged (the log keeps the last LOG_LINES)

    def note(self, line: LogLine) -> None:
        self.log.append(line)
        self.logged += 1

    @property
    def activity(self) -> str:
        return str(self.state.get("activity", "unknown"))

    @property
    def faults(self) -> list[Mapping[str, Any]]:
        faults = self.state.get("faults")
        return [f for f in faults if isinstance(f, Mapping)] if isinstance(faults, list) else []

    @property
    def job(self) -> Mapping[str, Any] | None:
        job = self.state.get("job")
        return job if isinstance(job, Mapping) else None

    def tree(self) -> Any | None:
        """The tree rebuilt from its shape and latest statuses (``trees.snapshot.rebuild``)."""
        if not self.tree_nodes:
            return None
        status = (
            self.tree_status if self.tree_status and len(self.tree_status) == len(self.tree_nodes) else None
        )
        try:
            return snapshot.rebuild(self.tree_nodes, status)
        except snapshot.ShapeError:
            return None


class Fleet:
    """Every robot heard of, by id, in the order first heard."""

    def __init__(self) -> None:
        self.robots: dict[str, RobotView] = {}
        self.link_online: bool | None = None
        self.link_detail = ""
        self.dropped = 0  # payloads without the documented shape

    def view(self, robot: str) -> RobotView:
        if robot not in self.robots:
            self.robots[robot] = RobotView(robot)
        return self.robots[robot]

    def apply(self, message: Incoming) -> RobotView | None:
        """File one message; the view it changed (None for the source's own news or a bad payload)."""
        if message.robot is None and message.topic == "reset":  # a replay starts over
            self.robots.clear()
            return None
        if message.robot is None:
            self.link_online = bool(message.payload.get("online"))
            self.link_detail = str(message.payload.get("detail", ""))
            return None
        robot = printable(message.robot)[:64]
        view = self.robots.get(robot) or RobotView(robot)  # filed only once a message of its applies
        try:
            _APPLY[message.topic](view, printable(message.payload), message.received)
        except (KeyError, TypeError, ValueError, AttributeError, IndexError, ArithmeticError, RecursionError):
            self.dropped += 1
            return None
        self.robots.setdefault(robot, view)
        view.last_heard = message.received
        return view


#: Numbers past this are not a robot's: they become None (as NaN and infinity do), so that every
#: number a panel formats is a finite float's worth.
MAX_NUMBER = 1e15


def printable(value: Any) -> Any:
    """``value`` with every string made safe to put on a terminal: a control character (an escape
    sequence that would move the cursor or retitle the window, a newline that would break a line)
    becomes U+FFFD; and with every number finite and within MAX_NUMBER, else None. Robots'
    payloads are hostile until checked, like any input."""
    if isinstance(value, bool):
        return value
    if isinstance(value, int | float):
        return value if abs(value) <= MAX_NUMBER else None  # NaN compares false: None too
    if isinstance(value, str):
        return value if value.isprintable() else "".join(c if c.isprintable() else "\ufffd" for c in value)
    if isinstance(value, Mapping):
        return {printable(str(k)): printable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [printable(v) for v in value]
    return value


#: VDA 5050's connectionState (the robot's ``connection`` topic), as the log says it.
CONNECTION_STATES = {
    "ONLINE": "online",
    "OFFLINE": "offline",
    "CONNECTIONBROKEN": "offline (connection lost)",
}


def _connection(view: RobotView, payload: Mapping[str, Any], received: float) -> None:
    said = CONNECTION_STATES[payload["connectionState"]]  # a KeyError (or TypeError) drops it
    online = said == "online"
    if view.online is not None and online != view.online:
        view.note(LogLine(received, "connection", said, "good" if online else "error"))
    view.online = online


def _state(view: RobotView, payload: Mapping[str, Any], received: float) -> None:
    if not isinstance(payload.get("activity"), str):
        raise TypeError("activity")
    before = view.state
    view.state = dict(payload)
    job = view.job
    if job is not None and isinstance(job.get("id"), int):
        view.jobs[job["id"]] = job
    if before and before.get("activity") != payload["activity"]:
        view.note(LogLine(received, "state", f"{before.get('activity')} → {payload['activity']}"))
    if view.online is None:
        view.online = True  # it publishes, so it is up (its connection message may come later)


def _number(value: Any) -> float | None:
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else None


def _telemetry(view: RobotView, payload: Mapping[str, Any], received: float) -> None:
    # Checked whole before anything is kept: a payload is applied entirely or not at all.
    ir = payload.get("ir_m") or [None, None]
    beacons = payload.get("beacons") or {}
    if not isinstance(ir, list) or not isinstance(beacons, Mapping):
        raise TypeError("ir_m must be a list and beacons an object")
    view.telemetry = dict(payload)
    for series, value in ((view.ir_front, ir[0]), (view.ir_rear, ir[1] if len(ir) > 1 else None)):
        reading = _number(value)
        series.append(reading if reading is not None else 0.0)
    wall = _number(payload.get("wall_m"))
    view.wall.append(wall if wall is not None else 0.0)
    for name, rssi in beacons.items():
        value = _number(rssi)
        if value is not None:
            view.beacons.setdefault(str(name), deque(maxlen=HISTORY)).append(value)
    for name, series in view.beacons.items():
        if name not in beacons:
            series.append(-100.0)  # not heard: the floor of the scale


def _events(view: RobotView, payload: Mapping[str, Any], received: float) -> None:
    kind = str(payload["kind"])
    detail = payload.get("detail") or {}
    if not isinstance(detail, Mapping):
        raise TypeError("detail")
    line = describe_event(kind, detail, received)
    view.note(line)
    request = detail.get("id")
    if kind in ("accepted", "rejected") and isinstance(request, str):
        view.answers[request] = line
        while len(view.answers) > LOG_LINES:
            view.answers.pop(next(iter(view.answers)))
    job = detail.get("job")
    if isinstance(job, Mapping) and isinstance(job.get("id"), int):
        view.jobs[job["id"]] = job
        path = detail.get("path")
        if isinstance(path, Sequence) and not isinstance(path, str):
            view.path = [str(j) for j in path]


def describe_event(kind: str, detail: Mapping[str, Any], received: float) -> LogLine:
    """One line for the log, in words."""
    command = detail.get("command", "command")
    if kind == "accepted":
        return LogLine(received, kind, f"{command} accepted{_did(detail)}", "good")
    if kind == "rejected":
        return LogLine(received, kind, f"{command} rejected: {detail.get('reason', '?')}", "error")
    if kind == "fault":
        if detail.get("active"):
            return LogLine(received, kind, f"FAULT {detail.get('what')} — {detail.get('do')}", "error")
        return LogLine(received, kind, f"cleared: {detail.get('fault')}", "good")
    if kind == "junction":
        return LogLine(received, kind, f"passed {detail.get('passed')} (leg {detail.get('leg')})")
    if kind == "job":
        job = detail.get("job")
        if isinstance(job, Mapping):
            level = {"failed": "error", "delivered": "good", "paused": "warning"}.get(
                str(job.get("state")), "info"
            )
            reason = f" ({job.get('reason')})" if job.get("reason") else ""
            return LogLine(received, kind, f"job {job.get('id')} {job.get('state')}{reason}", level)
    return LogLine(received, kind, f"{kind}: {_short(dict(detail))}")


def _did(detail: Mapping[str, Any]) -> str:
    """What an accepted command did, in words: ``: job 3 to Canal``, ``: e-stop engaged``."""
    if "estop" in detail:
        return ": e-stop engaged" if detail["estop"] else ": e-stop released"
    if "dock" in detail:
        return f": driving to the dock at {detail['dock']}"
    if "job" in detail:
        job = detail["job"]
        return f": job {_short(job)}" if job is not None else ": the drive to the dock stopped"
    what = ", ".join(f"{k} {_short(v)}" for k, v in detail.items() if k not in ("id", "command"))
    return f": {what}" if what else ""


def _short(value: Any) -> str:
    if isinstance(value, Mapping):
        if "id" in value and "destination" in value:
            return f"{value['id']} to {value['destination']}"
        return ", ".join(f"{k}={v}" for k, v in value.items())
    return str(value)


def _tree(view: RobotView, payload: Mapping[str, Any], received: float) -> None:
    nodes = payload["nodes"]
    snapshot.rebuild(nodes)  # checks the shape (ShapeError is a ValueError)
    view.tree_nodes = list(nodes)
    view.tree_status = None
    view.tip = None


def _tree_status(view: RobotView, payload: Mapping[str, Any], received: float) -> None:
    status = payload["status"]
    if not isinstance(status, str):
        raise TypeError("status")
    view.tree_status = status
    tip = payload.get("tip")
    # A status for a tree not received yet is kept (its tree may follow) but not believed.
    view.tip = tip if isinstance(tip, str) and len(status) == len(view.tree_nodes) else None


_APPLY = {
    "connection": _connection,
    "state": _state,
    "telemetry": _telemetry,
    "events": _events,
    "tree": _tree,
    "tree_status": _tree_status,
}
