"""What the service tells the world, and how often: state on every change (and every few seconds,
so a late subscriber's retained copy is fresh), telemetry at the configured rate, events as they
happen. The payloads are ``schema``'s; the link is the broker's (``MqttLink``) or none."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol

from mailbot.service import schema

#: State is published on every change and at least this often.
STATE_EVERY_S = 5.0
#: The tree's statuses change nearly every tick; they are published on change, at most this often.
TREE_STATUS_EVERY_S = 0.2


class Link(Protocol):
    """What the service needs of the broker link (``MqttLink``)."""

    @property
    def online(self) -> bool: ...

    def commands(self) -> list[schema.Command]: ...

    def publish_state(self, payload: bytes) -> None: ...

    def publish_telemetry(self, payload: bytes) -> None: ...

    def publish_event(self, payload: bytes) -> None: ...

    def publish_tree(self, payload: bytes) -> None: ...

    def publish_tree_status(self, payload: bytes) -> None: ...

    def fleet_messages(self) -> list[tuple[str, bytes]]: ...

    def publish_fleet(self, name: str, payload: bytes) -> None: ...


class Reporter:
    """``now`` is the service's clock (rates are counted on it); every payload's ``t`` is Unix
    seconds from ``wall``, and a ``simulated`` service adds its clock's seconds as ``sim_t``."""

    def __init__(
        self,
        link: Link | None,
        robot_id: str,
        telemetry_hz: float,
        *,
        wall: Callable[[], float] = time.time,
        simulated: bool = False,
    ) -> None:
        self.link = link
        self._wall = wall
        self._simulated = simulated
        self.robot_id = robot_id
        self.telemetry_period_s = 1.0 / telemetry_hz
        self._last_state: dict[str, Any] | None = None
        self._next_state_t = -math.inf
        self._next_telemetry_t = -math.inf
        self._last_tree_status: str | None = None
        self._next_tree_status_t = -math.inf

    def state(self, now: float, state: dict[str, Any]) -> None:
        """``state`` as ``Service.state()`` gives it; published when it changed or is due."""
        if self.link is None or (state == self._last_state and now < self._next_state_t):
            return
        self.link.publish_state(
            schema.state_payload(
                robot=self.robot_id,
                t=self._wall(),
                sim_t=self._sim_t(now),
                activity=state["activity"],
                mode=state["mode"],
                battery_fraction=state["battery_fraction"],
                charging=state["charging"],
                docked=state["docked"],
                job=state["job"],
                queued=state["queued"],
                faults=state["faults"],
            )
        )
        self._last_state = state
        self._next_state_t = now + STATE_EVERY_S

    def telemetry_due(self, now: float) -> bool:
        return self.link is not None and now >= self._next_telemetry_t

    def telemetry(self, now: float, fields: Mapping[str, Any]) -> None:
        """``fields``: the keyword arguments of ``schema.telemetry_payload`` but the times."""
        if self.link is None:
            return
        self._next_telemetry_t = now + self.telemetry_period_s
        self.link.publish_telemetry(
            schema.telemetry_payload(t=self._wall(), sim_t=self._sim_t(now), **fields)
        )

    def tree(self, now: float, nodes: Sequence[Sequence[object]]) -> None:
        """A new tree's shape (retained); its statuses start afresh."""
        if self.link is None:
            return
        self.link.publish_tree(schema.tree_payload(self._wall(), nodes, self._sim_t(now)))
        self._last_tree_status = None
        self._next_tree_status_t = -math.inf

    def tree_status(self, now: float, status: str, tip: str | None) -> None:
        """Published when it changed, at most every TREE_STATUS_EVERY_S: a change inside that time
        goes out when it has passed, so the last status of a burst is never lost."""
        if self.link is None or status == self._last_tree_status or now < self._next_tree_status_t:
            return
        self.link.publish_tree_status(schema.tree_status_payload(self._wall(), status, tip, self._sim_t(now)))
        self._last_tree_status = status
        self._next_tree_status_t = now + TREE_STATUS_EVERY_S

    def event(self, now: float, kind: str, detail: Mapping[str, Any]) -> None:
        if self.link is not None:
            self.link.publish_event(schema.event_payload(self._wall(), kind, detail, self._sim_t(now)))

    def _sim_t(self, now: float) -> float | None:
        return now if self._simulated else None
