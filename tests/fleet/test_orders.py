"""Orders from routes and the robot's order tracker (mailbot/fleet/orders.py), on the bundled
carleton map, every message checked against the official VDA 5050 2.1 schemas."""

from __future__ import annotations

from typing import Any

import pytest

from mailbot.errors import MailbotError
from mailbot.fleet.messages import Order
from mailbot.fleet.orders import OrderTracker, Outcome, order_from_route
from mailbot.fleet.vda5050 import Headers, encode, parse_order
from mapping.model import Side
from mapping.planner import Route, all_routes, plan, replan
from tests.fleet.test_vda5050 import NOW, assert_valid, carleton, robot_state

#: Steacie → Library: UC (a left), Azrieli/Tory (a right), 269.3 m.
PATH = ("Steacie", "UC", "Azrieli/Tory", "Library")


def build(route: Route, **options: Any) -> dict[str, Any]:
    arguments: dict[str, Any] = {
        "order_id": "job-7",
        "order_update_id": 0,
        "headers": Headers("mb-1"),
        "now": NOW,
    }
    return order_from_route(route, carleton(), **(arguments | options))


def parsed(message: dict[str, Any]) -> Order:
    return parse_order(encode(message), carleton())


def route() -> Route:
    return plan(carleton(), "Steacie", "Library")


def update_from_uc(update_id: int = 1, **options: Any) -> Order:
    """Update ``update_id`` of job-7: from UC (entered from Steacie, sequenceId 2) to the Library."""
    again = replan(carleton(), "UC", Side.S, "Library")
    return parsed(build(again, order_update_id=update_id, first_sequence_id=2, **options))


# -- building -----------------------------------------------------------------------------------------


def test_every_route_of_the_map_makes_a_valid_order_that_parses_back() -> None:
    routes = list(all_routes(carleton()))
    assert len(routes) > 100
    for each in routes:
        for released in {1, len(each.path)}:
            message = build(each, released_nodes=released)
            assert_valid("order", message)
            order = parsed(message)
            assert [n.node_id for n in order.nodes] == list(each.path)
            assert sum(e.length_m or 0.0 for e in order.edges) == pytest.approx(each.length_m)


def test_sequence_ids_alternate_node_edge_node_from_zero() -> None:
    message = build(route())
    assert [n["sequenceId"] for n in message["nodes"]] == [0, 2, 4, 6]
    assert [e["sequenceId"] for e in message["edges"]] == [1, 3, 5]
    assert [n["nodeId"] for n in message["nodes"]] == list(PATH)
    assert [(e["edgeId"], e["startNodeId"], e["endNodeId"]) for e in message["edges"]] == [
        ("Steacie->UC", "Steacie", "UC"),
        ("UC->Azrieli/Tory", "UC", "Azrieli/Tory"),
        ("Azrieli/Tory->Library", "Azrieli/Tory", "Library"),
    ]
    assert [e["length"] for e in message["edges"]] == [101.3, 80.4, 87.6]


@pytest.mark.parametrize("released", [1, 2, 3, 4])
def test_the_released_nodes_and_the_edges_into_them_are_the_base(released: int) -> None:
    message = build(route(), released_nodes=released)
    assert_valid("order", message)
    assert [n["released"] for n in message["nodes"]] == [i < released for i in range(4)]
    assert [e["released"] for e in message["edges"]] == [i + 1 < released for i in range(3)]
    assert parsed(message).decision_point.node_id == PATH[released - 1]


def test_all_nodes_are_released_by_default() -> None:
    message = build(route())
    assert all(n["released"] for n in message["nodes"]) and all(e["released"] for e in message["edges"])


def test_directions_are_the_planners_turn_at_each_edges_start() -> None:
    planned = route()
    edges = build(planned)["edges"]
    assert "direction" not in edges[0]  # the departure from the origin: plan() gives no turn there
    assert [e["direction"] for e in edges[1:]] == [str(s.action) for s in planned.steps[:-1]]
    assert [e["direction"] for e in edges[1:]] == ["left", "right"]
    # From a junction the robot has entered, the first edge carries the turn at it too.
    again = replan(carleton(), "UC", Side.S, "Library")
    assert [e["direction"] for e in build(again)["edges"]] == ["left", "right"]
    back = replan(carleton(), "UC", Side.W, "Steacie")  # came from Azrieli/Tory: a right to Steacie
    assert [e["direction"] for e in build(back)["edges"]] == [str(back.steps[0].action)]


