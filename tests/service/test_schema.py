"""The MQTT topics, the command parser and the payload builders (mailbot/service/schema.py)."""

from __future__ import annotations

import json
import math

import pytest

from mailbot.errors import MailbotError
from mailbot.service.schema import (
    Cancel,
    Deliver,
    Dock,
    Estop,
    Pause,
    Resume,
    SchemaError,
    Topics,
    command_identity,
    event_payload,
    parse_command,
    state_payload,
    telemetry_payload,
    tree_payload,
    tree_status_payload,
)


def test_topics_are_per_robot() -> None:
    topics = Topics("mb-2")
    assert topics.state == "mailbot/v1/mb-2/state"
    assert topics.telemetry == "mailbot/v1/mb-2/telemetry"
    assert topics.command == "mailbot/v1/mb-2/command"
    assert topics.events == "mailbot/v1/mb-2/events"


@pytest.mark.parametrize("robot_id", ["", "a/b", "a+", "#", "a b", "a\tb"])
def test_topics_refuse_bad_robot_ids(robot_id: str) -> None:
    with pytest.raises(MailbotError, match="robot id"):
        Topics(robot_id)


@pytest.mark.parametrize(
    ("payload", "expected"),
    [
        ({"command": "deliver", "to": "B"}, Deliver(to="B")),
        (
            {"command": "deliver", "to": "ML", "from": "UC", "sender": "Ann", "recipient": "Bo", "id": "r7"},
            Deliver(to="ML", from_="UC", sender="Ann", recipient="Bo", request_id="r7"),
        ),
        ({"command": "deliver", "to": "B", "from": None}, Deliver(to="B")),
        ({"command": "cancel"}, Cancel()),
        ({"command": "cancel", "job": 12, "id": "c1"}, Cancel(job=12, request_id="c1")),
        ({"command": "pause"}, Pause()),
        ({"command": "resume", "id": "x"}, Resume(request_id="x")),
        ({"command": "estop"}, Estop(engaged=True)),
        ({"command": "estop", "engaged": False}, Estop(engaged=False)),
        ({"command": "dock"}, Dock()),
        ({"command": "dock", "station": "home"}, Dock(station="home")),
    ],
)
def test_every_command_parses(payload: dict[str, object], expected: object) -> None:
    assert parse_command(json.dumps(payload).encode()) == expected


def test_commands_are_frozen() -> None:
    command = parse_command(b'{"command":"deliver","to":"B"}')
    with pytest.raises(AttributeError):
        command.to = "C"  # type: ignore[misc, union-attr]


@pytest.mark.parametrize(
    ("payload", "message"),
    [
        (b"{", "not valid JSON"),
        (b"", "not valid JSON"),
        (b'{"command": "estop", "engaged": NaN}', "not valid JSON (NaN is not allowed)"),
        (b"\xff\xfe", "not UTF-8"),
        (b"[1, 2]", "must be a JSON object, not [1, 2]"),
        (b'"pause"', 'must be a JSON object, not "pause"'),
        (b"{}", '"command" is required'),
        (
            b'{"command": "fly"}',
            '"command" must be one of deliver, cancel, pause, resume, estop, dock, not "fly"',
        ),
        (b'{"command": 3}', '"command" must be one of'),
        (b'{"command": "deliver", "to": 3}', 'command: "to" must be a non-empty string, not 3'),
        (b'{"command": "deliver", "to": ""}', '"to" must be a non-empty string, not ""'),
        (b'{"command": "deliver"}', '"to" is required'),
        (b'{"command": "deliver", "to": "B", "colour": "red"}', 'unknown key "colour" for deliver'),
        (b'{"command": "pause", "to": "B"}', 'unknown key "to" for pause'),
        (b'{"command": "deliver", "to": "B", "sender": ["x"]}', '"sender" must be a non-empty string'),
        (b'{"command": "pause", "id": 5}', '"id" must be a non-empty string, not 5'),
        (b'{"command": "cancel", "job": "4"}', '"job" must be a positive integer below 2^63, not "4"'),
        (b'{"command": "cancel", "job": true}', '"job" must be a positive integer below 2^63, not true'),
        (b'{"command": "cancel", "job": 1.5}', '"job" must be a positive integer below 2^63, not 1.5'),
        (b'{"command": "cancel", "job": 0}', '"job" must be a positive integer below 2^63, not 0'),
        # SQLite holds no larger integer: this one used to kill the service with an OverflowError.
        (
            b'{"command":"cancel","job":1000000000000000000000000000000}',
            '"job" must be a positive integer below 2^63, not 1000000000000000000000000000000',
        ),
        (b'{"command": "estop", "engaged": 1}', '"engaged" must be true or false, not 1'),
        (b'{"command": "dock", "station": 2}', '"station" must be a non-empty string, not 2'),
        (b'{"command": "deliver", "to": "' + b"x" * 20000 + b'"}', "limit"),
    ],
)
def test_bad_payloads_give_one_line(payload: bytes, message: str) -> None:
    with pytest.raises(SchemaError) as caught:
        parse_command(payload)
    text = str(caught.value)
    assert message in text
    assert text.startswith("command: ")
    assert "\n" not in text
    assert len(text) < 200
    assert isinstance(caught.value, MailbotError)


