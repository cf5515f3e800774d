"""The dispatcher's broker link: every robot's VDA 5050 ``state`` and ``connection`` in, orders and
instant actions out, and delivery requests from operators (docs/dispatch.md).

paho's network loop runs in its own thread; what arrives crosses to the dispatcher's loop through a
bounded queue (:meth:`DispatcherLink.received`). The session is persistent (MQTT 5, ``clean_start``
false), so what robots report while the dispatcher restarts waits for it, and the retained
``state`` and ``connection`` of every robot arrive on every connect.
"""

from __future__ import annotations

import logging
import queue
import threading
from dataclasses import dataclass
from typing import Any

import paho.mqtt.client as mqtt
from paho.mqtt.enums import CallbackAPIVersion, MQTTProtocolVersion
from paho.mqtt.packettypes import PacketTypes
from paho.mqtt.properties import Properties
from paho.mqtt.reasoncodes import ReasonCode

from mailbot.config import robot_id_problem
from mailbot.fleet import vda5050
from mailbot.service.credentials import BrokerAccess

log = logging.getLogger("mailbot.dispatch")

#: Delivery requests come on ``REQUESTS/<account>``: the ACL lets each account write only its own,
#: so the last level names who asked. Answers go to ``ANSWERS/<account>``.
REQUESTS = "mailbot/v1/dispatch/request"
ANSWERS = "mailbot/v1/dispatch/answer"
#: Messages waiting for the dispatcher's loop; more are dropped, with a warning (robots publish
#: state on every change and every 30 s, so the next one comes).
MAX_PENDING = 4096
#: The largest payload read: a robot's state is a few kilobytes, a request a few hundred bytes.
MAX_PAYLOAD_BYTES = vda5050.MAX_PAYLOAD_BYTES


@dataclass(frozen=True, slots=True)
class Received:
    """One message: ``kind`` is ``state``, ``connection`` or ``request``; ``who`` the robot's
    serial number, or the account that sent the request."""

    kind: str
    who: str
    payload: bytes


def classify(topic: str) -> tuple[str, str] | None:
    """(kind, who) for a topic the dispatcher reads, or None."""
    parts = topic.split("/")
    vda = (vda5050.INTERFACE, vda5050.MAJOR, vda5050.MANUFACTURER)
    if len(parts) == 5 and tuple(parts[:3]) == vda and parts[4] in ("state", "connection"):
        return (parts[4], parts[3]) if vda5050.TOPIC_LEVEL.fullmatch(parts[3]) else None
    prefix = REQUESTS.split("/")
    if len(parts) == len(prefix) + 1 and parts[:-1] == prefix and robot_id_problem(parts[-1]) is None:
        return "request", parts[-1]
    return None


class DispatcherLink:
    def __init__(
        self,
        access: BrokerAccess,
        *,
        client_id: str = "mailbot-dispatcher",
        session_expiry_s: int = 7 * 24 * 3600,
    ) -> None:
        self.access = access
        self.session_expiry_s = session_expiry_s
        self._received: queue.Queue[Received] = queue.Queue(MAX_PENDING)
        self._online = threading.Event()
        self._dropped_logged = False
        client = mqtt.Client(
            CallbackAPIVersion.VERSION2, client_id=client_id, protocol=MQTTProtocolVersion.MQTTv5
        )
        client.suppress_exceptions = True
        client.reconnect_delay_set(1, 10)
        if access.username is not None:
            client.username_pw_set(access.username, access.password)
        if access.tls is not None:
            client.tls_set_context(access.tls)
        client.on_connect = self._on_connect
        client.on_disconnect = self._on_disconnect
        client.on_message = self._on_message
        self._client = client

    @property
    def online(self) -> bool:
        return self._online.is_set()

    def start(self) -> None:
        properties = Properties(PacketTypes.CONNECT)  # type: ignore[no-untyped-call]
        properties.SessionExpiryInterval = self.session_expiry_s
        self._client.connect_async(
            self.access.host, self.access.port, keepalive=10, clean_start=False, properties=properties
        )
        self._client.loop_start()

    def wait_online(self, timeout_s: float) -> bool:
        return self._online.wait(timeout_s)

    def received(self) -> list[Received]:
        """What arrived since the last call, oldest first (never blocks)."""
        taken: list[Received] = []
        while True:
            try:
                taken.append(self._received.get_nowait())
            except queue.Empty:
                return taken

    def send(self, serial: str, name: str, payload: bytes) -> None:
        """An ``order`` or ``instantActions`` to robot ``serial``: QoS 1, not retained (the robot's
        persistent session keeps it while the robot is away)."""
        self._client.publish(vda5050.topic(vda5050.MANUFACTURER, serial, name), payload, qos=1, retain=False)

    def answer(self, who: str, payload: bytes) -> None:
        """The answer to a request from account ``who``."""
        self._client.publish(f"{ANSWERS}/{who}", payload, qos=1, retain=False)

    def close(self) -> None:
        self._client.disconnect()
        self._client.loop_stop()
        self._online.clear()

    # -- paho's thread ---------------------------------------------------------------------------

    def _on_connect(
        self, client: mqtt.Client, userdata: Any, flags: Any, reason: ReasonCode, properties: Any
    ) -> None:
        if reason.is_failure:
            who = f" as {self.access.username}" if self.access.username else ""
            log.error("broker %s refused the dispatcher%s: %s", self.access.address, who, reason)
            return
        prefix = f"{vda5050.INTERFACE}/{vda5050.MAJOR}/{vda5050.MANUFACTURER}/+"
        client.subscribe([(f"{prefix}/state", 1), (f"{prefix}/connection", 1), (f"{REQUESTS}/+", 1)])
        self._online.set()
        log.info("broker %s online", self.access.address)

    def _on_disconnect(
        self, client: mqtt.Client, userdata: Any, flags: Any, reason: ReasonCode, props: Any
    ) -> None:
        if self._online.is_set():
            log.warning("broker %s offline: %s; retrying", self.access.address, reason)
        self._online.clear()

    def _on_message(self, client: mqtt.Client, userdata: Any, message: mqtt.MQTTMessage) -> None:
        found = classify(message.topic)
        if found is None or len(message.payload) > MAX_PAYLOAD_BYTES:
            return
        try:
            self._received.put_nowait(Received(found[0], found[1], bytes(message.payload)))
            self._dropped_logged = False
        except queue.Full:
            if not self._dropped_logged:
                self._dropped_logged = True
                log.warning("%d messages wait for the dispatcher already: dropping", MAX_PENDING)
