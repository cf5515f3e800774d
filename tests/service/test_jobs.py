"""The job store: its state machine, persistence, surviving ``kill -9``, and refusing bad files."""

from __future__ import annotations

import os
import re
import select
import signal
import sqlite3
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from mailbot.errors import MailbotError
from mailbot.service.jobs import MAX_QUEUED_JOBS, TRANSITIONS, JobState, JobStore

ROOT = Path(__file__).resolve().parents[2]
#: The transitions that bring a new job to each state.
ROUTE_TO = {
    JobState.QUEUED: [],
    JobState.RUNNING: [JobState.RUNNING],
    JobState.PAUSED: [JobState.RUNNING, JobState.PAUSED],
    JobState.DELIVERED: [JobState.RUNNING, JobState.DELIVERED],
    JobState.FAILED: [JobState.RUNNING, JobState.FAILED],
    JobState.CANCELLED: [JobState.CANCELLED],
}
TERMINAL = [JobState.DELIVERED, JobState.FAILED, JobState.CANCELLED]


@pytest.fixture
def store(tmp_path: Path) -> Iterator[JobStore]:
    with JobStore.open(tmp_path / "jobs.db") as opened:
        yield opened


def clock(*times: float) -> Iterator[float]:
    return iter(times)


def test_lifecycle_records_progress_history_and_the_injected_times(tmp_path: Path) -> None:
    times = clock(10.0, 11.0, 12.0, 13.0)
    with JobStore.open(tmp_path / "jobs.db", now=lambda: next(times)) as jobs:
        job = jobs.add("Herzberg", origin="Mackenzie", request_id="r1", sender="ann", recipient="bob")
        assert (job.state, job.leg, job.last_junction, job.created_t, job.updated_t) == (
            JobState.QUEUED,
            0,
            None,
            10.0,
            10.0,
        )
        assert jobs.transition(job.id, JobState.RUNNING).state is JobState.RUNNING
        moved = jobs.progress(job.id, 2, "Nicol")
        assert (moved.leg, moved.last_junction, moved.updated_t) == (2, "Nicol", 12.0)
        done = jobs.transition(job.id, JobState.DELIVERED, reason="handed to the front desk")
        assert jobs.get(job.id) == done
        assert done.as_dict() == {
            "id": job.id,
            "origin": "Mackenzie",
            "destination": "Herzberg",
            "state": "delivered",
            "reason": "handed to the front desk",
            "leg": 2,
            "last_junction": "Nicol",
            "request_id": "r1",
            "sender": "ann",
            "recipient": "bob",
            "created_t": 10.0,
            "updated_t": 13.0,
        }
        assert type(done.as_dict()["state"]) is str
        assert jobs.history(job.id) == [
            (10.0, "queued", None),
            (11.0, "running", None),
            (13.0, "delivered", "handed to the front desk"),
        ]
        assert jobs.current() is None


def test_every_disallowed_transition_is_refused_naming_the_job(store: JobStore) -> None:
    refused = 0
    for start, route in ROUTE_TO.items():
        job = store.add(f"to {start}")
        for state in route:
            store.transition(job.id, state)
        for target in JobState:
            if target in TRANSITIONS.get(start, frozenset()):
                continue
            with pytest.raises(MailbotError, match=f"^job {job.id} is {start}; it cannot become {target}$"):
                store.transition(job.id, target)
            refused += 1
            assert store.get(job.id) == store.jobs()[0]  # nothing else changed
            assert store.get(job.id).state is start  # type: ignore[union-attr]
        assert len(store.history(job.id)) == 1 + len(route)
        if start in (JobState.RUNNING, JobState.PAUSED):
            store.transition(job.id, JobState.CANCELLED)  # let the next job become current
    assert refused == 6 * 6 - 9


@pytest.mark.parametrize("terminal", TERMINAL)
def test_terminal_states_cannot_change(store: JobStore, terminal: JobState) -> None:
    job = store.add("Herzberg")
    for state in ROUTE_TO[terminal]:
        store.transition(job.id, state)
    before = store.get(job.id)
    for target in JobState:
        with pytest.raises(MailbotError, match=f"job {job.id} is {terminal}"):
            store.transition(job.id, target)
    with pytest.raises(MailbotError, match=f"job {job.id} is {terminal}"):
        store.progress(job.id, 3, "Nicol")
    assert store.get(job.id) == before


