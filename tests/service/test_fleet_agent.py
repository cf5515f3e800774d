"""The robot's side of VDA 5050 (mailbot/service/fleet_agent.py): orders driven stop by stop, the
dwell at each, pauses and cancels, refusals; every state it reports checked against the official
schema."""

from __future__ import annotations

from typing import Any

import pytest

from mailbot.fleet.orders import Outcome, order_from_route
from mailbot.fleet.vda5050 import Headers, encode, parse_state
from mailbot.service.fleet_agent import FleetAgent
from mapping.model import TunnelMap
from mapping.planner import plan, route_along
from tests.fleet.test_vda5050 import NOW, assert_valid, carleton
from tests.sim.worlds import hallway_map

#: A pickup at UC for a delivery to the Library, by a robot standing at Steacie.
PICKUP, DESTINATION = "UC", "Library"


def job_order(
    start: str = "Steacie",
    origin: str = PICKUP,
    destination: str = DESTINATION,
    *,
    order_id: str = "req-1",
    update: int = 0,
    released: int | None = None,
    tmap: TunnelMap | None = None,
    wait: bool = True,
    charge: bool = False,
) -> bytes:
    tmap = tmap or carleton()
    path = [*plan(tmap, start, origin).path, *plan(tmap, origin, destination).path[1:]]
    message = order_from_route(
        route_along(tmap, path),
        tmap,
        order_id=order_id,
        order_update_id=update,
        headers=Headers("dispatcher"),
        now=NOW,
        released_nodes=released,
        wait_at=(origin, destination) if wait else (),
        charge_at_end=charge,
    )
    return encode(message)


def agent(last_node: str = "Steacie", tmap: TunnelMap | None = None) -> FleetAgent:
    return FleetAgent(tmap or carleton(), Headers("mb-1"), dwell_s=20.0, last_node_id=last_node)


def state(a: FleetAgent, now: float = NOW) -> dict[str, Any]:
    message = a.state(now, battery_percent=80.0, charging=False, driving=False, estop=False)
    assert_valid("state", message)
    return message


def drive_to_stop(a: FleetAgent, now: float) -> str:
    """Drive the stop now due: pass its junctions, arrive; the stop's node id."""
    stop = a.next_stop()
    assert stop is not None
    for junction in stop.route.path[1:-1]:
        a.passed(junction)
    a.arrived(stop.node, now)
    return stop.node.node_id


def test_an_order_is_driven_stop_by_stop_with_a_dwell_at_each() -> None:
    a = agent()
    verdict = a.take_order(job_order(), NOW)
    assert verdict is not None and verdict.outcome is Outcome.ACCEPTED
    first = a.next_stop()
    assert first is not None
    assert first.route.path == ("Steacie", "UC") and first.node.node_id == PICKUP
    s = state(a)
    assert [n["nodeId"] for n in s["nodeStates"]] == ["UC", "Azrieli/Tory", "Library"]
    assert {x["actionStatus"] for x in s["actionStates"]} == {"WAITING"}

    assert drive_to_stop(a, NOW + 60) == PICKUP
    assert a.waiting and a.next_stop() is None  # the sender has dwell_s to load it
    s = state(a)
    assert s["lastNodeId"] == PICKUP
    assert [x["actionStatus"] for x in s["actionStates"]] == ["RUNNING", "WAITING"]
    a.tick(NOW + 60 + 19.9)
    assert a.waiting
    a.tick(NOW + 60 + 20.0)
    assert not a.waiting and a.changed
    second = a.next_stop()
    assert second is not None and second.route.path == ("UC", "Azrieli/Tory", "Library")

    assert drive_to_stop(a, NOW + 300) == DESTINATION
    assert a.pending  # the recipient's dwell: the order is not finished yet
    a.tick(NOW + 320)
    s = state(a)
    assert s["nodeStates"] == [] and s["edgeStates"] == []
    assert [x["actionStatus"] for x in s["actionStates"]] == ["FINISHED", "FINISHED"]
    assert not a.pending and a.next_stop() is None
    assert s["errors"] == []


def test_junctions_passed_are_reported_as_they_are_reached() -> None:
    a = agent()
    a.take_order(job_order("Steacie", "Steacie", "Library"), NOW)
    assert a.waiting and a.next_stop() is None  # the pickup where it stands starts at once
    a.tick(NOW + 20)
    stop = a.next_stop()
    assert stop is not None and stop.route.path == ("Steacie", "UC", "Azrieli/Tory", "Library")
    a.passed("UC")
    assert state(a)["lastNodeId"] == "UC"
    a.passed("Canal")  # not the order's next node: nothing changes
    assert state(a)["lastNodeId"] == "UC"


