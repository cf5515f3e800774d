"""The dispatcher's logic: queued requests to robots, VDA 5050 orders out, the robots' reports in,
every request followed to its end in the database (docs/dispatch.md).

No broker here: the service hands in what arrived (:meth:`Dispatcher.on_state`,
:meth:`Dispatcher.on_connection`), calls :meth:`Dispatcher.step` a few times a second, and
``send(serial, subtopic, payload)`` carries the orders out. Time is ``now()``, Unix seconds.

- **Assigning.** Each queued request, oldest first, goes to the robot :func:`choose_robot` picks
  (online, free, charge for the trip, soonest at the origin). Its order drives from where the robot
  stands to the origin and on to the destination, with a ``waitForTrigger`` at both (the sender
  loads, the recipient collects). With no robot able, the request waits; why is audited once for
  each change of reasons.
- **Following.** The pickup's wait FINISHED: the request is under way. The drop-off's FINISHED
  with no node left: delivered. A ``runFailed`` error while the order is live: failed, with the
  robot's reason. The order rejected (an error naming its orderId), or an update of it refused
  (an orderUpdateError naming it: sent again as it was, it would be refused for ever): the
  request is queued again for any robot, and the robot gets a ``cancelOrder``.
- **Cancelling.** A request cancelled while a robot carries it (``mailbot request cancel``) gets
  a ``cancelOrder`` instant action, once; so does the order of a run that failed, which frees the
  robot for the next request from where it stopped.
- **Traffic.** Every order is released only as far as the narrow hallways on its way are free
  the way it drives them, back to a station to wait at; an update releases the rest once they
  are (``mailbot.dispatch.traffic``).
- **Charging.** An idle robot low on charge is sent to the nearest free dock, with an order that
  ends in ``startCharging`` (``mailbot.dispatch.charging``).
- **Sending again.** An order a robot does not report after ``RESEND_S`` (lost, or the dispatcher
  died between writing the assignment and sending it) is sent again as stored: orders are
  idempotent by (orderId, orderUpdateId).

Every change is written with its audit row in one transaction, before anything is sent.
"""

from __future__ import annotations

import datetime as dt
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from mailbot.config import Config
from mailbot.dispatch.assign import Candidate, choose_robot
from mailbot.dispatch.charging import Charging
from mailbot.dispatch.database import Database
from mailbot.dispatch.models import Assignment as AssignmentRow
from mailbot.dispatch.models import AssignmentState, Request, RequestState
from mailbot.dispatch.mqtt_request import take_request
from mailbot.dispatch.records import audit, busy_robots, live_assignment, robot_row, set_state
from mailbot.dispatch.traffic import Reservations, Traffic, narrow_for
from mailbot.fleet.messages import ActionStatus, ConnectionState
from mailbot.fleet.orders import wait_action_ids
from mailbot.fleet.validation import MessageError
from mailbot.fleet.vda5050 import Headers, Report, encode, parse_connection, parse_state
from mapping.model import TunnelMap
from mapping.planner import plan

log = logging.getLogger("mailbot.dispatch")

#: An order its robot has not reported after this long is sent again (seconds).
RESEND_S = 30.0
#: A robot that rejected a request's order is not offered that request again for this long.
REJECTED_HOLD_S = 120.0
#: A full battery, when the robots say nothing else: the Create 2's 2068 mAh.
CAPACITY_AH = 2.068

Send = Callable[[str, str, bytes], None]


@dataclass(slots=True)
class RobotView:
    """A robot as its latest messages left it."""

    serial: str
    online: bool = False
    report: Report | None = None


@dataclass(slots=True)
class _Sent:
    order_id: str
    at: float