def test_the_exact_message_for_a_delivered_job(store: JobStore) -> None:
    job = store.add("Herzberg")
    store.transition(job.id, JobState.RUNNING)
    store.transition(job.id, JobState.DELIVERED)
    with pytest.raises(MailbotError) as caught:
        store.transition(job.id, JobState.PAUSED)
    assert caught.value.lines == [f"job {job.id} is delivered; it cannot become paused"]


def test_progress_only_for_the_current_job(store: JobStore) -> None:
    job = store.add("Herzberg")
    with pytest.raises(MailbotError, match=f"job {job.id} is queued"):
        store.progress(job.id, 1, "Nicol")
    store.transition(job.id, JobState.RUNNING)
    store.transition(job.id, JobState.PAUSED)
    assert store.progress(job.id, 1, "Nicol").leg == 1
    assert store.get(job.id).last_junction == "Nicol"  # type: ignore[union-attr]


def test_only_one_job_is_running_or_paused(store: JobStore) -> None:
    first, second = store.add("Herzberg"), store.add("Nicol")
    store.transition(first.id, JobState.RUNNING)
    with pytest.raises(MailbotError, match=f"^job {second.id} cannot start: job {first.id} is running$"):
        store.transition(second.id, JobState.RUNNING)
    store.transition(first.id, JobState.PAUSED)
    assert store.current() == store.get(first.id)
    with pytest.raises(MailbotError, match=f"^job {second.id} cannot start: job {first.id} is paused$"):
        store.transition(second.id, JobState.RUNNING)
    assert store.get(second.id).state is JobState.QUEUED  # type: ignore[union-attr]
    store.transition(first.id, JobState.RUNNING)  # resuming itself is no conflict
    store.transition(first.id, JobState.FAILED, reason="bumper stuck")
    assert store.current() is None
    store.transition(second.id, JobState.RUNNING)
    assert store.current() == store.get(second.id)


def test_next_queued_is_first_come_first_served_even_if_the_clock_jumps_back(tmp_path: Path) -> None:
    times = clock(1_700_000_000.0, 1_000.0, 1_000.0, 5.0, 6.0)  # NTP syncing in between
    with JobStore.open(tmp_path / "jobs.db", now=lambda: next(times)) as store:
        a, b, c = store.add("A"), store.add("B"), store.add("C")
        assert store.next_queued() == a
        store.transition(a.id, JobState.CANCELLED)
        assert store.next_queued() == b
        store.transition(b.id, JobState.RUNNING)
        assert store.next_queued() == c


def test_an_empty_store_has_no_jobs(store: JobStore) -> None:
    assert (store.current(), store.next_queued(), store.jobs()) == (None, None, [])


def test_a_repeated_request_id_returns_the_first_job_unchanged(store: JobStore) -> None:
    first = store.add("Herzberg", request_id="mqtt-42", sender="ann")
    again = store.add("Nicol", request_id="mqtt-42", sender="zed")
    assert again == first
    store.transition(first.id, JobState.RUNNING)
    assert store.add("Herzberg", request_id="mqtt-42") == store.get(first.id)
    other = store.add("Herzberg", request_id="mqtt-43")
    anonymous = [store.add("Herzberg"), store.add("Herzberg")]
    assert len({first.id, other.id, *(j.id for j in anonymous)}) == 4
    assert len(store.jobs()) == 4
    assert len(store.history(first.id)) == 2


def test_jobs_filters_by_state_newest_first(store: JobStore) -> None:
    ids = [store.add(f"room {n}").id for n in range(5)]
    store.transition(ids[0], JobState.CANCELLED)
    store.transition(ids[1], JobState.RUNNING)
    store.transition(ids[1], JobState.DELIVERED)
    store.transition(ids[2], JobState.RUNNING)
    assert [j.id for j in store.jobs()] == ids[::-1]
    assert [j.id for j in store.jobs([JobState.QUEUED])] == [ids[4], ids[3]]
    assert [j.id for j in store.jobs([JobState.DELIVERED, JobState.CANCELLED])] == [ids[1], ids[0]]
    assert [j.id for j in store.jobs(iter([JobState.RUNNING]))] == [ids[2]]
    assert store.jobs([]) == []
    assert [j.id for j in store.jobs(limit=2)] == [ids[4], ids[3]]
    assert store.jobs([JobState.PAUSED]) == []


