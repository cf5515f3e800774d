"""The service's delivery jobs, kept in one SQLite file so that a restart — after ``kill -9``, a
crash or a pulled battery mid-delivery — finds every job in the state it last reached.

Every write is one transaction begun with ``BEGIN IMMEDIATE``: the write lock is taken before the
checks that guard the write (one current job, one job per request id), so a second process on the
same file cannot slip between check and write, and a killed process leaves the old state or the
new one, never half of each. WAL with ``synchronous=FULL`` makes a commit survive a power cut as
well as a killed process. ``PRAGMA user_version`` is the schema version. A version-1 file (jobs
only) is upgraded in place by adding the service's own state (version 2); a file of a newer
version is refused, so an older mailbot never rewrites a newer one's file.

Besides the jobs, the file keeps what the service itself must remember across a restart: the
e-stop and where the robot last was (``service_state``).

Jobs are ordered by id, never by time: the Pi has no real-time clock, so its clock can jump when
NTP first syncs after boot, while ids (``AUTOINCREMENT``, never reused) follow arrival order.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import sqlite3
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

from mailbot.errors import MailbotError
from mapping.errors import MapError
from mapping.model import TunnelMap

SCHEMA_VERSION = 2
#: The queue holds at most this many jobs waiting: a flood of deliver commands (or a script gone
#: wrong) is refused at the door rather than filling the robot's disk and day.
MAX_QUEUED_JOBS = 100
#: Job ids are SQLite integers: anything outside 1 … 2⁶³ − 1 names no job.
MAX_JOB_ID = 2**63 - 1


def station_id(tmap: TunnelMap, name: str) -> str:
    """The id of the station a job or command names, by id or by name (the map's lookup)."""
    try:
        return tmap.junction(name).id
    except MapError as exc:
        raise MailbotError(f"unknown station {name!r}: {exc}") from None


class JobState(StrEnum):
    QUEUED = "queued"
    RUNNING = "running"
    PAUSED = "paused"
    DELIVERED = "delivered"
    FAILED = "failed"
    CANCELLED = "cancelled"


#: Where each state may go; a state with no entry (delivered, failed, cancelled) is terminal.
TRANSITIONS: dict[JobState, frozenset[JobState]] = {
    JobState.QUEUED: frozenset({JobState.RUNNING, JobState.CANCELLED}),
    JobState.RUNNING: frozenset({JobState.PAUSED, JobState.DELIVERED, JobState.FAILED, JobState.CANCELLED}),
    JobState.PAUSED: frozenset({JobState.RUNNING, JobState.CANCELLED, JobState.FAILED}),
}
#: The robot carries out one job at a time: at most one job is in one of these states.
CURRENT_STATES = (JobState.RUNNING, JobState.PAUSED)


@dataclass(frozen=True, slots=True)
class Job:
    """One delivery as the file last recorded it; ``reason`` is that of the latest transition."""

    id: int
    origin: str | None  # None: wherever the robot is when the job starts
    destination: str
    state: JobState
    reason: str | None
    leg: int  # the index of the route's current leg
    last_junction: str | None
    request_id: str | None
    sender: str | None
    recipient: str | None
    created_t: float  # unix seconds, from the store's ``now``
    updated_t: float

    def as_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "state": self.state.value}


_COLUMNS = (
    "id, origin, destination, state, reason, leg, last_junction, request_id, sender, recipient, "
    "created_t, updated_t"
)
_SCHEMA = (
    """CREATE TABLE jobs (
        id INTEGER PRIMARY KEY AUTOINCREMENT, origin TEXT, destination TEXT NOT NULL,
        state TEXT NOT NULL, reason TEXT, leg INTEGER NOT NULL DEFAULT 0, last_junction TEXT,
        request_id TEXT UNIQUE, sender TEXT, recipient TEXT,
        created_t REAL NOT NULL, updated_t REAL NOT NULL)""",
    # The file keeps the one-current-job rule too, should a bug get past ``transition``'s check.
    "CREATE UNIQUE INDEX jobs_current ON jobs (state IN ('running', 'paused'))"
    " WHERE state IN ('running', 'paused')",
    "CREATE INDEX jobs_state ON jobs (state, id)",
    """CREATE TABLE events (
        id INTEGER PRIMARY KEY, job_id INTEGER NOT NULL REFERENCES jobs (id),
        t REAL NOT NULL, state TEXT NOT NULL, reason TEXT)""",
    "CREATE INDEX events_job ON events (job_id, id)",
)
#: Version 2 adds the service's own state: one JSON value per key.
_SCHEMA_2 = ("CREATE TABLE service_state (key TEXT PRIMARY KEY, value TEXT NOT NULL)",)
_EVENT = "INSERT INTO events (job_id, t, state, reason) VALUES (?, ?, ?, ?)"
#: SQLite's primary error codes, as the user should read them.
_SQLITE_ERRORS = {
    "SQLITE_NOTADB": "not a mailbot job file ({})",
    "SQLITE_CORRUPT": "job file is damaged ({})",
    "SQLITE_READONLY": "cannot write the job file ({})",
    "SQLITE_BUSY": "job file is locked by another process ({})",
    "SQLITE_FULL": "cannot write the job file: the disk is full",
}


