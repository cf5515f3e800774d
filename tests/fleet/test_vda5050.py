"""The VDA 5050 2.1 message layer (mailbot/fleet/vda5050.py, messages.py, validation.py, factsheet.py):
topics and headers, parsing orders and instant actions, and the state, connection and factsheet
messages, each checked against the official schemas the package ships (mailbot/fleet/schemas/)."""

from __future__ import annotations

import copy
import json
import math
from functools import cache
from typing import Any

import pytest
from jsonschema import Draft202012Validator, FormatChecker

from mailbot.errors import MailbotError
from mailbot.fleet.factsheet import factsheet_message
from mailbot.fleet.messages import (
    ActionState,
    ActionStatus,
    ConnectionState,
    InstantActionType,
    StateError,
    validation_error,
)
from mailbot.fleet.orders import OrderTracker, order_from_route
from mailbot.fleet.validation import VDA5050_SCHEMAS, MessageError
from mailbot.fleet.vda5050 import (
    MAX_PAYLOAD_BYTES,
    Headers,
    connection_message,
    encode,
    parse_instant_actions,
    parse_order,
    parse_state,
    state_message,
    timestamp,
    topic,
)
from mapping import store
from mapping.model import TunnelMap
from mapping.planner import plan

NOW = 1_700_000_000.25  # 2023-11-14T22:13:20.250Z


@cache
def validator(name: str) -> Draft202012Validator:
    """The official validator of one message (``order``, ``state``, …), with formats checked
    (``date-time`` by rfc3339-validator, which jsonschema uses when it is installed)."""
    schema = json.loads((VDA5050_SCHEMAS / f"{name}.schema").read_text(encoding="utf-8"))
    Draft202012Validator.check_schema(schema)
    return Draft202012Validator(schema, format_checker=FormatChecker())


def assert_valid(name: str, message: Any) -> None:
    problems = [
        f"{'/'.join(map(str, e.absolute_path))}: {e.message}" for e in validator(name).iter_errors(message)
    ]
    assert problems == []


@cache
def carleton() -> TunnelMap:
    return store.load("carleton").require_valid()


def built_order(**changes: Any) -> dict[str, Any]:
    """The order for Steacie → Library (UC, Azrieli/Tory), base Steacie and UC, waiting at both ends."""
    tmap = carleton()
    route = plan(tmap, "Steacie", "Library")
    order = order_from_route(
        route,
        tmap,
        order_id="job-7",
        order_update_id=0,
        released_nodes=2,
        wait_at=("Steacie", "Library"),
        headers=Headers("mb-1"),
        now=NOW,
    )
    order.update(changes)
    return order


def refusal(parse: Any, payload: bytes) -> str:
    with pytest.raises(MessageError) as caught:
        parse(payload)
    assert len(caught.value.lines) == 1 and "\n" not in caught.value.lines[0]
    return caught.value.lines[0]


# -- topics and headers -------------------------------------------------------------------------------


def test_topics_follow_the_vda5050_layout() -> None:
    assert topic("mailbot", "mb-1", "order") == "uagv/v2/mailbot/mb-1/order"
    assert topic("KIT", "0001:a_b.c", "instantActions") == "uagv/v2/KIT/0001:a_b.c/instantActions"
    for name in ("state", "connection", "factsheet"):
        assert topic("mailbot", "mb-1", name).endswith(f"/mb-1/{name}")


@pytest.mark.parametrize("serial", ["", "a/b", "a+", "#", "a b", "mb$1", "é", "x" * 65, "a\nb"])
def test_a_serial_that_is_not_one_topic_level_is_refused(serial: str) -> None:
    with pytest.raises(MailbotError) as caught:
        topic("mailbot", serial, "state")
    assert len(caught.value.lines) == 1 and caught.value.lines[0].startswith("serial number: ")
    with pytest.raises(MailbotError, match="serial number"):
        Headers(serial)


def test_an_unknown_subtopic_is_refused() -> None:
    with pytest.raises(MailbotError, match="topic: must be one of order, instantActions"):
        topic("mailbot", "mb-1", "visualization")