def test_an_unknown_job_is_named(store: JobStore) -> None:
    assert store.get(99) is None
    for call in (
        lambda: store.transition(99, JobState.RUNNING),
        lambda: store.progress(99, 1, "Nicol"),
        lambda: store.history(99),
    ):
        with pytest.raises(MailbotError, match=r"^job 99: no such job$"):
            call()


def test_a_job_needs_a_destination(store: JobStore) -> None:
    with pytest.raises(MailbotError, match="destination"):
        store.add("")
    assert store.jobs() == []


def test_jobs_persist_across_close_and_reopen(tmp_path: Path) -> None:
    path = tmp_path / "state" / "mailbot" / "jobs.db"
    with JobStore.open(path) as store:
        job = store.add("Herzberg", request_id="r1")
        store.transition(job.id, JobState.RUNNING, reason="go")
        store.progress(job.id, 3, "Tory")
        queued = store.add("Nicol")
        before, history = store.current(), store.history(job.id)
    with JobStore.open(path) as store:
        assert store.current() == before
        assert store.history(job.id) == history
        assert store.next_queued() == queued
        assert store.add("Herzberg", request_id="r1") == before
        assert store.add("Loeb").id > queued.id
    raw = sqlite3.connect(path)
    try:
        assert raw.execute("PRAGMA user_version").fetchone() == (2,)
        assert raw.execute("PRAGMA journal_mode").fetchone() == ("wal",)
    finally:
        raw.close()


KILLED_WHILE_SLEEPING = """
import sys, time
from pathlib import Path
from mailbot.service.jobs import JobState, JobStore
store = JobStore.open(Path(sys.argv[1]))
job = store.add("Herzberg", origin="Mackenzie", request_id="req-1")
store.transition(job.id, JobState.RUNNING, reason="started")
store.progress(job.id, 2, "Nicol")
print("ready", job.id, flush=True)
time.sleep(60)
"""

KILLED_WHILE_WRITING = """
import sys
from pathlib import Path
from mailbot.service.jobs import JobState, JobStore
store = JobStore.open(Path(sys.argv[1]))
job = store.add("Herzberg")
store.transition(job.id, JobState.RUNNING)
leg = 0
while True:
    leg += 1
    store.progress(job.id, leg, f"J{leg}")
    if leg == 5:
        print("looping", job.id, flush=True)
"""


