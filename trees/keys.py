"""Every blackboard key, its type, and who writes it: the one place the tree's data is named.

A key is typed: ``get(bb, ROUTE)`` is a ``Route | None`` and ``put(bb, LEG, ...)`` takes an
``int``, for mypy as for the reader. :func:`reset` writes every key's start-of-run value (the
runner's :meth:`~mailbot.runner.Runner.start`, and the test rigs); the runner then writes what the
robot sensed (``FRAME``, ``PERCEPTION``, ``POSE``, ``NOW``, ``ESTOP``) and a stop ``COMMAND``
before each tick, and reads ``COMMAND`` and ``MODE`` after it. So during a run every key is on the
blackboard: :func:`get` without a default needs it there, and only the runner's per-tick inputs
are read with a default (a behaviour ticked alone, in a test or a tuning scenario, may not have
them).

Behaviours read and write only through blackboard clients attached to them in ``__init__`` with
:func:`attach`, registered with exactly the keys they declare, so py_trees knows who owns what.
A key's ``writers`` name the subtrees whose behaviours write it during a run (a behaviour belongs
to the innermost of the root's subtrees above it: safety, collision recovery, battery, route
tracking, delivery, undock, docking, intersection, wall follow, idle) and the runner;
``tests/trees/test_keys.py`` derives them from the registered clients and fails when they differ.
State that must survive a preemption (the route leg, the junction manoeuvre, recovery and docking
attempts) lives here rather than in composites.

One process may run several robots' stacks (the fleet's shared world). py_trees' blackboard is
one store per process, so each stack is built inside :func:`namespace` (``"/mb-1"``): every client
registered there remaps its keys to the namespace plus the key's path, and :func:`reset` and
:func:`clear` touch only that namespace. Behaviours still name keys by their paths here and cannot
see another robot's. A lone robot's stack is built at the root (``""``), as before.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass
from enum import StrEnum
from typing import TYPE_CHECKING, Any, Generic, TypeVar, overload

import py_trees
from py_trees.blackboard import Blackboard, Client
from py_trees.common import Access

from mailbot.messages import DriveCommand, OiMode

if TYPE_CHECKING:
    from mailbot.messages import MapPose, PerceptionState, SensorFrame, Song
    from mapping.planner import Leg, Route
    from trees.clearance import Blocked
    from trees.collision import Recovery
    from trees.docking import Docking
    from trees.manoeuvres import Manoeuvre
    from trees.route import Relocation
    from trees.undock import Undocking

T = TypeVar("T")
D = TypeVar("D")


@dataclass(frozen=True, slots=True)
class Key(Generic[T]):
    path: str
    kind: str  # the value's type, as the key's annotation below writes it
    writers: tuple[str, ...]
    doc: str


# -- written by the runner, every tick -------------------------------------------------------
FRAME: Key[SensorFrame] = Key("/sensors/frame", "SensorFrame", ("runner",), "what the robot read this tick")
PERCEPTION: Key[PerceptionState] = Key(
    "/perception/state", "PerceptionState", ("runner",), "odometry, wall estimate, beacons"
)
POSE: Key[MapPose] = Key(
    "/perception/pose", "MapPose", ("runner",), "the robot's pose on the map (localiser)"
)
NOW: Key[float] = Key("/clock/now", "float", ("runner",), "seconds, from the injected clock")
ESTOP: Key[bool] = Key(
    "/safety/estop", "bool", ("runner",), "an emergency stop is held (service or dashboard)"
)

# -- the mission ------------------------------------------------------------------------------
ROUTE: Key[Route | None] = Key(
    "/route/plan", "Route | None", ("route tracking", "battery", "delivery"), "the route being driven"
)
LEG: Key[int] = Key(
    "/route/leg",
    "int",
    ("route tracking", "battery", "delivery", "intersection"),
    "index in the route's steps of the junction ahead",
)
MANOEUVRE: Key[Manoeuvre | None] = Key(
    "/route/manoeuvre",
    "Manoeuvre | None",
    ("battery", "route tracking", "delivery", "undock", "docking", "intersection"),
    "the junction (or dock) path in progress",
)
JUNCTIONS: Key[list[dict[str, Any]]] = Key(
    "/route/junctions",
    "list[dict[str, Any]]",
    ("battery", "delivery", "docking", "intersection"),
    "reports of junctions taken, in order",
)
OUTCOME: Key[Outcome | None] = Key(
    "/mission/outcome",
    "Outcome | None",
    ("collision recovery", "battery", "delivery", "docking"),
    "how the mission ended",
)
BATTERY_STOP: Key[str | None] = Key(
    "/mission/charge_stop", "str | None", ("battery",), "a dock to charge at before going on"
)
DESTINATION: Key[str | None] = Key(
    "/mission/destination",
    "str | None",
    ("battery",),
    "where the mail goes, kept while a charge stop has the route",
)
DOCK_AT_END: Key[bool] = Key(
    "/mission/dock_at_end",
    "bool",
    ("battery",),
    "whether a route ending at a dock ends on it (a fleet order's stop that does not charge, "
    "or another robot's dock, ends at the station)",
)
CHARGE_CHECKED: Key[float | None] = Key(
    "/battery/checked_t", "float | None", ("battery",), "when the charge was last held against the route"
)

# -- docking ----------------------------------------------------------------------------------
DOCKING: Key[Docking | None] = Key(
    "/docking/state", "Docking | None", ("docking",), "the docking in progress: attempt, phase, seek start"
)
UNDOCK: Key[Undocking | None] = Key(
    "/docking/undock",
    "Undocking | None",
    ("undock",),
    "the undock in progress (or a station left facing away): where it began",
)

# -- commands ---------------------------------------------------------------------------------
COMMAND: Key[DriveCommand] = Key(
    "/command/drive",
    "DriveCommand",
    (
        "runner",
        "safety",
        "collision recovery",
        "battery",
        "delivery",
        "undock",
        "docking",
        "intersection",
        "wall follow",
        "idle",
    ),
    "the motion wanted this tick (the runner's stop, unless a behaviour writes another)",
)
MODE: Key[OiMode] = Key(
    "/command/mode",
    "OiMode",
    ("battery", "undock", "docking"),
    "the OI mode wanted (Full to drive, Passive to charge)",
)
MAX_SPEED: Key[float] = Key(
    "/config/max_speed", "float", (), "cruise speed limit, m/s (the run's: only reset writes it)"
)

# -- people and things in the way -------------------------------------------------------------
BLOCKED: Key[Blocked | None] = Key(
    "/clearance/blocked",
    "Blocked | None",
    ("delivery",),
    "since when something in the path has held the robot stopped (trees.clearance)",
)
TURN_BACK: Key[float | None] = Key(
    "/clearance/turn_back",
    "float | None",
    ("delivery",),
    "the heading a turn back from a blocked hallway is turning to (trees.blocked)",
)
SONG: Key[Song | None] = Key(
    "/command/song",
    "Song | None",
    ("runner", "delivery"),
    "a song to play (the runner sends it, and clears it)",
)

# -- recovery ---------------------------------------------------------------------------------
RELOCATE: Key[Relocation | None] = Key(
    "/route/relocate",
    "Relocation | None",
    ("runner", "route tracking"),
    "put the map pose at a junction heard (the runner does, and clears it)",
)
BUMPS: Key[list[float]] = Key(
    "/recovery/bumps", "list[float]", ("collision recovery",), "times of recent collisions"
)
RECOVERY: Key[Recovery | None] = Key(
    "/recovery/state", "Recovery | None", ("collision recovery",), "a back-off in progress"
)

ALL: tuple[Key[Any], ...] = (
    RELOCATE,
    FRAME,
    PERCEPTION,
    POSE,
    NOW,
    ESTOP,
    ROUTE,
    LEG,
    MANOEUVRE,
    JUNCTIONS,
    OUTCOME,
    BATTERY_STOP,
    DESTINATION,
    DOCK_AT_END,
    CHARGE_CHECKED,
    DOCKING,
    UNDOCK,
    COMMAND,
    MODE,
    MAX_SPEED,
    BUMPS,
    RECOVERY,
    BLOCKED,
    TURN_BACK,
    SONG,
)


class OutcomeReason(StrEnum):
    """Why a mission ended (``TIMEOUT``: the runner's caller gave up on it)."""

    DELIVERED = "delivered"
    DOCKED = "docked"
    COULD_NOT_DOCK = "could not dock"
    STUCK = "stuck"  # detail: "N collisions in W s"
    NO_ROUTE = "no route"  # detail: "<the dock charged at>: <why>"
    TIMEOUT = "timeout"


#: What joins a reason and its detail in :attr:`Outcome.text` (": " unless named here).
_JOINS = {OutcomeReason.NO_ROUTE: " on from "}


@dataclass(frozen=True, slots=True)
class Outcome:
    delivered: bool
    reason: OutcomeReason
    detail: str = ""

    @property
    def text(self) -> str:
        """The outcome as the run reports it: ``"docked"``, ``"stuck: 7 collisions in 60 s"``."""
        if not self.detail:
            return str(self.reason)
        return f"{self.reason}{_JOINS.get(self.reason, ': ')}{self.detail}"

    def __str__(self) -> str:
        return self.text


#: The namespace clients are registered in while a stack is built (:func:`namespace`).
_NAMESPACE: ContextVar[str] = ContextVar("mailbot_blackboard_namespace", default="")
_NAMESPACE_FORM = re.compile(r"(/[A-Za-z0-9_.:-]+)?")


@contextmanager
def namespace(prefix: str) -> Iterator[None]:
    """Register every client made inside (and :func:`reset` there) under ``prefix``: ``""`` (the
    root) or ``"/<name>"``, one topic-safe level such as a robot's id."""
    if not _NAMESPACE_FORM.fullmatch(prefix):
        raise ValueError(f"a blackboard namespace is '' or '/name', not {prefix!r}")
    token = _NAMESPACE.set(prefix)
    try:
        yield
    finally:
        _NAMESPACE.reset(token)


def stored_at(key: Key[Any], prefix: str = "") -> str:
    """Where ``key`` is kept in the store for the stack of namespace ``prefix``."""
    return prefix + key.path


def clear(prefix: str = "") -> None:
    """Forget one stack's keys and clients, before its next run: for the root, everything (py_trees'
    ``Blackboard.clear``); for a namespace, only what is under it, so that other robots' stacks in
    the process keep theirs."""
    if not prefix:
        Blackboard.clear()
        return
    under = prefix + "/"
    for path in [p for p in Blackboard.storage if p.startswith(under)]:
        del Blackboard.storage[path]
    gone: set[Any] = set()
    for path in [p for p in Blackboard.metadata if p.startswith(under)]:
        meta = Blackboard.metadata.pop(path)
        gone |= meta.read | meta.write | meta.exclusive
    for uuid in gone:
        Blackboard.clients.pop(uuid, None)


def _register(bb: Client, read: Iterable[Key[Any]], write: Iterable[Key[Any]]) -> Client:
    prefix = _NAMESPACE.get()
    written = tuple(write)
    for key in read:
        if key not in written:
            bb.register_key(key=key.path, access=Access.READ, remap_to=stored_at(key, prefix))
    for key in written:
        bb.register_key(key=key.path, access=Access.WRITE, remap_to=stored_at(key, prefix))
    return bb


def attach(
    behaviour: py_trees.behaviour.Behaviour,
    *,
    read: Iterable[Key[Any]] = (),
    write: Iterable[Key[Any]] = (),
) -> Client:
    """A client attached to ``behaviour`` (named after it, in its ``blackboards``), with exactly
    the keys it declares (a key written may be read too)."""
    return _register(behaviour.attach_blackboard_client(name=behaviour.name), read, write)


def client(name: str, *, read: Iterable[Key[Any]] = (), write: Iterable[Key[Any]] = ()) -> Client:
    """A client of no behaviour's (the runner's, a test's, a tool's), with exactly these keys."""
    return _register(py_trees.blackboard.Client(name=name), read, write)


class _Required:
    """``get``'s default when none is given: the key must be on the blackboard."""


_REQUIRED = _Required()


@overload
def get(bb: Client, key: Key[T]) -> T: ...
@overload
def get(bb: Client, key: Key[T], default: D) -> T | D: ...
def get(bb: Client, key: Key[Any], default: Any = _REQUIRED) -> Any:
    """A key's value; ``default`` when it has not been written yet (without one: KeyError).

    The client's own access check, then the store: what ``Client.get`` does, without its name
    parsing, which cost a fifth of a simulated run (60 reads a tick). With py_trees' activity
    stream on, the library's path, so that every read is logged."""
    path = key.path
    if Blackboard.activity_stream is None and (path in bb.read or path in bb.write or path in bb.exclusive):
        value = Blackboard.storage.get(bb.remappings[path], _REQUIRED)
        if value is not _REQUIRED:
            return value
        if default is not _REQUIRED:
            return default
        # Not written yet, and required: the library's own KeyError, below.
    try:
        return bb.get(path)
    except KeyError:
        if default is _REQUIRED:
            raise
        return default


def put(bb: Client, key: Key[T], value: T) -> None:
    """Write a key the client may write (``Client.set``'s check, then the store)."""
    path = key.path
    if Blackboard.activity_stream is not None or not (path in bb.write or path in bb.exclusive):
        bb.set(path, value, overwrite=True)
        return
    Blackboard.storage[bb.remappings[path]] = value


def leg_ahead(bb: Client) -> Leg | None:
    """The route's leg the robot is on (``ROUTE`` at ``LEG``): None without a route or past its
    end. ``bb`` must read both keys."""
    route = get(bb, ROUTE)
    return route.leg(get(bb, LEG)) if route is not None else None


def _start(key: Key[T], value: T) -> None:
    Blackboard.set(stored_at(key, _NAMESPACE.get()), value)


def reset(route: Route | None, max_speed: float, *, dock_at_end: bool = True) -> None:
    """Every key's start-of-run value, for a run along ``route`` (None: no mission, the tree
    idles) at ``max_speed``, docking at its end where that is a dock unless ``dock_at_end`` is
    false: nothing under way, nothing reported, Full mode, a stop command.

    Written through no client (a start is nobody's write), in the current :func:`namespace`:
    ``writers`` are who writes a key during the run. The runner's per-tick inputs (``FRAME`` to
    ``ESTOP``) have no start value.
    """
    _start(ROUTE, route)
    _start(LEG, 0)
    _start(MANOEUVRE, None)
    _start(JUNCTIONS, [])
    _start(OUTCOME, None)
    _start(BATTERY_STOP, None)
    _start(DESTINATION, None)
    _start(DOCK_AT_END, dock_at_end)
    _start(CHARGE_CHECKED, None)
    _start(DOCKING, None)
    _start(UNDOCK, None)
    _start(COMMAND, DriveCommand())
    _start(MODE, OiMode.FULL)
    _start(MAX_SPEED, max_speed)
    _start(RELOCATE, None)
    _start(BUMPS, [])
    _start(RECOVERY, None)
    _start(BLOCKED, None)
    _start(TURN_BACK, None)
    _start(SONG, None)
