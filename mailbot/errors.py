"""The error a user can cause at the robot's command line or in its config."""

from __future__ import annotations

from mapping.errors import UserError


class MailbotError(UserError):
    """A user-caused failure (bad argument, bad file, missing device); printed one line each, no traceback."""