def start_and_kill(script: str, path: Path, word: str) -> int:
    """Runs ``script`` on ``path``, SIGKILLs it once it has printed ``word``; returns the job id."""
    child = subprocess.Popen(
        [sys.executable, "-c", script, str(path)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout is not None
        ready, _, _ = select.select([child.stdout], [], [], 30.0)
        assert ready, "the child did not start"
        line = child.stdout.readline().split()
        assert line[:1] == [word], child.stderr.read() if child.stderr else line
        if word == "looping":
            time.sleep(0.2)  # well inside the loop of writes
        assert child.poll() is None, "the child ended by itself"
        child.send_signal(signal.SIGKILL)
        assert child.wait(10) == -signal.SIGKILL
        return int(line[1])
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        for stream in (child.stdout, child.stderr):
            if stream is not None:
                stream.close()


def test_a_job_survives_kill_9(tmp_path: Path) -> None:
    path = tmp_path / "jobs.db"
    job_id = start_and_kill(KILLED_WHILE_SLEEPING, path, "ready")
    assert path.with_name("jobs.db-wal").exists()  # the writes were never checkpointed
    with JobStore.open(path) as store:
        job = store.current()
        assert job is not None and job.id == job_id
        assert (job.state, job.leg, job.last_junction) == (JobState.RUNNING, 2, "Nicol")
        assert (job.origin, job.destination, job.request_id) == ("Mackenzie", "Herzberg", "req-1")
        assert [(state, reason) for _, state, reason in store.history(job_id)] == [
            ("queued", None),
            ("running", "started"),
        ]


def test_kill_9_in_the_middle_of_writes_leaves_a_whole_write(tmp_path: Path) -> None:
    path = tmp_path / "jobs.db"
    job_id = start_and_kill(KILLED_WHILE_WRITING, path, "looping")
    with JobStore.open(path) as store:
        job = store.get(job_id)
        assert job is not None and job.state is JobState.RUNNING
        assert job.leg >= 5 and job.last_junction == f"J{job.leg}"  # a leg and junction written together
    raw = sqlite3.connect(path)
    try:
        assert raw.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
    finally:
        raw.close()


def test_a_text_file_is_not_a_job_file(tmp_path: Path) -> None:
    path = tmp_path / "jobs.db"
    text = "robot_id = 'mailbot-1'\n" * 40
    path.write_text(text)
    with pytest.raises(MailbotError) as caught:
        JobStore.open(path)
    assert caught.value.lines == [f"{path}: not a mailbot job file (file is not a database)"]
    assert path.read_text() == text


def test_a_directory_is_not_a_job_file(tmp_path: Path) -> None:
    path = tmp_path / "jobs.db"
    path.mkdir()
    with pytest.raises(MailbotError) as caught:
        JobStore.open(path)
    assert caught.value.lines == [f"{path}: is a directory, not a job file"]


def test_a_parent_that_is_a_file_is_named(tmp_path: Path) -> None:
    (tmp_path / "state").write_text("")
    path = tmp_path / "state" / "jobs.db"
    with pytest.raises(MailbotError) as caught:
        JobStore.open(path)
    assert len(caught.value.lines) == 1 and caught.value.lines[0].startswith(f"{path}: cannot create")


def test_another_schema_version_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "jobs.db"
    with JobStore.open(path) as store:
        store.add("Herzberg")
    raw = sqlite3.connect(path)
    raw.execute("PRAGMA user_version = 7")
    raw.close()
    with pytest.raises(MailbotError) as caught:
        JobStore.open(path)
    assert caught.value.lines == [f"{path}: job file schema version 7, this mailbot reads 2"]


def test_a_version_1_file_is_upgraded_in_place_with_its_jobs(tmp_path: Path) -> None:
    """The first job files held jobs only; version 2 adds the service's own state."""
    path = tmp_path / "jobs.db"
    with JobStore.open(path) as store:
        job = store.add("Herzberg")
    raw = sqlite3.connect(path)
    raw.execute("DROP TABLE service_state")
    raw.execute("PRAGMA user_version = 1")
    raw.commit()
    raw.close()
    with JobStore.open(path) as store:
        assert store.get(job.id) == job
        assert store.service_state("estop") is None
        store.save_service_state("estop", True)
    with JobStore.open(path) as store:
        assert store.service_state("estop") is True


def test_another_programs_database_is_refused_and_left_alone(tmp_path: Path) -> None:
    path = tmp_path / "photos.db"
    raw = sqlite3.connect(path)
    raw.execute("CREATE TABLE photos (name TEXT)")
    raw.commit()
    raw.close()
    with pytest.raises(MailbotError, match=f"^{re.escape(str(path))}: not a mailbot job file"):
        JobStore.open(path)
    raw = sqlite3.connect(path)
    try:
        assert raw.execute("PRAGMA journal_mode").fetchone() == ("delete",)
        assert raw.execute("SELECT name FROM sqlite_master").fetchall() == [("photos",)]
    finally:
        raw.close()


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads and writes any file")
def test_a_read_only_file_is_named(tmp_path: Path) -> None:
    path = tmp_path / "jobs.db"
    JobStore.open(path).close()
    path.chmod(0o444)
    with pytest.raises(MailbotError) as caught:
        JobStore.open(path)
    assert caught.value.lines == [f"{path}: cannot read and write the job file: permission denied"]


def test_the_queue_is_bounded_and_an_overflow_is_refused(tmp_path: Path) -> None:
    with JobStore.open(tmp_path / "jobs.db") as store:
        for i in range(MAX_QUEUED_JOBS):
            store.add("Canal", request_id=f"r{i}")
        assert store.add("Canal", request_id="r7").id == 8  # a redelivered command is no new job
        with pytest.raises(MailbotError) as caught:
            store.add("Canal", request_id="one-too-many")
        assert caught.value.lines == [
            f"the queue is full: {MAX_QUEUED_JOBS} jobs are waiting; cancel some first"
        ]
        assert len(store.jobs([JobState.QUEUED], limit=1000)) == MAX_QUEUED_JOBS
        store.transition(1, JobState.CANCELLED)
        assert store.add("Canal", request_id="now-there-is-room").state is JobState.QUEUED
