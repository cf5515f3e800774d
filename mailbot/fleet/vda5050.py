"""VDA 5050 2.1 messages between the fleet's dispatcher and a robot: topics, headers, parsing what
arrives (``order``, ``instantActions``) and building what a robot sends (``state``, ``connection``;
the ``factsheet`` is in :mod:`mailbot.fleet.factsheet`). Pure: no MQTT here, and the time is always
passed in (``now``, Unix seconds). What the messages hold is in :mod:`mailbot.fleet.messages`;
orders built from planner routes, and the robot's view of its current order, are in
:mod:`mailbot.fleet.orders`.

Parsing is strict, in steps, and any problem is one :class:`MessageError` line naming the topic,
the field path and the value (cut short): the payload's size (over :data:`MAX_PAYLOAD_BYTES` it is
refused unread), then JSON, whose numbers must be finite and text UTF-8 (safe to store and send on),
then the official schema and the project's limits (:mod:`mailbot.fleet.validation`), then what the
schema cannot state: the order's own logic (one edge fewer than nodes, sequenceIds running node,
edge, node, edges joining the nodes either side, the base a prefix, nodes and hallways of the map
when one is given) and unique actionIds. Unknown fields are allowed, as the schema allows them, and
dropped.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any

from mailbot.errors import MailbotError
from mailbot.fleet.messages import (
    Action,
    ActionState,
    ActionStatus,
    BlockingType,
    ConnectionState,
    Edge,
    EStop,
    Header,
    InstantAction,
    Node,
    OperatingMode,
    Order,
    StateError,
)
from mailbot.fleet.validation import UINT32_MAX, MessageError, show, validate

if TYPE_CHECKING:
    from mailbot.fleet.orders import OrderTracker
    from mapping.model import TunnelMap

VERSION = "2.1.0"
INTERFACE = "uagv"
MAJOR = "v2"
MANUFACTURER = "mailbot"
#: The subtopics this layer speaks (visualization is metric-only and left out).
TOPIC_NAMES = ("order", "instantActions", "state", "connection", "factsheet")
#: A serial number (and a manufacturer): one MQTT topic level, in the characters VDA 5050 allows.
TOPIC_LEVEL = re.compile(r"[A-Za-z0-9_.:-]{1,64}")

#: Larger payloads are refused unread (the factsheet's ``msgLen``).
MAX_PAYLOAD_BYTES = 256 * 1024


def topic(manufacturer: str, serial: str, name: str) -> str:
    """The MQTT topic ``uagv/v2/<manufacturer>/<serial>/<name>`` of one robot's subtopic ``name``."""
    for what, level in (("manufacturer", manufacturer), ("serial number", serial)):
        if not (isinstance(level, str) and TOPIC_LEVEL.fullmatch(level)):
            raise MailbotError(
                f"{what}: must be 1–64 letters, digits, '_', '.', ':' or '-', not {show(level)}"
            )
    if name not in TOPIC_NAMES:
        raise MailbotError(f"topic: must be one of {', '.join(TOPIC_NAMES)}, not {show(name)}")
    return f"{INTERFACE}/{MAJOR}/{manufacturer}/{serial}/{name}"


def timestamp(now: float) -> str:
    """``now`` (Unix seconds) as the header writes it: ISO 8601 UTC with milliseconds and a Z."""
    if not (math.isfinite(now) and 0 <= now < 253_402_300_800):  # 1970 to the end of 9999
        raise ValueError(f"now: must be Unix seconds from 1970 to 9999, not {now!r}")
    return datetime.fromtimestamp(now, UTC).isoformat(timespec="milliseconds").removesuffix("+00:00") + "Z"


@dataclass(slots=True)
class Headers:
    """The header of every message one robot's topics carry, with a headerId counter per topic:
    0, 1, 2, … for each message built (uint32: it wraps to 0 after 4294967295)."""

    serial_number: str
    manufacturer: str = MANUFACTURER
    _next_ids: dict[str, int] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        topic(self.manufacturer, self.serial_number, "state")  # refuses what cannot be a topic level

    def next(self, name: str, now: float) -> dict[str, Any]:
        """The header of the next message on subtopic ``name``, stamped ``now`` (Unix seconds)."""
        if name not in TOPIC_NAMES:
            raise ValueError(f"name: must be one of {', '.join(TOPIC_NAMES)}, not {name!r}")
        stamp = timestamp(now)
        header_id = self._next_ids.get(name, 0)
        self._next_ids[name] = (header_id + 1) % (UINT32_MAX + 1)
        return {
            "headerId": header_id,
            "timestamp": stamp,
            "version": VERSION,
            "manufacturer": self.manufacturer,
            "serialNumber": self.serial_number,
        }


# -- parsing what arrives --------------------------------------------------------------------------