def test_header_ids_count_per_topic_from_zero() -> None:
    headers = Headers("mb-1")
    assert [headers.next("state", NOW)["headerId"] for _ in range(3)] == [0, 1, 2]
    assert headers.next("connection", NOW)["headerId"] == 0
    assert headers.next("state", NOW)["headerId"] == 3
    assert Headers("mb-2").next("state", NOW)["headerId"] == 0  # per robot as well


def test_the_header_is_stamped_with_the_injected_time() -> None:
    header = Headers("mb-1").next("order", NOW)
    assert header == {
        "headerId": 0,
        "timestamp": "2023-11-14T22:13:20.250Z",
        "version": "2.1.0",
        "manufacturer": "mailbot",
        "serialNumber": "mb-1",
    }
    assert timestamp(0.0) == "1970-01-01T00:00:00.000Z"
    assert timestamp(NOW + 3600) == "2023-11-14T23:13:20.250Z"
    for bad in (float("nan"), float("inf"), -1.0):
        with pytest.raises(ValueError, match="now"):
            timestamp(bad)


def test_the_date_time_check_can_fail() -> None:
    """The plain FormatChecker refuses what is not a date-time (rfc3339-validator, a dependency, is
    installed), so "validates" means something, in the tests and in the robot."""
    assert_valid("connection", connection_message(ConnectionState.ONLINE, Headers("mb-1"), NOW))
    for stamp in ("yesterday", "2023-02-29T00:00:00Z", "2023-11-14 22:13:20Z"):
        bad = {**connection_message(ConnectionState.ONLINE, Headers("mb-1"), NOW), "timestamp": stamp}
        assert not validator("connection").is_valid(bad)


# -- parsing an order ---------------------------------------------------------------------------------


def test_a_built_order_parses_back_with_the_map() -> None:
    message = built_order()
    order = parse_order(encode(message), carleton())
    assert order.order_id == "job-7" and order.order_update_id == 0
    assert order.header.serial_number == "mb-1" and order.header.timestamp == "2023-11-14T22:13:20.250Z"
    assert [n.node_id for n in order.nodes] == ["Steacie", "UC", "Azrieli/Tory", "Library"]
    assert [n.sequence_id for n in order.nodes] == [0, 2, 4, 6]
    assert [e.sequence_id for e in order.edges] == [1, 3, 5]
    assert [n.released for n in order.nodes] == [True, True, False, False]
    assert [e.released for e in order.edges] == [True, False, False]
    assert [e.direction for e in order.edges] == [None, "left", "right"]
    assert [e.length_m for e in order.edges] == [101.3, 80.4, 87.6]
    assert order.decision_point.node_id == "UC"
    assert [a.action_type for a in order.nodes[0].actions] == ["waitForTrigger"]
    assert order.nodes[3].actions[0].action_id == "job-7/waitForTrigger@6"


def edited(path: str, value: Any = None, *, delete: bool = False) -> dict[str, Any]:
    """The built order with one field (``nodes.1.released``) set to ``value`` or deleted."""
    message = copy.deepcopy(built_order())
    *parents, last = path.split(".")
    target: Any = message
    for parent in parents:
        target = target[int(parent)] if isinstance(target, list) else target[parent]
    field: Any = int(last) if isinstance(target, list) else last
    if delete:
        del target[field]
    else:
        target[field] = value
    return message


def renamed_node(index: int, node_id: str) -> dict[str, Any]:
    """The built order with node ``index`` (and the edges either side of it) moved to ``node_id``."""
    message = copy.deepcopy(built_order())
    message["nodes"][index]["nodeId"] = node_id
    if index > 0:
        message["edges"][index - 1]["endNodeId"] = node_id
    if index < len(message["edges"]):
        message["edges"][index]["startNodeId"] = node_id
    return message


