"""Where the dashboard's messages come from (tui/sources.py): ``decode`` reads only the documented
topics and payloads, the ``Inbox`` hands messages from a source's threads to the app, and
``MqttSource`` against a real Mosquitto (tests/service/broker.py) follows the link going and coming."""

from __future__ import annotations

import json
import threading
from collections.abc import Callable

import paho.mqtt.client as mqtt
import pytest
from paho.mqtt.enums import CallbackAPIVersion, MQTTProtocolVersion
from paho.mqtt.subscribeoptions import SubscribeOptions

from mailbot.service.credentials import BrokerAccess
from tests.polling import wait_until
from tests.service.broker import Mosquitto
from tui.model import Incoming
from tui.sources import MAX_PAYLOAD_BYTES, Inbox, MqttSource, decode, request_ids

STATE = {"robot": "robot-1", "t": 1718000000.5, "activity": "idle", "job": None, "faults": []}


# -- decode -----------------------------------------------------------------------------------------


def test_decode_reads_a_robots_state() -> None:
    message = decode("mailbot/v1/robot-1/state", json.dumps(STATE).encode(), 12.5)
    assert message == Incoming("robot-1", "state", STATE, 12.5)


@pytest.mark.parametrize("name", ["state", "telemetry", "events", "tree", "tree_status"])
def test_decode_reads_every_topic_the_robots_publish(name: str) -> None:
    message = decode(f"mailbot/v1/mb-2/{name}", b'{"t": 1}', 0.0)
    assert message == Incoming("mb-2", name, {"t": 1}, 0.0)


def test_a_robots_online_state_is_its_vda5050_connection() -> None:
    """The topic that carries the robot's last will (docs/mqtt.md); the service's own is gone."""
    payload = b'{"serialNumber": "mb-2", "connectionState": "CONNECTIONBROKEN"}'
    message = decode("uagv/v2/mailbot/mb-2/connection", payload, 0.0)
    assert message == Incoming("mb-2", "connection", json.loads(payload), 0.0)
    assert decode("mailbot/v1/mb-2/connection", payload, 0.0) is None
    assert decode("uagv/v2/mailbot/mb-2/state", payload, 0.0) is None  # the dispatcher's, not ours
    assert decode("uagv/v2/other/mb-2/connection", payload, 0.0) is None


@pytest.mark.parametrize(
    "topic",
    [
        "mailbot/v2/robot-1/state",
        "other/v1/robot-1/state",
        "Mailbot/v1/robot-1/state",
        "mailbot/v1/robot-1/state/extra",
        "mailbot/v1/state",
        "mailbot/v1/robot-1",
        "/mailbot/v1/robot-1/state",
        "mailbot/v1/robot-1/command",  # the dashboard's own commands are not news
        "mailbot/v1/robot-1/status",
        "mailbot/v1/robot-1/",
        "",
    ],
)
def test_decode_ignores_other_topics(topic: str) -> None:
    assert decode(topic, json.dumps(STATE).encode(), 0.0) is None


def test_decode_ignores_an_empty_robot_id() -> None:
    assert decode("mailbot/v1//state", json.dumps(STATE).encode(), 0.0) is None


@pytest.mark.parametrize(
    "payload",
    [
        pytest.param(b'\xff{"activity": "idle"}', id="not-utf8"),
        pytest.param(b'{"activity": "idle"', id="invalid-json"),
        pytest.param(b"", id="empty"),
        pytest.param(b'["activity", "idle"]', id="array"),
        pytest.param(b'"idle"', id="string"),
        pytest.param(b"3", id="number"),
        pytest.param(b"null", id="null"),
        pytest.param(b"[" * 60000, id="nested-within-the-size-limit"),
        pytest.param(b'{"a":' * 10000 + b"1" + b"}" * 10000, id="nested-objects"),
        pytest.param(b"[" * 100000, id="nested-past-the-size-limit"),
    ],
)
def test_decode_drops_payloads_that_are_not_a_json_object(payload: bytes) -> None:
    assert decode("mailbot/v1/robot-1/state", payload, 0.0) is None


def _object_of(size: int) -> bytes:
    payload = json.dumps({"activity": "idle", "pad": ""}).encode()
    payload = json.dumps({"activity": "idle", "pad": "x" * (size - len(payload))}).encode()
    assert len(payload) == size
    return payload


def test_decode_takes_a_payload_of_exactly_the_limit_and_drops_one_byte_more() -> None:
    at_limit = decode("mailbot/v1/robot-1/state", _object_of(MAX_PAYLOAD_BYTES), 0.0)
    assert at_limit is not None and at_limit.payload["activity"] == "idle"
    assert decode("mailbot/v1/robot-1/state", _object_of(MAX_PAYLOAD_BYTES + 1), 0.0) is None


# -- Inbox ------------------------------------------------------------------------------------------


def _message(i: int, robot: str = "robot-1") -> Incoming:
    return Incoming(robot, "telemetry", {"i": i}, float(i))