class _Refusal(Exception):
    """A rule of an order's logic broken somewhere inside a message; the parser adds the topic."""


def _load(topic_name: str, payload: bytes) -> Any:
    """A payload's JSON, or MessageError: refused unread when too large."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise MessageError(
            f"{topic_name}: payload of {len(payload)} bytes is over the {MAX_PAYLOAD_BYTES}-byte limit"
        )
    try:
        text = bytes(payload).decode("utf-8")
    except UnicodeDecodeError as err:
        raise MessageError(f"{topic_name}: not UTF-8 (byte {err.start}: {err.reason})") from None
    try:
        return json.loads(text)
    except RecursionError:
        raise MessageError(f"{topic_name}: not valid JSON (nested too deeply)") from None
    except ValueError as err:
        if isinstance(err, json.JSONDecodeError):
            raise MessageError(
                f"{topic_name}: not valid JSON ({err.msg} at line {err.lineno} column {err.colno})"
            ) from None
        raise MessageError(f"{topic_name}: not valid JSON ({err})") from None


def _check_sendable(topic_name: str, obj: Any) -> None:
    """MessageError unless ``obj`` encodes, so that what is taken can be stored and sent on: its
    numbers finite (JSON's ``1e400`` is a float's infinity, and Python reads ``NaN``) and its text
    UTF-8 (a JSON escape can leave a lone surrogate)."""
    try:
        encode(obj)
    except UnicodeEncodeError as err:
        lone = show(err.object[err.start : err.end])
        raise MessageError(f"{topic_name}: text that is not UTF-8 (a lone surrogate, {lone})") from None
    except ValueError:
        raise MessageError(
            f"{topic_name}: a number that is not finite (NaN, or too large for a float)"
        ) from None
    except RecursionError:
        raise MessageError(f"{topic_name}: nested too deeply") from None


def _header(obj: Mapping[str, Any]) -> Header:
    header_id = int(obj["headerId"])  # the schema's integers include 1.0
    return Header(header_id, obj["timestamp"], obj["version"], obj["manufacturer"], obj["serialNumber"])


def _action_fields(obj: Mapping[str, Any]) -> dict[str, Any]:
    """The fields of an :class:`Action` (or :class:`InstantAction`) from its checked JSON."""
    return {
        "action_type": obj["actionType"],
        "action_id": obj["actionId"],
        "blocking_type": BlockingType(obj["blockingType"]),
        "parameters": tuple((p["key"], p["value"]) for p in obj.get("actionParameters", ())),
        "description": obj.get("actionDescription"),
    }


def _check_unique_action_ids(groups: Sequence[tuple[str, Sequence[Mapping[str, Any]]]]) -> None:
    """Each actionId once in a message: ``groups`` are (path, its actions)."""
    seen: dict[str, str] = {}
    for path, actions in groups:
        for i, action in enumerate(actions):
            action_id = action["actionId"]
            if action_id in seen:
                raise _Refusal(
                    f"{path}[{i}].actionId: {show(action_id)} is already the id of {seen[action_id]}"
                )
            seen[action_id] = f"{path}[{i}]"


def _check_order_logic(obj: Mapping[str, Any], tmap: TunnelMap | None) -> None:
    """The rules of an order the schema cannot state (VDA 5050 §6.6.1–6.6.2)."""
    nodes, edges = obj["nodes"], obj["edges"]
    if not nodes:
        raise _Refusal("nodes: empty; an order needs at least one node")
    if len(edges) != len(nodes) - 1:
        raise _Refusal(f"edges: {len(edges)} for {len(nodes)} nodes; an order has one edge fewer than nodes")
    if not nodes[0]["released"]:
        raise _Refusal("nodes[0].released: false; the first node must be released (the base cannot be empty)")
    first = nodes[0]["sequenceId"]
    horizon_from: str | None = None  # the first unreleased element
    for i, node in enumerate(nodes):
        elements = [(f"nodes[{i}]", node, first + 2 * i)]
        if i < len(edges):
            elements.append((f"edges[{i}]", edges[i], first + 2 * i + 1))
        for path, element, sequence_id in elements:
            if element["sequenceId"] != sequence_id:
                raise _Refusal(
                    f"{path}.sequenceId: {show(element['sequenceId'])}, expected {sequence_id} "
                    "(sequenceIds run node, edge, node, … without gaps)"
                )
            if element["released"] and horizon_from is not None:
                raise _Refusal(
                    f"{path}.released: true after unreleased {horizon_from}; the base must come first"
                )
            if not element["released"] and horizon_from is None:
                horizon_from = path
    for i, edge in enumerate(edges):
        if edge["released"] and not nodes[i + 1]["released"]:
            raise _Refusal(f"edges[{i}].released: true, but its end node nodes[{i + 1}] is not released")
        for end, node in (("startNodeId", nodes[i]), ("endNodeId", nodes[i + 1])):
            if edge[end] != node["nodeId"]:
                raise _Refusal(
                    f"edges[{i}].{end}: {show(edge[end])}, but the node "
                    f"{'before' if end == 'startNodeId' else 'after'} it is {show(node['nodeId'])}"
                )
    _check_unique_action_ids(
        [(f"nodes[{i}].actions", n["actions"]) for i, n in enumerate(nodes)]
        + [(f"edges[{i}].actions", e["actions"]) for i, e in enumerate(edges)]
    )
    if tmap is not None:
        for i, node in enumerate(nodes):
            if node["nodeId"] not in tmap.junctions:
                raise _Refusal(f"nodes[{i}].nodeId: {show(node['nodeId'])} is not a junction of the map")
        for i, edge in enumerate(edges):
            if not tmap.graph.has_edge(edge["startNodeId"], edge["endNodeId"]):
                raise _Refusal(
                    f"edges[{i}]: no hallway of the map joins {show(edge['startNodeId'])} "
                    f"and {show(edge['endNodeId'])}"
                )


def check_order(obj: Mapping[str, Any], tmap: TunnelMap | None = None) -> None:
    """Raise MessageError unless ``obj``, an order as JSON-ready data, encodes, follows the official
    schema and the project's limits, and an order's logic; with ``tmap``, its nodes must be junctions
    of the map and its edges hallways of it. What :func:`parse_order` checks after the JSON, and
    what a built order passes."""
    _check_sendable("order", obj)
    validate("order", obj)
    try:
        _check_order_logic(obj, tmap)
    except _Refusal as refusal:
        raise MessageError(f"order: {refusal}") from None


def parse_order(payload: bytes, tmap: TunnelMap | None = None) -> Order:
    """An ``order`` payload as an :class:`Order`, or MessageError (:func:`check_order`)."""
    obj = _load("order", payload)
    check_order(obj, tmap)
    return Order(
        header=_header(obj),
        order_id=obj["orderId"],
        order_update_id=int(obj["orderUpdateId"]),
        nodes=tuple(
            Node(
                node_id=n["nodeId"],
                sequence_id=int(n["sequenceId"]),
                released=n["released"],
                actions=tuple(Action(**_action_fields(a)) for a in n["actions"]),
                description=n.get("nodeDescription"),
            )
            for n in obj["nodes"]
        ),
        edges=tuple(
            Edge(
                edge_id=e["edgeId"],
                sequence_id=int(e["sequenceId"]),
                released=e["released"],
                start_node_id=e["startNodeId"],
                end_node_id=e["endNodeId"],
                actions=tuple(Action(**_action_fields(a)) for a in e["actions"]),
                direction=e.get("direction"),
                length_m=e.get("length"),
                max_speed_mps=e.get("maxSpeed"),
            )
            for e in obj["edges"]
        ),
    )


def parse_instant_actions(payload: bytes) -> list[InstantAction]:
    """An ``instantActions`` payload's actions, in order, or MessageError. Actions this robot does
    not perform are returned too (their ``kind`` is None), to be reported, not obeyed."""
    obj = _load("instantActions", payload)
    _check_sendable("instantActions", obj)
    validate("instantActions", obj)
    try:
        _check_unique_action_ids([("actions", obj["actions"])])
    except _Refusal as refusal:
        raise MessageError(f"instantActions: {refusal}") from None
    return [InstantAction(**_action_fields(a)) for a in obj["actions"]]


@dataclass(frozen=True, slots=True)
class Report:
    """What the dispatcher keeps of a robot's ``state``: where it is in which order, what its
    actions are doing (actionId → status), its charge (0–1) and the types of its errors."""

    serial_number: str
    order_id: str
    order_update_id: int
    last_node_id: str
    nodes_left: int
    actions: Mapping[str, ActionStatus]
    battery_fraction: float
    charging: bool
    driving: bool
    errors: tuple[tuple[str, str, str], ...]  # (errorType, errorDescription, the orderId it names)
    #: The errorTypes at level FATAL: the robot cannot drive until a person sees to it.
    fatal: tuple[str, ...] = ()

    def update_refused(self, order_id: str) -> str | None:
        """Why the robot refused an update of ``order_id`` (its orderUpdateError naming that
        order), or None when it refused none."""
        return next(
            (d for kind, d, order in self.errors if kind == "orderUpdateError" and order == order_id), None
        )

    def order_refused(self, order_id: str) -> str | None:
        """Why the robot refused ``order_id`` or an update of it (an ``order…`` error naming it),
        or None."""
        return next(
            (d for kind, d, order in self.errors if kind.startswith("order") and order == order_id), None
        )

    def run_failed(self, order_id: str) -> str | None:
        """The robot's reason when its run of ``order_id`` failed (``runFailed``), or None."""
        return next((d for kind, d, order in self.errors if kind == "runFailed" and order == order_id), None)

    @property
    def acting(self) -> bool:
        """An action of its order is still waiting or running."""
        return any(status in (ActionStatus.WAITING, ActionStatus.RUNNING) for status in self.actions.values())

    @property
    def holds_no_order(self) -> bool:
        """No order at all, nothing left to drive, nothing acting: as after a restart (the
        service forgets its order)."""
        return self.order_id == "" and self.nodes_left == 0 and not self.acting