#: (the order, whether the official schema takes it, what the one-line refusal says).
HOSTILE: list[tuple[str, Any, bool, str]] = [
    ("wrong type", edited("orderUpdateId", "1"), False, 'order: orderUpdateId: must be an integer, not "1"'),
    ("bool for int", edited("headerId", True), False, "order: headerId: must be an integer, not true"),
    ("negative", edited("nodes.1.sequenceId", -2), False, "order: nodes[1].sequenceId: must be ≥ 0, not -2"),
    (
        "over uint32",
        edited("orderUpdateId", 2**32),
        True,
        "order: orderUpdateId: must be ≤ 4294967295, not 4294967296",
    ),
    ("negative header", edited("headerId", -1), True, "order: headerId: must be ≥ 0, not -1"),
    (
        "bad bool",
        edited("nodes.1.released", "yes"),
        False,
        'order: nodes[1].released: must be a boolean, not "yes"',
    ),
    (
        "missing",
        edited("nodes.0.actions", delete=True),
        False,
        "order: nodes[0].actions: missing; must be an array",
    ),
    ("missing top", edited("edges", delete=True), False, "order: edges: missing; must be an array"),
    (
        "enum",
        edited("nodes.0.actions.0.blockingType", "MAYBE"),
        False,
        'order: nodes[0].actions[0].blockingType: must be one of NONE, SOFT, HARD, not "MAYBE"',
    ),
    (
        "null param",
        edited("nodes.0.actions.0.actionParameters", [{"key": "k", "value": None}]),
        False,
        "order: nodes[0].actions[0].actionParameters[0].value: must be an array, a boolean, a number, "
        "a string or an object, not null",
    ),
    (
        "timestamp",
        edited("timestamp", "yesterday"),
        False,
        'order: timestamp: must be an RFC 3339 date-time, not "yesterday"',
    ),
    (
        "impossible date",
        edited("timestamp", "2023-02-30T12:00:00Z"),
        False,
        'order: timestamp: must be an RFC 3339 date-time, not "2023-02-30T12:00:00Z"',
    ),
    ("empty id", edited("orderId", ""), True, 'order: orderId: must have 1 or more characters, not ""'),
    (
        "control id",
        edited("nodes.2.nodeId", "UC\x1b[2J"),
        True,
        'order: nodes[2].nodeId: must be printable text, not "UC\\u001b[2J"',
    ),
    (
        "long id",
        edited("orderId", "x" * 5000),
        True,
        'order: orderId: must have 200 or fewer characters, not 5000: "' + "x" * 38 + "…",
    ),
    (
        "version",
        edited("version", "3.0.0"),
        True,
        'order: version: must match ^2\\.[0-9]+\\.[0-9]+$, not "3.0.0"',
    ),
    (
        "version newline",
        edited("version", "2.1.0\n"),
        True,
        'order: version: must be printable text, not "2.1.0\\n"',
    ),
    ("no nodes", edited("nodes", []), True, "order: nodes: empty"),
    ("edge count", edited("edges", built_order()["edges"][:2]), True, "order: edges: 2 for 4 nodes"),
    ("gap", edited("nodes.2.sequenceId", 5), True, "order: nodes[2].sequenceId: 5, expected 4"),
    (
        "not a prefix",
        edited("nodes.3.released", True),
        True,
        "order: nodes[3].released: true after unreleased edges[1]",
    ),
    (
        "edge into horizon",
        edited("edges.1.released", True),
        True,
        "order: edges[1].released: true, but its end node nodes[2] is not released",
    ),
    (
        "empty base",
        edited("nodes.0.released", False),
        True,
        "order: nodes[0].released: false; the first node must be released",
    ),
    (
        "not joining",
        edited("edges.1.startNodeId", "Canal"),
        True,
        'order: edges[1].startNodeId: "Canal", but the node before it is "UC"',
    ),
    (
        "not joining end",
        edited("edges.2.endNodeId", "Canal"),
        True,
        'order: edges[2].endNodeId: "Canal", but the node after it is "Library"',
    ),
    (
        "same action id",
        edited("nodes.3.actions.0.actionId", "job-7/waitForTrigger@0"),
        True,
        'order: nodes[3].actions[0].actionId: "job-7/waitForTrigger@0" is already the id of '
        "nodes[0].actions[0]",
    ),
    (
        "unknown node",
        renamed_node(3, "Nowhere"),
        True,
        'order: nodes[3].nodeId: "Nowhere" is not a junction of the map',
    ),
    (
        "no hallway",
        renamed_node(2, "Richcraft"),
        True,
        'order: edges[1]: no hallway of the map joins "UC" and "Richcraft"',
    ),
]


