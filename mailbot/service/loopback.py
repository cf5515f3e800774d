"""A broker link within one process: the service's payloads go to a callback as they would go to
the broker, and commands come in as the bytes a broker would carry. ``mailbot dash --sim`` runs a
simulated service on it, so the dashboard reads exactly what a robot publishes (docs/mqtt.md)."""

from __future__ import annotations

import logging
import queue
import time
from collections.abc import Callable

from mailbot.fleet import vda5050
from mailbot.fleet.messages import ConnectionState
from mailbot.service import schema
from mailbot.service.mqtt import MAX_PENDING_COMMANDS, MAX_PENDING_FLEET
from mailbot.service.schema import Command, SchemaError

log = logging.getLogger("mailbot.loopback")

#: ``deliver(topic, payload)``: topic is the last segment (``state``, ``telemetry``, …).
Deliver = Callable[[str, bytes], None]


class LoopbackLink:
    online = True

    def __init__(self, robot_id: str, deliver: Deliver, *, now: Callable[[], float] = time.time) -> None:
        self.robot_id = robot_id
        self._deliver = deliver
        self._now = now
        self._headers = vda5050.Headers(robot_id)
        self._commands: queue.Queue[Command] = queue.Queue(MAX_PENDING_COMMANDS)
        self._fleet: queue.Queue[tuple[str, bytes]] = queue.Queue(MAX_PENDING_FLEET)
        self.fleet: dict[str, bytes] = {}

    def start(self) -> None:
        self._deliver("connection", self._connection(ConnectionState.ONLINE))

    def close(self) -> None:
        self._deliver("connection", self._connection(ConnectionState.OFFLINE))

    def _connection(self, state: ConnectionState) -> bytes:
        """VDA 5050 ``connection``, as the broker link publishes it."""
        return vda5050.encode(vda5050.connection_message(state, self._headers, self._now()))

    def submit(self, payload: bytes) -> None:
        """A command, as the bytes of an MQTT payload: parsed and refused as the broker link does."""
        try:
            command = schema.parse_command(payload)
        except SchemaError as err:
            self._reject(str(err), schema.command_identity(payload))
            return
        try:
            self._commands.put_nowait(command)
        except queue.Full:
            identity = schema.Identity(command.request_id, schema.command_name(command))
            self._reject(f"command: {MAX_PENDING_COMMANDS} commands waiting already", identity)

    def commands(self) -> list[Command]:
        taken: list[Command] = []
        while True:
            try:
                taken.append(self._commands.get_nowait())
            except queue.Empty:
                return taken

    def publish_state(self, payload: bytes) -> None:
        self._deliver("state", payload)

    def publish_telemetry(self, payload: bytes) -> None:
        self._deliver("telemetry", payload)

    def publish_event(self, payload: bytes) -> None:
        self._deliver("events", payload)

    def publish_tree(self, payload: bytes) -> None:
        self._deliver("tree", payload)

    def publish_tree_status(self, payload: bytes) -> None:
        self._deliver("tree_status", payload)

    def submit_fleet(self, name: str, payload: bytes) -> None:
        """A dispatcher's message (``order`` or ``instantActions``), as the broker link queues it."""
        self._fleet.put_nowait((name, payload))

    def fleet_messages(self) -> list[tuple[str, bytes]]:
        taken: list[tuple[str, bytes]] = []
        while True:
            try:
                taken.append(self._fleet.get_nowait())
            except queue.Empty:
                return taken

    def publish_fleet(self, name: str, payload: bytes) -> None:
        """VDA 5050 ``state`` and ``factsheet``: kept, the latest of each (the dashboard reads the
        service's own topics)."""
        self.fleet[name] = payload

    def _reject(self, reason: str, identity: schema.Identity) -> None:
        log.warning("command rejected: %s", reason)
        self.publish_event(schema.event_payload(self._now(), "rejected", schema.rejection(reason, identity)))