def parse_state(payload: bytes) -> Report:
    """A robot's ``state`` payload, or MessageError (size, JSON, the official schema, the limits)."""
    obj = _load("state", payload)
    _check_sendable("state", obj)
    validate("state", obj)
    return Report(
        serial_number=obj["serialNumber"],
        order_id=obj["orderId"],
        order_update_id=int(obj["orderUpdateId"]),
        last_node_id=obj["lastNodeId"],
        nodes_left=len(obj["nodeStates"]),
        actions={a["actionId"]: ActionStatus(a["actionStatus"]) for a in obj["actionStates"]},
        battery_fraction=min(max(float(obj["batteryState"]["batteryCharge"]) / 100.0, 0.0), 1.0),
        charging=bool(obj["batteryState"]["charging"]),
        driving=bool(obj["driving"]),
        errors=tuple(
            (e["errorType"], e.get("errorDescription", ""), _reference(e, "orderId")) for e in obj["errors"]
        ),
        fatal=tuple(e["errorType"] for e in obj["errors"] if e["errorLevel"] == "FATAL"),
    )


def _reference(error: Mapping[str, Any], key: str) -> str:
    """The value an error's references give ``key`` ("" when none does)."""
    return next(
        (r["referenceValue"] for r in error.get("errorReferences", []) if r["referenceKey"] == key), ""
    )