@pytest.mark.parametrize(
    ("message", "schema_valid", "expected"), [h[1:] for h in HOSTILE], ids=[h[0] for h in HOSTILE]
)
def test_a_bad_order_is_one_line_naming_the_field(message: Any, schema_valid: bool, expected: str) -> None:
    assert validator("order").is_valid(message) is schema_valid  # which rules are the schema's own
    line = refusal(lambda p: parse_order(p, carleton()), json.dumps(message).encode())
    assert line.startswith(expected)
    assert len(line) < 200  # long values are cut short


@pytest.mark.parametrize(
    ("payload", "expected"),
    [
        (b"not json", "order: not valid JSON (Expecting value at line 1 column 1)"),
        (b"", "order: not valid JSON"),
        (b"\xff{}", "order: not UTF-8 (byte 0: invalid start byte)"),
        (b"[1, 2]", "order: must be an object, not [1, 2]"),
        (b'"order"', 'order: must be an object, not "order"'),
        (b"[" * 100_000, "order: not valid JSON"),
        (
            json.dumps(built_order()).replace('"length": 101.3', '"length": NaN').encode(),
            "order: a number that is not finite (NaN, or too large for a float)",
        ),
        (
            json.dumps(built_order()).replace('"length": 101.3', '"length": -1e400').encode(),
            "order: a number that is not finite",
        ),
        (
            json.dumps(built_order()).replace('"job-7"', '"\\ud800"').encode(),
            'order: text that is not UTF-8 (a lone surrogate, "\\ud800")',
        ),
        (  # in a field the robot drops, too: what it takes it can store and send on
            json.dumps(built_order(extra=["\udc00"])).encode(),
            "order: text that is not UTF-8",
        ),
    ],
)
def test_a_payload_that_is_not_an_order_is_one_line(payload: bytes, expected: str) -> None:
    assert refusal(parse_order, payload).startswith(expected)


def test_json_nested_as_deep_as_python_reads_is_one_line() -> None:
    """json.loads reads it, but encoding or checking it, further down the stack, would exhaust Python's."""
    depth = 2000
    while True:
        payload = json.dumps(built_order(headerId=0)).replace(
            '"headerId": 0', '"headerId": ' + "[" * depth + "]" * depth
        )
        try:
            json.loads(payload)
            break
        except RecursionError:
            depth -= 10
    assert refusal(parse_order, payload.encode()).startswith("order: ")


def test_an_oversized_payload_is_refused_before_it_is_read() -> None:
    huge = b"{" + b" " * MAX_PAYLOAD_BYTES + b"}"  # not even JSON: the size is what is checked
    line = refusal(parse_order, huge)
    assert line == f"order: payload of {len(huge)} bytes is over the 262144-byte limit"
    assert "over the 262144-byte limit" in refusal(parse_instant_actions, huge)


def test_the_map_is_checked_only_when_given() -> None:
    message = renamed_node(3, "Nowhere")
    assert parse_order(json.dumps(message).encode()).nodes[3].node_id == "Nowhere"


def test_unknown_fields_are_allowed_and_dropped() -> None:
    message = built_order(zoneSetId="z1", extra={"anything": [None]})
    message["edges"][0]["trajectory"] = {
        "degree": 1,
        "knotVector": [0, 1],
        "controlPoints": [{"x": 0, "y": 0}],
    }
    message["nodes"][0]["nodePosition"] = {"x": 1.0, "y": 2.0, "mapId": "carleton"}
    assert_valid("order", message)
    assert parse_order(encode(message)).order_id == "job-7"
    message["edges"][0]["trajectory"]["knotVector"] = [0, 2]  # the schema's range, nested deep
    assert not validator("order").is_valid(message)
    assert (
        refusal(parse_order, encode(message))
        == "order: edges[0].trajectory.knotVector[1]: must be ≤ 1, not 2"
    )


