"""Scenes for the dashboard's tests: the carleton map, the robot stack's real tree shape with a
plausible status, and the messages a robot delivering from Loeb to Canal publishes (docs/mqtt.md).

Every builder returns plain payloads; ``deliver_scene`` and ``estop_scene`` publish a whole scene
through a ``FakeSource`` at fixed times (``fake.T0`` + seconds), so screens are the same every run.
"""

from __future__ import annotations

import functools
from typing import Any

import py_trees

import mailbot.config
import mailbot.stack
from mapping import store
from mapping.model import TunnelMap
from tests.tui.fake import T0, FakeSource
from trees import snapshot

ROBOT = "robot-1"
OTHER = "robot-2"
#: The route of the job being driven (``mapping.planner.plan(carleton, "Loeb", "Canal")``).
PATH = ["Loeb", "Southam", "TunnelJunction", "Azrieli/Tory", "UC", "Canal"]
#: The hallway the robot is in, and how far along it (0 at its first junction, 1 at its second).
HALLWAY = ["Southam", "TunnelJunction"]
ALONG = 0.5

#: The nodes running while the robot follows a wall between junctions, from the root down.
RUNNING = ("Mailbot", "Delivery", "KeepClear", "Deliver", "WallFollow", "OnTheWall", "FollowWall")
#: The nodes that succeeded on the way there.
SUCCEEDED = ("HasMission?", "TrackRoute", "IsWallVisible?")
#: The guards and branches ticked before, that failed (nothing to do there).
FAILED = (
    "Safety",
    "IsHazard?",
    "CollisionRecovery",
    "IsCollision?",
    "Battery",
    "CheckBattery",
    "Charging",
    "IsChargeStop?",
    "MissionOver",
    "IsMissionOver?",
    "ExcuseMe",
    "Undock",
    "IsUndocking?",
    "AtDestination",
    "IsAtDestination?",
    "GoRound",
    "AtJunction",
    "IsJunctionAhead?",
)


@functools.cache
def carleton() -> TunnelMap:
    return store.load("carleton").map


@functools.cache
def _shape() -> tuple[tuple[int, str, str], ...]:
    tmap = carleton()
    tree = mailbot.stack.new_tree(mailbot.stack.tree_context(tmap, mailbot.config.Config()))
    try:
        return tuple(snapshot.shape(tree.root))
    finally:
        py_trees.blackboard.Blackboard.clear()


def tree_nodes() -> list[list[Any]]:
    """The real robot tree's shape, as the ``tree`` topic carries it."""
    return [list(node) for node in _shape()]


def following_status() -> str:
    """The tree's statuses while it follows a wall: ``RUNNING`` R, ``SUCCEEDED`` S, ``FAILED`` F."""
    letters = []
    for _, _, name in _shape():
        if name in RUNNING:
            letters.append("R")
        elif name in SUCCEEDED:
            letters.append("S")
        elif name in FAILED:
            letters.append("F")
        else:
            letters.append("-")
    status = "".join(letters)
    assert status.count("R") == len(RUNNING), "a running node's name is not in the tree"
    return status


def between(a: str, b: str, along: float = ALONG) -> tuple[float, float]:
    """A point ``along`` the way from junction ``a`` to junction ``b``."""
    tmap = carleton()
    start, end = tmap.junctions[a].position, tmap.junctions[b].position
    assert start is not None and end is not None, "carleton places every junction"
    (xa, ya), (xb, yb) = start, end
    return round(xa + (xb - xa) * along, 3), round(ya + (yb - ya) * along, 3)


def telemetry(at: float = 0.0, **changes: Any) -> dict[str, Any]:
    x, y = between(HALLWAY[0], HALLWAY[1])
    payload: dict[str, Any] = {
        "t": T0 + at,
        "x_m": x,
        "y_m": y,
        "heading_rad": 1.6262,
        "speed_mps": 0.4,
        "wall_m": 0.151,
        "wall_angle_rad": 0.0028,
        "ir_m": [0.172, 0.155],
        "beacons": {"UC": -88.4, "Canal": -93.0},
        "battery_v": 16.79,
        "battery_a": -0.55,
        "hallway": list(HALLWAY),
        "leg": 1,
    }
    payload.update(changes)
    return payload


