"""The dispatcher's charging rule (mailbot/dispatch/charging.py): idle robots low on charge to the
nearest free dock, message by message against the robot's own order logic, on SQLite and on
PostgreSQL."""

from __future__ import annotations

import json

from mailbot.dispatch import charging
from mailbot.dispatch.database import Database
from mailbot.dispatch.models import RequestState
from mapping.model import TunnelMap
from mapping.planner import plan
from tests.dispatch.test_dispatcher import Fleet, Robot
from trees.battery import path_m


def orders_to(fleet: Fleet, serial: str) -> list[dict[str, object]]:
    return [json.loads(p) for s, name, p in fleet.sent if s == serial and name == "order"]


def idle_a_while(fleet: Fleet) -> None:
    """Long enough idle and low to be sent: the first state, then IDLE_BEFORE_S later."""
    fleet.tick()
    fleet.tick(charging.IDLE_BEFORE_S)


def last_node(order: dict[str, object]) -> dict[str, object]:
    nodes = order["nodes"]
    assert isinstance(nodes, list)
    return nodes[-1]


def test_the_nearest_free_dock_is_by_the_hallways_and_never_where_the_robot_stands(tmap: TunnelMap) -> None:
    assert charging.docks(tmap) == ("UC", "Canal", "Mackenzie/Minto", "ResComms")
    route = charging.nearest_free_dock(tmap, "Nicol", charging.docks(tmap))
    assert route is not None and route.path == ("Nicol", "Canal")
    elsewhere = charging.nearest_free_dock(tmap, "Canal", charging.docks(tmap))
    assert elsewhere is not None and elsewhere.destination != "Canal"
    lengths = {d: path_m(tmap, plan(tmap, "Canal", d).path) for d in ("UC", "Mackenzie/Minto", "ResComms")}
    assert elsewhere.destination == min(lengths, key=lengths.__getitem__)
    assert charging.nearest_free_dock(tmap, "Nicol", []) is None


def test_an_idle_robot_low_on_charge_docks_at_the_nearest_free_dock_and_stays_until_needed(
    database: Database, tmap: TunnelMap
) -> None:
    low = Robot(tmap, "mb-1", "Nicol", battery=40.0)
    fleet = Fleet(database, tmap, [low])
    idle_a_while(fleet)
    [order] = orders_to(fleet, "mb-1")
    assert [n["nodeId"] for n in order["nodes"]] == ["Nicol", "Canal"]  # type: ignore[index]
    assert [a["actionType"] for a in last_node(order)["actions"]] == ["startCharging"]  # type: ignore[index]
    assert set(fleet.dispatcher.charging.trips) == {"mb-1"}
    fleet.tick()
    assert len(orders_to(fleet, "mb-1")) == 1  # one trip, not one a step
    assert low.drive_to_next_stop(fleet.t) == "Canal"
    fleet.tick()
    assert fleet.dispatcher.charging.trips == {}  # on the dock, charging
    fleet.tick(120.0)
    assert len(orders_to(fleet, "mb-1")) == 1  # it stays there
    # A request: its charge covers the trip, so it leaves the dock for it.
    rid = fleet.request("Nicol", "CTTC")
    fleet.tick()
    assert fleet.request_state(rid) is RequestState.ASSIGNED
    taken = orders_to(fleet, "mb-1")[-1]
    assert [n["nodeId"] for n in taken["nodes"]][:2] == ["Canal", "Nicol"]  # type: ignore[index]


def test_a_dock_another_robot_charges_at_or_is_sent_to_is_not_offered(
    database: Database, tmap: TunnelMap
) -> None:
    docked = Robot(tmap, "mb-1", "Canal", battery=30.0)
    docked.charging = True  # on Canal's dock: not sent anywhere
    low = Robot(tmap, "mb-2", "Nicol", battery=30.0)
    fleet = Fleet(database, tmap, [docked, low])
    idle_a_while(fleet)
    assert orders_to(fleet, "mb-1") == []
    [order] = orders_to(fleet, "mb-2")
    assert last_node(order)["nodeId"] not in ("Canal",)
    assert fleet.dispatcher.charging.trips["mb-2"].dock == last_node(order)["nodeId"]


def test_a_dock_with_a_robot_standing_at_its_station_is_not_offered(
    database: Database, tmap: TunnelMap
) -> None:
    """A robot that delivered to Canal stands in front of its dock, off it: a robot sent there
    would find it in the way of its docking and fail."""
    standing = Robot(tmap, "mb-1", "Canal", battery=90.0)
    low = Robot(tmap, "mb-2", "Nicol", battery=30.0)
    fleet = Fleet(database, tmap, [standing, low])
    idle_a_while(fleet)
    [order] = orders_to(fleet, "mb-2")
    assert last_node(order)["nodeId"] != "Canal"