def test_a_station_to_wait_at_gets_a_hard_wait_for_trigger_with_a_unique_id() -> None:
    message = build(route(), wait_at=("Library", "Steacie"))
    assert_valid("order", message)
    actions = {n["nodeId"]: n["actions"] for n in message["nodes"]}
    assert actions["UC"] == [] and actions["Azrieli/Tory"] == []
    assert actions["Steacie"] == [
        {"actionType": "waitForTrigger", "actionId": "job-7/waitForTrigger@0", "blockingType": "HARD"}
    ]
    assert actions["Library"][0]["actionId"] == "job-7/waitForTrigger@6"
    assert build(route(), wait_at=("Library", "Steacie")) == message  # built again: the same ids


def test_a_charge_at_the_end_is_a_hard_start_charging_on_the_last_node_after_its_wait() -> None:
    to_dock = plan(carleton(), "Nicol", "Canal")  # Canal has a dock
    message = build(to_dock, wait_at=("Canal",), charge_at_end=True)
    assert_valid("order", message)
    last = message["nodes"][-1]
    assert [a["actionType"] for a in last["actions"]] == ["waitForTrigger", "startCharging"]
    assert last["actions"][1] == {
        "actionType": "startCharging",
        "actionId": f"job-7/startCharging@{last['sequenceId']}",
        "blockingType": "HARD",
    }
    assert all(a["actionType"] != "startCharging" for n in message["nodes"][:-1] for a in n["actions"])
    assert parsed(message).nodes[-1].actions[1].action_type == "startCharging"  # the robot takes it


@pytest.mark.parametrize(
    ("options", "expected"),
    [
        ({"released_nodes": 0}, "released_nodes: must be from 1 to 4"),
        ({"released_nodes": 5}, "released_nodes: must be from 1 to 4"),
        (
            {"wait_at": ("Canal",)},
            "wait_at: 'Canal' is not on the route Steacie → UC → Azrieli/Tory → Library",
        ),
        ({"order_id": ""}, "order_id: must be 1–"),
        ({"order_id": "x" * 300}, "order_id: must be 1–"),
        ({"order_id": "a\nb"}, "order_id: must be 1–"),
        ({"order_update_id": -1}, "order_update_id: must be from 0 to 4294967295"),
        ({"first_sequence_id": 2**32 - 2}, "first_sequence_id"),
        ({"charge_at_end": True}, "charge_at_end: 'Library' has no dock"),
    ],
)
def test_arguments_that_do_not_fit_the_route_are_one_line(options: dict[str, Any], expected: str) -> None:
    with pytest.raises(MailbotError) as caught:
        build(route(), **options)
    assert len(caught.value.lines) == 1 and expected in caught.value.lines[0]


def test_a_route_the_map_does_not_hold_is_refused() -> None:
    fake = Route("Steacie", "Library", ("Steacie", "Library"), route().steps[-1:], None, None)
    with pytest.raises(MailbotError, match="route: no hallway of the map joins 'Steacie' and 'Library'"):
        build(fake)
    with pytest.raises(MailbotError, match="route: 'Atlantis' is not a junction of the map"):
        build(Route("Atlantis", "UC", ("Atlantis", "UC"), (), None, None))


# -- the robot follows an order -----------------------------------------------------------------------


def tracker_with_order(released: int = 2) -> tuple[OrderTracker, Order]:
    tracker = OrderTracker("Steacie")
    order = parsed(build(route(), released_nodes=released))
    assert tracker.receive(order).outcome is Outcome.ACCEPTED
    return tracker, order


def test_a_new_order_is_accepted_and_its_first_node_counts_as_reached() -> None:
    tracker, _ = tracker_with_order()
    assert (tracker.order_id, tracker.order_update_id) == ("job-7", 0)
    assert (tracker.last_node_id, tracker.last_node_sequence_id) == ("Steacie", 0)
    assert [n.node_id for n in tracker.node_states] == ["UC", "Azrieli/Tory", "Library"]
    assert [e.edge_id for e in tracker.edge_states] == [
        "Steacie->UC",
        "UC->Azrieli/Tory",
        "Azrieli/Tory->Library",
    ]
    assert not tracker.released_done


