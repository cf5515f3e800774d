"""VDA 5050 orders: built from a planner route by the dispatcher, and followed by the robot.

**Building** (:func:`order_from_route`). Junctions are nodes (nodeId = the junction id) and the
hallways between them are edges (edgeId ``"A->B"``, from A to B, with ``length`` in metres when the
map knows it). sequenceIds run node, edge, node, … from ``first_sequence_id``: 0 for a new order,
the decision point's for an update, which starts there.

An edge's ``direction`` is the planner's action at the edge's *start* junction: the turn taken
there into this hallway (``straight``, ``left``, ``right`` or ``u-turn``, :class:`mapping.planner.Action`),
which is where a line-guided vehicle needs it ("sets direction at junctions"). The destination's
``arrive`` is on no edge. The first edge starts at the origin, where a route from
:func:`mapping.planner.plan` has no action (the robot leaves through ``Route.depart``, a side of the
origin, not a turn), so that edge has no direction; a route from :func:`mapping.planner.replan` has
an action at its first junction, and its first edge carries it, so an update planned with
``replan`` from the decision point tells the robot which way to turn there.

The first ``released_nodes`` nodes and the edges into them are released (the base); the nodes after
and the edges into them are the horizon. A station listed in ``wait_at`` gets a HARD
``waitForTrigger`` at each visit, with the actionId ``<orderId>/waitForTrigger@<sequenceId>``:
unique in the order, and the same when the same order is built again.

**Following** (:class:`OrderTracker`): the robot's current order, what of it is still to traverse,
and what to do with an order that arrives (VDA 5050 §6.6.2, Figure 8): take a new one when idle,
ignore a re-send of the current (orderId, orderUpdateId), reject an older update, and stitch a newer
one onto the decision point.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Iterable
from dataclasses import dataclass, replace
from enum import StrEnum
from itertools import pairwise
from typing import Any

from mailbot.errors import MailbotError
from mailbot.fleet.messages import START_CHARGING, WAIT_FOR_TRIGGER, Edge, Node, Order, StateError
from mailbot.fleet.validation import MAX_ID_CHARS, UINT32_MAX
from mailbot.fleet.vda5050 import Headers, check_order
from mapping.model import TunnelMap
from mapping.planner import Route

#: The node actions this robot performs.
NODE_ACTIONS = (WAIT_FOR_TRIGGER, START_CHARGING)
#: An order id leaves room in :data:`MAX_ID_CHARS` for the action ids built from it.
MAX_ORDER_ID_CHARS = MAX_ID_CHARS - len(f"/{WAIT_FOR_TRIGGER}@{UINT32_MAX}")


def order_from_route(
    route: Route,
    tmap: TunnelMap,
    *,
    order_id: str,
    order_update_id: int,
    headers: Headers,
    now: float,
    released_nodes: int | None = None,
    wait_at: Iterable[str] = (),
    wait_at_steps: Iterable[int] = (),
    charge_at_end: bool = False,
    first_sequence_id: int = 0,
) -> dict[str, Any]:
    """The ``order`` message that drives ``route`` on ``tmap`` (module docstring); ``released_nodes``
    defaults to all of them. ``wait_at`` puts a waitForTrigger at every visit of those stations;
    ``wait_at_steps`` at those positions of the route's path only (a pickup at a station the route
    passes twice). ``charge_at_end`` puts a startCharging at the last node, which must have a dock:
    the robot docks there (without it, a stop at a station with a dock ends at the station).
    MailbotError, in one line, for arguments that do not fit the route."""
    path = route.path
    if not (
        isinstance(order_id, str) and 1 <= len(order_id) <= MAX_ORDER_ID_CHARS and order_id.isprintable()
    ):
        raise MailbotError(
            f"order_id: must be 1–{MAX_ORDER_ID_CHARS} printable characters, not {order_id!r:.60}"
        )
    if not 0 <= order_update_id <= UINT32_MAX:
        raise MailbotError(f"order_update_id: must be from 0 to {UINT32_MAX}, not {order_update_id}")
    if not 0 <= first_sequence_id <= UINT32_MAX - 2 * (len(path) - 1):
        raise MailbotError(
            f"first_sequence_id: {first_sequence_id} leaves no room for the route's sequenceIds"
        )
    for junction in path:
        if junction not in tmap.junctions:
            raise MailbotError(f"route: {junction!r} is not a junction of the map")
    for start, end in pairwise(path):
        if not tmap.graph.has_edge(start, end):
            raise MailbotError(f"route: no hallway of the map joins {start!r} and {end!r}")
    released = len(path) if released_nodes is None else released_nodes
    if not 1 <= released <= len(path):
        raise MailbotError(
            f"released_nodes: must be from 1 to {len(path)} (the route's junctions), not {released}"
        )
    waits = set(wait_at)
    for station in sorted(waits):
        if station not in path:
            raise MailbotError(f"wait_at: {station!r} is not on the route {' → '.join(path)}")
        if not tmap.junction_strict(station).station:
            raise MailbotError(f"wait_at: {station!r} is not a station")
    if charge_at_end and not tmap.junction_strict(path[-1]).dock:
        raise MailbotError(f"charge_at_end: {path[-1]!r} has no dock")
    steps = set(wait_at_steps)
    for index in sorted(steps):
        if not 0 <= index < len(path):
            raise MailbotError(
                f"wait_at_steps: {index} is not a position of the route's {len(path)} junctions"
            )
        if not tmap.junction_strict(path[index]).station:
            raise MailbotError(f"wait_at_steps: {path[index]!r} (at {index}) is not a station")
    # A route from plan() has no step for its origin; one from replan() has a step for every junction.
    skipped = len(path) - len(route.steps)
    if skipped not in (0, 1):
        raise MailbotError(f"route: {len(route.steps)} steps do not fit a path of {len(path)} junctions")

    nodes: list[dict[str, Any]] = []
    edges: list[dict[str, Any]] = []
    for i, junction in enumerate(path):
        sequence_id = first_sequence_id + 2 * i
        if i > 0:
            start = path[i - 1]
            hallway = tmap.hallway(start, junction)
            edge: dict[str, Any] = {
                "edgeId": f"{start}->{junction}",
                "sequenceId": sequence_id - 1,
                "released": i < released,
                "startNodeId": start,
                "endNodeId": junction,
                "actions": [],
            }
            if i - 1 >= skipped:
                edge["direction"] = str(route.steps[i - 1 - skipped].action)
            if hallway is not None and hallway.length_m is not None:
                edge["length"] = hallway.length_m
            edges.append(edge)
        actions = []
        if junction in waits or i in steps:
            actions.append(
                {
                    "actionType": WAIT_FOR_TRIGGER,
                    "actionId": f"{order_id}/{WAIT_FOR_TRIGGER}@{sequence_id}",
                    "blockingType": "HARD",
                }
            )
        if charge_at_end and i == len(path) - 1:
            actions.append(
                {
                    "actionType": START_CHARGING,
                    "actionId": f"{order_id}/{START_CHARGING}@{sequence_id}",
                    "blockingType": "HARD",
                }
            )
        node: dict[str, Any] = {
            "nodeId": junction,
            "sequenceId": sequence_id,
            "released": i < released,
            "actions": actions,
        }
        name = tmap.junction_strict(junction).name
        if name is not None and name != junction:
            node["nodeDescription"] = name
        nodes.append(node)
    order = {
        **headers.next("order", now),
        "orderId": order_id,
        "orderUpdateId": order_update_id,
        "nodes": nodes,
        "edges": edges,
    }
    check_order(order, tmap)  # what the robot would refuse, such as a junction id too long for an id
    return order


# -- the robot's side ---------------------------------------------------------------------------------


class Outcome(StrEnum):
    ACCEPTED = "accepted"
    IGNORED = "ignored"  # a re-send of the order the robot holds: not an error
    REJECTED = "rejected"


@dataclass(frozen=True, slots=True)
class Verdict:
    """What the robot made of an order that arrived, and why; a rejection's ``error`` is the
    warning its state reports (referencing the orderId and orderUpdateId)."""

    outcome: Outcome
    reason: str
    error: StateError | None = None


def _rejected(error_type: str, reason: str, order: Order, *references: tuple[str, str]) -> Verdict:
    refs = (("orderId", order.order_id), ("orderUpdateId", str(order.order_update_id)), *references)
    return Verdict(Outcome.REJECTED, reason, StateError(error_type, reason, references=refs))


def _unperformable(order: Order, nodes: Iterable[Node], edges: Iterable[Edge]) -> Verdict | None:
    """A rejection for the first action this robot cannot perform (VDA 5050 §6.6.4.2), or None."""
    for node in nodes:
        for action in node.actions:
            if action.action_type not in NODE_ACTIONS:
                return _rejected(
                    "orderError",
                    f"node {node.node_id!r} asks for {action.action_type!r:.40}; "
                    f"this robot's node actions are {' and '.join(NODE_ACTIONS)}",
                    order,
                    ("actionId", action.action_id),
                )
    for edge in edges:
        if edge.actions:
            action = edge.actions[0]
            return _rejected(
                "orderError",
                f"edge {edge.edge_id!r} asks for {action.action_type!r:.40}; this robot has no edge actions",
                order,
                ("actionId", action.action_id),
            )
    return None


class OrderTracker:
    """The robot's current order and its progress through it.

    A node counts as traversed when :meth:`node_reached` says so: it leaves :attr:`node_states`, and
    the edge into it leaves :attr:`edge_states`. A new order's first node is where the robot stands,
    so it is traversed on acceptance. The robot drives only released nodes: once it has reached the
    decision point (:attr:`released_done`) it stops there until an update releases more, which is
    what a robot that lost its wifi does. The tracker does not follow actions: a caller that has one
    of the order's actions still running says so (``actions_pending``), as VDA 5050 counts such an
    order as unfinished.
    """

    def __init__(self, last_node_id: str = "") -> None:
        """``last_node_id``: the junction the robot stands at, when known; a new order must start
        there (an empty string: anywhere)."""
        self._order: Order | None = None
        self._last_node_id = last_node_id
        self._last_sequence_id = 0
        self._cancelled = False

    @property
    def order(self) -> Order | None:
        """The current order, updates stitched on; None before the first."""
        return self._order

    @property
    def order_id(self) -> str:
        return "" if self._order is None else self._order.order_id

    @property
    def order_update_id(self) -> int:
        return 0 if self._order is None else self._order.order_update_id

    @property
    def last_node_id(self) -> str:
        return self._last_node_id

    @property
    def last_node_sequence_id(self) -> int:
        return self._last_sequence_id

    @property
    def node_states(self) -> tuple[Node, ...]:
        """The nodes still to traverse, in order (none when idle or cancelled)."""
        if self._order is None or self._cancelled:
            return ()
        return tuple(n for n in self._order.nodes if n.sequence_id > self._last_sequence_id)

    @property
    def edge_states(self) -> tuple[Edge, ...]:
        """The edges still to traverse, the one being driven first (none when idle or cancelled)."""
        if self._order is None or self._cancelled:
            return ()
        return tuple(e for e in self._order.edges if e.sequence_id > self._last_sequence_id)

    @property
    def released_done(self) -> bool:
        """True when the robot may drive no further: it has reached the decision point (or has no
        order, or it was cancelled)."""
        if self._order is None or self._cancelled:
            return True
        return self._last_sequence_id >= self._order.decision_point.sequence_id

    def receive(self, order: Order, *, actions_pending: bool = False) -> Verdict:
        """Take, ignore or reject ``order`` (VDA 5050 §6.6.2 Figure 8, §6.6.4)."""
        current = self._order
        unfinished = bool(self.node_states) or actions_pending
        first = order.nodes[0]
        if current is None or order.order_id != current.order_id:
            if current is not None and unfinished:
                return _rejected(
                    "orderError",
                    f"order {order.order_id!r} arrived while order {current.order_id!r} is unfinished "
                    "(cancel it first)",
                    order,
                )
            if self._last_node_id and first.node_id != self._last_node_id:
                return _rejected(
                    "orderError",
                    f"order {order.order_id!r} starts at {first.node_id!r}, "
                    f"but the robot is at {self._last_node_id!r}",
                    order,
                )
            refused = _unperformable(order, order.nodes, order.edges)
            if refused is not None:
                return refused
            self._order, self._cancelled = order, False
            self._last_node_id, self._last_sequence_id = first.node_id, first.sequence_id
            return Verdict(Outcome.ACCEPTED, f"order {order.order_id!r}: new, {len(order.nodes)} nodes")
        if order.order_update_id < current.order_update_id:
            return _rejected(
                "orderUpdateError",
                f"order {order.order_id!r} update {order.order_update_id} is older than "
                f"update {current.order_update_id}, which the robot keeps",
                order,
            )
        if order.order_update_id == current.order_update_id:
            return Verdict(
                Outcome.IGNORED, f"order {order.order_id!r} update {order.order_update_id}: already held"
            )
        # Still driving: the update continues from the decision point; done (or cancelled): from
        # the last node traversed. Either way nodeId and sequenceId must both match.
        if self.node_states:
            stitch, where = current.decision_point, "the decision point"
        else:
            stitch, where = Node(self._last_node_id, self._last_sequence_id, True), "the last node reached"
        if (first.node_id, first.sequence_id) != (stitch.node_id, stitch.sequence_id):
            return _rejected(
                "orderUpdateError",
                f"order {order.order_id!r} update {order.order_update_id} starts at {first.node_id!r} "
                f"(sequenceId {first.sequence_id}), not at {where} {stitch.node_id!r} "
                f"(sequenceId {stitch.sequence_id})",
                order,
            )
        refused = _unperformable(order, order.nodes[1:], order.edges)
        if refused is not None:
            return refused
        # The base is never sent again and the stitching node keeps what the first order said of it.
        kept_nodes = tuple(n for n in current.nodes if n.sequence_id <= first.sequence_id)
        kept_edges = tuple(e for e in current.edges if e.sequence_id < first.sequence_id)
        self._order = replace(order, nodes=kept_nodes + order.nodes[1:], edges=kept_edges + order.edges)
        self._cancelled = False
        return Verdict(
            Outcome.ACCEPTED,
            f"order {order.order_id!r} update {order.order_update_id}: stitched at {first.node_id!r}",
        )

    def node_reached(self, node_id: str) -> Node:
        """Mark the next node traversed and return it (its actions are due now). MailbotError when
        ``node_id`` is not the next node, or when that node is not released."""
        remaining = self.node_states
        if not remaining:
            raise MailbotError(f"node_reached: {node_id!r}, but no node of an order is left to reach")
        upcoming = remaining[0]
        if upcoming.node_id != node_id:
            raise MailbotError(
                f"node_reached: {node_id!r} is not the next node, {upcoming.node_id!r} "
                f"(sequenceId {upcoming.sequence_id})"
            )
        if not upcoming.released:
            assert self._order is not None
            raise MailbotError(
                f"node_reached: {node_id!r} (sequenceId {upcoming.sequence_id}) is not released; "
                f"the robot stops at {self._order.decision_point.node_id!r}"
            )
        self._last_node_id, self._last_sequence_id = upcoming.node_id, upcoming.sequence_id
        return upcoming

    def cancel(self, action_id: str, *, actions_pending: bool = False) -> StateError | None:
        """Cancel the current order (instant action cancelOrder ``action_id``): nothing is left to
        traverse, and lastNodeId, orderId and orderUpdateId stay. With no unfinished order, the
        ``noOrderToCancel`` warning to report (VDA 5050 §6.6.3.2)."""
        if self._cancelled or not (self.node_states or actions_pending):
            return StateError("noOrderToCancel", "no order to cancel", references=(("actionId", action_id),))
        self._cancelled = True
        return None


@functools.lru_cache(maxsize=256)
def wait_action_ids(order_json: str) -> tuple[str, str]:
    """The actionIds of an order's first and last waitForTrigger (the pickup's and the
    drop-off's), or empty strings. Asked of the stored order at every state its robot sends, so
    each order is parsed once."""
    try:
        nodes = json.loads(order_json)["nodes"]
    except (ValueError, KeyError, TypeError):
        return "", ""
    ids = [
        a["actionId"] for n in nodes for a in n.get("actions", []) if a.get("actionType") == WAIT_FOR_TRIGGER
    ]
    return (ids[0], ids[-1]) if ids else ("", "")