def test_a_refused_order_becomes_the_states_validation_error() -> None:
    with pytest.raises(MessageError) as caught:
        parse_order(b"{}")
    error = validation_error(caught.value)
    assert error.to_json() == {
        "errorType": "validationError",
        "errorLevel": "WARNING",
        "errorDescription": "order: headerId: missing; must be an integer",
    }


# -- instant actions ----------------------------------------------------------------------------------


def instant_actions(*actions: dict[str, Any]) -> dict[str, Any]:
    return {**Headers("mb-1").next("instantActions", NOW), "actions": list(actions)}


def test_instant_actions_parse_and_an_unknown_type_is_reported_not_obeyed() -> None:
    message = instant_actions(
        *(
            {"actionType": str(kind), "actionId": f"a{i}", "blockingType": "HARD"}
            for i, kind in enumerate(InstantActionType)
        ),
        {
            "actionType": "pick",
            "actionId": "p1",
            "blockingType": "SOFT",
            "actionParameters": [{"key": "lhd", "value": "LHD1"}],
        },
    )
    assert_valid("instantActions", message)
    actions = parse_instant_actions(encode(message))
    assert [a.kind for a in actions] == [*InstantActionType, None]
    assert [a.action_id for a in actions] == ["a0", "a1", "a2", "a3", "a4", "p1"]
    assert actions[5].parameters == (("lhd", "LHD1"),)
    error = actions[5].unsupported_error()
    assert error.error_type == "instantActionError" and ("actionId", "p1") in error.references
    assert "not supported" in error.description and "cancelOrder" in error.description
    assert parse_instant_actions(encode(instant_actions())) == []


@pytest.mark.parametrize(
    ("message", "expected"),
    [
        ({"headerId": 0}, "instantActions: timestamp: missing"),
        (
            instant_actions({"actionType": "cancelOrder", "actionId": "a", "blockingType": "hard"}),
            'actions[0].blockingType: must be one of NONE, SOFT, HARD, not "hard"',
        ),
        (
            instant_actions({"actionType": 7, "actionId": "a", "blockingType": "NONE"}),
            "actions[0].actionType: must be a string, not 7",
        ),
        (
            instant_actions(
                {"actionType": "stateRequest", "actionId": "a", "blockingType": "NONE"},
                {"actionType": "stateRequest", "actionId": "a", "blockingType": "NONE"},
            ),
            'actions[1].actionId: "a" is already the id of actions[0]',
        ),
        ({**instant_actions(), "actions": {"actionType": "cancelOrder"}}, "actions: must be an array, not {"),
    ],
)
def test_bad_instant_actions_are_one_line(message: dict[str, Any], expected: str) -> None:
    line = refusal(parse_instant_actions, json.dumps(message).encode())
    assert line.startswith("instantActions: ") and expected in line


# -- what the robot sends -----------------------------------------------------------------------------


def robot_state(tracker: OrderTracker, headers: Headers, **changes: Any) -> dict[str, Any]:
    arguments: dict[str, Any] = {
        "headers": headers,
        "now": NOW,
        "battery_charge": 87.5,
        "charging": False,
        "driving": False,
        "paused": False,
        "errors": [],
        "action_states": [],
    }
    return state_message(tracker, **(arguments | changes))


def test_an_idle_robots_state_validates() -> None:
    state = robot_state(OrderTracker(), Headers("mb-1"))
    assert_valid("state", state)
    assert (state["orderId"], state["orderUpdateId"], state["lastNodeId"]) == ("", 0, "")
    assert state["nodeStates"] == [] and state["edgeStates"] == []
    assert state["batteryState"] == {"batteryCharge": 87.5, "charging": False}
    assert state["safetyState"] == {"eStop": "NONE", "fieldViolation": False}
    assert state["operatingMode"] == "AUTOMATIC" and "distanceSinceLastNode" not in state


