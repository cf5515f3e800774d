"""The broker link against a real Mosquitto (tests/service/broker.py): retained connection and
state, commands in, rejections out, the last will, the persistent session and reconnection."""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import paho.mqtt.client as mqtt
import pytest
from paho.mqtt.enums import CallbackAPIVersion, MQTTProtocolVersion
from paho.mqtt.packettypes import PacketTypes
from paho.mqtt.properties import Properties

from mailbot.fleet import vda5050
from mailbot.service.credentials import BrokerAccess
from mailbot.service.mqtt import MqttLink
from mailbot.service.schema import (
    Cancel,
    Deliver,
    Estop,
    Pause,
    Topics,
    event_payload,
    state_payload,
    telemetry_payload,
    tree_payload,
    tree_status_payload,
)
from tests.fleet.test_vda5050 import assert_valid
from tests.polling import wait_until
from tests.service.broker import Mosquitto, free_port

REPO = Path(__file__).resolve().parents[2]
ROBOT = "mb-test"
TOPICS = Topics(ROBOT)
#: The robot's connection topic: VDA 5050's, which carries the link's one last will.
CONNECTION = vda5050.topic(vda5050.MANUFACTURER, ROBOT, "connection")


@dataclass(frozen=True)
class Received:
    topic: str
    payload: bytes
    retain: bool

    def json(self) -> Any:
        return json.loads(self.payload)


class Watcher:
    """A plain paho client (the dashboard's side): subscribes on every connect, keeps every message."""

    def __init__(
        self, broker: Mosquitto, topics: list[str], *, client_id: str = "", persistent: bool = False
    ):
        self.messages: list[Received] = []
        self._lock = threading.Lock()
        self._subscribed = threading.Event()
        self._topics = topics
        self.client = mqtt.Client(
            CallbackAPIVersion.VERSION2, client_id=client_id, protocol=MQTTProtocolVersion.MQTTv5
        )
        self.client.reconnect_delay_set(1, 2)
        self.client.on_connect = self._on_connect
        self.client.on_subscribe = lambda *args: self._subscribed.set()
        self.client.on_message = self._on_message
        properties = None
        if persistent:
            properties = Properties(PacketTypes.CONNECT)  # type: ignore[no-untyped-call]
            properties.SessionExpiryInterval = 3600
        self.client.connect(broker.host, broker.port, clean_start=not persistent, properties=properties)
        self.client.loop_start()
        assert self._subscribed.wait(5), "watcher did not subscribe"

    def _on_connect(self, client: mqtt.Client, *args: Any) -> None:
        if self._topics:
            client.subscribe([(topic, 1) for topic in self._topics])
        else:
            self._subscribed.set()

    def _on_message(self, client: mqtt.Client, userdata: Any, message: mqtt.MQTTMessage) -> None:
        with self._lock:
            self.messages.append(Received(message.topic, bytes(message.payload), bool(message.retain)))

    def on(self, topic: str) -> list[Received]:
        with self._lock:
            return [m for m in self.messages if m.topic == topic]

    def wait_for(
        self, topic: str, predicate: Callable[[Any], bool] = lambda data: True, timeout_s: float = 5.0
    ) -> Received:
        """The first message on ``topic`` whose JSON satisfies ``predicate``."""
        found: Received = wait_until(
            lambda: next((m for m in self.on(topic) if predicate(m.json())), None),
            timeout_s,
            f"a message on {topic}",
        )
        return found

    def publish(self, topic: str, payload: bytes | str, qos: int = 1) -> None:
        info = self.client.publish(topic, payload, qos=qos)
        info.wait_for_publish(5)
        assert info.is_published()

    def close(self) -> None:
        self.client.disconnect()
        self.client.loop_stop()


Watchers = Callable[..., Watcher]
Links = Callable[..., MqttLink]


@pytest.fixture
def watchers() -> Iterator[Callable[..., Watcher]]:
    made: list[Watcher] = []

    def make(broker: Mosquitto, topics: list[str] | None = None, **kwargs: Any) -> Watcher:
        watcher = Watcher(broker, topics or [], **kwargs)
        made.append(watcher)
        return watcher

    yield make
    for watcher in made:
        watcher.close()


