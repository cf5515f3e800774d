"""The dispatcher (mailbot/dispatch/dispatcher.py) against robots that are the robot's own order
logic (``FleetAgent``), message by message, on SQLite and on PostgreSQL; and, slow, against two
simulated robots' services, every request delivered."""

from __future__ import annotations

import datetime as dt
import json
from typing import Any

import pytest
from sqlalchemy import select

from mailbot.dispatch.database import Database
from mailbot.dispatch.dispatcher import RESEND_S, Dispatcher
from mailbot.dispatch.models import (
    Assignment,
    AssignmentState,
    AuditEvent,
    Request,
    RequestSource,
    RequestState,
)
from mailbot.dispatch.requests import add_request, cancel_request
from mailbot.fleet.vda5050 import Headers, encode
from mailbot.service.fleet_agent import FleetAgent
from mapping.model import TunnelMap
from tests.fleet.test_vda5050 import assert_valid

T0 = 1_780_000_000.0


class Robot:
    """A robot as the dispatcher meets it: its order logic, driven by hand."""

    def __init__(self, tmap: TunnelMap, serial: str, at: str, battery: float = 90.0) -> None:
        self.serial = serial
        self.agent = FleetAgent(tmap, Headers(serial), dwell_s=20.0, last_node_id=at)
        self.battery = battery
        self.charging = False
        self.faults: list[tuple[str, str]] = []  # (code, what): faults that stop it
        self.orders: list[dict[str, Any]] = []

    def take(self, name: str, payload: bytes, now: float) -> None:
        message = json.loads(payload)
        assert_valid(name, message)
        if name == "order":
            self.orders.append(message)
            self.agent.take_order(payload, now)
        else:
            self.agent.take_instant_actions(payload)

    def state(self, now: float) -> bytes:
        message = self.agent.state(
            now,
            battery_percent=self.battery,
            charging=self.charging,
            driving=False,
            estop=False,
            faults=self.faults,
        )
        assert_valid("state", message)
        return encode(message)

    def drive_to_next_stop(self, now: float, *, docked: bool = True) -> str:
        """Drive the stop now due; where it asks to dock, dock (``docked``) or fail to."""
        stop = self.agent.next_stop()
        assert stop is not None
        for junction in stop.route.path[1:-1]:
            self.agent.passed(junction)
        on_dock = stop.dock and docked
        self.agent.arrived(stop.node, now, docked=on_dock)
        self.charging = on_dock
        return stop.node.node_id


class Fleet:
    """A dispatcher and its robots, with a clock, and the messages between them."""

    def __init__(self, database: Database, tmap: TunnelMap, robots: list[Robot]) -> None:
        self.t = T0
        self.robots = {r.serial: r for r in robots}
        self.sent: list[tuple[str, str, bytes]] = []
        self.dispatcher = Dispatcher(database, tmap, self._send, now=lambda: self.t)
        self.db = database
        self.tmap = tmap

    def _send(self, serial: str, name: str, payload: bytes) -> None:
        self.sent.append((serial, name, payload))
        if serial in self.robots:
            self.robots[serial].take(name, payload, self.t)

    def report(self) -> None:
        for robot in self.robots.values():
            self.dispatcher.on_state(robot.serial, robot.state(self.t))

    def request(self, origin: str, destination: str) -> int:
        with self.db.transaction() as session:
            return add_request(
                session,
                self.tmap,
                origin,
                destination,
                sender="Ann",
                recipient="Bo",
                actor="cli:test",
                source=RequestSource.CLI,
                now=dt.datetime.fromtimestamp(self.t, dt.UTC),
            ).id

    def request_state(self, request_id: int) -> RequestState:
        with self.db.transaction() as session:
            request = session.get(Request, request_id)
            assert request is not None
            return request.state

    def actions(self, request_id: int) -> list[str]:
        with self.db.transaction() as session:
            return [
                a.action
                for a in session.scalars(
                    select(AuditEvent).where(AuditEvent.request_id == request_id).order_by(AuditEvent.id)
                )
            ]

    def tick(self, seconds: float = 0.5) -> None:
        self.t += seconds
        for robot in self.robots.values():
            robot.agent.tick(self.t)
        self.report()
        self.dispatcher.step()


