"""The MQTT topics and message payloads between the robot's service and the dashboard/dispatcher
(docs/mqtt.md). Pure: no paho here, so the dashboard and the tests can share it.

Incoming commands are parsed strictly (unknown keys and wrong types are refused with one line that
names the field); outgoing payloads are built from keyword arguments as compact JSON, with floats
rounded and NaN/infinity sent as ``null``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, ClassVar, NamedTuple, TypeAlias, cast

from mailbot.config import robot_id_problem
from mailbot.errors import MailbotError
from mailbot.service.jobs import MAX_JOB_ID

#: The version segment of every topic; a change of payloads that breaks readers bumps it.
TOPIC_ROOT = "mailbot/v1"


class Activity(StrEnum):
    """The service's ``activity`` in the state payload."""

    IDLE = "idle"
    DELIVERING = "delivering"
    BLOCKED = "blocked"  # delivering, but stopped for something in the way and has asked to pass
    PAUSED = "paused"
    DOCKING = "docking"
    CHARGING = "charging"
    ESTOP = "estop"


ACTIVITIES = frozenset(str(a) for a in Activity)

#: Larger command payloads are refused unread.
MAX_COMMAND_BYTES = 16 * 1024
#: A station, a name or a request id longer than this is refused.
MAX_STRING_CHARS = 200


class SchemaError(MailbotError):
    """A payload that does not follow the schema; the message is one line naming the field."""


def _check_robot_id(robot_id: object) -> str:
    problem = robot_id_problem(robot_id)
    if problem:
        raise MailbotError(f"robot id: {problem}")
    return cast(str, robot_id)


@dataclass(frozen=True, slots=True)
class Topics:
    """The topics of one robot: ``mailbot/v1/<robot>/<name>``."""

    robot_id: str

    def __post_init__(self) -> None:
        _check_robot_id(self.robot_id)

    def _topic(self, name: str) -> str:
        return f"{TOPIC_ROOT}/{self.robot_id}/{name}"

    @property
    def state(self) -> str:
        return self._topic("state")

    @property
    def telemetry(self) -> str:
        return self._topic("telemetry")

    @property
    def command(self) -> str:
        return self._topic("command")

    @property
    def events(self) -> str:
        return self._topic("events")

    @property
    def tree(self) -> str:
        return self._topic("tree")

    @property
    def tree_status(self) -> str:
        return self._topic("tree_status")


# -- commands ---------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Deliver:
    """Carry mail to station ``to`` (an id or a name), from ``from_`` (JSON ``"from"``; default: where
    the robot is)."""

    KIND: ClassVar[str] = "deliver"
    to: str
    from_: str | None = None
    sender: str | None = None
    recipient: str | None = None
    #: The sender's request id (JSON ``"id"``): a redelivered command carries the same one.
    request_id: str | None = None


@dataclass(frozen=True, slots=True)
class Cancel:
    """Cancel job ``job``, or the current job when it is None."""

    KIND: ClassVar[str] = "cancel"
    job: int | None = None
    request_id: str | None = None


@dataclass(frozen=True, slots=True)
class Pause:
    KIND: ClassVar[str] = "pause"
    request_id: str | None = None


@dataclass(frozen=True, slots=True)
class Resume:
    KIND: ClassVar[str] = "resume"
    request_id: str | None = None


@dataclass(frozen=True, slots=True)
class Estop:
    """Engage the emergency stop (``engaged`` true, the default) or release it (false)."""

    KIND: ClassVar[str] = "estop"
    engaged: bool = True
    request_id: str | None = None


@dataclass(frozen=True, slots=True)
class Dock:
    """Go to ``station`` (default: home) and dock there."""

    KIND: ClassVar[str] = "dock"
    station: str | None = None
    request_id: str | None = None


Command: TypeAlias = Deliver | Cancel | Pause | Resume | Estop | Dock

#: The keys each command kind may carry besides ``"command"`` and ``"id"``.
COMMAND_KEYS: dict[str, tuple[str, ...]] = {
    "deliver": ("to", "from", "sender", "recipient"),
    "cancel": ("job",),
    "pause": (),
    "resume": (),
    "estop": ("engaged",),
    "dock": ("station",),
}