def test_a_driving_robots_state_lists_what_is_left_and_validates() -> None:
    tracker = OrderTracker("Steacie")
    tracker.receive(parse_order(encode(built_order())))
    headers = Headers("mb-1")
    state = robot_state(
        tracker,
        headers,
        driving=True,
        distance_since_last_node=12.3456,
        errors=[StateError("lowBattery", "battery at 19 %")],
        action_states=[
            ActionState("job-7/waitForTrigger@0", ActionStatus.FINISHED, "waitForTrigger"),
            ActionState("job-7/waitForTrigger@6", ActionStatus.WAITING),
        ],
    )
    assert_valid("state", state)
    assert (state["orderId"], state["lastNodeId"], state["lastNodeSequenceId"]) == ("job-7", "Steacie", 0)
    assert [(n["nodeId"], n["sequenceId"], n["released"]) for n in state["nodeStates"]] == [
        ("UC", 2, True),
        ("Azrieli/Tory", 4, False),
        ("Library", 6, False),
    ]
    assert [(e["edgeId"], e["released"]) for e in state["edgeStates"]] == [
        ("Steacie->UC", True),
        ("UC->Azrieli/Tory", False),
        ("Azrieli/Tory->Library", False),
    ]
    assert state["distanceSinceLastNode"] == 12.346 and state["headerId"] == 0
    assert robot_state(tracker, headers)["headerId"] == 1


def test_what_a_parsed_state_says_about_an_order() -> None:
    # What the dispatcher asks of a robot's state: only errors naming the order count for it.
    errors = [
        StateError("orderError", "no such node", references=(("orderId", "request-1-1"),)),
        StateError("orderUpdateError", "older update", references=(("orderId", "request-2-1"),)),
        StateError("runFailed", "blocked at Loeb", references=(("orderId", "request-3-1"),)),
        StateError("orderError", "not this one", references=(("orderId", "other"),)),
    ]
    report = parse_state(encode(robot_state(OrderTracker(), Headers("mb-1"), errors=errors)))
    assert report.order_refused("request-1-1") == "no such node"
    assert report.order_refused("request-2-1") == "older update"  # an update refused counts
    assert (
        report.update_refused("request-1-1") is None
        and report.update_refused("request-2-1") == "older update"
    )
    assert report.order_refused("request-3-1") is None
    assert report.run_failed("request-3-1") == "blocked at Loeb" and report.run_failed("request-1-1") is None
    assert report.holds_no_order and not report.acting  # idle, as after a restart
    waiting = robot_state(
        OrderTracker(),
        Headers("mb-1"),
        action_states=[ActionState("a/waitForTrigger@0", ActionStatus.WAITING, "waitForTrigger")],
    )
    report = parse_state(encode(waiting))
    assert report.acting and not report.holds_no_order


@pytest.mark.parametrize(
    "changes",
    [{"battery_charge": 101.0}, {"battery_charge": float("nan")}, {"distance_since_last_node": -1.0}],
)
def test_a_state_out_of_range_is_a_bug_not_a_message(changes: dict[str, Any]) -> None:
    with pytest.raises(ValueError):
        robot_state(OrderTracker(), Headers("mb-1"), **changes)


@pytest.mark.parametrize("state", list(ConnectionState))
def test_connection_messages_validate(state: ConnectionState) -> None:
    message = connection_message(state, Headers("mb-1"), NOW)
    assert_valid("connection", message)
    assert message["connectionState"] == str(state)


def test_the_factsheet_validates_and_describes_a_create_2() -> None:
    factsheet = factsheet_message(Headers("mb-1"), NOW)
    assert_valid("factsheet", factsheet)
    physical = factsheet["physicalParameters"]
    assert physical["speedMax"] == 0.5 and physical["width"] == physical["length"] == 0.34
    assert factsheet["typeSpecification"]["agvKinematic"] == "DIFF"
    points = factsheet["agvGeometry"]["envelopes2d"][0]["polygonPoints"]
    assert len(points) >= 8 and min(math.hypot(p["x"], p["y"]) for p in points) > 0.17  # around the disc
    actions = {a["actionType"]: a["actionScopes"] for a in factsheet["protocolFeatures"]["agvActions"]}
    assert actions == {
        "waitForTrigger": ["NODE"],
        "startCharging": ["NODE"],
        **{str(kind): ["INSTANT"] for kind in InstantActionType},
    }
    assert factsheet["protocolLimits"]["maxStringLens"]["msgLen"] == MAX_PAYLOAD_BYTES
