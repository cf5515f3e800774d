"""Where the dashboard's messages come from, and where its commands go.

A source runs on threads of its own (paho's network loop, a simulated service's loop) and never on
the app's: it drops what it receives into an ``Inbox`` and the app drains that when woken. Sending a
command never waits on the network either: paho queues the publish.
"""

from __future__ import annotations

import itertools
import json
import logging
import os
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any, Protocol

from paho.mqtt import client as mqtt
from paho.mqtt.enums import CallbackAPIVersion, MQTTProtocolVersion
from paho.mqtt.properties import Properties
from paho.mqtt.reasoncodes import ReasonCode

from mailbot.config import robot_id_problem
from mailbot.fleet import vda5050
from mailbot.service.credentials import BrokerAccess
from mailbot.service.schema import TOPIC_ROOT
from tui.model import TOPICS, Incoming

log = logging.getLogger("mailbot.dash")

#: Largest payload the dashboard reads; a robot's are a few hundred bytes.
MAX_PAYLOAD_BYTES = 64 * 1024


class Inbox:
    """Messages from the source's threads to the app: ``wake`` is called (on the source's thread)
    when the first message arrives at an empty inbox, so a burst costs the app one wake-up."""

    def __init__(self, wake: Callable[[], None] = lambda: None) -> None:
        self._items: deque[Incoming] = deque()
        self._lock = threading.Lock()
        self.wake = wake

    def put(self, message: Incoming) -> None:
        with self._lock:
            was_empty = not self._items
            self._items.append(message)
        if was_empty:
            self.wake()

    @property
    def waiting(self) -> bool:
        with self._lock:
            return bool(self._items)

    def drain(self) -> list[Incoming]:
        with self._lock:
            items = list(self._items)
            self._items.clear()
        return items


class Source(Protocol):
    """What the app needs of a source."""

    @property
    def description(self) -> str:
        """What the dashboard is attached to, for its top line."""
        ...

    def start(self, inbox: Inbox) -> None: ...

    def send(self, robot: str, command: dict[str, Any]) -> str:
        """Send ``command`` (without its ``id``) to ``robot``; the request id it was given."""
        ...

    def close(self) -> None: ...


def request_ids(prefix: str) -> Callable[[], str]:
    """Unique request ids for this dashboard: its user, process and a count."""
    counter = itertools.count(1)
    return lambda: f"{prefix}-{next(counter)}"


#: A robot's online state is VDA 5050's ``connection`` topic, the one that carries its last will
#: (docs/mqtt.md); its other topics are the service's own.
CONNECTION_TOPIC = f"{vda5050.INTERFACE}/{vda5050.MAJOR}/{vda5050.MANUFACTURER}/+/connection"


def _robot_and_topic(topic: str) -> tuple[str, str] | None:
    parts = topic.split("/")
    if (
        len(parts) == 4
        and "/".join(parts[:2]) == TOPIC_ROOT
        and parts[3] in TOPICS
        and parts[3] != "connection"
    ):
        return parts[2], parts[3]
    vda = (vda5050.INTERFACE, vda5050.MAJOR, vda5050.MANUFACTURER)
    if len(parts) == 5 and tuple(parts[:3]) == vda and parts[4] == "connection":
        return parts[3], "connection"
    return None


def decode(topic: str, payload: bytes, received: float) -> Incoming | None:
    """A message on ``mailbot/v1/<robot>/<name>``, or a robot's VDA 5050 ``connection``, as
    ``Incoming``; None for anything else."""
    found = _robot_and_topic(topic)
    if found is None:
        return None
    robot, name = found
    if robot_id_problem(robot):  # not a name a robot can have (config.ROBOT_ID)
        return None
    if len(payload) > MAX_PAYLOAD_BYTES:
        return None
    try:
        data = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        return None
    if not isinstance(data, dict):
        return None
    return Incoming(robot, name, data, received)


class MqttSource:
    """Every robot on a broker: ``mailbot/v1/+/<topic>`` for each topic the dashboard reads."""

    def __init__(self, access: BrokerAccess, *, user: str, clock: Callable[[], float] = time.time) -> None:
        self.access = access
        self.description = f"broker {access.address}"
        self._clock = clock
        self._inbox: Inbox | None = None
        self._next_id = request_ids(f"dash-{user}-{os.getpid()}")
        self._online = False
        client = mqtt.Client(
            CallbackAPIVersion.VERSION2,
            # A client id of its own per process: two dashboards must not end each other's session.
            client_id=f"mailbot-dash-{user}-{os.getpid()}",
            protocol=MQTTProtocolVersion.MQTTv5,
        )
        client.suppress_exceptions = True
        client.reconnect_delay_set(1, 5)
        if access.username is not None:
            client.username_pw_set(access.username, access.password)
        if access.tls is not None:
            client.tls_set_context(access.tls)
        client.on_connect = self._on_connect
        client.on_connect_fail = self._on_connect_fail
        client.on_disconnect = self._on_disconnect
        client.on_message = self._on_message
        self._client = client

    def start(self, inbox: Inbox) -> None:
        self._inbox = inbox
        self._link(False, f"connecting to {self.access.describe()}")
        self._client.connect_async(self.access.host, self.access.port, keepalive=10, clean_start=True)
        self._client.loop_start()

    def send(self, robot: str, command: dict[str, Any]) -> str:
        request = self._next_id()
        payload = json.dumps({**command, "id": request}, separators=(",", ":")).encode()
        self._client.publish(f"{TOPIC_ROOT}/{robot}/command", payload, qos=1, retain=False)
        return request

    def close(self) -> None:
        self._client.disconnect()
        self._client.loop_stop()

    def _link(self, online: bool, detail: str) -> None:
        self._online = online
        if self._inbox is not None:
            self._inbox.put(Incoming(None, "link", {"online": online, "detail": detail}, self._clock()))

    def _on_connect(
        self,
        client: mqtt.Client,
        userdata: Any,
        flags: mqtt.ConnectFlags,
        reason_code: ReasonCode,
        properties: Properties | None,
    ) -> None:
        if reason_code.is_failure:
            who = f" as {self.access.username}" if self.access.username else ""
            self._link(False, f"refused{who}: {reason_code}; check [broker] username and password_file")
            return
        client.subscribe(
            [(f"{TOPIC_ROOT}/+/{topic}", 1) for topic in TOPICS if topic != "connection"]
            + [(CONNECTION_TOPIC, 1)]
        )
        self._link(True, f"online: {self.access.describe()}")

    def _on_connect_fail(self, client: mqtt.Client, userdata: Any) -> None:
        self._link(False, f"{self.access.address} unreachable; retrying")

    def _on_disconnect(
        self,
        client: mqtt.Client,
        userdata: Any,
        flags: mqtt.DisconnectFlags,
        reason_code: ReasonCode,
        properties: Properties | None,
    ) -> None:
        self._link(False, f"{self.access.address} lost ({reason_code}); reconnecting")

    def _on_message(self, client: mqtt.Client, userdata: Any, message: mqtt.MQTTMessage) -> None:
        incoming = decode(message.topic, bytes(message.payload), self._clock())
        if incoming is not None and self._inbox is not None:
            self._inbox.put(incoming)