@pytest.fixture
def links() -> Iterator[Callable[..., MqttLink]]:
    """Make started links; all are closed at the end of the test."""
    made: list[MqttLink] = []

    def make(port: int, robot_id: str = ROBOT, **kwargs: Any) -> MqttLink:
        link = MqttLink(robot_id, BrokerAccess("127.0.0.1", port), **kwargs)
        made.append(link)
        link.start()
        return link

    yield make
    for link in made:
        link.close()


def online_link(make: Callable[..., MqttLink], broker: Mosquitto, **kwargs: Any) -> MqttLink:
    link = make(broker.port, **kwargs)
    wait_until(lambda: link.online, 5, "the link to come online")
    return link


def commands_within(link: MqttLink, count: int = 1, timeout_s: float = 5.0) -> list[Any]:
    """Drain the link until ``count`` commands have arrived."""
    got: list[Any] = []

    def enough() -> bool:
        got.extend(link.commands())
        return len(got) >= count

    wait_until(enough, timeout_s, f"{count} command(s)")
    return got


def deliver(request_id: str, to: str = "ML") -> str:
    return json.dumps({"command": "deliver", "to": to, "from": "UC", "id": request_id})


# -- online ---------------------------------------------------------------------------------------


def test_connection_is_retained_online(broker: Mosquitto, links: Links, watchers: Watchers) -> None:
    link = online_link(links, broker)
    assert link.online
    watchers(broker, [CONNECTION]).wait_for(CONNECTION)  # it has reached the broker (live or retained)
    # A dashboard that subscribes afterwards gets the retained message at once.
    message = watchers(broker, [CONNECTION]).wait_for(CONNECTION)
    assert message.retain
    assert message.json()["connectionState"] == "ONLINE"
    assert message.json()["serialNumber"] == ROBOT
    assert_valid("connection", message.json())


def test_state_is_retained(broker: Mosquitto, links: Links, watchers: Watchers) -> None:
    link = online_link(links, broker)
    early = watchers(broker, [TOPICS.state])
    for activity in ("idle", "delivering"):
        link.publish_state(
            state_payload(
                robot=ROBOT,
                t=1.0,
                activity=activity,
                mode="sim",
                battery_fraction=0.9,
                docked=False,
                job=None,
                queued=0,
            )
        )
    early.wait_for(TOPICS.state, lambda state: state["activity"] == "delivering")
    # A dashboard that subscribes later gets the latest one only, retained.
    late = watchers(broker, [TOPICS.state])
    message = late.wait_for(TOPICS.state)
    assert message.retain
    assert message.json()["activity"] == "delivering"
    time.sleep(0.1)
    assert len(late.on(TOPICS.state)) == 1


def test_the_tree_is_retained_and_its_statuses_are_not(
    broker: Mosquitto, links: Links, watchers: Watchers
) -> None:
    link = online_link(links, broker)
    early = watchers(broker, [TOPICS.tree, TOPICS.tree_status])
    link.publish_tree(tree_payload(1.0, [(0, "selector", "Root"), (1, "behaviour", "Idle")]))
    link.publish_tree_status(tree_status_payload(1.1, "RR", "Idle"))
    assert early.wait_for(TOPICS.tree_status).json()["status"] == "RR"
    late = watchers(broker, [TOPICS.tree, TOPICS.tree_status])
    message = late.wait_for(TOPICS.tree)
    assert message.retain and message.json()["nodes"][1] == [1, "behaviour", "Idle"]
    time.sleep(0.1)
    assert late.on(TOPICS.tree_status) == []  # not retained


def test_telemetry_and_events_are_published(broker: Mosquitto, links: Links, watchers: Watchers) -> None:
    link = online_link(links, broker)
    watcher = watchers(broker, [TOPICS.telemetry, TOPICS.events])
    link.publish_telemetry(
        telemetry_payload(
            t=2.0, x_m=1.0, y_m=2.0, heading_rad=0.5, speed_mps=0.3, wall_m=None, hallway=("A", "B"), leg=0
        )
    )
    link.publish_event(event_payload(2.0, "junction", {"junction": "B"}))
    telemetry = watcher.wait_for(TOPICS.telemetry)
    assert not telemetry.retain
    assert telemetry.json()["hallway"] == ["A", "B"]
    assert watcher.wait_for(TOPICS.events).json() == {
        "t": 2.0,
        "kind": "junction",
        "detail": {"junction": "B"},
    }