def parse_connection(payload: bytes) -> tuple[str, ConnectionState]:
    """A robot's ``connection`` payload as (serial number, state), or MessageError."""
    obj = _load("connection", payload)
    _check_sendable("connection", obj)
    validate("connection", obj)
    return obj["serialNumber"], ConnectionState(obj["connectionState"])


# -- what a robot sends -------------------------------------------------------------------------------


def encode(message: Mapping[str, Any]) -> bytes:
    """A built message as the compact UTF-8 JSON that goes on the broker."""
    return json.dumps(message, separators=(",", ":"), ensure_ascii=False, allow_nan=False).encode("utf-8")


def state_message(
    tracker: OrderTracker,
    *,
    headers: Headers,
    now: float,
    battery_charge: float,
    charging: bool,
    driving: bool,
    paused: bool,
    errors: Sequence[StateError],
    action_states: Sequence[ActionState],
    operating_mode: OperatingMode = OperatingMode.AUTOMATIC,
    distance_since_last_node: float | None = None,
    e_stop: EStop = EStop.NONE,
    field_violation: bool = False,
) -> dict[str, Any]:
    """``state``: the current order's progress from ``tracker`` (what is left to traverse; empty
    when idle) and the robot's condition; ``battery_charge`` is in percent."""
    if not (math.isfinite(battery_charge) and 0 <= battery_charge <= 100):
        raise ValueError(f"battery_charge: must be a percentage from 0 to 100, not {battery_charge!r}")
    message: dict[str, Any] = {
        **headers.next("state", now),
        "orderId": tracker.order_id,
        "orderUpdateId": tracker.order_update_id,
        "lastNodeId": tracker.last_node_id,
        "lastNodeSequenceId": tracker.last_node_sequence_id,
        "nodeStates": [n.to_state() for n in tracker.node_states],
        "edgeStates": [e.to_state() for e in tracker.edge_states],
        "driving": bool(driving),
        "paused": bool(paused),
        "actionStates": [a.to_json() for a in action_states],
        "batteryState": {"batteryCharge": round(float(battery_charge), 1), "charging": bool(charging)},
        "operatingMode": str(OperatingMode(operating_mode)),
        "errors": [e.to_json() for e in errors],
        "safetyState": {"eStop": str(EStop(e_stop)), "fieldViolation": bool(field_violation)},
    }
    if distance_since_last_node is not None:
        if not (math.isfinite(distance_since_last_node) and distance_since_last_node >= 0):
            raise ValueError(
                f"distance_since_last_node: must be metres ≥ 0, not {distance_since_last_node!r}"
            )
        message["distanceSinceLastNode"] = round(float(distance_since_last_node), 3)
    return message


def connection_message(state: ConnectionState, headers: Headers, now: float) -> dict[str, Any]:
    """``connection`` (retained; CONNECTIONBROKEN is the last will)."""
    return {**headers.next("connection", now), "connectionState": str(ConnectionState(state))}