def test_a_request_goes_to_the_nearest_free_robot_and_is_followed_to_delivery(
    database: Database, tmap: TunnelMap
) -> None:
    near, far = Robot(tmap, "mb-1", "UC"), Robot(tmap, "mb-2", "Loeb")
    fleet = Fleet(database, tmap, [near, far])
    fleet.report()
    rid = fleet.request("Canal", "Nicol")
    fleet.tick()
    assert fleet.request_state(rid) is RequestState.ASSIGNED
    assert [(s, n) for s, n, _ in fleet.sent] == [("mb-1", "order")]
    [order] = near.orders
    assert [n["nodeId"] for n in order["nodes"]] == ["UC", "Canal", "Nicol"]
    waits = [n["nodeId"] for n in order["nodes"] if n["actions"]]
    assert waits == ["Canal", "Nicol"]  # the sender loads at the origin, the recipient collects
    assert order["serialNumber"] == "mb-1" and order["orderId"] == f"request-{rid}-1"

    assert near.drive_to_next_stop(fleet.t) == "Canal"
    fleet.tick()
    assert fleet.request_state(rid) is RequestState.ASSIGNED  # at the pickup, still loading
    fleet.tick(20.0)
    assert fleet.request_state(rid) is RequestState.UNDERWAY
    assert near.drive_to_next_stop(fleet.t) == "Nicol"
    fleet.tick()
    assert fleet.request_state(rid) is RequestState.UNDERWAY  # the recipient has not collected it yet
    fleet.tick(20.0)
    assert fleet.request_state(rid) is RequestState.DELIVERED
    assert fleet.actions(rid) == ["request.add", "request.assign", "request.pickup", "request.delivered"]
    with database.transaction() as session:
        [assignment] = session.scalars(select(Assignment)).all()
        assert assignment.state is AssignmentState.DONE and assignment.robot_serial == "mb-1"
    fleet.tick(60.0)
    assert len(fleet.sent) == 1  # nothing sent again


def test_with_no_robot_able_a_request_waits_and_says_why_once(database: Database, tmap: TunnelMap) -> None:
    flat = Robot(tmap, "mb-1", "UC", battery=5.0)
    flat.charging = True  # on UC's dock (off it, it would be sent to one)
    fleet = Fleet(database, tmap, [flat])
    rid = fleet.request("Canal", "Nicol")
    for _ in range(5):
        fleet.tick()
    assert fleet.request_state(rid) is RequestState.QUEUED
    assert fleet.actions(rid) == ["request.add", "request.wait"]
    with database.transaction() as session:
        detail = json.loads(
            session.scalars(select(AuditEvent).where(AuditEvent.action == "request.wait")).one().detail
        )
    assert detail["reasons"][0].startswith("mb-1: charge 5 % is short")
    flat.battery = 95.0
    fleet.tick()
    assert fleet.request_state(rid) is RequestState.ASSIGNED


def test_one_robot_takes_one_request_at_a_time(database: Database, tmap: TunnelMap) -> None:
    robot = Robot(tmap, "mb-1", "UC")
    fleet = Fleet(database, tmap, [robot])
    first, second = fleet.request("Canal", "Nicol"), fleet.request("Nicol", "Canal")
    fleet.tick()
    assert (fleet.request_state(first), fleet.request_state(second)) == (
        RequestState.ASSIGNED,
        RequestState.QUEUED,
    )
    robot.drive_to_next_stop(fleet.t)
    fleet.tick(20.0)
    robot.drive_to_next_stop(fleet.t)
    fleet.tick(20.0)
    assert fleet.request_state(first) is RequestState.DELIVERED
    fleet.tick()
    assert fleet.request_state(second) is RequestState.ASSIGNED
    assert [n["nodeId"] for n in robot.orders[-1]["nodes"]] == ["Nicol", "Canal"]  # picked up where it stands