def test_a_re_sent_order_is_ignored_and_an_older_update_rejected() -> None:
    a = agent()
    a.take_order(job_order(update=1), NOW)
    drive_to_stop(a, NOW)
    again = a.take_order(job_order(update=1), NOW)
    assert again is not None and again.outcome is Outcome.IGNORED
    assert state(a)["lastNodeId"] == PICKUP  # progress kept
    older = a.take_order(job_order(update=0), NOW)
    assert older is not None and older.outcome is Outcome.REJECTED
    assert state(a)["errors"][-1]["errorType"] == "orderUpdateError"


def test_the_robot_stops_at_the_decision_point_until_an_update_releases_more() -> None:
    """Offline, or held back by traffic: it drives its released base and waits at its end."""
    a = agent()
    # The base: Steacie, UC, Azrieli/Tory.
    a.take_order(job_order("Steacie", "Steacie", "Library", released=3, wait=False), NOW)
    stop = a.next_stop()
    assert stop is not None and stop.node.node_id == "Azrieli/Tory"
    drive_to_stop(a, NOW)
    assert a.next_stop() is None
    assert [n["released"] for n in state(a)["nodeStates"]] == [False]
    update = order_from_route(
        route_along(carleton(), ["Azrieli/Tory", "Library"]),
        carleton(),
        order_id="req-1",
        order_update_id=1,
        headers=Headers("dispatcher"),
        now=NOW,
        first_sequence_id=4,
    )
    verdict = a.take_order(encode(update), NOW)
    assert verdict is not None and verdict.outcome is Outcome.ACCEPTED
    stop = a.next_stop()
    assert stop is not None and stop.route.path == ("Azrieli/Tory", "Library")


def test_pause_holds_the_next_run_and_cancel_ends_the_order() -> None:
    a = agent()
    a.take_order(job_order(), NOW)
    a.take_instant_actions(_instant("p1", "startPause"))
    assert a.next_stop() is None and state(a)["paused"]
    a.take_instant_actions(_instant("p2", "stopPause"))
    assert a.next_stop() is not None
    drive_to_stop(a, NOW)
    a.take_instant_actions(_instant("c1", "cancelOrder"))
    assert a.cancelled and not a.waiting and a.next_stop() is None
    s = state(a)
    assert s["nodeStates"] == [] and s["orderId"] == "req-1" and s["lastNodeId"] == PICKUP
    by_id = {x["actionId"]: x["actionStatus"] for x in s["actionStates"]}
    assert by_id["c1"] == "FINISHED"
    assert sorted(v for k, v in by_id.items() if "waitForTrigger" in k) == ["FAILED", "FAILED"]
    a.take_instant_actions(_instant("c2", "cancelOrder"))  # nothing left to cancel
    s = state(a)
    assert {x["actionId"]: x["actionStatus"] for x in s["actionStates"]}["c2"] == "FAILED"
    assert s["errors"][-1]["errorType"] == "noOrderToCancel"
    # A new order is taken after a cancel, from where the robot stands.
    verdict = a.take_order(job_order(PICKUP, PICKUP, DESTINATION, order_id="req-2"), NOW)
    assert verdict is not None and verdict.outcome is Outcome.ACCEPTED


def _instant(action_id: str, action_type: str) -> bytes:
    return encode(
        {
            **Headers("dispatcher").next("order", NOW),
            "actions": [{"actionType": action_type, "actionId": action_id, "blockingType": "HARD"}],
        }
    )


@pytest.mark.parametrize(
    "payload",
    [b"", b"{", b'{"orderId": 3}', "ü".encode("latin-1"), b"[]" * 10],
    ids=["empty", "cut", "wrong-type", "not-utf8", "not-an-object"],
)
def test_an_order_that_does_not_parse_is_a_validation_error_and_changes_nothing(payload: bytes) -> None:
    a = agent()
    assert a.take_order(payload, NOW) is None
    s = state(a)
    assert s["errors"][-1]["errorType"] == "validationError"
    assert s["orderId"] == "" and a.next_stop() is None


def test_errors_kept_are_the_latest_ten() -> None:
    a = agent()
    for _ in range(50):
        a.take_order(b"{", NOW)
    assert len(state(a)["errors"]) == 10


