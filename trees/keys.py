"""Every blackboard key, its type, and who writes it: the one place the tree's data is named.

The runner writes what the robot sensed (``FRAME``, ``PERCEPTION``, ``POSE``) before each tick
and reads ``COMMAND`` after it. Behaviours read and write only through blackboard clients they
register in ``__init__`` with :func:`client`. State that must survive a preemption (the route
leg, the junction manoeuvre, recovery and docking attempts) lives here rather than in composites.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import py_trees
from py_trees.common import Access


@dataclass(frozen=True, slots=True)
class Key:
    path: str
    kind: object  # the value's type, or its name where importing it here would loop
    writer: str
    doc: str

    @property
    def name(self) -> str:
        """The attribute name on a client (the path without its slashes)."""
        return self.path.strip("/").replace("/", "_")


# -- written by the runner, every tick -------------------------------------------------------
FRAME = Key("/sensors/frame", "SensorFrame", "runner", "what the robot read this tick")
PERCEPTION = Key("/perception/state", "PerceptionState", "runner", "odometry, wall estimate, beacons")
POSE = Key("/perception/pose", "MapPose", "runner", "the robot's pose on the map (localiser)")
NOW = Key("/clock/now", float, "runner", "seconds, from the injected clock")
ESTOP = Key("/safety/estop", bool, "runner", "an emergency stop is held (service or dashboard)")

# -- the mission ------------------------------------------------------------------------------
ROUTE = Key("/route/plan", "Route | None", "runner, route tracking, battery", "the route being driven")
LEG = Key("/route/leg", int, "route tracking, battery", "index in the route's steps of the junction ahead")
MANOEUVRE = Key(
    "/route/manoeuvre", "Manoeuvre | None", "intersection, docking", "the junction (or dock) path in progress"
)
JUNCTIONS = Key("/route/junctions", list, "route tracking", "reports of junctions taken, in order")
OUTCOME = Key(
    "/mission/outcome", "Outcome | None", "delivery, docking, safety, recovery", "how the mission ended"
)
BATTERY_STOP = Key("/mission/charge_stop", "str | None", "battery", "a dock to charge at before going on")
DESTINATION = Key(
    "/mission/destination",
    "str | None",
    "battery",
    "where the mail goes, kept while a charge stop has the route",
)
CHARGE_CHECKED = Key(
    "/battery/checked_t", "float | None", "battery", "when the charge was last held against the route"
)

# -- docking ----------------------------------------------------------------------------------
DOCKING = Key(
    "/docking/state", "Docking | None", "docking", "the docking in progress: attempt, phase, seek start"
)
UNDOCK = Key(
    "/docking/undock", "Undocking | None", "undock", "the undock in progress: where the reverse began"
)

# -- commands ---------------------------------------------------------------------------------
COMMAND = Key("/command/drive", "DriveCommand", "behaviours", "the motion wanted this tick")
MODE = Key("/command/mode", "OiMode", "behaviours", "the OI mode wanted (Full to drive, Passive to charge)")
MAX_SPEED = Key("/config/max_speed", float, "runner", "cruise speed limit, m/s")

# -- recovery ---------------------------------------------------------------------------------
RELOCATE = Key(
    "/route/relocate", "Relocation | None", "route tracking", "put the map pose at a junction heard"
)
BUMPS = Key("/recovery/bumps", list, "collision recovery", "times of recent collisions")
RECOVERY = Key("/recovery/state", "Recovery | None", "collision recovery", "a back-off in progress")

ALL: tuple[Key, ...] = (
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
    CHARGE_CHECKED,
    DOCKING,
    UNDOCK,
    COMMAND,
    MODE,
    MAX_SPEED,
    BUMPS,
    RECOVERY,
)


@dataclass(frozen=True, slots=True)
class Outcome:
    delivered: bool
    reason: str


def client(name: str, *, read: tuple[Key, ...] = (), write: tuple[Key, ...] = ()) -> Any:
    """A blackboard client for a behaviour, with exactly the keys it declares."""
    bb = py_trees.blackboard.Client(name=name)
    for key in read:
        if key not in write:
            bb.register_key(key=key.path, access=Access.READ)
    for key in write:
        bb.register_key(key=key.path, access=Access.WRITE)
    return bb


def get(bb: Any, key: Key, default: Any = None) -> Any:
    """A key's value, or ``default`` when it has not been written yet."""
    try:
        return bb.get(key.path)
    except KeyError:
        return default


def put(bb: Any, key: Key, value: Any) -> None:
    bb.set(key.path, value, overwrite=True)