def test_inbox_wakes_once_per_burst() -> None:
    wakes: list[int] = []
    inbox = Inbox(lambda: wakes.append(1))
    for i in range(3):
        inbox.put(_message(i))
    assert len(wakes) == 1  # only the put that found it empty
    assert [m.payload["i"] for m in inbox.drain()] == [0, 1, 2]
    inbox.put(_message(3))
    inbox.put(_message(4))
    assert len(wakes) == 2
    assert [m.payload["i"] for m in inbox.drain()] == [3, 4]


def test_inbox_drain_empties_it() -> None:
    inbox = Inbox()
    assert inbox.drain() == []
    inbox.put(_message(1))
    assert inbox.drain() == [_message(1)]
    assert inbox.drain() == []


def test_inbox_from_four_threads_drains_every_message_exactly_once() -> None:
    inbox = Inbox()
    drained: list[Incoming] = []
    done = threading.Event()

    def drainer() -> None:
        while not done.is_set():
            drained.extend(inbox.drain())
        drained.extend(inbox.drain())

    def putter(robot: str) -> None:
        for i in range(1000):
            inbox.put(_message(i, robot))

    reader = threading.Thread(target=drainer)
    reader.start()
    writers = [threading.Thread(target=putter, args=(f"mb-{n}",)) for n in range(4)]
    for writer in writers:
        writer.start()
    for writer in writers:
        writer.join(5)
    done.set()
    reader.join(5)
    assert not reader.is_alive()
    assert len(drained) == 4000
    for n in range(4):
        # Each thread's messages, once each, in the order it put them.
        assert [m.payload["i"] for m in drained if m.robot == f"mb-{n}"] == list(range(1000))


def test_request_ids_count_up_from_one_per_prefix() -> None:
    ids = request_ids("x")
    others = request_ids("y")
    assert [ids(), ids(), ids()] == ["x-1", "x-2", "x-3"]
    assert others() == "y-1"
    assert ids() == "x-4"


# -- MqttSource against a real broker ---------------------------------------------------------------


class Collected:
    """Everything the source put in its inbox, drained as it comes."""

    def __init__(self) -> None:
        self.inbox = Inbox()
        self.messages: list[Incoming] = []

    def drain(self) -> list[Incoming]:
        self.messages.extend(self.inbox.drain())
        return self.messages

    def after(self, count: int, predicate: Callable[[Incoming], bool]) -> Incoming | None:
        return next((m for m in self.drain()[count:] if predicate(m)), None)


def _link(online: bool) -> Callable[[Incoming], bool]:
    return lambda m: m.robot is None and m.topic == "link" and m.payload["online"] is online


def _robot_state(m: Incoming) -> bool:
    return m.robot == "robot-1" and m.topic == "state"


@pytest.mark.slow
def test_mqtt_source_reads_robots_sends_commands_and_follows_the_link(broker: Mosquitto) -> None:
    commands: list[mqtt.MQTTMessage] = []
    subscribed = threading.Event()
    robot = mqtt.Client(CallbackAPIVersion.VERSION2, client_id="robot-1", protocol=MQTTProtocolVersion.MQTTv5)
    robot.on_message = lambda client, userdata, message: commands.append(message)
    robot.on_subscribe = lambda *args: subscribed.set()
    robot.connect(broker.host, broker.port)
    robot.loop_start()
    # Retain as published: the flag the command was published with, not the broker's "is a replay".
    robot.subscribe("mailbot/v1/robot-1/command", options=SubscribeOptions(qos=1, retainAsPublished=True))
    assert subscribed.wait(5), "the robot's client did not subscribe"

    collected = Collected()
    source = MqttSource(BrokerAccess(broker.host, broker.port), user="tester", clock=lambda: 42.0)
    assert source.description == f"broker {broker.host}:{broker.port}"
    try:
        source.start(collected.inbox)
        online = wait_until(lambda: collected.after(0, _link(True)), 10, "the link online")
        assert online.received == 42.0

        robot.publish("mailbot/v1/robot-1/state", json.dumps(STATE), qos=1, retain=True).wait_for_publish(5)
        heard = wait_until(lambda: collected.after(0, _robot_state), 5, "robot-1's state")
        assert heard == Incoming("robot-1", "state", STATE, 42.0)

        request = source.send("robot-1", {"command": "pause"})
        wait_until(lambda: commands, 5, "the command at the robot")
        [command] = commands
        assert command.topic == "mailbot/v1/robot-1/command"
        assert json.loads(command.payload) == {"command": "pause", "id": request}
        assert command.qos == 1
        assert command.retain is False
        assert request != source.send("robot-1", {"command": "resume"})  # every request its own id

        seen = len(collected.drain())
        broker.stop()
        offline = wait_until(lambda: collected.after(seen, _link(False)), 10, "the link offline")
        assert "lost" in offline.payload["detail"]  # at once, not at the first failed retry
        seen = len(collected.drain())
        broker.start()
        wait_until(lambda: collected.after(seen, _link(True)), 10, "the link online again")
        # Subscribed afresh: the retained state comes again.
        wait_until(lambda: collected.after(seen, _robot_state), 5, "robot-1's state after reconnecting")
    finally:
        source.close()
        robot.loop_stop()
        robot.disconnect()
