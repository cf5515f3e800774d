"""The error a user can cause at the robot's command line or in its config."""

from __future__ import annotations

from collections.abc import Iterable


class MailbotError(Exception):
    """A user-caused failure (bad argument, bad file, missing device); printed one line each, no traceback."""

    def __init__(self, message: str | Iterable[str]) -> None:
        self.lines = [message] if isinstance(message, str) else [str(m) for m in message]
        super().__init__("\n".join(self.lines))
