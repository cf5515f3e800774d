"""What VDA 5050 2.1 messages hold, as this robot reads and writes them: the enums of their fields,
the parsed ``order`` and ``instantActions`` (:class:`Order`, :class:`InstantAction`) and the entries
of the ``state`` it sends (:class:`StateError`, :class:`ActionState`)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Any

from mailbot.fleet.validation import MessageError, show


class BlockingType(StrEnum):
    NONE = "NONE"  # drives and runs other actions meanwhile
    SOFT = "SOFT"  # runs other actions, does not drive
    HARD = "HARD"  # the only thing happening


class InstantActionType(StrEnum):
    """The instant actions this robot performs."""

    CANCEL_ORDER = "cancelOrder"
    START_PAUSE = "startPause"
    STOP_PAUSE = "stopPause"
    STATE_REQUEST = "stateRequest"
    FACTSHEET_REQUEST = "factsheetRequest"


#: The one action this robot performs on a node: wait there for the sender or the recipient.
WAIT_FOR_TRIGGER = "waitForTrigger"
#: On a node with a dock: dock there, to charge (VDA 5050's predefined action). Without it a stop
#: at a station with a dock ends at the station: the dock may be another robot's.
START_CHARGING = "startCharging"


class ErrorLevel(StrEnum):
    WARNING = "WARNING"
    FATAL = "FATAL"


class ActionStatus(StrEnum):
    WAITING = "WAITING"
    INITIALIZING = "INITIALIZING"
    RUNNING = "RUNNING"
    FINISHED = "FINISHED"
    FAILED = "FAILED"


class ConnectionState(StrEnum):
    """The retained ``connection`` message: ONLINE on connect, OFFLINE before a clean disconnect,
    CONNECTIONBROKEN as the last will."""

    ONLINE = "ONLINE"
    OFFLINE = "OFFLINE"
    CONNECTIONBROKEN = "CONNECTIONBROKEN"


class OperatingMode(StrEnum):
    AUTOMATIC = "AUTOMATIC"
    SEMIAUTOMATIC = "SEMIAUTOMATIC"
    MANUAL = "MANUAL"
    SERVICE = "SERVICE"
    TEACHIN = "TEACHIN"


class EStop(StrEnum):
    """``safetyState.eStop``: the kind of acknowledgement an engaged emergency stop needs, or NONE."""

    AUTOACK = "AUTOACK"
    MANUAL = "MANUAL"
    REMOTE = "REMOTE"
    NONE = "NONE"


@dataclass(frozen=True, slots=True)
class Header:
    """The header a received message carried."""

    header_id: int
    timestamp: str
    version: str
    manufacturer: str
    serial_number: str


@dataclass(frozen=True, slots=True)
class Action:
    """An action on a node or an edge: its type, its id (the key of its actionState) and what it
    blocks; ``parameters`` are the ``actionParameters`` as (key, value) pairs, in order."""

    action_type: str
    action_id: str
    blocking_type: BlockingType
    parameters: tuple[tuple[str, Any], ...] = ()
    description: str | None = None

    def to_json(self) -> dict[str, Any]:
        obj: dict[str, Any] = {
            "actionType": self.action_type,
            "actionId": self.action_id,
            "blockingType": str(self.blocking_type),
        }
        if self.description is not None:
            obj["actionDescription"] = self.description
        if self.parameters:
            obj["actionParameters"] = [{"key": k, "value": v} for k, v in self.parameters]
        return obj


@dataclass(frozen=True, slots=True)
class InstantAction(Action):
    """An action of an ``instantActions`` message; one this robot does not perform is still parsed,
    so that it can be reported (:meth:`unsupported_error`) rather than crash the reader."""

    @property
    def kind(self) -> InstantActionType | None:
        """What to do, or None for an action type this robot does not perform."""
        try:
            return InstantActionType(self.action_type)
        except ValueError:
            return None

    def unsupported_error(self) -> StateError:
        """The warning the state reports for an instant action this robot does not perform."""
        return StateError(
            "instantActionError",
            f"instant action {show(self.action_type)} is not supported "
            f"(supported: {', '.join(InstantActionType)})",
            references=(("actionId", self.action_id), ("actionType", self.action_type)),
        )


@dataclass(frozen=True, slots=True)
class Node:
    """A node of an order: here always a junction of the map."""

    node_id: str
    sequence_id: int
    released: bool
    actions: tuple[Action, ...] = ()
    description: str | None = None

    def to_state(self) -> dict[str, Any]:
        """The node as ``state.nodeStates`` lists it."""
        obj: dict[str, Any] = {
            "nodeId": self.node_id,
            "sequenceId": self.sequence_id,
            "released": self.released,
        }
        if self.description is not None:
            obj["nodeDescription"] = self.description
        return obj


@dataclass(frozen=True, slots=True)
class Edge:
    """An edge of an order: a hallway from ``start_node_id`` to ``end_node_id``; ``direction`` is the
    turn to take at its start, ``length_m`` the hallway's length when known."""

    edge_id: str
    sequence_id: int
    released: bool
    start_node_id: str
    end_node_id: str
    actions: tuple[Action, ...] = ()
    direction: str | None = None
    length_m: float | None = None
    max_speed_mps: float | None = None

    def to_state(self) -> dict[str, Any]:
        """The edge as ``state.edgeStates`` lists it."""
        return {"edgeId": self.edge_id, "sequenceId": self.sequence_id, "released": self.released}


@dataclass(frozen=True, slots=True)
class Order:
    """A parsed ``order`` (or order update): nodes and edges in the order they are driven, the
    released ones (the base) first, the unreleased ones (the horizon) after."""

    header: Header
    order_id: str
    order_update_id: int
    nodes: tuple[Node, ...]
    edges: tuple[Edge, ...]

    @property
    def decision_point(self) -> Node:
        """The base's last node: where the robot stops unless an update releases more."""
        return [n for n in self.nodes if n.released][-1]


@dataclass(frozen=True, slots=True)
class StateError:
    """One entry of ``state.errors``; ``references`` are (referenceKey, referenceValue) pairs."""

    error_type: str
    description: str
    level: ErrorLevel = ErrorLevel.WARNING
    references: tuple[tuple[str, str], ...] = ()

    def to_json(self) -> dict[str, Any]:
        obj: dict[str, Any] = {
            "errorType": self.error_type,
            "errorLevel": str(self.level),
            "errorDescription": self.description,
        }
        if self.references:
            obj["errorReferences"] = [{"referenceKey": k, "referenceValue": v} for k, v in self.references]
        return obj


@dataclass(frozen=True, slots=True)
class ActionState:
    """One entry of ``state.actionStates``: how far an order's or an instant action has got."""

    action_id: str
    status: ActionStatus
    action_type: str | None = None
    result_description: str | None = None

    def to_json(self) -> dict[str, Any]:
        obj: dict[str, Any] = {"actionId": self.action_id, "actionStatus": str(self.status)}
        if self.action_type is not None:
            obj["actionType"] = self.action_type
        if self.result_description is not None:
            obj["resultDescription"] = self.result_description
        return obj


def validation_error(error: MessageError) -> StateError:
    """The warning the state reports for a message that did not parse (VDA 5050 §6.6.4.1)."""
    return StateError("validationError", error.lines[0])