def test_a_fault_that_stops_the_robot_is_a_fatal_error_while_it_lasts() -> None:
    a = agent()
    a.take_order(b"{", NOW)  # a kept error, for contrast
    message = a.state(
        NOW,
        battery_percent=80.0,
        charging=False,
        driving=False,
        estop=False,
        faults=[("wheel_drop", "a wheel has dropped: the robot is lifted or stuck on something")],
    )
    assert_valid("state", message)
    levels = [(e["errorType"], e["errorLevel"]) for e in message["errors"]]  # type: ignore[union-attr]
    assert levels[-1] == ("wheel_drop", "FATAL") and levels[0][1] == "WARNING"
    report = parse_state(encode(message))
    assert report.fatal == ("wheel_drop",)
    cleared = parse_state(encode(state(a)))  # the fault over: gone from the state, not kept
    assert cleared.fatal == () and [e[0] for e in cleared.errors] == [levels[0][0]]


def test_an_order_while_busy_with_a_local_job_is_rejected() -> None:
    a = agent()
    verdict = a.take_order(job_order(), NOW, busy_with="job 4")
    assert verdict is not None and verdict.outcome is Outcome.REJECTED
    assert "job 4" in state(a)["errors"][-1]["errorDescription"]
    assert a.next_stop() is None


def test_an_unsupported_instant_action_fails_and_is_reported() -> None:
    a = agent()
    a.take_instant_actions(_instant("x1", "liftUp"))
    s = state(a)
    assert {x["actionId"]: x["actionStatus"] for x in s["actionStates"]}["x1"] == "FAILED"
    assert s["errors"][-1]["errorType"] == "instantActionError"


def test_a_stop_that_is_not_a_station_is_refused() -> None:
    tmap = hallway_map()  # A and B: junctions, neither a station
    a = agent("A", tmap)
    message = order_from_route(
        plan(tmap, "A", "B"), tmap, order_id="r", order_update_id=0, headers=Headers("d"), now=NOW
    )
    verdict = a.take_order(encode(message), NOW)
    assert verdict is not None and verdict.outcome is Outcome.REJECTED
    assert "not a station" in state(a)["errors"][-1]["errorDescription"]


def test_a_failed_run_is_not_driven_again_until_the_dispatcher_says() -> None:
    a = agent()
    a.take_order(job_order(), NOW)
    assert a.next_stop() is not None
    a.failed("the run to UC failed: lost the wall")
    s = state(a)
    assert a.next_stop() is None and a.busy  # stopped, the order still unfinished
    assert s["errors"][-1]["errorType"] == "runFailed"
    assert s["errors"][-1]["errorReferences"] == [{"referenceKey": "orderId", "referenceValue": "req-1"}]
    a.take_instant_actions(_instant("c1", "cancelOrder"))
    assert not a.busy
    verdict = a.take_order(job_order(order_id="req-2"), NOW)  # from where it stands: Steacie still
    assert verdict is not None and verdict.outcome is Outcome.ACCEPTED
    assert a.next_stop() is not None


@pytest.mark.parametrize("docked", [True, False])
def test_a_start_charging_node_is_a_stop_that_docks_and_says_whether_it_did(docked: bool) -> None:
    a = agent("Nicol")
    verdict = a.take_order(job_order("Nicol", "Nicol", "Canal", charge=True, wait=False), NOW)
    assert verdict is not None and verdict.outcome is Outcome.ACCEPTED
    stop = a.next_stop()
    assert stop is not None and stop.node.node_id == "Canal" and stop.dock
    a.arrived(stop.node, NOW + 100, docked=docked)
    [charging] = state(a, NOW + 100)["actionStates"]
    assert charging["actionType"] == "startCharging"
    assert charging["actionStatus"] == ("FINISHED" if docked else "FAILED")
    assert not a.pending and a.next_stop() is None


def test_a_delivery_to_a_station_with_a_dock_does_not_dock_there() -> None:
    a = agent("Nicol")
    a.take_order(job_order("Nicol", "Nicol", "Canal"), NOW)
    a.tick(NOW + 20.0)  # the pickup's dwell, where it stands
    stop = a.next_stop()
    assert stop is not None and stop.node.node_id == "Canal" and not stop.dock  # the dock may be taken


def test_start_charging_where_there_is_no_dock_is_refused() -> None:
    message = order_from_route(
        plan(carleton(), "Steacie", "UC"),
        carleton(),
        order_id="c-1",
        order_update_id=0,
        headers=Headers("dispatcher"),
        now=NOW,
        charge_at_end=True,
    )
    message["nodes"][0]["actions"] = [dict(message["nodes"][-1]["actions"][0], actionId="c-1/x")]
    a = agent()
    verdict = a.take_order(encode(message), NOW)
    assert verdict is not None and verdict.outcome is Outcome.REJECTED
    assert "'Steacie' asks for startCharging but has no dock" in verdict.reason
    assert state(a)["errors"][0]["errorType"] == "orderError"