def test_identity_of_a_bad_payload() -> None:
    assert command_identity(b'{"command": "fly", "id": "q1"}') == ("q1", None)
    assert command_identity(b'{"command": "deliver", "id": "q2", "to": 5}') == ("q2", "deliver")
    assert command_identity(b"{") == (None, None)
    assert command_identity(b'{"id": 4}') == (None, None)
    assert command_identity(b'{"id": "\\u001b[2J"}') == (None, None)  # not echoed: not printable
    assert command_identity(b"[" * 100_000) == (None, None)  # too large, or nested too deeply
    assert command_identity(b'{"id": "q3", "x": ' + b"[" * 5000 + b"]" * 5000 + b"}") == (None, None)


def test_state_payload() -> None:
    payload = state_payload(
        robot="mb",
        t=100.0,
        activity="delivering",
        mode="robot",
        battery_fraction=0.81234,
        docked=False,
        job={"id": 3, "to": "ML", "eta_s": math.nan, "path": ("UC", "ML")},
        queued=2,
    )
    assert b" " not in payload  # compact
    assert json.loads(payload) == {
        "robot": "mb",
        "t": 100.0,
        "activity": "delivering",
        "mode": "robot",
        "battery_fraction": 0.812,
        "charging": "unknown",
        "docked": False,
        "job": {"id": 3, "to": "ML", "eta_s": None, "path": ["UC", "ML"]},
        "queued": 2,
        "faults": [],
    }
    idle = json.loads(
        state_payload(
            robot="mb",
            t=1,
            activity="idle",
            mode="sim",
            battery_fraction=None,
            docked=True,
            job=None,
            queued=0,
        )
    )
    assert idle["job"] is None
    assert idle["battery_fraction"] is None


def test_state_payload_refuses_an_unknown_activity() -> None:
    with pytest.raises(ValueError, match="activity"):
        state_payload(
            robot="mb",
            t=1,
            activity="dancing",
            mode="sim",
            battery_fraction=1,
            docked=True,
            job=None,
            queued=0,
        )


def test_telemetry_payload() -> None:
    data = json.loads(
        telemetry_payload(
            t=5.0004,
            x_m=1.23456,
            y_m=-2.0,
            heading_rad=math.pi,
            speed_mps=0.3999,
            wall_m=math.inf,
            hallway=("UC", "ML"),
            leg=1,
        )
    )
    assert data == {
        "t": 5.0,
        "x_m": 1.235,
        "y_m": -2.0,
        "heading_rad": 3.1416,
        "speed_mps": 0.4,
        "wall_m": None,
        "wall_angle_rad": None,
        "ir_m": [None, None],
        "beacons": {},
        "battery_v": None,
        "battery_a": None,
        "hallway": ["UC", "ML"],
        "leg": 1,
    }
    data = json.loads(
        telemetry_payload(
            t=1, x_m=math.nan, y_m=0, heading_rad=0, speed_mps=0, wall_m=None, hallway=None, leg=None
        )
    )
    assert data["x_m"] is None
    assert data["hallway"] is None
    assert data["leg"] is None