def _show(value: object, limit: int = 40) -> str:
    """A value as JSON would write it, cut short: for one-line messages."""
    try:
        text = json.dumps(value, ensure_ascii=True, allow_nan=True)
    except (TypeError, ValueError, RecursionError):
        text = f"a {type(value).__name__} that cannot be shown"  # too deep, too many digits
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _string(obj: Mapping[str, Any], key: str, *, required: bool = False) -> str | None:
    """An optional (``null`` or absent) or required non-empty string."""
    value = obj.get(key)
    if value is None and not required:
        return None
    if not isinstance(value, str) or not value.strip():
        if value is None:
            raise SchemaError(f'command: "{key}" is required (a non-empty string)')
        raise SchemaError(f'command: "{key}" must be a non-empty string, not {_show(value)}')
    if len(value) > MAX_STRING_CHARS:
        raise SchemaError(f'command: "{key}" is longer than {MAX_STRING_CHARS} characters')
    if not value.isprintable():
        # Neither a control character (it would reach a log or a terminal raw) nor a lone
        # surrogate (it cannot be stored or sent on) is printable.
        raise SchemaError(f'command: "{key}" must be printable text, not {_show(value)}')
    return value


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not allowed")


def command_name(command: Command) -> str:
    """The ``"command"`` a payload names for this command (``deliver``, ``estop``, ...)."""
    return type(command).__name__.lower()


def parse_command(payload: bytes) -> Command:
    """One command from a JSON payload, or SchemaError with one line saying what is wrong."""
    if len(payload) > MAX_COMMAND_BYTES:
        raise SchemaError(f"command: payload of {len(payload)} bytes is over the {MAX_COMMAND_BYTES} limit")
    try:
        text = bytes(payload).decode("utf-8")
    except UnicodeDecodeError as err:
        raise SchemaError(f"command: not UTF-8 (byte {err.start}: {err.reason})") from None
    try:
        obj = json.loads(text, parse_constant=_reject_constant)
    except RecursionError:
        raise SchemaError("command: not valid JSON (nested too deeply)") from None
    except ValueError as err:
        message = err.msg if isinstance(err, json.JSONDecodeError) else str(err)
        where = f" at line {err.lineno} column {err.colno}" if isinstance(err, json.JSONDecodeError) else ""
        raise SchemaError(f"command: not valid JSON ({message}{where})") from None
    if not isinstance(obj, dict):
        raise SchemaError(f"command: must be a JSON object, not {_show(obj)}")
    kind = obj.get("command")
    if kind is None:
        raise SchemaError('command: "command" is required (one of ' + ", ".join(COMMAND_KEYS) + ")")
    if not isinstance(kind, str) or kind not in COMMAND_KEYS:
        raise SchemaError(f'command: "command" must be one of {", ".join(COMMAND_KEYS)}, not {_show(kind)}')
    allowed = ("command", "id", *COMMAND_KEYS[kind])
    unknown = [key for key in obj if key not in allowed]
    if unknown:
        raise SchemaError(
            f"command: unknown key {_show(unknown[0])} for {kind} (allowed: {', '.join(allowed)})"
        )
    request_id = _string(obj, "id")

    if kind == "deliver":
        to = _string(obj, "to", required=True)
        assert to is not None
        return Deliver(
            to=to,
            from_=_string(obj, "from"),
            sender=_string(obj, "sender"),
            recipient=_string(obj, "recipient"),
            request_id=request_id,
        )
    if kind == "cancel":
        job = obj.get("job")
        if job is not None and (
            not isinstance(job, int) or isinstance(job, bool) or not 1 <= job <= MAX_JOB_ID
        ):
            raise SchemaError(f'command: "job" must be a positive integer below 2^63, not {_show(job)}')
        return Cancel(job=job, request_id=request_id)
    if kind == "pause":
        return Pause(request_id=request_id)
    if kind == "resume":
        return Resume(request_id=request_id)
    if kind == "estop":
        engaged = obj.get("engaged", True)
        if not isinstance(engaged, bool):
            raise SchemaError(f'command: "engaged" must be true or false, not {_show(engaged)}')
        return Estop(engaged=engaged, request_id=request_id)
    return Dock(station=_string(obj, "station"), request_id=request_id)


class Identity(NamedTuple):
    """What a rejection can say about a payload that did not parse: its id and command, where the
    payload gave them in a form fit to echo back (known command names, ids that ``_string`` takes)."""

    request_id: str | None
    command: str | None


def command_identity(payload: bytes) -> Identity:
    """The ``"id"`` and ``"command"`` of a payload that may not parse as a command."""
    if len(payload) > MAX_COMMAND_BYTES:
        return Identity(None, None)
    try:
        obj = json.loads(bytes(payload).decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        return Identity(None, None)
    if not isinstance(obj, dict):
        return Identity(None, None)
    try:
        request_id = _string(obj, "id")
    except SchemaError:
        request_id = None
    kind = obj.get("command")
    return Identity(request_id, kind if isinstance(kind, str) and kind in COMMAND_KEYS else None)


# -- outgoing payloads ------------------------------------------------------------------------------


def _num(value: float | None, digits: int) -> float | None:
    """A float rounded to ``digits`` decimals; None, NaN and infinity become None (JSON null)."""
    if value is None:
        return None
    value = float(value)
    return round(value, digits) if math.isfinite(value) else None


def _clean(value: Any) -> Any:
    """A JSON-ready copy: non-finite floats become None, tuples become lists, keys become strings."""
    if isinstance(value, bool) or value is None or isinstance(value, int | str):
        return value
    if isinstance(value, float):
        return _num(value, 6)
    if isinstance(value, Mapping):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, Sequence):
        return [_clean(v) for v in value]
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")


