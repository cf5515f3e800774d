"""The service's link to the MQTT broker (docs/mqtt.md).

paho's network loop runs in its own thread (``loop_start``). Commands cross to the control loop
through a thread-safe queue that :meth:`MqttLink.commands` drains; the publish methods only queue
packets for that thread. Nothing here blocks for the network or raises because of the broker:
without one the link reports offline and paho keeps retrying, 1 s doubling to 10 s.

The session is persistent (MQTT 5, ``clean_start`` false, a session expiry interval), so QoS 1
commands sent while the robot is out of wifi, or while the service is restarting, are kept by the
broker and delivered when it reconnects.

Every command is answered, so a burst of commands is a burst of answers. The link acknowledges a
command (PUBACK) only while fewer than ``HOLD_ACKS_AT`` of its own QoS 1 messages await the broker's
acknowledgement and the control loop has room for more; past that it holds the PUBACK back, and the
broker, which may have only ``RECEIVE_MAXIMUM`` unacknowledged commands out to us, slows down.
(Mosquitto 2.0 lets more through than that while the client publishes too; a command that finds the
control loop's queue full is answered "rejected" all the same.) Online, no answer is dropped.
"""

from __future__ import annotations

import collections
import logging
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

import paho.mqtt.client as mqtt
from paho.mqtt.enums import CallbackAPIVersion, MQTTErrorCode, MQTTProtocolVersion
from paho.mqtt.packettypes import PacketTypes
from paho.mqtt.properties import Properties
from paho.mqtt.reasoncodes import ReasonCode
from paho.mqtt.subscribeoptions import SubscribeOptions

from mailbot.fleet import vda5050
from mailbot.fleet.messages import ConnectionState
from mailbot.service import schema
from mailbot.service.credentials import BrokerAccess
from mailbot.service.schema import Command, SchemaError, Topics

log = logging.getLogger("mailbot.mqtt")

#: QoS 1 messages (events, state, connection) held while offline; more are dropped, with one warning.
MAX_QUEUED_MESSAGES = 500
#: With this many of ours unacknowledged, commands' PUBACKs are held back (flow control).
HOLD_ACKS_AT = 100
#: Unacknowledged commands the broker may have out to us (MQTT 5 Receive Maximum).
RECEIVE_MAXIMUM = 20
#: Commands parsed but not yet drained by the control loop; more are rejected.
MAX_PENDING_COMMANDS = 256
#: The dispatcher's messages (VDA 5050 order, instantActions) waiting for the control loop; more
#: are dropped, with a warning (the dispatcher re-sends: orders are idempotent).
MAX_PENDING_FLEET = 64
#: The VDA 5050 subtopics the robot receives.
FLEET_IN = ("order", "instantActions")
#: Request ids remembered to drop a redelivered command (QoS 1 is at least once).
SEEN_REQUEST_IDS = 512
#: How long :meth:`MqttLink.close` waits for the offline message to reach the broker.
CLOSE_WAIT_S = 2.0
#: paho's retry delays, seconds: after a lost connection, and after the broker refused who we are
#: (that takes a person to fix, so the link asks less often and says so once).
RETRY_DELAY_S = (1, 10)
REFUSED_RETRY_DELAY_S = (30, 60)
#: CONNACK reasons that mean the broker will not have us as we are (MQTT 5 §3.2.2.2).
#: (Mosquitto answers "Not authorized" to a wrong password as well as to an unknown account.)
_CHECK_ACCOUNT = "check [broker] username and password_file against the broker's accounts"
REFUSALS = {
    "Not authorized": _CHECK_ACCOUNT,
    "Bad user name or password": _CHECK_ACCOUNT,
    "Client identifier not valid": "the broker refused the client id",
    "Banned": "the broker has banned this client",
}
#: Without credentials, what a refusal means.
ANONYMOUS_REFUSED = "the broker wants an account: set [broker] password_file (docs/mqtt.md, Security)"


class _Client(mqtt.Client):
    """paho's client, keeping why the last connection attempt failed (paho's own retry loop
    swallows the OSError and ``on_connect_fail`` gets no reason)."""

    last_error: str = ""

    def reconnect(self) -> MQTTErrorCode:
        try:
            return super().reconnect()
        except OSError as err:
            self.last_error = err.strerror or str(err) or type(err).__name__
            raise


