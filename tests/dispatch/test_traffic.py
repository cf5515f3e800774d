"""mailbot/dispatch/traffic.py: narrow hallways are reserved one way at a time, an order is
released only up to the junction before a hallway held the other way, and of two robots that meet
anyway exactly one backs off."""

from __future__ import annotations

import json
from functools import cache

import pytest

from mailbot.dispatch.database import Database
from mailbot.dispatch.dispatcher import RESEND_S
from mailbot.dispatch.models import RequestState
from mailbot.dispatch.traffic import Reservations, narrow_hallways
from mapping import store
from mapping.model import Junction, Side, TunnelMap
from tests.dispatch.test_dispatcher import Fleet, Robot
from trees.context import TreeContext

LANE_M, RADIUS_M = 0.32, 0.17  # the robot's lane from the right wall, and its body


def corridor() -> TunnelMap:
    """A ─ B ─ C ─ D in a row: A–B and C–D 2 m wide (robots pass), B–C 1 m (they cannot)."""
    tmap = TunnelMap()
    for i, jid in enumerate("ABCD"):
        tmap.add_junction(Junction(jid, position=(10.0 * i, 0.0), station=jid in "AD"))
    tmap.link("A", Side.E, "B", length_m=10.0, width_m=2.0)
    tmap.link("B", Side.E, "C", length_m=10.0, width_m=1.0)
    tmap.link("C", Side.E, "D", length_m=10.0, width_m=2.0)
    return tmap


@cache
def carleton() -> TunnelMap:
    return store.load("carleton").require_valid()


def test_a_hallway_is_narrow_when_two_lanes_and_the_gap_do_not_fit() -> None:
    narrow = narrow_hallways(corridor(), lane_offset_m=LANE_M, radius_m=RADIUS_M)
    assert narrow == {frozenset("BC")}
    # 2 × 0.49 m of robot and 0.2 m between: 1.18 m is the least two pass in.
    assert narrow_hallways(corridor(), lane_offset_m=LANE_M, radius_m=RADIUS_M, passing_gap_m=1.1) == {
        frozenset("AB"),
        frozenset("BC"),
        frozenset("CD"),
    }


def test_carletons_hallways_are_all_wide_enough_to_pass_in() -> None:
    assert narrow_hallways(carleton(), lane_offset_m=LANE_M, radius_m=RADIUS_M) == frozenset()


def test_the_lane_is_the_trees() -> None:
    from mailbot.config import Config
    from mailbot.stack import tree_context

    ctx: TreeContext = tree_context(corridor(), Config())
    assert ctx.lane_offset_m == pytest.approx(LANE_M, abs=0.005)
    assert ctx.body_radius_m == pytest.approx(RADIUS_M)


def test_a_robot_sent_the_other_way_is_released_only_to_the_junction_before() -> None:
    book = Reservations(narrow_hallways(corridor(), lane_offset_m=LANE_M, radius_m=RADIUS_M))
    assert book.reserve("mb-1", ["A", "B", "C", "D"]) == 4  # nothing in the way: the whole route
    assert book.holders("B", "C") == {("mb-1", "B", "C")}
    # mb-2 from D to A would meet mb-1 head-on in B–C: it may go as far as C and wait there.
    assert book.reserve("mb-2", ["D", "C", "B", "A"]) == 2
    assert book.holders("C", "B") == {("mb-1", "B", "C")}  # and it holds nothing it was not given
    # A third robot following mb-1 the same way shares the hallway.
    assert book.reserve("mb-3", ["A", "B", "C"]) == 3
    # mb-1 reaches C: B–C is still held by mb-3, so mb-2 still waits; then mb-3 reaches C too.
    book.release("mb-1", "B", "C")
    assert book.reserve("mb-2", ["C", "B", "A"]) == 1
    book.release("mb-3", "B", "C")
    assert book.reserve("mb-2", ["C", "B", "A"]) == 3
    assert book.holders("B", "C") == {("mb-2", "C", "B")}


def test_a_robot_never_blocks_itself_and_release_all_frees_everything() -> None:
    book = Reservations(narrow_hallways(corridor(), lane_offset_m=LANE_M, radius_m=RADIUS_M))
    assert book.reserve("mb-1", ["A", "B", "C", "D"]) == 4
    assert book.reserve("mb-1", ["D", "C", "B", "A"]) == 4  # its own way back: no conflict
    book.release_all("mb-1")
    assert book.holders("B", "C") == set()
    assert book.reserve("mb-2", ["D", "C", "B", "A"]) == 4


# -- the dispatcher's side: orders released as traffic allows, message by message -----------------


def _released(order: dict[str, object]) -> list[str]:
    nodes = order["nodes"]
    assert isinstance(nodes, list)
    return [n["nodeId"] for n in nodes if n["released"]]