def test_the_same_order_sent_again_is_ignored_not_an_error() -> None:
    tracker, order = tracker_with_order()
    resent = parsed(build(route(), released_nodes=2, now=NOW + 5))  # a new header, the same ids
    assert resent.header != order.header
    verdict = tracker.receive(resent)
    assert verdict.outcome is Outcome.IGNORED and verdict.error is None
    assert tracker.order is order  # kept as it was


def test_progress_runs_to_the_decision_point_and_stops_there() -> None:
    tracker, _ = tracker_with_order(released=2)
    reached = tracker.node_reached("UC")
    assert reached.node_id == "UC" and reached.sequence_id == 2
    assert (tracker.last_node_id, tracker.last_node_sequence_id) == ("UC", 2)
    assert [n.node_id for n in tracker.node_states] == ["Azrieli/Tory", "Library"]
    assert [e.edge_id for e in tracker.edge_states] == ["UC->Azrieli/Tory", "Azrieli/Tory->Library"]
    assert tracker.released_done  # wifi lost here: the robot finishes its base and stops
    with pytest.raises(
        MailbotError, match="'Azrieli/Tory' \\(sequenceId 4\\) is not released; the robot stops at 'UC'"
    ):
        tracker.node_reached("Azrieli/Tory")
    assert tracker.last_node_id == "UC"


def test_a_node_out_of_turn_is_refused() -> None:
    tracker, _ = tracker_with_order()
    with pytest.raises(MailbotError, match="'Azrieli/Tory' is not the next node, 'UC' \\(sequenceId 2\\)"):
        tracker.node_reached("Azrieli/Tory")
    with pytest.raises(MailbotError, match="no node of an order is left"):
        OrderTracker().node_reached("UC")


def test_an_update_stitched_at_the_decision_point_extends_the_base() -> None:
    tracker, order = tracker_with_order(released=2)
    update = update_from_uc()
    assert update.nodes[0].sequence_id == order.decision_point.sequence_id == 2
    verdict = tracker.receive(update)  # before the robot has reached UC
    assert verdict.outcome is Outcome.ACCEPTED and "stitched at 'UC'" in verdict.reason
    assert tracker.order_update_id == 1
    assert [(n.node_id, n.sequence_id, n.released) for n in tracker.node_states] == [
        ("UC", 2, True),
        ("Azrieli/Tory", 4, True),
        ("Library", 6, True),
    ]
    assert [e.sequence_id for e in tracker.edge_states] == [1, 3, 5]
    for node_id in PATH[1:]:
        tracker.node_reached(node_id)
    assert tracker.released_done and tracker.node_states == () and tracker.edge_states == ()
    state = robot_state(tracker, Headers("mb-1"))
    assert_valid("state", state)
    assert (state["lastNodeId"], state["lastNodeSequenceId"], state["orderUpdateId"]) == ("Library", 6, 1)


def test_the_stitching_node_keeps_what_the_first_order_said() -> None:
    tracker = OrderTracker("Steacie")
    tracker.receive(parsed(build(route(), released_nodes=2, wait_at=("UC",))))
    tracker.receive(update_from_uc())  # UC without its wait this time
    assert [a.action_type for a in tracker.node_states[0].actions] == ["waitForTrigger"]


def test_an_older_update_is_rejected_and_the_current_kept() -> None:
    tracker, _ = tracker_with_order()
    assert tracker.receive(update_from_uc(2)).outcome is Outcome.ACCEPTED
    verdict = tracker.receive(update_from_uc(1))
    assert verdict.outcome is Outcome.REJECTED and verdict.error is not None
    assert verdict.error.error_type == "orderUpdateError" and "is older than update 2" in verdict.reason
    assert set(verdict.error.references) == {("orderId", "job-7"), ("orderUpdateId", "1")}
    assert tracker.order_update_id == 2
    state = robot_state(tracker, Headers("mb-1"), errors=[verdict.error])
    assert_valid("state", state)
    assert state["errors"][0]["errorType"] == "orderUpdateError"