def test_two_low_robots_are_not_sent_to_one_dock(database: Database, tmap: TunnelMap) -> None:
    a, b = Robot(tmap, "mb-1", "Nicol", battery=30.0), Robot(tmap, "mb-2", "Nicol", battery=30.0)
    fleet = Fleet(database, tmap, [a, b])
    idle_a_while(fleet)
    docks = [last_node(orders_to(fleet, s)[0])["nodeId"] for s in ("mb-1", "mb-2")]
    assert docks[0] == "Canal" and docks[1] != "Canal"


def test_a_robot_with_charge_enough_or_on_a_request_is_not_sent(database: Database, tmap: TunnelMap) -> None:
    full = Robot(tmap, "mb-1", "Nicol", battery=90.0)
    fleet = Fleet(database, tmap, [full])
    fleet.tick()
    assert orders_to(fleet, "mb-1") == []
    fleet.request("Nicol", "CTTC")
    fleet.tick()
    full.battery = 30.0  # it drains on the way: the request's order is not interrupted
    fleet.tick()
    assert [str(o["orderId"]).split("-")[0] for o in orders_to(fleet, "mb-1")] == ["request"]


def test_a_failed_docking_is_not_tried_at_that_dock_again_by_that_robot(
    database: Database, tmap: TunnelMap
) -> None:
    low = Robot(tmap, "mb-1", "Nicol", battery=40.0)
    fleet = Fleet(database, tmap, [low])
    idle_a_while(fleet)
    assert low.drive_to_next_stop(fleet.t, docked=False) == "Canal"
    idle_a_while(fleet)
    orders = orders_to(fleet, "mb-1")
    assert len(orders) == 2 and last_node(orders[1])["nodeId"] != "Canal"
    assert orders[1]["nodes"][0]["nodeId"] == "Canal"  # type: ignore[index]


def test_a_charge_trip_whose_run_fails_is_cancelled_and_another_dock_tried(
    database: Database, tmap: TunnelMap
) -> None:
    """Stopped on its way to the dock (its time ran out), the robot kept the trip's nodes and
    looked busy for good; now the trip's order is cancelled and the next dock is offered."""
    low = Robot(tmap, "mb-1", "Nicol", battery=40.0)
    fleet = Fleet(database, tmap, [low])
    idle_a_while(fleet)
    first = orders_to(fleet, "mb-1")[0]
    low.agent.failed("timeout: on the way to the dock")
    fleet.tick()
    cancels = [json.loads(p) for s, n, p in fleet.sent if n == "instantActions"]
    assert [(a["actionType"], a["actionId"]) for c in cancels for a in c["actions"]] == [
        ("cancelOrder", f"cancel-{first['orderId']}")
    ]
    assert not low.agent.busy
    idle_a_while(fleet)
    orders = orders_to(fleet, "mb-1")
    assert len(orders) == 2 and last_node(orders[1])["nodeId"] != last_node(first)["nodeId"]


def test_a_low_robot_with_a_fault_that_stops_it_is_not_sent_to_charge(
    database: Database, tmap: TunnelMap
) -> None:
    low = Robot(tmap, "mb-1", "Nicol", battery=30.0)
    low.faults = [("bumper_stuck", "the bumper has been pressed for over 5 s")]
    fleet = Fleet(database, tmap, [low])
    idle_a_while(fleet)
    assert orders_to(fleet, "mb-1") == []
    low.faults = []
    idle_a_while(fleet)
    assert len(orders_to(fleet, "mb-1")) == 1


def test_a_robot_just_low_waits_a_while_and_a_request_meanwhile_takes_it(
    database: Database, tmap: TunnelMap
) -> None:
    low = Robot(tmap, "mb-1", "Nicol", battery=50.0)
    fleet = Fleet(database, tmap, [low])
    fleet.tick()
    fleet.tick(charging.IDLE_BEFORE_S - 1.0)
    assert orders_to(fleet, "mb-1") == []  # not yet
    rid = fleet.request("Nicol", "CTTC")  # a short trip its charge covers
    fleet.tick()
    assert fleet.request_state(rid) is RequestState.ASSIGNED
    assert [str(o["orderId"]) for o in orders_to(fleet, "mb-1")] == [f"request-{rid}-1"]