def _dump(obj: dict[str, Any]) -> bytes:
    return json.dumps(obj, separators=(",", ":"), ensure_ascii=False, allow_nan=False).encode("utf-8")


def state_payload(
    *,
    robot: str,
    t: float,
    activity: str,
    mode: str,
    battery_fraction: float | None,
    docked: bool,
    job: Mapping[str, Any] | None,
    queued: int,
    charging: str = "unknown",
    faults: Sequence[Mapping[str, str]] = (),
    sim_t: float | None = None,
) -> bytes:
    """``state`` (retained): what the robot is doing, published on every change."""
    if activity not in ACTIVITIES:
        raise ValueError(f"activity: must be one of {', '.join(sorted(ACTIVITIES))}, not {activity!r}")
    return _dump(
        {
            "robot": robot,
            **_stamp(t, sim_t),
            "activity": activity,
            "mode": mode,
            "battery_fraction": _num(battery_fraction, 3),
            "charging": charging,
            "docked": bool(docked),
            "job": None if job is None else _clean(job),
            "queued": int(queued),
            "faults": [_clean(f) for f in faults],
        }
    )


def telemetry_payload(
    *,
    t: float,
    x_m: float,
    y_m: float,
    heading_rad: float,
    speed_mps: float,
    wall_m: float | None,
    hallway: Sequence[str] | None,
    leg: int | None,
    wall_angle_rad: float | None = None,
    ir_m: Sequence[float | None] = (None, None),
    beacons: Mapping[str, float] | None = None,
    battery_v: float | None = None,
    battery_a: float | None = None,
    sim_t: float | None = None,
) -> bytes:
    """``telemetry`` (QoS 0, a few times a second): the pose, what perception sees, the battery."""
    return _dump(
        {
            **_stamp(t, sim_t),
            "x_m": _num(x_m, 3),
            "y_m": _num(y_m, 3),
            "heading_rad": _num(heading_rad, 4),
            "speed_mps": _num(speed_mps, 3),
            "wall_m": _num(wall_m, 3),
            "wall_angle_rad": _num(wall_angle_rad, 4),
            "ir_m": [_num(r, 3) for r in ir_m],
            "beacons": {str(b): _num(rssi, 1) for b, rssi in sorted((beacons or {}).items())},
            "battery_v": _num(battery_v, 2),
            "battery_a": _num(battery_a, 3),
            "hallway": None if hallway is None else [str(j) for j in hallway],
            "leg": None if leg is None else int(leg),
        }
    )


def tree_payload(t: float, nodes: Sequence[Sequence[object]], sim_t: float | None = None) -> bytes:
    """``tree`` (retained): the behaviour tree's shape, ``[[depth, kind, name], …]`` depth first
    (``trees.snapshot.shape``); published when a tree is built."""
    return _dump({**_stamp(t, sim_t), "nodes": [[int(str(d)), str(k), str(n)] for d, k, n in nodes]})


def tree_status_payload(t: float, status: str, tip: str | None, sim_t: float | None = None) -> bytes:
    """``tree_status`` (QoS 0): one letter per node of ``tree`` (``trees.snapshot.statuses``) and
    the tip's name; on change, at most a few times a second."""
    return _dump({**_stamp(t, sim_t), "status": status, "tip": tip})


def rejection(reason: str, identity: Identity) -> dict[str, Any]:
    """A ``rejected`` event's detail: the reason, and the command's id and name where readable."""
    detail: dict[str, Any] = {"reason": reason}
    if identity.request_id is not None:
        detail["id"] = identity.request_id
    if identity.command is not None:
        detail["command"] = identity.command
    return detail


def event_payload(t: float, kind: str, detail: Mapping[str, Any], sim_t: float | None = None) -> bytes:
    """``events`` (QoS 1, not retained): something that happened once."""
    if not kind:
        raise ValueError("kind: must be a non-empty string")
    return _dump({**_stamp(t, sim_t), "kind": kind, "detail": _clean(detail)})


def _stamp(t: float, sim_t: float | None) -> dict[str, float | None]:
    """``t``, Unix seconds; and ``sim_t``, the simulated clock's seconds, for a simulated robot."""
    return {"t": _num(t, 3)} if sim_t is None else {"t": _num(t, 3), "sim_t": _num(sim_t, 3)}