@pytest.mark.parametrize(
    ("junction", "first_sequence_id", "expected"),
    [
        (
            "Azrieli/Tory",
            4,
            "starts at 'Azrieli/Tory' (sequenceId 4), not at the decision point 'UC' (sequenceId 2)",
        ),
        ("UC", 6, "starts at 'UC' (sequenceId 6), not at the decision point 'UC' (sequenceId 2)"),
    ],
)
def test_an_update_that_does_not_stitch_is_rejected(
    junction: str, first_sequence_id: int, expected: str
) -> None:
    tracker, order = tracker_with_order(released=2)
    elsewhere = plan(carleton(), junction, "Library")
    verdict = tracker.receive(
        parsed(build(elsewhere, order_update_id=1, first_sequence_id=first_sequence_id))
    )
    assert verdict.outcome is Outcome.REJECTED and expected in verdict.reason
    assert verdict.error is not None and verdict.error.error_type == "orderUpdateError"
    assert tracker.order is order and tracker.order_update_id == 0


def test_another_order_while_this_one_is_unfinished_is_an_order_error() -> None:
    tracker, order = tracker_with_order()
    other = parsed(build(route(), order_id="job-8"))
    verdict = tracker.receive(other)
    assert verdict.outcome is Outcome.REJECTED and verdict.error is not None
    assert verdict.error.error_type == "orderError" and "unfinished" in verdict.reason
    assert tracker.order is order


def test_another_order_after_this_one_is_taken_from_where_the_robot_is() -> None:
    tracker, _ = tracker_with_order(released=4)
    for node_id in PATH[1:]:
        tracker.node_reached(node_id)
    home = parsed(build(plan(carleton(), "Library", "Steacie"), order_id="job-8"))
    # An action still running (the recipient has not collected) keeps the order unfinished.
    assert tracker.receive(home, actions_pending=True).outcome is Outcome.REJECTED
    assert tracker.receive(home).outcome is Outcome.ACCEPTED
    assert (tracker.order_id, tracker.last_node_id) == ("job-8", "Library")
    elsewhere = parsed(build(plan(carleton(), "Canal", "UC"), order_id="job-9"))
    fresh = OrderTracker("Library")
    verdict = fresh.receive(elsewhere)
    assert (
        verdict.outcome is Outcome.REJECTED
        and "starts at 'Canal', but the robot is at 'Library'" in verdict.reason
    )


@pytest.mark.parametrize(
    ("where", "expected"),
    [("nodes", "node actions are waitForTrigger and startCharging"), ("edges", "no edge actions")],
)
def test_an_order_asking_for_an_action_this_robot_lacks_is_an_order_error(where: str, expected: str) -> None:
    message = build(route())
    message[where][1]["actions"] = [{"actionType": "pick", "actionId": "p1", "blockingType": "HARD"}]
    verdict = OrderTracker("Steacie").receive(parsed(message))
    assert verdict.outcome is Outcome.REJECTED and verdict.error is not None and expected in verdict.reason
    assert verdict.error.error_type == "orderError" and ("actionId", "p1") in verdict.error.references


def test_cancel_empties_what_is_left_and_a_second_cancel_is_no_order_to_cancel() -> None:
    tracker, _ = tracker_with_order(released=4)
    tracker.node_reached("UC")
    assert tracker.cancel("c1") is None
    assert tracker.node_states == () and tracker.edge_states == () and tracker.released_done
    assert (tracker.order_id, tracker.last_node_id) == ("job-7", "UC")  # kept (VDA 5050 §6.6.3)
    again = tracker.cancel("c2")
    assert (
        again is not None
        and again.error_type == "noOrderToCancel"
        and again.references == (("actionId", "c2"),)
    )
    assert OrderTracker().cancel("c3") is not None
    assert_valid("state", robot_state(tracker, Headers("mb-1"), errors=[again]))
    # After the cancel an update continues from the last node reached, as for a finished order.
    verdict = tracker.receive(update_from_uc(1))
    assert verdict.outcome is Outcome.ACCEPTED and [n.node_id for n in tracker.node_states] == [
        "Azrieli/Tory",
        "Library",
    ]