def test_an_order_the_robot_rejects_is_queued_again_for_another(database: Database, tmap: TunnelMap) -> None:
    busy, other = Robot(tmap, "mb-1", "UC"), Robot(tmap, "mb-2", "Loeb")
    fleet = Fleet(database, tmap, [busy, other])
    fleet.report()
    busy.agent.take_order(b"{", fleet.t)  # noise first: an earlier bad message stays in its errors
    rid = fleet.request("Canal", "Nicol")
    # mb-1 is busy with a local job: it rejects the order, naming it.
    real_take = busy.agent.take_order
    busy.agent.take_order = lambda payload, now, **_: real_take(payload, now, busy_with="job 3")  # type: ignore[method-assign]
    fleet.tick()
    fleet.tick()
    assert fleet.actions(rid)[:4] == ["request.add", "request.assign", "request.requeue", "request.assign"]
    assert fleet.request_state(rid) is RequestState.ASSIGNED
    assert other.orders and other.orders[-1]["orderId"] == f"request-{rid}-2"


def test_a_cancelled_request_cancels_its_order_once(database: Database, tmap: TunnelMap) -> None:
    robot = Robot(tmap, "mb-1", "UC")
    fleet = Fleet(database, tmap, [robot])
    fleet.report()
    rid = fleet.request("Canal", "Nicol")
    fleet.tick()
    robot.drive_to_next_stop(fleet.t)
    with database.transaction() as session:
        cancel_request(
            session, rid, actor="cli:ann", reason=None, now=dt.datetime.fromtimestamp(fleet.t, dt.UTC)
        )
    fleet.tick()
    fleet.tick()
    cancels = [json.loads(p) for s, n, p in fleet.sent if n == "instantActions"]
    assert [a["actionType"] for c in cancels for a in c["actions"]] == ["cancelOrder"]
    assert robot.agent.next_stop() is None and not robot.agent.busy
    assert fleet.request_state(rid) is RequestState.CANCELLED
    with database.transaction() as session:
        assert session.scalars(select(Assignment)).one().state is AssignmentState.CANCELLED


def test_a_failed_run_cancels_its_order_so_that_the_robot_is_free_for_the_next(
    database: Database, tmap: TunnelMap
) -> None:
    """A run that fails (its time ran out, the wall lost) fails its request, and the robot, stopped
    with the order's nodes still on it, got no other request ever again: it looked busy. Now the
    order is cancelled, once, and the robot takes the next request from where it stands."""
    robot = Robot(tmap, "mb-1", "UC")
    fleet = Fleet(database, tmap, [robot])
    fleet.report()
    first = fleet.request("Canal", "Nicol")
    fleet.tick()
    robot.drive_to_next_stop(fleet.t)  # at Canal: picked up
    fleet.tick(25.0)
    robot.agent.failed("timeout: 300 s on the way to Nicol")
    fleet.tick()
    assert fleet.request_state(first) is RequestState.FAILED
    fleet.tick()
    cancels = [json.loads(p) for s, n, p in fleet.sent if n == "instantActions"]
    assert [a["actionType"] for c in cancels for a in c["actions"]] == ["cancelOrder"]
    assert not robot.agent.busy
    assert fleet.actions(first)[-1] == "order.cancel"
    second = fleet.request("Loeb", "Nicol")
    fleet.tick()
    fleet.tick()
    assert fleet.request_state(second) is RequestState.ASSIGNED
    assert robot.orders[-1]["orderId"] == f"request-{second}-1"
    assert robot.orders[-1]["nodes"][0]["nodeId"] == "Canal"  # from the last node it reached
    assert len([m for _, n, m in fleet.sent if n == "instantActions"]) == 1  # cancelled once


