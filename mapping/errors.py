"""The errors a map user can cause, and the problems validation reports.

Anything a user can get wrong (a bad file, an unknown junction, an impossible edit) raises
:class:`MapError`; the CLIs print its lines and exit non-zero, so no traceback reaches a user.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from enum import StrEnum


class Severity(StrEnum):
    ERROR = "error"
    WARNING = "warning"


@dataclass(frozen=True, slots=True)
class Problem:
    """One finding about a map file, located by file and line where it has one.

    ``code`` and ``subject`` identify the problem independently of line numbers, so an edit can
    tell the problems it introduced from those the map already had.
    """

    severity: Severity
    file: str
    line: int | None
    code: str
    message: str
    subject: tuple[str, ...] = ()

    @property
    def is_error(self) -> bool:
        return self.severity is Severity.ERROR

    @property
    def key(self) -> tuple[str, tuple[str, ...]]:
        return (self.code, self.subject)

    def __str__(self) -> str:
        where = f"{self.file}:{self.line}" if self.line is not None else self.file
        return f"{where}: {self.severity}: {self.message}"


class UserError(Exception):
    """A user-caused failure (bad argument, bad file, missing device): ``lines`` are printed one
    per line, with no traceback. The map's and the robot's errors are both of this kind."""

    def __init__(self, message: str | Iterable[str]) -> None:
        self.lines = [message] if isinstance(message, str) else [str(m) for m in message]
        super().__init__("\n".join(self.lines))


class MapError(UserError):
    """A map that cannot be read, edited or routed on."""


def errors_in(problems: Iterable[Problem]) -> list[Problem]:
    return [p for p in problems if p.is_error]