def test_the_dispatcher_holds_a_robot_at_the_last_station_before_a_hallway_held_the_other_way(
    database: Database,
) -> None:
    """mb-1 takes A → D through the 1 m hallway B–C. mb-2's D → A would meet it head on there: its
    order is released only at D, the last station before (C and B are no stations to wait at).
    Once mb-1 has passed C, an update releases the rest, and mb-2 drives."""
    tmap = corridor()
    one, two = Robot(tmap, "mb-1", "A"), Robot(tmap, "mb-2", "D")
    fleet = Fleet(database, tmap, [one, two])
    fleet.report()
    first = fleet.request("A", "D")
    fleet.tick()
    [order_1] = one.orders
    assert _released(order_1) == ["A", "B", "C", "D"]
    second = fleet.request("D", "A")
    fleet.tick()
    [order_2] = two.orders
    assert [n["nodeId"] for n in order_2["nodes"]] == ["D", "C", "B", "A"]  # the whole way, in the horizon
    assert _released(order_2) == ["D"]
    fleet.tick(20.0)  # both pickups' dwell
    assert two.agent.next_stop() is None  # mb-2 waits at D
    one.agent.passed("B")
    fleet.tick()
    assert len(two.orders) == 1  # B–C still mb-1's
    one.agent.passed("C")
    fleet.tick()
    assert len(two.orders) == 2
    update = two.orders[1]
    assert (update["orderId"], update["orderUpdateId"]) == (order_2["orderId"], 1)
    assert _released(update) == ["D", "C", "B", "A"] and update["nodes"][0]["sequenceId"] == 0
    stop = two.agent.next_stop()
    assert stop is not None and stop.route.path == ("D", "C", "B", "A")
    # Both deliver.
    assert one.drive_to_next_stop(fleet.t) == "D"
    assert two.drive_to_next_stop(fleet.t) == "A"
    fleet.tick(20.0)
    fleet.tick()
    assert fleet.request_state(first) is RequestState.DELIVERED
    assert fleet.request_state(second) is RequestState.DELIVERED
    assert fleet.dispatcher.traffic.reservations.holders("B", "C") == set()


def held_at_d(database: Database) -> tuple[Fleet, Robot, Robot, int]:
    """mb-1 sent A → D through B–C, and mb-2's D → A held at D behind it, both past their pickup:
    the fleet, the two robots and mb-2's request."""
    tmap = corridor()
    one, two = Robot(tmap, "mb-1", "A"), Robot(tmap, "mb-2", "D")
    fleet = Fleet(database, tmap, [one, two])
    fleet.report()
    fleet.request("A", "D")
    fleet.tick()
    second = fleet.request("D", "A")
    fleet.tick()
    fleet.tick(20.0)  # the pickups' dwell
    return fleet, one, two, second


def test_an_update_the_robot_does_not_hold_is_sent_again_as_it_was(database: Database) -> None:
    fleet, one, two, _ = held_at_d(database)
    deliver = fleet.robots.pop("mb-2")  # mb-2 out of reach: what is sent to it is lost
    one.agent.passed("B")
    one.agent.passed("C")
    fleet.tick()
    lost = [p for s, name, p in fleet.sent if s == "mb-2" and name == "order"]
    assert len(lost) == 2  # the first order, and update 1, which it never got
    fleet.robots["mb-2"] = deliver
    fleet.tick(RESEND_S - 1.0)
    assert len([1 for s, name, _ in fleet.sent if s == "mb-2"]) == 2  # not yet
    fleet.tick(1.0)
    again = [p for s, name, p in fleet.sent if s == "mb-2" and name == "order"]
    assert len(again) == 3 and again[2] == lost[1]  # the same update, byte for byte
    assert two.orders[-1]["orderUpdateId"] == 1
    fleet.tick(RESEND_S)
    assert len([1 for s, name, _ in fleet.sent if s == "mb-2"]) == 3  # held now: no more


def test_an_update_the_robot_rejects_ends_the_order_instead_of_being_sent_forever(
    database: Database, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An update stitched in the wrong place (a fault, here injected) is refused by the robot with
    an orderUpdateError. Sending it again, as it was, can never be held: the order ends there
    instead. The request goes back to the queue, the robot gets one cancelOrder, and its holds
    on the narrow hallway are freed."""
    from mailbot.dispatch import traffic

    fleet, one, two, second = held_at_d(database)
    real = traffic.order_from_route

    def stitched_late(*args: object, **kwargs: object) -> dict[str, object]:
        return real(*args, **{**kwargs, "first_sequence_id": int(kwargs.get("first_sequence_id", 0)) + 2})  # type: ignore[arg-type]

    monkeypatch.setattr(traffic, "order_from_route", stitched_late)
    one.agent.passed("B")
    one.agent.passed("C")
    fleet.tick()  # the faulty update goes out, and mb-2 refuses it
    assert [o["orderUpdateId"] for o in two.orders] == [0, 1]
    fleet.tick()  # its state names the error
    fleet.tick(RESEND_S * 3)
    to_two = [(name, p) for s, name, p in fleet.sent if s == "mb-2"]
    assert [name for name, _ in to_two].count("order") == 2  # the order and the update, once each
    assert [json.loads(p)["actions"][0]["actionType"] for name, p in to_two if name == "instantActions"] == [
        "cancelOrder"
    ]
    assert fleet.request_state(second) is RequestState.QUEUED
    assert "mb-2" not in fleet.dispatcher.traffic.drives
    assert {s for s, _, _ in fleet.dispatcher.traffic.reservations.holders("B", "C")} <= {"mb-1"}