def test_telemetry_carries_what_perception_sees() -> None:
    data = json.loads(
        telemetry_payload(
            t=1,
            x_m=0,
            y_m=0,
            heading_rad=0,
            speed_mps=0,
            wall_m=0.15049,
            wall_angle_rad=-0.031234,
            ir_m=(0.1512, None),
            beacons={"B2": -71.26, "B1": -80.04},
            battery_v=15.234,
            battery_a=-0.8126,
            hallway=None,
            leg=None,
        )
    )
    assert data["wall_m"] == 0.15
    assert data["wall_angle_rad"] == -0.0312
    assert data["ir_m"] == [0.151, None]
    assert list(data["beacons"].items()) == [("B1", -80.0), ("B2", -71.3)]  # sorted, 0.1 dB
    assert (data["battery_v"], data["battery_a"]) == (15.23, -0.813)


def test_state_carries_charging_and_the_active_faults() -> None:
    fault = {"fault": "cliff", "what": "a cliff sensor sees a drop", "do": "move it back"}
    data = json.loads(
        state_payload(
            robot="mb",
            t=1,
            activity="idle",
            mode="passive",
            battery_fraction=0.5,
            charging="trickle_charging",
            docked=True,
            job=None,
            queued=0,
            faults=[fault],
        )
    )
    assert data["charging"] == "trickle_charging"
    assert data["faults"] == [fault]


def test_tree_payloads() -> None:
    nodes = [(0, "selector", "Root"), (1, "behaviour", "A"), (1, "behaviour", "B")]
    assert json.loads(tree_payload(2.0, nodes, sim_t=1.5)) == {
        "t": 2.0,
        "sim_t": 1.5,
        "nodes": [[0, "selector", "Root"], [1, "behaviour", "A"], [1, "behaviour", "B"]],
    }
    assert json.loads(tree_status_payload(2.0, "RFR", "B")) == {"t": 2.0, "status": "RFR", "tip": "B"}


@pytest.mark.parametrize("kind", ["accepted", "rejected", "job", "junction", "fault"])
def test_event_payload(kind: str) -> None:
    data = json.loads(event_payload(7.5, kind, {"reason": "x", "value": -math.inf, "n": 1}))
    assert data == {"t": 7.5, "kind": kind, "detail": {"reason": "x", "value": None, "n": 1}}


def test_payloads_are_strict_json() -> None:
    payload = event_payload(math.nan, "fault", {"nested": [math.nan, {"a": math.inf}]})
    assert json.loads(payload, parse_constant=lambda name: pytest.fail(f"{name} in {payload!r}")) == {
        "t": None,
        "kind": "fault",
        "detail": {"nested": [None, {"a": None}]},
    }


@pytest.mark.parametrize(
    "payload",
    [
        b"[" * 5000 + b"]" * 5000,  # used to raise RecursionError in the parser: no rejected event
        b'{"command":"deliver","to":' + b"[" * 3000 + b"]" * 3000 + b"}",
        b'{"command":"deliver","to":"\\ud800"}',  # a lone surrogate: SQLite cannot store it
        b'{"command":"deliver","to":"Canal\\u001b[2J"}',  # a terminal escape, bound for the logs
        b'{"command":"deliver","to":"' + b"x" * 500 + b'"}',
        b'{"command":"cancel","job":' + b"9" * 5000 + b"}",
    ],
)
def test_hostile_payloads_are_refused_in_one_line(payload: bytes) -> None:
    with pytest.raises(SchemaError) as caught:
        parse_command(payload)
    assert len(caught.value.lines) == 1 and len(caught.value.lines[0]) < 300