@dataclass
class Dispatcher:
    db: Database
    tmap: TunnelMap
    send: Send
    now: Callable[[], float] = time.time
    capacity_ah: float = CAPACITY_AH
    robots: dict[str, RobotView] = field(default_factory=dict)
    #: The hallways too narrow to pass in (None: from the map and the robots' default config).
    narrow: frozenset[frozenset[str]] | None = None
    traffic: Traffic = field(init=False)
    charging: Charging = field(init=False)
    #: Messages refused (did not parse, or named another robot than their topic).
    refused: int = 0
    _waiting: dict[int, tuple[str, ...]] = field(default_factory=dict)
    _sent: dict[int, _Sent] = field(default_factory=dict)  # assignment id → last send
    _headers: dict[str, Headers] = field(default_factory=dict)
    _rejected: dict[tuple[int, str], float] = field(default_factory=dict)  # (request, robot) → when
    _cancel_sent: set[int] = field(default_factory=set)  # cancelled assignments told to their robot
    _pending_out: list[tuple[str, str, bytes]] = field(default_factory=list)  # sent after the commit

    def __post_init__(self) -> None:
        narrow = self.narrow if self.narrow is not None else narrow_for(self.tmap, Config())
        self.traffic = Traffic(self.tmap, Reservations(narrow))
        self.charging = Charging(self.tmap, lost_after_s=RESEND_S)

    # ------------------------------------------------------------------ what robots say

    def on_connection(self, serial: str, payload: bytes) -> None:
        try:
            said, state = parse_connection(payload)
        except MessageError as err:
            self._refuse(serial, str(err))
            return
        if said != serial:
            self._refuse(serial, f"connection: serialNumber {said!r} on robot {serial!r}'s topic")
            return
        view = self.robots.setdefault(serial, RobotView(serial))
        online = state is ConnectionState.ONLINE
        if online != view.online:
            log.info("robot %s %s", serial, "online" if online else str(state).lower())
        view.online = online
        with self.db.transaction() as session:
            row = robot_row(session, serial)
            row.online = online
            row.last_seen_t = self._utc()

    def on_state(self, serial: str, payload: bytes) -> None:
        try:
            report = parse_state(payload)
        except MessageError as err:
            self._refuse(serial, str(err))
            return
        if report.serial_number != serial:
            self._refuse(serial, f"state: serialNumber {report.serial_number!r} on robot {serial!r}'s topic")
            return
        view = self.robots.setdefault(serial, RobotView(serial))
        view.report = report
        view.online = True  # it speaks, so it is up (its connection message may come later)
        if self.charging.follow(serial, report, self.now()) and report.nodes_left:
            self._pending_out.append(self._cancel_order(serial, report.order_id))  # stopped on its way
        self.traffic.follow(serial, report)
        with self.db.transaction() as session:
            row = robot_row(session, serial)
            row.online = True
            row.battery_fraction = report.battery_fraction
            row.last_node = report.last_node_id or None
            row.last_seen_t = self._utc()
            live = live_assignment(session, serial)
            if live is not None:
                self._follow(session, live, report)
        out, self._pending_out = self._pending_out, []
        for message in out:
            self.send(*message)

    def _follow(self, session: Session, live: AssignmentRow, report: Report) -> None:
        request = session.get(Request, live.request_id)
        assert request is not None
        if report.order_id != live.order_id:
            rejected = report.order_refused(live.order_id)
            if rejected is None and live.state is AssignmentState.UNDERWAY and report.holds_no_order:
                self._carry_on(session, live, request, report)
                return
            if rejected is not None:
                self._requeue_refused(session, live, request, f"rejected: {rejected}")
            return
        refused = report.update_refused(live.order_id)
        if refused is not None:  # traffic has dropped the drive; _cancel stops the robot
            self._requeue_refused(session, live, request, f"update rejected: {refused}")
            return
        self._sent.pop(live.id, None)  # the robot has it
        pickup, dropoff = wait_action_ids(live.order_json)
        if live.state is AssignmentState.ASSIGNED and report.actions.get(pickup) is ActionStatus.FINISHED:
            live.state = AssignmentState.UNDERWAY
            if request.state is RequestState.ASSIGNED:
                set_state(
                    session,
                    request,
                    RequestState.UNDERWAY,
                    "request.pickup",
                    {"robot": live.robot_serial},
                    t=self._utc(),
                )
        if report.actions.get(dropoff) is ActionStatus.FINISHED and report.nodes_left == 0:
            self._end(
                session, live, request, ended=AssignmentState.DONE, state=RequestState.DELIVERED, reason=None
            )
            return
        failed = report.run_failed(live.order_id)
        if failed is not None and request.state in (RequestState.ASSIGNED, RequestState.UNDERWAY):
            self._end(
                session, live, request, ended=AssignmentState.FAILED, state=RequestState.FAILED, reason=failed
            )

    def on_request(self, who: str, payload: bytes) -> bytes:
        """A delivery request from account ``who`` (MQTT), answered in one line (``mqtt_request``)."""
        return take_request(self.db, self.tmap, who, payload, self._utc())

    # ------------------------------------------------------------------ the loop's step

    def step(self) -> None:
        """Assign what can be assigned, cancel what was cancelled, send again what was lost."""
        out: list[tuple[str, str, bytes]] = []
        with self.db.transaction() as session:
            self._cancel(session, out)
            self._assign(session, out)
            self._resend(session, out)
            self._send_to_charge(session, out)
            self._release_more(out)
        for serial, name, payload in out:
            self.send(serial, name, payload)

    def _assign(self, session: Session, out: list[tuple[str, str, bytes]]) -> None:
        queued = session.scalars(
            select(Request).where(Request.state == RequestState.QUEUED).order_by(Request.id)
        ).all()
        if not queued:
            return
        busy = busy_robots(session)
        now = self.now()
        for request in queued:
            held = {
                serial
                for (rid, serial), at in self._rejected.items()
                if rid == request.id and now - at < REJECTED_HOLD_S
            }
            candidates = [
                Candidate(
                    r.serial,
                    r.online,
                    # Its own order, or a local job under way (driving with no order of ours).
                    r.serial in busy
                    or r.serial in self.charging.trips
                    or (r.report is not None and (r.report.nodes_left > 0 or r.report.driving)),
                    (r.report.last_node_id or None) if r.report is not None else None,
                    r.report.battery_fraction if r.report is not None else None,
                    r.report.fatal if r.report is not None else (),
                )
                for r in self.robots.values()
                if r.serial not in held
            ]
            choice, passed = choose_robot(
                self.tmap, request.origin, request.destination, candidates, capacity_ah=self.capacity_ah
            )
            if choice is None:
                reasons = tuple(
                    [f"{serial}: rejected it" for serial in sorted(held)]
                    + [f"{p.serial}: {p.reason}" for p in passed]
                ) or ("no robot has been heard from",)
                if self._waiting.get(request.id) != reasons:
                    self._waiting[request.id] = reasons
                    audit(session, request, "request.wait", {"reasons": list(reasons)}, t=self._utc())
                continue
            self._waiting.pop(request.id, None)
            view = self.robots[choice.serial]
            assert view.report is not None
            attempt = 1 + (
                session.scalar(
                    select(func.count())
                    .select_from(AssignmentRow)
                    .where(AssignmentRow.request_id == request.id)
                )
                or 0
            )
            order_id = f"request-{request.id}-{attempt}"
            message = self._order(choice.serial, view.report.last_node_id, request, order_id)
            assignment = AssignmentRow(
                request_id=request.id,
                robot_serial=choice.serial,
                order_id=order_id,
                order_update_id=0,
                state=AssignmentState.ASSIGNED,
                created_t=self._utc(),
                updated_t=self._utc(),
                order_json=encode(message).decode("utf-8"),
            )
            robot_row(session, choice.serial)
            session.add(assignment)
            session.flush()
            detail = {
                "robot": choice.serial,
                "order": order_id,
                "to_origin_m": round(choice.to_origin_m, 1),
                "trip_m": round(choice.trip_m, 1),
                "passed": [f"{p.serial}: {p.reason}" for p in passed],
            }
            set_state(session, request, RequestState.ASSIGNED, "request.assign", detail, t=self._utc())
            busy.add(choice.serial)
            self._sent[assignment.id] = _Sent(order_id, self.now())
            out.append((choice.serial, "order", encode(message)))
            log.info("request %d → %s (%s)", request.id, choice.serial, order_id)

    def _carry_on(self, session: Session, live: AssignmentRow, request: Request, report: Report) -> None:
        """The robot restarted with the mail on board and lost its order: a new one, from where it
        stands to the destination, waiting there for the recipient."""
        at = report.last_node_id
        order_id = f"{live.order_id}r"
        if at == request.destination:  # it had arrived: the mail is there for the recipient
            reason = "the robot restarted at the destination"
            self._end(
                session,
                live,
                request,
                ended=AssignmentState.DONE,
                state=RequestState.DELIVERED,
                reason=reason,
            )
            return
        path = list(plan(self.tmap, at, request.destination).path)
        message = self._drive(live.robot_serial, order_id, path, waits=(len(path) - 1,))
        previous = live.order_id
        live.order_id, live.order_json, live.updated_t = (
            order_id,
            encode(message).decode("utf-8"),
            self._utc(),
        )
        audit(
            session,
            request,
            "order.resend",
            {"robot": live.robot_serial, "was": previous, "order": order_id, "from": at},
            t=self._utc(),
        )
        self._pending_out.append((live.robot_serial, "order", encode(message)))
        log.info(
            "robot %s lost order %s with the mail on board: %s from %s",
            live.robot_serial,
            previous,
            order_id,
            at,
        )

    def _order(self, serial: str, at: str, request: Request, order_id: str) -> dict[str, object]:
        to_origin = [at] if at == request.origin else list(plan(self.tmap, at, request.origin).path)
        path = [*to_origin, *plan(self.tmap, request.origin, request.destination).path[1:]]
        return self._drive(serial, order_id, path, waits=(len(to_origin) - 1, len(path) - 1))

    # ------------------------------------------------------------------ traffic

    def _drive(
        self,
        serial: str,
        order_id: str,
        path: list[str],
        *,
        waits: tuple[int, ...] = (),
        charge: bool = False,
    ) -> dict[str, object]:
        """A new order along ``path`` for ``serial``, released as far as traffic lets it."""
        headers = self._headers.setdefault(serial, Headers(serial))
        return self.traffic.order(
            serial, order_id, path, headers=headers, now=self.now(), waits=waits, charge=charge
        )

    def _release_more(self, out: list[tuple[str, str, bytes]]) -> None:
        reports = {s: v.report for s, v in self.robots.items() if v.report is not None}
        for serial, payload in self.traffic.updates(
            reports, lambda s: self._headers.setdefault(s, Headers(s)), self.now(), resend_s=RESEND_S
        ):
            out.append((serial, "order", payload))

    def _cancel(self, session: Session, out: list[tuple[str, str, bytes]]) -> None:
        """A cancelled assignment (``mailbot request cancel``), or a failed one (its run failed),
        whose robot still carries its order gets one ``cancelOrder``: a robot stopped with an
        order's nodes on it looks busy, and would never be given another request."""
        carried = {
            r.report.order_id: r.serial
            for r in self.robots.values()
            if r.report is not None and r.report.order_id and (r.report.nodes_left or r.report.acting)
        }
        if not carried:
            return
        rows = session.scalars(
            select(AssignmentRow).where(
                AssignmentRow.state.in_((AssignmentState.CANCELLED, AssignmentState.FAILED)),
                AssignmentRow.order_id.in_(list(carried)),
            )
        ).all()
        for cancelled in rows:
            if cancelled.id in self._cancel_sent or carried[cancelled.order_id] != cancelled.robot_serial:
                continue
            self._cancel_sent.add(cancelled.id)
            self._sent.pop(cancelled.id, None)
            serial = cancelled.robot_serial
            out.append(self._cancel_order(serial, cancelled.order_id))
            request = session.get(Request, cancelled.request_id)
            assert request is not None
            audit(
                session,
                request,
                "order.cancel",
                {"robot": serial, "order": cancelled.order_id},
                t=self._utc(),
            )
            log.info("order %s of %s cancelled", cancelled.order_id, serial)

    def _cancel_order(self, serial: str, order_id: str) -> tuple[str, str, bytes]:
        """The ``cancelOrder`` instant action that tells ``serial`` to drop ``order_id``."""
        headers = self._headers.setdefault(serial, Headers(serial))
        action = {"actionType": "cancelOrder", "actionId": f"cancel-{order_id}", "blockingType": "HARD"}
        message = {**headers.next("instantActions", self.now()), "actions": [action]}
        return serial, "instantActions", encode(message)

    def _resend(self, session: Session, out: list[tuple[str, str, bytes]]) -> None:
        now = self.now()
        for live in session.scalars(
            select(AssignmentRow).where(AssignmentRow.state == AssignmentState.ASSIGNED)
        ):
            view = self.robots.get(live.robot_serial)
            if view is not None and view.report is not None and view.report.order_id == live.order_id:
                continue
            sent = self._sent.get(live.id)
            if sent is not None and now - sent.at < RESEND_S:
                continue
            self._sent[live.id] = _Sent(live.order_id, now)
            out.append((live.robot_serial, "order", live.order_json.encode()))
            log.info("order %s sent again to %s", live.order_id, live.robot_serial)

    # ------------------------------------------------------------------ charging

    def _send_to_charge(self, session: Session, out: list[tuple[str, str, bytes]]) -> None:
        """Every idle robot low on charge to the nearest free dock (``charging``)."""
        now = self.now()
        reports = {s: v.report for s, v in self.robots.items() if v.report is not None}
        online = [s for s, v in self.robots.items() if v.online]
        for serial, route in self.charging.due(reports, online=online, busy=busy_robots(session), now=now):
            order_id = f"charge-{serial}-{now:.0f}"
            message = self._drive(serial, order_id, list(route.path), charge=True)
            self.charging.sent(serial, route, order_id, now)
            out.append((serial, "order", encode(message)))
            log.info(
                "robot %s at %.0f %% to charge at %s (%s)",
                serial,
                100 * reports[serial].battery_fraction,
                route.destination,
                order_id,
            )

    # ------------------------------------------------------------------ helpers

    def _requeue_refused(self, session: Session, live: AssignmentRow, request: Request, reason: str) -> None:
        """The robot refused the order (or an update of it): the request goes back to the queue,
        and is not offered to that robot again for ``REJECTED_HOLD_S``."""
        self._rejected[(request.id, live.robot_serial)] = self.now()
        self._end(
            session, live, request, ended=AssignmentState.FAILED, state=RequestState.QUEUED, reason=reason
        )

    def _end(
        self,
        session: Session,
        live: AssignmentRow,
        request: Request,
        *,
        ended: AssignmentState,
        state: RequestState,
        reason: str | None,
    ) -> None:
        live.state = ended
        live.updated_t = self._utc()
        self._sent.pop(live.id, None)
        if request.state in (RequestState.CANCELLED, RequestState.DELIVERED, RequestState.FAILED):
            return
        request.reason = reason
        action = {
            RequestState.DELIVERED: "request.delivered",
            RequestState.FAILED: "request.failed",
            RequestState.QUEUED: "request.requeue",
        }[state]
        set_state(
            session,
            request,
            state,
            action,
            {"robot": live.robot_serial, "order": live.order_id, "reason": reason},
            t=self._utc(),
        )
        log.info(
            "request %d %s by %s%s", request.id, state, live.robot_serial, f": {reason}" if reason else ""
        )

    def _refuse(self, serial: str, reason: str) -> None:
        self.refused += 1
        log.warning("robot %s: message refused: %s", serial, reason)

    def _utc(self) -> dt.datetime:
        return dt.datetime.fromtimestamp(self.now(), dt.UTC)