class JobStore:
    """The job file, open for reading and writing by one thread (sqlite3's default).

    Get one with ``JobStore.open``; a second add with the same ``request_id`` returns the first
    job unchanged, even if its other arguments differ, because an MQTT QoS 1 broker may deliver
    one command twice. A transition to the state a job is already in is refused like any other
    transition not in ``TRANSITIONS``: a repeated command is the caller's to recognise.
    """

    def __init__(self, conn: sqlite3.Connection, path: Path, now: Callable[[], float]) -> None:
        self._conn = conn
        self.path = path
        self._now = now

    @classmethod
    def open(cls, path: Path, *, now: Callable[[], float] = time.time) -> JobStore:
        """The store in ``path``, created with its directory if missing; checked before use, so that
        a bad file stops the service at start rather than at its first write mid-delivery."""
        path = Path(path)
        if path.is_dir():
            raise MailbotError(f"{path}: is a directory, not a job file")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise MailbotError(f"{path}: cannot create the directory {path.parent}: {exc.strerror}") from None
        # SQLite opens a read-only file without complaint and fails at the first write, and WAL
        # creates files beside the job file: both are checked here for a clear message.
        if path.exists() and not os.access(path, os.R_OK | os.W_OK):
            raise MailbotError(f"{path}: cannot read and write the job file: permission denied")
        if not os.access(path.parent, os.W_OK | os.X_OK):
            raise MailbotError(f"{path}: cannot create files in {path.parent}: permission denied")
        try:
            store = cls(sqlite3.connect(path, isolation_level=None, timeout=10.0), path, now)
        except sqlite3.DatabaseError as exc:
            raise _error(path, exc) from None
        try:
            with store._guard():
                store._prepare()
        except BaseException:
            store.close()
            raise
        return store

    def _prepare(self) -> None:
        conn = self._conn
        # Look before changing anything, so that another program's SQLite file is left as it was.
        version = conn.execute("PRAGMA user_version").fetchone()[0]
        if version == 0 and conn.execute("SELECT count(*) FROM sqlite_master").fetchone()[0]:
            raise MailbotError(f"{self.path}: not a mailbot job file (an SQLite database of something else)")
        if version not in (0, 1, SCHEMA_VERSION):
            raise MailbotError(
                f"{self.path}: job file schema version {version}, this mailbot reads {SCHEMA_VERSION}"
            )
        conn.execute("PRAGMA journal_mode=WAL")  # a filesystem without WAL keeps its rollback journal
        conn.execute("PRAGMA synchronous=FULL")
        if version != SCHEMA_VERSION:
            with self._write():
                # Another process may have created or upgraded the schema while this one looked.
                version = conn.execute("PRAGMA user_version").fetchone()[0]
                for statement in (_SCHEMA if version == 0 else ()) + (_SCHEMA_2 if version < 2 else ()):
                    conn.execute(statement)
                conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")

    @contextlib.contextmanager
    def _guard(self) -> Iterator[sqlite3.Connection]:
        try:
            yield self._conn
        except sqlite3.IntegrityError:
            raise  # a broken invariant is a bug, not the user's: keep its traceback
        except sqlite3.DatabaseError as exc:
            raise _error(self.path, exc) from None

    @contextlib.contextmanager
    def _write(self) -> Iterator[sqlite3.Connection]:
        with self._guard(), self._conn:
            self._conn.execute("BEGIN IMMEDIATE")
            yield self._conn

    def _select(self, where: str, params: tuple[Any, ...] = ()) -> list[Job]:
        with self._guard() as conn:
            rows = conn.execute(f"SELECT {_COLUMNS} FROM jobs {where}", params)
            return [Job(row[0], row[1], row[2], JobState(row[3]), *row[4:]) for row in rows]

    def _one(self, where: str, params: tuple[Any, ...]) -> Job | None:
        found = self._select(f"{where} ORDER BY id LIMIT 1", params)
        return found[0] if found else None

    def _require(self, job_id: int) -> Job:
        job = self.get(job_id)
        if job is None:
            raise MailbotError(f"job {job_id}: no such job")
        return job

    def _set(self, conn: sqlite3.Connection, job: Job, **values: Any) -> Job:
        values["updated_t"] = self._now()
        columns = ", ".join(f"{name} = ?" for name in values)
        conn.execute(f"UPDATE jobs SET {columns} WHERE id = ?", (*values.values(), job.id))
        return dataclasses.replace(job, **values)

    def add(
        self,
        destination: str,
        *,
        origin: str | None = None,
        request_id: str | None = None,
        sender: str | None = None,
        recipient: str | None = None,
    ) -> Job:
        """A new queued job (its creation is the first ``history`` entry), or the existing job
        with this ``request_id``."""
        if not destination:
            raise MailbotError("a job needs a destination")
        with self._write() as conn:
            existing = None if request_id is None else self._one("WHERE request_id = ?", (request_id,))
            if existing is not None:
                return existing
            waiting = conn.execute("SELECT count(*) FROM jobs WHERE state = ?", (JobState.QUEUED.value,))
            if waiting.fetchone()[0] >= MAX_QUEUED_JOBS:
                raise MailbotError(
                    f"the queue is full: {MAX_QUEUED_JOBS} jobs are waiting; cancel some first"
                )
            t = self._now()
            cursor = conn.execute(
                "INSERT INTO jobs (origin, destination, state, request_id, sender, recipient,"
                " created_t, updated_t) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (origin, destination, JobState.QUEUED.value, request_id, sender, recipient, t, t),
            )
            assert cursor.lastrowid is not None
            conn.execute(_EVENT, (cursor.lastrowid, t, JobState.QUEUED.value, None))
            return self._require(cursor.lastrowid)

    def get(self, job_id: int) -> Job | None:
        if not 1 <= job_id <= MAX_JOB_ID:
            return None  # no such id can exist (and SQLite cannot hold the number)
        return self._one("WHERE id = ?", (job_id,))

    def transition(self, job_id: int, state: JobState, *, reason: str | None = None) -> Job:
        """``job_id`` moved to ``state``; a job starts (or resumes) only while no other job is current."""
        state = JobState(state)
        with self._write() as conn:
            job = self._require(job_id)
            if state not in TRANSITIONS.get(job.state, frozenset()):
                raise MailbotError(f"job {job_id} is {job.state}; it cannot become {state}")
            current = self.current() if state is JobState.RUNNING else None
            if current is not None and current.id != job_id:
                raise MailbotError(f"job {job_id} cannot start: job {current.id} is {current.state}")
            changed = self._set(conn, job, state=state, reason=reason)
            conn.execute(_EVENT, (job_id, changed.updated_t, state.value, reason))
            return changed

    def progress(self, job_id: int, leg: int, last_junction: str | None) -> Job:
        """Route progress of the current job, so a restart can resume where the robot was; ``leg``
        may go down, as a replanned route counts its legs afresh. Not an event in ``history``."""
        if leg < 0:
            raise ValueError(f"leg must be 0 or more, not {leg}")
        with self._write() as conn:
            job = self._require(job_id)
            if job.state not in CURRENT_STATES:
                raise MailbotError(f"job {job_id} is {job.state}; only a current job makes progress")
            return self._set(conn, job, leg=leg, last_junction=last_junction)

    def current(self) -> Job | None:
        """The running or paused job: after a restart, the one the robot was carrying out."""
        return self._one("WHERE state IN (?, ?)", tuple(CURRENT_STATES))

    def next_queued(self) -> Job | None:
        """The queued job that arrived first."""
        return self._one("WHERE state = ?", (JobState.QUEUED.value,))

    def jobs(self, states: Iterable[JobState] | None = None, limit: int = 100) -> list[Job]:
        """Up to ``limit`` jobs in ``states`` (all states if None), the latest to arrive first."""
        if limit < 0:
            raise ValueError(f"limit must be 0 or more, not {limit}")
        wanted = (
            [s.value for s in JobState] if states is None else sorted({JobState(s).value for s in states})
        )
        marks = ", ".join("?" * len(wanted))
        return self._select(f"WHERE state IN ({marks}) ORDER BY id DESC LIMIT ?", (*wanted, limit))

    def history(self, job_id: int) -> list[tuple[float, str, str | None]]:
        """``(t, state, reason)`` for each state the job has entered, oldest first."""
        self._require(job_id)
        with self._guard() as conn:
            rows = conn.execute("SELECT t, state, reason FROM events WHERE job_id = ? ORDER BY id", (job_id,))
            return [(t, state, reason) for t, state, reason in rows]

    def service_state(self, key: str) -> Any:
        """What the service saved under ``key`` (None if nothing): it outlives the process."""
        with self._guard() as conn:
            row = conn.execute("SELECT value FROM service_state WHERE key = ?", (key,)).fetchone()
        return None if row is None else json.loads(row[0])

    def save_service_state(self, key: str, value: Any) -> None:
        """Keep ``value`` (JSON-able) under ``key``, durably, before returning."""
        with self._write() as conn:
            conn.execute(
                "INSERT INTO service_state (key, value) VALUES (?, ?)"
                " ON CONFLICT (key) DO UPDATE SET value = excluded.value",
                (key, json.dumps(value)),
            )

    def close(self) -> None:
        self._conn.close()

    def __enter__(self) -> JobStore:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _error(path: Path, exc: sqlite3.DatabaseError) -> MailbotError:
    code = "_".join(getattr(exc, "sqlite_errorname", "").split("_")[:2])
    return MailbotError(f"{path}: " + _SQLITE_ERRORS.get(code, "cannot use the job file ({})").format(exc))