def test_commands_arrive_in_order(broker: Mosquitto, links: Links, watchers: Watchers) -> None:
    link = online_link(links, broker)
    dispatcher = watchers(broker)
    time.sleep(0.1)  # the link's SUBSCRIBE follows its CONNACK
    dispatcher.publish(TOPICS.command, deliver("d1"))
    dispatcher.publish(TOPICS.command, '{"command": "estop"}')
    dispatcher.publish(TOPICS.command, '{"command": "cancel", "job": 4, "id": "c1"}')
    got = commands_within(link, 3)
    assert got == [
        Deliver(to="ML", from_="UC", request_id="d1"),
        Estop(engaged=True),
        Cancel(job=4, request_id="c1"),
    ]
    assert link.commands() == []


def test_bad_payloads_are_rejected_as_events(
    broker: Mosquitto, links: Links, watchers: Watchers, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.WARNING, logger="mailbot.mqtt")
    link = online_link(links, broker)
    watcher = watchers(broker, [TOPICS.events])
    time.sleep(0.1)
    watcher.publish(TOPICS.command, b"{not json")
    watcher.publish(TOPICS.command, '{"command": "deliver", "to": 3, "id": "r9"}')
    watcher.publish(TOPICS.command, '{"command": "pause"}')  # a good one still gets through
    assert commands_within(link, 1) == [Pause()]
    first = watcher.wait_for(TOPICS.events, lambda e: "not valid JSON" in e["detail"]["reason"])
    assert first.json()["kind"] == "rejected"
    second = watcher.wait_for(TOPICS.events, lambda e: e["detail"].get("id") == "r9")
    assert second.json()["detail"]["reason"] == 'command: "to" must be a non-empty string, not 3'
    assert link.commands() == []
    assert any("rejected" in r.getMessage() and "not 3" in r.getMessage() for r in caplog.records)


def test_a_redelivered_request_id_is_dropped(broker: Mosquitto, links: Links, watchers: Watchers) -> None:
    link = online_link(links, broker)
    dispatcher = watchers(broker)
    time.sleep(0.1)
    dispatcher.publish(TOPICS.command, deliver("same"))
    dispatcher.publish(TOPICS.command, deliver("same"))
    dispatcher.publish(TOPICS.command, deliver("other"))
    got = commands_within(link, 2)
    time.sleep(0.2)
    got += link.commands()
    assert [c.request_id for c in got] == ["same", "other"]


def test_a_retained_command_is_not_replayed(broker: Mosquitto, links: Links, watchers: Watchers) -> None:
    dispatcher = watchers(broker)
    dispatcher.client.publish(TOPICS.command, '{"command": "pause"}', qos=1, retain=True).wait_for_publish(5)
    link = online_link(links, broker)
    time.sleep(0.3)
    assert link.commands() == []


def test_close_says_offline(broker: Mosquitto, links: Links, watchers: Watchers) -> None:
    link = online_link(links, broker)
    link.close()
    assert not link.online
    message = watchers(broker, [CONNECTION]).wait_for(CONNECTION)
    assert message.retain
    assert message.json()["connectionState"] == "OFFLINE"
    assert_valid("connection", message.json())


# -- the last will and the persistent session -------------------------------------------------------

CHILD = """
import sys, time
from mailbot.service.credentials import BrokerAccess
from mailbot.service.mqtt import MqttLink
link = MqttLink(sys.argv[1], BrokerAccess("127.0.0.1", int(sys.argv[2])), keepalive_s=2)
link.start()
deadline = time.monotonic() + 10
while not link.online:
    if time.monotonic() > deadline:
        print("not online", flush=True)
        sys.exit(1)
    time.sleep(0.02)
print("online", flush=True)
time.sleep(60)
"""


