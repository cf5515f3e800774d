"""The errors a map user can cause, and the problems validation reports.

Anything a user can get wrong (a bad file, an unknown junction, an impossible edit) raises
:class:`MapError`; the CLIs print its lines and exit non-zero, so no traceback reaches a user.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterable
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


#: How a command line ends: done, the user's input was wrong, usage, a bug of ours.
EXIT_OK, EXIT_INVALID, EXIT_USAGE, EXIT_INTERNAL = 0, 1, 2, 3
EXIT_INTERRUPTED = 130  # as a shell reports SIGINT


def run_verb(prog: str, verb: Callable[[], int]) -> int:
    """Run one CLI verb and say how it ended, never with a traceback: a ``UserError`` prints its
    lines (exit 1); a closed stdout pipe is not an error (exit 0); Ctrl-C is one line (exit 130);
    anything else is a bug of ours, said in one line (exit 3; ``MAILBOT_DEBUG=1`` lets it raise)."""
    try:
        return verb()
    except UserError as exc:
        for line in exc.lines:
            print(line, file=sys.stderr)
        return EXIT_INVALID
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:
        if os.environ.get("MAILBOT_DEBUG"):
            raise
        print(
            f"{prog}: internal error: {type(exc).__name__}: {exc} (MAILBOT_DEBUG=1 shows more)",
            file=sys.stderr,
        )
        return EXIT_INTERNAL


def errors_in(problems: Iterable[Problem]) -> list[Problem]:
    return [p for p in problems if p.is_error]
