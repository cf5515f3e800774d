"""A source the tests drive by hand: it publishes what a test tells it to, at fixed times, and keeps
the commands the dashboard sends."""

from __future__ import annotations

from typing import Any

from tui.model import Incoming
from tui.sources import Inbox

#: Every fake message arrives at this Unix time (18:00:00 UTC on 2026-12-17), so screens are stable.
T0 = 1797530400.0


class FakeSource:
    description = "fake broker"

    def __init__(self) -> None:
        self.inbox: Inbox | None = None
        self.sent: list[tuple[str, dict[str, Any], str]] = []  # (robot, command, request id)
        self.closed = False

    def start(self, inbox: Inbox) -> None:
        self.inbox = inbox

    def send(self, robot: str, command: dict[str, Any]) -> str:
        request = f"fake-{len(self.sent) + 1}"
        self.sent.append((robot, command, request))
        return request

    def close(self) -> None:
        self.closed = True

    def publish(self, robot: str | None, topic: str, payload: dict[str, Any], at: float = 0.0) -> None:
        """As if ``robot`` published ``payload`` on ``topic``, received ``at`` seconds after T0."""
        assert self.inbox is not None, "the app has not started the source yet"
        self.inbox.put(Incoming(robot, topic, payload, T0 + at))

    def answer(self, robot: str, request: str, accepted: bool = True, **detail: Any) -> None:
        """The robot's answer to request ``request``."""
        command = next(c for r, c, i in self.sent if i == request)["command"]
        kind = "accepted" if accepted else "rejected"
        self.publish(
            robot, "events", {"t": T0, "kind": kind, "detail": {"id": request, "command": command, **detail}}
        )