def job(state: str = "running", **changes: Any) -> dict[str, Any]:
    payload: dict[str, Any] = {
        "id": 3,
        "origin": None,
        "destination": "Canal",
        "state": state,
        "reason": "driving to Canal" if state == "running" else None,
        "leg": 1,
        "last_junction": "Southam",
        "request_id": "req-41",
        "sender": "Ann",
        "recipient": "Bo",
        "created_t": T0 - 60.0,
        "updated_t": T0 - 30.0,
    }
    payload.update(changes)
    return payload


def state(activity: str = "delivering", at: float = 0.0, **changes: Any) -> dict[str, Any]:
    payload: dict[str, Any] = {
        "robot": ROBOT,
        "t": T0 + at,
        "activity": activity,
        "mode": "full",
        "battery_fraction": 0.812,
        "charging": "not_charging",
        "docked": False,
        "job": job(),
        "queued": 1,
        "faults": [],
    }
    payload.update(changes)
    return payload


CLIFF = {
    "fault": "cliff",
    "what": "a cliff sensor sees a drop: the robot stopped",
    "do": "move it back from the edge or stairs, then resume",
}


def event(kind: str, detail: dict[str, Any], at: float = 0.0) -> dict[str, Any]:
    return {"t": T0 + at, "kind": kind, "detail": detail}


def deliver_scene(source: FakeSource, robot: str = ROBOT) -> None:
    """``robot`` half way from Southam to the tunnel junction on its way from Loeb to Canal."""
    source.publish(robot, "connection", {"serialNumber": robot, "connectionState": "ONLINE"}, at=-70)
    source.publish(robot, "tree", {"t": T0 - 70, "nodes": tree_nodes()}, at=-70)
    source.publish(robot, "state", state("idle", at=-65, job=None, queued=0), at=-65)
    accepted = {"id": "req-41", "command": "deliver", "job": job("queued", reason=None, leg=0)}
    source.publish(robot, "events", event("accepted", accepted, at=-60), at=-60)
    source.publish(robot, "events", event("job", {"job": job(), "path": PATH}, at=-58), at=-58)
    source.publish(robot, "state", state(at=-58), at=-58)
    source.publish(robot, "events", event("junction", {"passed": "Southam", "leg": 1}, at=-30), at=-30)
    source.publish(robot, "tree_status", {"t": T0, "status": following_status(), "tip": "FollowWall"}, at=-1)
    source.publish(robot, "telemetry", telemetry(at=-1), at=-1)
    source.publish(robot, "telemetry", telemetry(ir_m=[0.168, 0.151], wall_m=0.149), at=0)


def estop_scene(source: FakeSource) -> None:
    """``deliver_scene``, then a cliff fault and the e-stop; a second robot heard, then offline."""
    deliver_scene(source)
    source.publish(OTHER, "connection", {"serialNumber": OTHER, "connectionState": "ONLINE"}, at=-50)
    source.publish(OTHER, "state", {**state("idle", job=None, queued=0), "robot": OTHER}, at=-50)
    source.publish(ROBOT, "events", event("fault", {**CLIFF, "active": True}, at=1), at=1)
    source.publish(
        ROBOT, "events", event("accepted", {"id": "req-42", "command": "estop", "estop": True}), at=2
    )
    source.publish(ROBOT, "state", state("estop", at=2, faults=[CLIFF]), at=2)
    source.publish(ROBOT, "telemetry", telemetry(speed_mps=0.0), at=3)
    source.publish(OTHER, "connection", {"serialNumber": OTHER, "connectionState": "OFFLINE"}, at=4)
