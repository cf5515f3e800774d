"""The robot's side of VDA 5050: the dispatcher's orders turned into runs, and the ``state`` that
reports them (docs/fleet.md, "The robot's side").

An order is driven stop by stop. A stop is the next node ahead that has a ``waitForTrigger``
action, or else the decision point (the released base's last node). The run to it drives the
order's own nodes (``mapping.planner.route_along``), not a route the robot plans itself. Each
junction the run passes is a node reached. At a stop the robot waits for the trigger: the person
loading or collecting the mail has ``dwell_s`` seconds, after which the action is FINISHED and
the robot drives on. A robot that has reached the decision point stops there until an update
releases more. That is how a robot out of wifi finishes its released base and then waits.

Only stations can be stops. An order whose decision point, or a ``waitForTrigger``, is at a
junction without a station is rejected: the tree arrives only at stations.

The agent holds no connection and no clock of its own: the service hands it what arrived and
the time, and asks it what to drive and what to report.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from mailbot.fleet.messages import (
    START_CHARGING,
    WAIT_FOR_TRIGGER,
    ActionState,
    ActionStatus,
    ErrorLevel,
    EStop,
    InstantActionType,
    Node,
    Order,
    StateError,
    validation_error,
)
from mailbot.fleet.orders import OrderTracker, Outcome, Verdict
from mailbot.fleet.validation import MessageError
from mailbot.fleet.vda5050 import Headers, parse_instant_actions, parse_order, state_message
from mapping.model import TunnelMap
from mapping.planner import Route, route_along

#: How long a person has at a stop to load or collect the mail, by default (``[service]
#: station_dwell_s``).
DWELL_S = 20.0
#: The state is published on every change and at least this often (VDA 5050 §6.10: 30 s).
STATE_EVERY_S = 30.0
#: Errors kept in the state: the latest few, so a flood of bad messages cannot grow it.
MAX_ERRORS = 10


@dataclass(slots=True)
class _Waiting:
    action_id: str
    node_id: str
    until_t: float


@dataclass(frozen=True, slots=True)
class Stop:
    """Where the run now due ends, the order's nodes it drives, and whether it docks there (the
    node carries ``startCharging``)."""

    node: Node
    route: Route

    @property
    def dock(self) -> bool:
        return any(a.action_type == START_CHARGING for a in self.node.actions)


class FleetAgent:
    """One robot's order, its progress and its reports. ``last_node_id``: the station the robot
    stands at when the service starts (an empty string: not known)."""

    def __init__(
        self, tmap: TunnelMap, headers: Headers, *, dwell_s: float = DWELL_S, last_node_id: str = ""
    ) -> None:
        self.tmap = tmap
        self.headers = headers
        self.dwell_s = dwell_s
        self.tracker = OrderTracker(last_node_id)
        self.errors: list[StateError] = []
        self._actions: dict[str, ActionState] = {}
        self._waiting: _Waiting | None = None
        self.paused = False
        #: Something a dispatcher should hear about has changed: publish the state now.
        self.changed = True
        #: A factsheet was asked for (``factsheetRequest``).
        self.factsheet_due = True
        #: The run under way must stop: the order was cancelled.
        self.cancelled = False
        #: A run of the order failed: the robot drives it no further until the dispatcher cancels
        #: it or sends another order (driving the same stop again would fail the same way).
        self.stuck = False

    # ------------------------------------------------------------------ what arrives

    def take_order(self, payload: bytes, now: float, *, busy_with: str | None = None) -> Verdict | None:
        """An ``order`` payload, at ``now``. ``busy_with`` says what else the robot is doing (a
        local job): a new order is then rejected. A new order's first node is where the robot
        stands, so its waitForTrigger (a pickup right here) starts at once. Returns the verdict
        (None when it did not parse)."""
        known = self.tracker.order_id
        self.changed = True
        try:
            order = parse_order(payload, self.tmap)
        except MessageError as err:
            self._error(validation_error(err))
            return None
        if busy_with is not None and order.order_id != self.tracker.order_id:
            verdict = Verdict(
                Outcome.REJECTED,
                f"order {order.order_id!r}: the robot is busy with {busy_with}",
                StateError("orderError", f"busy with {busy_with}", references=(("orderId", order.order_id),)),
            )
        else:
            verdict = self._stops_at_stations(order) or self.tracker.receive(
                order, actions_pending=self.pending
            )
        if verdict.outcome is Outcome.ACCEPTED:
            if order.order_update_id == 0 or self.tracker.order_id != order.order_id:
                self.errors.clear()
            self.cancelled = self.stuck = False
            for node in order.nodes:
                for action in node.actions:
                    self._actions.setdefault(
                        action.action_id,
                        ActionState(action.action_id, ActionStatus.WAITING, action.action_type),
                    )
            if order.order_id != known:
                self._start_actions(order.nodes[0], now, docked=False)  # (not driven there)
        elif verdict.error is not None:
            self._error(verdict.error)
        return verdict

    def take_instant_actions(self, payload: bytes) -> None:
        """An ``instantActions`` payload: each action done at once, and its state reported."""
        self.changed = True
        try:
            actions = parse_instant_actions(payload)
        except MessageError as err:
            self._error(validation_error(err))
            return
        for action in actions:
            kind = action.kind
            if kind is None:
                self._error(action.unsupported_error())
                self._actions[action.action_id] = ActionState(
                    action.action_id, ActionStatus.FAILED, action.action_type, "not supported"
                )
                continue
            status, result = ActionStatus.FINISHED, None
            if kind is InstantActionType.CANCEL_ORDER:
                refused = self.tracker.cancel(action.action_id, actions_pending=self.pending)
                if refused is not None:
                    self._error(refused)
                    status, result = ActionStatus.FAILED, refused.description
                else:
                    self._cancel_actions()
                    self.cancelled, self.stuck = True, False
            elif kind is InstantActionType.START_PAUSE:
                self.paused = True
            elif kind is InstantActionType.STOP_PAUSE:
                self.paused = False
            elif kind is InstantActionType.FACTSHEET_REQUEST:
                self.factsheet_due = True
            self._actions[action.action_id] = ActionState(
                action.action_id, status, action.action_type, result
            )

    # ------------------------------------------------------------------ driving the order

    @property
    def pending(self) -> bool:
        """An action of the order is still waiting or running (the order is unfinished)."""
        order = self.tracker.order
        if order is None:
            return False
        ids = {a.action_id for n in order.nodes for a in n.actions}
        return any(
            st.status in (ActionStatus.WAITING, ActionStatus.RUNNING)
            for action_id, st in self._actions.items()
            if action_id in ids
        )

    @property
    def busy(self) -> bool:
        """An order is under way: nodes left to traverse, or an action of it still running."""
        return bool(self.tracker.node_states) or self.pending

    @property
    def waiting(self) -> bool:
        """At a stop, waiting for the trigger."""
        return self._waiting is not None

    def next_stop(self) -> Stop | None:
        """The run now due, or None: nothing released is left, or the robot waits at a stop, or
        is paused."""
        if self._waiting is not None or self.paused or self.stuck:
            return None
        remaining = [n for n in self.tracker.node_states if n.released]
        if not remaining:
            return None
        stop = next((n for n in remaining if _is_stop(n)), remaining[-1])
        path = [self.tracker.last_node_id, *(n.node_id for n in remaining[: remaining.index(stop) + 1])]
        return Stop(stop, route_along(self.tmap, path))

    def passed(self, junction: str) -> None:
        """The run passed ``junction``: the order's next node is reached."""
        if self.tracker.node_states and self.tracker.node_states[0].node_id == junction:
            self.tracker.node_reached(junction)
            self.changed = True

    def arrived(self, stop: Node, now: float, *, docked: bool = False) -> None:
        """The run to ``stop`` arrived (``docked``: on the dock's contacts): its node is reached,
        its waitForTrigger starts, and its startCharging is FINISHED, or FAILED off the dock."""
        while self.tracker.node_states and self.tracker.node_states[0].sequence_id <= stop.sequence_id:
            self._start_actions(self.tracker.node_reached(self.tracker.node_states[0].node_id), now, docked)
        self.changed = True

    def _start_actions(self, node: Node, now: float, docked: bool) -> None:
        """At ``node``: its waitForTrigger runs for the dwell; its startCharging is done or not."""
        for action in node.actions:
            if action.action_type == WAIT_FOR_TRIGGER:
                self._actions[action.action_id] = ActionState(
                    action.action_id, ActionStatus.RUNNING, action.action_type
                )
                self._waiting = _Waiting(action.action_id, node.node_id, now + self.dwell_s)
            elif action.action_type == START_CHARGING:
                status = ActionStatus.FINISHED if docked else ActionStatus.FAILED
                result = "on the dock" if docked else "could not dock"
                self._actions[action.action_id] = ActionState(
                    action.action_id, status, action.action_type, result
                )

    def failed(self, reason: str) -> None:
        """The run to the next stop failed (timeout, lost wall): the robot stops, and says why."""
        self._error(StateError("runFailed", reason[:200], references=(("orderId", self.tracker.order_id),)))
        self.stuck = True
        self.changed = True

    def tick(self, now: float) -> None:
        """Time passing: a stop's dwell ends."""
        waiting = self._waiting
        if waiting is not None and now >= waiting.until_t:
            self._actions[waiting.action_id] = ActionState(
                waiting.action_id, ActionStatus.FINISHED, WAIT_FOR_TRIGGER, "dwell over"
            )
            self._waiting = None
            self.changed = True

    # ------------------------------------------------------------------ reports

    def state(
        self,
        now: float,
        *,
        battery_percent: float,
        charging: bool,
        driving: bool,
        estop: bool,
        distance_since_last_node: float | None = None,
        faults: Sequence[tuple[str, str]] = (),
    ) -> dict[str, object]:
        """The ``state`` message now; ``faults`` (code, what) are the conditions that keep the
        robot from driving until a person sees to them, sent as FATAL errors while they last."""
        self.changed = False
        return state_message(
            self.tracker,
            headers=self.headers,
            now=now,
            battery_charge=max(0.0, min(100.0, battery_percent)),
            charging=charging,
            driving=driving,
            paused=self.paused,
            errors=[*self.errors, *(StateError(code, what[:200], ErrorLevel.FATAL) for code, what in faults)],
            action_states=list(self._actions.values()),
            distance_since_last_node=distance_since_last_node,
            e_stop=EStop.REMOTE if estop else EStop.NONE,
        )

    # ------------------------------------------------------------------ helpers

    def _error(self, error: StateError) -> None:
        self.errors.append(error)
        del self.errors[:-MAX_ERRORS]

    def _cancel_actions(self) -> None:
        self._waiting = None
        for action_id, st in self._actions.items():
            if st.status in (ActionStatus.WAITING, ActionStatus.RUNNING):
                self._actions[action_id] = ActionState(
                    action_id, ActionStatus.FAILED, st.action_type, "cancelled"
                )

    def _stops_at_stations(self, order: Order) -> Verdict | None:
        for node in order.nodes:
            junction = self.tmap.junctions.get(node.node_id)
            charges = any(a.action_type == START_CHARGING for a in node.actions)
            if charges and (junction is None or not junction.dock):
                return Verdict(
                    Outcome.REJECTED,
                    f"order {order.order_id!r}: node {node.node_id!r} asks for startCharging but has no dock",
                    StateError(
                        "orderError",
                        f"node {node.node_id!r} has no dock to charge on",
                        references=(("orderId", order.order_id), ("nodeId", node.node_id)),
                    ),
                )
        for node in (order.decision_point, *(n for n in order.nodes if _is_stop(n))):
            junction = self.tmap.junctions.get(node.node_id)
            if junction is None or not junction.station:
                return Verdict(
                    Outcome.REJECTED,
                    f"order {order.order_id!r}: node {node.node_id!r} is a stop but not a station",
                    StateError(
                        "orderError",
                        f"node {node.node_id!r} is not a station: this robot stops only at stations",
                        references=(("orderId", order.order_id), ("nodeId", node.node_id)),
                    ),
                )
        return None


def _is_stop(node: Node) -> bool:
    """A run ends at a node that waits for the trigger or charges."""
    return any(a.action_type in (WAIT_FOR_TRIGGER, START_CHARGING) for a in node.actions)