@pytest.mark.slow
@pytest.mark.parametrize("how", ["killed", "frozen"])
def test_a_dead_link_leaves_its_will_and_its_commands_wait(
    broker: Mosquitto, links: Links, watchers: Watchers, how: str
) -> None:
    """Killed (SIGKILL): the kernel closes the socket and the broker sends the will at once.
    Frozen (SIGSTOP, like a robot gone out of wifi): the broker sends it after keepalive × 1.5."""
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, ROBOT, str(broker.port)],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    try:
        assert child.stdout is not None
        assert child.stdout.readline().strip() == b"online", child.stderr.read() if child.stderr else ""
        watcher = watchers(broker, [CONNECTION])
        watcher.wait_for(CONNECTION, lambda c: c["connectionState"] == "ONLINE")
        time.sleep(0.1)  # the child's SUBSCRIBE is in the session
        silenced = time.monotonic()
        child.send_signal(signal.SIGKILL if how == "killed" else signal.SIGSTOP)
        will = watcher.wait_for(CONNECTION, lambda c: c["connectionState"] == "CONNECTIONBROKEN", timeout_s=9)
        waited = time.monotonic() - silenced
    finally:
        child.kill()
        child.wait(5)
        for stream in (child.stdout, child.stderr):
            if stream is not None:
                stream.close()
    if how == "frozen":
        # Not at once: only when the keepalive runs out (1.5 × 2 s; Mosquitto 2.0 checks it coarsely,
        # so it comes 3–6 s after the last packet).
        assert waited > 1.5, f"will after {waited:.1f} s, keepalive 2 s"
    assert will.json()["serialNumber"] == ROBOT
    assert_valid("connection", will.json())
    late = watchers(broker, [CONNECTION]).wait_for(CONNECTION)
    assert late.retain
    assert late.json()["connectionState"] == "CONNECTIONBROKEN"
    # A command sent while the robot is gone waits in its session for the next link.
    watcher.publish(TOPICS.command, deliver("while-dead"))
    link = online_link(links, broker)
    assert commands_within(link, 1) == [Deliver(to="ML", from_="UC", request_id="while-dead")]
    watcher.wait_for(
        CONNECTION, lambda c: c["connectionState"] == "ONLINE" and c["timestamp"] >= will.json()["timestamp"]
    )


@pytest.mark.parametrize("restart_broker", [False, True], ids=["closed", "closed-and-broker-restarted"])
def test_commands_sent_while_closed_arrive_on_the_next_connect(
    broker: Mosquitto, links: Links, watchers: Watchers, restart_broker: bool
) -> None:
    first = online_link(links, broker)
    first.close()
    dispatcher = watchers(broker)
    dispatcher.publish(TOPICS.command, deliver("queued-1"))
    dispatcher.publish(TOPICS.command, '{"command": "pause", "id": "queued-2"}')
    dispatcher.close()
    if restart_broker:  # the session and its queue survive in the broker's persistence file
        broker.stop()
        broker.start()
    second = online_link(links, broker)
    assert commands_within(second, 2) == [
        Deliver(to="ML", from_="UC", request_id="queued-1"),
        Pause(request_id="queued-2"),
    ]


def test_a_dispatchers_order_sent_while_the_robot_is_away_arrives_when_it_is_back(
    broker: Mosquitto, links: Links, watchers: Watchers
) -> None:
    """Out of wifi, or restarting: the broker keeps the order (QoS 1, the robot's persistent
    session) and the robot takes it on its next connect; its VDA 5050 state, kept meanwhile, is
    published then, retained."""
    first = online_link(links, broker)
    first.close()
    order_topic = vda5050.topic(vda5050.MANUFACTURER, ROBOT, "order")
    dispatcher = watchers(broker)
    dispatcher.publish(order_topic, '{"orderId": "while-away"}')
    dispatcher.close()
    second = links(broker.port)
    second.publish_fleet("state", b'{"orderId": "", "kept": true}')  # kept, and published once online
    wait_until(lambda: second.online, 5, "the link to come online")
    taken: list[tuple[str, bytes]] = []
    wait_until(lambda: taken.extend(second.fleet_messages()) or bool(taken), 5, "the order")
    assert taken == [("order", b'{"orderId": "while-away"}')]
    state_topic = vda5050.topic(vda5050.MANUFACTURER, ROBOT, "state")
    late = watchers(broker, [state_topic]).wait_for(state_topic)
    assert late.retain and late.json() == {"orderId": "", "kept": True}