def _acknowledged(info: mqtt.MQTTMessageInfo) -> bool:
    """Whether the broker has acknowledged a QoS 1 message. ``is_published()`` raises for one
    queued while offline (its ``rc`` stays "not connected" after paho sends it on reconnection),
    so this reads the flag paho sets on PUBACK either way."""
    return bool(info._published)


class MqttLink:
    """One robot's broker connection: the dashboard's commands in, state/telemetry/events out;
    and VDA 5050 for the dispatcher, on the same connection: order and instantActions in, state,
    factsheet and connection out. The one last will an MQTT connection carries is VDA 5050's
    ``connection`` (CONNECTIONBROKEN), which the dashboard reads as well (docs/mqtt.md)."""

    def __init__(
        self,
        robot_id: str,
        access: BrokerAccess,
        *,
        session_expiry_s: int = 7 * 24 * 3600,
        keepalive_s: int = 10,
        now: Callable[[], float] = time.time,
    ) -> None:
        self.topics = Topics(robot_id)  # validates the id
        self.fleet_topics = {
            name: vda5050.topic(vda5050.MANUFACTURER, robot_id, name) for name in vda5050.TOPIC_NAMES
        }
        self._fleet_in = {self.fleet_topics[name]: name for name in FLEET_IN}
        self._connection_headers = vda5050.Headers(robot_id)
        self.robot_id = robot_id
        self.access = access
        self.session_expiry_s = session_expiry_s
        self.keepalive_s = keepalive_s
        self._now = now
        self._lock = threading.Lock()
        self._online: bool | None = None  # None: no attempt has finished yet
        self._offline_reason = ""
        self._was_refused = False  # the broker's last CONNACK said no
        self._closing = False
        self._started = False
        self._commands: queue.Queue[Command] = queue.Queue(MAX_PENDING_COMMANDS)
        self._seen_ids: collections.deque[str] = collections.deque(maxlen=SEEN_REQUEST_IDS)
        self._fleet: queue.Queue[tuple[str, bytes]] = queue.Queue(MAX_PENDING_FLEET)
        self._last_state: bytes | None = None
        self._last_tree: bytes | None = None
        self._last_fleet: dict[str, bytes] = {}  # the latest VDA 5050 state and factsheet
        self._queue_full_logged = False
        self._held: collections.deque[mqtt.MQTTMessageInfo] = collections.deque()  # ours, QoS 1, unacked
        self._held_acks: collections.deque[int] = collections.deque()  # commands whose PUBACK waits

        client = _Client(
            CallbackAPIVersion.VERSION2,
            client_id=f"mailbot-{robot_id}",
            protocol=MQTTProtocolVersion.MQTTv5,
            manual_ack=True,  # a command is acknowledged once it is queued or answered (flow control)
        )
        # An exception in a callback must not end paho's thread (ours catch their own as well).
        client.suppress_exceptions = True
        client.reconnect_delay_set(*RETRY_DELAY_S)
        if access.username is not None:
            client.username_pw_set(access.username, access.password)
        if access.tls is not None:
            client.tls_set_context(access.tls)
        # The cap is ours (_publish), for while offline; paho's own would drop answers online too.
        client.max_queued_messages_set(0)
        client.will_set(
            self.fleet_topics["connection"],
            self._connection(ConnectionState.CONNECTIONBROKEN),
            qos=1,
            retain=True,
        )
        client.on_pre_connect = self._on_pre_connect
        client.on_connect = self._on_connect
        client.on_connect_fail = self._on_connect_fail
        client.on_disconnect = self._on_disconnect
        client.on_message = self._on_message
        client.on_publish = self._on_publish
        self._client = client

    # -- the control loop's side -----------------------------------------------------------------

    @property
    def online(self) -> bool:
        """Connected to the broker, session up (CONNACK received) and not yet seen to drop."""
        with self._lock:
            return bool(self._online)

    @property
    def address(self) -> str:
        return self.access.address

    def start(self) -> None:
        """Start connecting in paho's thread; returns at once and never raises for the broker."""
        with self._lock:
            if self._started:
                return
            self._started = True
        properties = Properties(PacketTypes.CONNECT)  # type: ignore[no-untyped-call]
        properties.SessionExpiryInterval = self.session_expiry_s
        properties.ReceiveMaximum = RECEIVE_MAXIMUM
        # clean_start=False on every connect, the first included (paho's default cleans the first
        # one, which would drop the commands queued for us while the service was down).
        self._client.connect_async(
            self.access.host,
            self.access.port,
            keepalive=self.keepalive_s,
            clean_start=False,
            properties=properties,
        )
        self._client.loop_start()

    def commands(self) -> list[Command]:
        """The commands received since the last call, oldest first (never blocks)."""
        drained: list[Command] = []
        while True:
            try:
                drained.append(self._commands.get_nowait())
            except queue.Empty:
                break
        if self._held_acks and not self._busy():
            self._release_acks()  # the broker may send the commands it held back
        return drained

    def fleet_messages(self) -> list[tuple[str, bytes]]:
        """The dispatcher's messages since the last call, oldest first, as (subtopic, payload):
        ``order`` or ``instantActions``, unparsed (``FleetAgent`` parses them)."""
        drained: list[tuple[str, bytes]] = []
        while True:
            try:
                drained.append(self._fleet.get_nowait())
            except queue.Empty:
                return drained

    def publish_fleet(self, name: str, payload: bytes) -> None:
        """VDA 5050 ``state`` or ``factsheet``: retained, QoS 1, the latest kept and published again
        on reconnect (so a dispatcher that starts later, or a robot back in wifi, is current)."""
        if name not in ("state", "factsheet"):
            raise ValueError(f"publish_fleet: not a topic the robot publishes: {name!r}")
        with self._lock:
            self._last_fleet[name] = payload
            online = bool(self._online) and not self._closing
        if online:
            self._publish(self.fleet_topics[name], payload, qos=1, retain=True)

    def publish_state(self, payload: bytes) -> None:
        """Retained, QoS 1. While offline only the latest is kept; it is published on reconnect."""
        with self._lock:
            self._last_state = payload
            online = bool(self._online) and not self._closing
        if online:
            self._publish(self.topics.state, payload, qos=1, retain=True)

    def publish_telemetry(self, payload: bytes) -> None:
        """QoS 0, not retained; dropped while offline."""
        if self.online and not self._closing:
            self._publish(self.topics.telemetry, payload, qos=0, retain=False)

    def publish_event(self, payload: bytes) -> None:
        """QoS 1, not retained; paho holds up to MAX_QUEUED_MESSAGES while offline (none after close)."""
        if not self._closing:
            self._publish(self.topics.events, payload, qos=1, retain=False)

    def publish_tree(self, payload: bytes) -> None:
        """Retained, QoS 1, like state: the latest is kept and published again on reconnect."""
        with self._lock:
            self._last_tree = payload
            online = bool(self._online) and not self._closing
        if online:
            self._publish(self.topics.tree, payload, qos=1, retain=True)

    def publish_tree_status(self, payload: bytes) -> None:
        """QoS 0, not retained; dropped while offline."""
        if self.online and not self._closing:
            self._publish(self.topics.tree_status, payload, qos=0, retain=False)

    def close(self) -> None:
        """Say offline (retained), wait up to CLOSE_WAIT_S for it, disconnect, stop paho's thread.

        The session stays on the broker: commands sent from now on wait for the next link."""
        with self._lock:
            if self._closing:
                return
            self._closing = True
            started = self._started
            online = bool(self._online)
        if not started:
            return
        if online:
            info = self._publish(
                self.fleet_topics["connection"], self._connection(ConnectionState.OFFLINE), qos=1, retain=True
            )
            if info is not None:
                try:
                    info.wait_for_publish(CLOSE_WAIT_S)
                except (RuntimeError, ValueError) as err:
                    log.debug("offline message not sent: %s", err)
        self._client.disconnect()
        self._client.loop_stop()
        with self._lock:
            self._online = False
        log.info("broker %s: link closed", self.address)

    def __enter__(self) -> MqttLink:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- helpers ---------------------------------------------------------------------------------

    def _connection(self, state: ConnectionState) -> bytes:
        """VDA 5050 ``connection``, stamped now (a will: when its connection was made)."""
        return vda5050.encode(vda5050.connection_message(state, self._connection_headers, self._now()))

    def _publish(self, topic: str, payload: bytes, *, qos: int, retain: bool) -> mqtt.MQTTMessageInfo | None:
        # Offline, what is held is capped. Online it is not: a command's answer must not be lost,
        # and the backlog drains at the network's pace while acknowledgements hold commands back.
        if qos and not self.online and self._backlog() >= MAX_QUEUED_MESSAGES:
            if not self._queue_full_logged:
                self._queue_full_logged = True
                log.warning("offline with %d messages held: dropping new ones", MAX_QUEUED_MESSAGES)
            return None
        try:
            info = self._client.publish(topic, payload, qos=qos, retain=retain)
        except Exception as err:  # a bad argument is a bug, but it must not stop the control loop
            log.error("publish to %s failed: %s", topic, err)
            return None
        if info.rc not in (MQTTErrorCode.MQTT_ERR_SUCCESS, MQTTErrorCode.MQTT_ERR_NO_CONN):
            log.error("publish to %s failed: %s", topic, mqtt.error_string(info.rc))
            return None
        self._queue_full_logged = False
        if qos:
            with self._lock:
                self._held.append(info)
        return info

    def _backlog(self) -> int:
        """Our QoS 1 messages the broker has not acknowledged yet (held while offline included)."""
        with self._lock:
            while self._held and _acknowledged(self._held[0]):
                self._held.popleft()
            return sum(not _acknowledged(info) for info in self._held)

    def _busy(self, acknowledging: int = 0) -> bool:
        """Too much waiting to take another command now: our answers at the broker (less the
        ``acknowledging`` being acknowledged now), or commands for the control loop (less the
        RECEIVE_MAXIMUM that may arrive before the broker stops)."""
        return (
            self._backlog() - acknowledging >= HOLD_ACKS_AT
            or self._commands.qsize() >= MAX_PENDING_COMMANDS - RECEIVE_MAXIMUM
            or self._fleet.qsize() >= MAX_PENDING_FLEET - RECEIVE_MAXIMUM
        )

    def _acknowledge(self, mid: int) -> None:
        """PUBACK a command now, or once the link has caught up (flow control, see the top)."""
        if not self._busy():
            self._client.ack(mid, 1)
            return
        with self._lock:
            self._held_acks.append(mid)
        if not self._busy():  # caught up meanwhile (the release below ran before the append)
            self._release_acks()

    def _release_acks(self) -> None:
        with self._lock:
            released, self._held_acks = list(self._held_acks), collections.deque()
        for mid in released:
            self._client.ack(mid, 1)

    def _on_publish(
        self, client: mqtt.Client, userdata: Any, mid: int, reason: ReasonCode, props: Any
    ) -> None:
        try:
            # The message acknowledged now is marked published only after this callback: count it out.
            if self._held_acks and not self._busy(acknowledging=1):
                self._release_acks()
        except Exception:
            log.exception("on_publish failed")

    def _set_online(
        self, online: bool, reason: str = "", *, level: int = logging.WARNING, retry: str = "retrying"
    ) -> None:
        """Record a change and log it once (a retry that fails again is not a change)."""
        with self._lock:
            previous, self._online = self._online, online
            last_reason, self._offline_reason = self._offline_reason, ("" if online else reason)
            closing = self._closing
        # Offline again for another transient reason is not news; a refusal, the first time, is.
        repeated = previous == online and (online or level < logging.ERROR or reason == last_reason)
        if closing or repeated:
            return
        if online:
            log.info("broker %s online", self.address)
        else:
            log.log(level, "broker %s offline: %s; %s", self.address, reason or "connection lost", retry)

    # -- paho's thread -------------------------------------------------------------------------

    def _on_pre_connect(self, client: mqtt.Client, userdata: Any) -> None:
        # The will's time: when this connection was made (the broker sends it later, unchanged).
        try:
            client.will_set(
                self.fleet_topics["connection"],
                self._connection(ConnectionState.CONNECTIONBROKEN),
                qos=1,
                retain=True,
            )
        except Exception:
            log.exception("setting the last will failed")

    def _on_connect(
        self,
        client: mqtt.Client,
        userdata: Any,
        flags: mqtt.ConnectFlags,
        reason_code: ReasonCode,
        properties: Properties | None,
    ) -> None:
        try:
            if reason_code.is_failure:
                self._refused(str(reason_code))
                return
            client.reconnect_delay_set(*RETRY_DELAY_S)
            with self._lock:
                self._was_refused = False
            # Retained commands are not replayed on subscribe: a command is meant once.
            options = SubscribeOptions(qos=1, retainHandling=SubscribeOptions.RETAIN_DO_NOT_SEND)
            client.subscribe(
                [(self.topics.command, options), *((topic, options) for topic in self._fleet_in)]
            )
            client.publish(
                self.fleet_topics["connection"], self._connection(ConnectionState.ONLINE), qos=1, retain=True
            )
            with self._lock:
                state, tree, fleet = self._last_state, self._last_tree, dict(self._last_fleet)
            if state is not None:
                client.publish(self.topics.state, state, qos=1, retain=True)
            if tree is not None:
                client.publish(self.topics.tree, tree, qos=1, retain=True)
            for name, payload in fleet.items():
                client.publish(self.fleet_topics[name], payload, qos=1, retain=True)
            log.debug("session present: %s", flags.session_present)
            self._set_online(True)
        except Exception:
            log.exception("on_connect failed")

    def _refused(self, reason: str) -> None:
        """The broker answered, and said no: log what to fix (once) and retry less often."""
        hint = REFUSALS.get(reason)
        if hint is None:
            self._set_online(False, f"refused: {reason}")
            return
        self._client.reconnect_delay_set(*REFUSED_RETRY_DELAY_S)
        with self._lock:
            self._was_refused = True  # the disconnect that follows is not news
        if self.access.username is None:
            hint = ANONYMOUS_REFUSED
        who = f" as {self.access.username}" if self.access.username else " without credentials"
        self._set_online(
            False,
            f"refused{who}: {reason}; {hint}",
            level=logging.ERROR,
            retry=f"retrying every {REFUSED_RETRY_DELAY_S[1]} s",
        )

    def _on_connect_fail(self, client: mqtt.Client, userdata: Any) -> None:
        reason = self._client.last_error or "connection failed"
        self._set_online(False, reason)

    def _on_disconnect(
        self,
        client: mqtt.Client,
        userdata: Any,
        flags: mqtt.DisconnectFlags,
        reason_code: ReasonCode,
        properties: Properties | None,
    ) -> None:
        with self._lock:
            self._held_acks.clear()  # the broker sends those commands again on the next connect
            if self._was_refused:
                return
        reason = str(reason_code)
        if reason == "Unspecified error" and not flags.is_disconnect_packet_from_server:
            reason = "connection lost"
        self._set_online(False, reason)

    def _on_message(self, client: mqtt.Client, userdata: Any, message: mqtt.MQTTMessage) -> None:
        try:
            self._take(message)
        finally:
            if message.qos == 1:
                self._acknowledge(message.mid)

    def _take(self, message: mqtt.MQTTMessage) -> None:
        try:
            name = self._fleet_in.get(message.topic)
            if name is not None:
                try:
                    self._fleet.put_nowait((name, bytes(message.payload)))
                except queue.Full:
                    log.warning("%s dropped: %d dispatcher messages waiting already", name, MAX_PENDING_FLEET)
                return
            if message.topic != self.topics.command:
                return
            payload = bytes(message.payload)
            try:
                command = schema.parse_command(payload)
            except SchemaError as err:
                self._reject(str(err), schema.command_identity(payload))
                return
            request_id = command.request_id
            if request_id is not None:
                with self._lock:
                    seen = request_id in self._seen_ids
                if seen:
                    log.info("command %s received again: ignored", request_id)
                    return
            try:
                self._commands.put_nowait(command)
            except queue.Full:
                identity = schema.Identity(request_id, schema.command_name(command))
                self._reject(f"command: {MAX_PENDING_COMMANDS} commands waiting already", identity)
                return
            if request_id is not None:
                with self._lock:
                    self._seen_ids.append(request_id)
        except Exception:
            log.exception("handling a command failed")

    def _reject(self, reason: str, identity: schema.Identity) -> None:
        log.warning("command rejected: %s", reason)
        self.publish_event(schema.event_payload(self._now(), "rejected", schema.rejection(reason, identity)))
