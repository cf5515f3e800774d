"""A broker link within one process: the service's payloads go to a callback as they would go to
the broker, and commands come in as the bytes a broker would carry. ``mailbot dash --sim`` runs a
simulated service on it, so the dashboard reads exactly what a robot publishes (docs/mqtt.md)."""

from __future__ import annotations

import logging
import queue
import time
from collections.abc import Callable

from mailbot.service import schema
from mailbot.service.mqtt import MAX_PENDING_COMMANDS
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
        self._commands: queue.Queue[Command] = queue.Queue(MAX_PENDING_COMMANDS)

    def start(self) -> None:
        self._deliver("connection", schema.connection_payload(self.robot_id, True, self._now()))

    def close(self) -> None:
        self._deliver("connection", schema.connection_payload(self.robot_id, False, self._now()))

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

    def _reject(self, reason: str, identity: schema.Identity) -> None:
        log.warning("command rejected: %s", reason)
        self.publish_event(schema.event_payload(self._now(), "rejected", schema.rejection(reason, identity)))