@pytest.mark.slow
def test_the_link_reconnects_after_the_broker_restarts(
    broker: Mosquitto, links: Links, watchers: Watchers, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="mailbot.mqtt")
    link = online_link(links, broker)
    # A dashboard with a persistent session of its own, so it gets events sent while it is away.
    dashboard = watchers(broker, [TOPICS.events], client_id="dashboard", persistent=True)
    time.sleep(0.1)
    broker.stop()
    wait_until(lambda: not link.online, 5, "the link to notice the broker went away")
    # Publishing while offline neither blocks nor raises.
    started = time.monotonic()
    link.publish_event(event_payload(3.0, "job", {"job": 1, "status": "done"}))
    link.publish_telemetry(
        telemetry_payload(t=3, x_m=0, y_m=0, heading_rad=0, speed_mps=0, wall_m=None, hallway=None, leg=None)
    )
    link.publish_state(
        state_payload(
            robot=ROBOT,
            t=3,
            activity="idle",
            mode="sim",
            battery_fraction=0.5,
            docked=True,
            job=None,
            queued=0,
        )
    )
    assert time.monotonic() - started < 0.1
    assert link.commands() == []
    time.sleep(1.5)  # a retry or two fails while the broker is down
    broker.start()
    wait_until(lambda: link.online, 15, "the link to reconnect by itself")
    # The event held while offline arrives; the state kept while offline is published and retained.
    assert dashboard.wait_for(TOPICS.events, timeout_s=10).json()["detail"] == {"job": 1, "status": "done"}
    state = watchers(broker, [TOPICS.state]).wait_for(TOPICS.state)
    assert state.retain
    assert state.json()["t"] == 3
    # And commands flow again.
    time.sleep(0.1)
    dashboard.publish(TOPICS.command, deliver("after"))
    assert commands_within(link, 1)[0].request_id == "after"
    messages = [r.getMessage() for r in caplog.records if r.name == "mailbot.mqtt"]
    assert sum("offline" in m for m in messages) == 1, messages
    assert sum(m.endswith(" online") for m in messages) == 2, messages


@pytest.mark.slow
def test_without_a_broker_the_link_waits_and_comes_online_by_itself(
    tmp_path: Path, mosquitto_path: str, links: Links, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="mailbot.mqtt")
    port = free_port()
    started = time.monotonic()
    link = links(port)
    assert time.monotonic() - started < 0.5  # start() does not wait for the network
    wait_until(lambda: any("offline" in r.getMessage() for r in caplog.records), 5, "the offline message")
    assert not link.online
    assert link.commands() == []
    link.publish_telemetry(
        telemetry_payload(t=1, x_m=0, y_m=0, heading_rad=0, speed_mps=0, wall_m=None, hallway=None, leg=None)
    )
    link.publish_event(event_payload(1.0, "fault", {"what": "test"}))
    link.publish_state(
        state_payload(
            robot=ROBOT,
            t=1,
            activity="estop",
            mode="sim",
            battery_fraction=0.5,
            docked=False,
            job=None,
            queued=0,
        )
    )
    # paho retries at 3 s (its first wait of 1 s is followed by one of 2 s), then 7 s, 15 s, 25 s…:
    # past the first retry, still one log line.
    time.sleep(max(0.0, 3.5 - (time.monotonic() - started)))
    offline = [r.getMessage() for r in caplog.records if "offline" in r.getMessage()]
    assert offline == [f"broker 127.0.0.1:{port} offline: Connection refused; retrying"]
    server = Mosquitto(tmp_path / "late-broker", mosquitto_path, port=port)
    server.start()
    try:
        wait_until(lambda: link.online, 15, "the link to come online once the broker starts")
        assert any(r.getMessage() == f"broker 127.0.0.1:{port} online" for r in caplog.records)
        watcher = Watcher(server, [TOPICS.state, CONNECTION])
        try:
            assert watcher.wait_for(TOPICS.state).json()["activity"] == "estop"
            assert watcher.wait_for(CONNECTION).json()["connectionState"] == "ONLINE"
        finally:
            watcher.close()
        link.close()
    finally:
        server.stop()


def test_close_without_a_broker_is_quick(links: Links, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO, logger="mailbot.mqtt")
    link = links(free_port())
    wait_until(lambda: any("offline" in r.getMessage() for r in caplog.records), 5, "the offline message")
    started = time.monotonic()
    link.close()  # paho's thread is waiting to retry; close() wakes it rather than waiting it out
    assert time.monotonic() - started < 1.5
    assert not link.online
    link.close()  # a second close is a no-op
    link.publish_event(event_payload(1.0, "fault", {}))  # and publishing after close does not raise