def test_a_robot_with_a_fault_that_stops_it_gets_no_request_until_it_is_cleared(
    database: Database, tmap: TunnelMap
) -> None:
    """A wheel dropped (the robot lifted, or stuck on something): it says so as a FATAL error, and
    the request waits, saying why, until a person has set it down."""
    robot = Robot(tmap, "mb-1", "Canal")
    robot.faults = [("wheel_drop", "a wheel has dropped: the robot is lifted or stuck on something")]
    fleet = Fleet(database, tmap, [robot])
    fleet.report()
    rid = fleet.request("Canal", "Nicol")
    fleet.tick()
    fleet.tick()
    assert fleet.request_state(rid) is RequestState.QUEUED and robot.orders == []
    with database.transaction() as session:
        wait = session.scalars(
            select(AuditEvent).where(AuditEvent.request_id == rid, AuditEvent.action == "request.wait")
        ).one()
    assert "mb-1: fault: wheel_drop" in wait.detail
    robot.faults = []
    fleet.tick()
    assert fleet.request_state(rid) is RequestState.ASSIGNED and len(robot.orders) == 1


def test_an_order_not_taken_is_sent_again_as_it_was(database: Database, tmap: TunnelMap) -> None:
    robot = Robot(tmap, "mb-1", "UC")
    fleet = Fleet(database, tmap, [robot])
    fleet.report()
    fleet.robots = {}  # the order is lost on the way
    fleet.request("Canal", "Nicol")
    fleet.tick()
    fleet.tick(RESEND_S - 1)
    assert len(fleet.sent) == 1
    fleet.robots = {"mb-1": robot}
    fleet.tick(2.0)
    assert len(fleet.sent) == 2 and fleet.sent[0][2] == fleet.sent[1][2]
    fleet.tick(RESEND_S + 1)
    assert len(fleet.sent) == 2  # taken now: not sent a third time


@pytest.mark.parametrize(
    "payload",
    [b"", b"{", b"[]", b'{"serialNumber": "mb-1"}', json.dumps({"x": "\ud800"}).encode()],
    ids=["empty", "cut", "array", "incomplete", "surrogate"],
)
def test_a_state_that_does_not_parse_is_refused_and_changes_nothing(
    database: Database, tmap: TunnelMap, payload: bytes
) -> None:
    fleet = Fleet(database, tmap, [])
    fleet.dispatcher.on_state("mb-1", payload)
    assert fleet.dispatcher.refused == 1 and fleet.dispatcher.robots == {}


def test_a_state_on_another_robots_topic_is_refused(database: Database, tmap: TunnelMap) -> None:
    robot = Robot(tmap, "mb-1", "UC")
    fleet = Fleet(database, tmap, [robot])
    fleet.dispatcher.on_state("mb-2", robot.state(fleet.t))
    assert fleet.dispatcher.refused == 1 and fleet.dispatcher.robots == {}


def test_a_robot_that_restarts_with_the_mail_on_board_gets_what_is_left_of_its_order(
    database: Database, tmap: TunnelMap
) -> None:
    robot = Robot(tmap, "mb-1", "UC")
    fleet = Fleet(database, tmap, [robot])
    fleet.report()
    rid = fleet.request("UC", "Nicol")  # picked up where it stands, via Canal
    fleet.tick()
    fleet.tick(20.0)
    assert fleet.request_state(rid) is RequestState.UNDERWAY
    stop = robot.agent.next_stop()
    assert stop is not None and stop.route.path == ("UC", "Canal", "Nicol")
    robot.agent.passed("Canal")
    # The service restarts there: it remembers where it is, not its order.
    robot.agent = FleetAgent(tmap, Headers("mb-1"), dwell_s=20.0, last_node_id="Canal")
    fleet.tick()
    resent = json.loads(fleet.sent[-1][2])
    assert resent["orderId"] == f"request-{rid}-1r"
    assert [n["nodeId"] for n in resent["nodes"]] == ["Canal", "Nicol"]
    assert [bool(n["actions"]) for n in resent["nodes"]] == [False, True]  # the recipient's wait only
    assert robot.drive_to_next_stop(fleet.t) == "Nicol"
    fleet.tick()
    fleet.tick(20.0)
    assert fleet.request_state(rid) is RequestState.DELIVERED
    assert fleet.actions(rid) == [
        "request.add", "request.assign", "request.pickup", "order.resend", "request.delivered",
    ]  # fmt: skip
