"""The dispatch database on SQLite and PostgreSQL: the migration makes exactly the models' schema,
its constraints hold, a reopened database keeps its rows and is not migrated again, and a database
that is not ours (another program's, a newer mailbot's, not a database, not reachable) is refused
in one line and left as it was."""

from __future__ import annotations

import datetime as dt
import sqlite3
import threading
from pathlib import Path
from typing import Any

import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import Column, Integer, MetaData, Table, inspect, select, text
from sqlalchemy.exc import IntegrityError, StatementError

from mailbot.dispatch import database as database_module
from mailbot.dispatch.database import Database, default_url, migration_config, open_database
from mailbot.dispatch.models import Base, Request, RequestSource, RequestState
from mailbot.errors import MailbotError
from tests.dispatch.conftest import NOW, PostgresServer, raw_engine
from tests.service.broker import free_port

TABLES = {"requests", "robots", "assignments", "audit_events"}


def _request(**changes: Any) -> Request:
    values: dict[str, Any] = {
        "origin": "Loeb",
        "destination": "Canal",
        "sender": "alice",
        "recipient": "bob",
        "state": RequestState.QUEUED,
        "created_t": NOW,
        "updated_t": NOW,
        "source": RequestSource.CLI,
    }
    return Request(**(values | changes))


def _revisions(url: str) -> list[str]:
    engine = raw_engine(url)
    try:
        with engine.connect() as conn:
            return [row[0] for row in conn.execute(text("SELECT version_num FROM alembic_version"))]
    finally:
        engine.dispose()


def test_the_migration_makes_exactly_the_models_schema(database: Database) -> None:
    with database.engine.connect() as conn:
        assert set(inspect(conn).get_table_names()) == TABLES | {"alembic_version"}
        assert compare_metadata(MigrationContext.configure(conn), Base.metadata) == []


def test_the_schema_comparison_does_see_a_difference(database: Database) -> None:
    """The check above can fail: a model the migration did not make is reported."""
    extra = MetaData()
    for table in Base.metadata.tables.values():
        table.to_metadata(extra)
    Table("requests", extra, Column("priority", Integer), extend_existing=True)
    with database.engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), extra)
    assert [(d[0], d[2], d[3].name) for d in diff] == [("add_column", "requests", "priority")]


def test_constraints_have_stable_names_and_hold(database: Database) -> None:
    with database.engine.connect() as conn:
        found = inspect(conn)
        checks = {c["name"] for t in TABLES for c in found.get_check_constraints(t)}
        keys = {k["name"] for t in TABLES for k in found.get_foreign_keys(t)}
        assert found.get_pk_constraint("requests")["name"] == "pk_requests"
        assert found.get_unique_constraints("assignments")[0]["name"] == "uq_assignments_order_id"
    assert checks == {
        "ck_requests_request_state",
        "ck_requests_request_source",
        "ck_robots_battery_fraction",
        "ck_assignments_order_update_id",
        "ck_assignments_assignment_state",
    }
    assert keys == {
        "fk_assignments_request_id_requests",
        "fk_assignments_robot_serial_robots",
        "fk_audit_events_request_id_requests",
    }
    columns = "origin, destination, sender, recipient, state, created_t, updated_t, source"
    row = "'Loeb', 'Canal', 'a', 'b', :state, :t, :t, 'cli'"
    with pytest.raises(IntegrityError), database.engine.begin() as conn:  # the CHECK on the state
        conn.execute(text(f"INSERT INTO requests ({columns}) VALUES ({row})"), {"state": "lost", "t": NOW})
    with pytest.raises(IntegrityError), database.engine.begin() as conn:  # foreign keys, on SQLite too
        event = (
            "INSERT INTO audit_events (t, actor, action, request_id, detail) VALUES (:t, 'x', 'y', 99, '')"
        )
        conn.execute(text(event), {"t": NOW})
    with database.engine.begin() as conn:  # and the same row with a real state is taken
        conn.execute(text(f"INSERT INTO requests ({columns}) VALUES ({row})"), {"state": "queued", "t": NOW})


def test_times_are_kept_in_utc_and_a_naive_time_is_refused(database: Database) -> None:
    ottawa = dt.timezone(dt.timedelta(hours=-5))
    with database.transaction() as session:
        session.add(_request(created_t=NOW.astimezone(ottawa)))
    with database.transaction() as session:
        stored = session.scalars(select(Request)).one()
    assert stored.created_t == NOW and stored.created_t.tzinfo is dt.UTC
    with pytest.raises(StatementError, match="naive datetime"), database.transaction() as session:
        session.add(_request(created_t=dt.datetime(2026, 3, 2, 9, 30)))  # naive: the point


def test_a_reopened_database_keeps_its_rows_and_is_not_migrated_again(
    db_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    with open_database(db_url) as db, db.transaction() as session:
        session.add(_request(sender="carol"))

    def no_upgrade(*args: object, **kwargs: object) -> None:
        raise AssertionError("a database at head was migrated again")

    monkeypatch.setattr(database_module.command, "upgrade", no_upgrade)
    with open_database(db_url) as db, db.transaction() as session:
        assert [r.sender for r in session.scalars(select(Request))] == ["carol"]
    assert _revisions(db_url) == ["0002"]


def test_a_database_at_an_older_revision_is_upgraded(db_url: str) -> None:
    with open_database(db_url) as db, db.engine.begin() as conn:
        command.downgrade(migration_config(conn), "base")
    engine = raw_engine(db_url)
    with engine.connect() as conn:
        assert set(inspect(conn).get_table_names()) == {"alembic_version"}
    engine.dispose()
    with open_database(db_url) as db, db.engine.connect() as conn:
        assert set(inspect(conn).get_table_names()) == TABLES | {"alembic_version"}
    assert _revisions(db_url) == ["0002"]


def test_a_database_from_a_newer_mailbot_is_refused_and_left_alone(db_url: str) -> None:
    with open_database(db_url) as db, db.transaction() as session:
        session.add(_request())
    engine = raw_engine(db_url)
    with engine.begin() as conn:
        conn.execute(text("UPDATE alembic_version SET version_num = '0042'"))
    engine.dispose()
    with pytest.raises(MailbotError) as refused:
        open_database(db_url)
    assert len(refused.value.lines) == 1
    line = refused.value.lines[0]
    assert "revision 0042, which this mailbot does not know (its newest is 0002)" in line
    assert "dispatch-test-secret" not in line and line.startswith(("sqlite:///", "postgresql://"))
    assert _revisions(db_url) == ["0042"]
    engine = raw_engine(db_url)
    with engine.connect() as conn:
        assert conn.execute(text("SELECT count(*) FROM requests")).scalar_one() == 1
    engine.dispose()


def test_another_programs_database_is_refused_and_left_alone(db_url: str) -> None:
    engine = raw_engine(db_url)
    with engine.begin() as conn:
        conn.execute(text("CREATE TABLE jobs (id INTEGER PRIMARY KEY)"))
    with pytest.raises(MailbotError, match=r"not a mailbot dispatch database: it has tables \(jobs\)"):
        open_database(db_url)
    with engine.connect() as conn:
        assert inspect(conn).get_table_names() == ["jobs"]
    engine.dispose()


def test_processes_opening_a_new_database_at_once_migrate_in_turn(db_url: str) -> None:
    start = threading.Barrier(3)
    failures: list[BaseException] = []

    def opener() -> None:
        start.wait()
        try:
            open_database(db_url).close()
        except BaseException as exc:
            failures.append(exc)

    threads = [threading.Thread(target=opener) for _ in range(3)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(120)
    assert failures == []
    assert _revisions(db_url) == ["0002"]


def test_sqlite_runs_with_wal_and_foreign_keys(tmp_path: Path) -> None:
    with (
        open_database(f"sqlite:///{tmp_path / 'new' / 'dir' / 'd.sqlite3'}") as db,
        db.engine.connect() as conn,
    ):
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar_one() == "wal"
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar_one() == 1
        assert conn.exec_driver_sql("PRAGMA synchronous").scalar_one() == 2  # FULL


def test_a_file_that_is_not_a_database_is_refused_and_left_alone(tmp_path: Path) -> None:
    notes = tmp_path / "notes.txt"
    notes.write_text("not a database\n" * 100)
    with pytest.raises(MailbotError) as refused:
        open_database(f"sqlite:///{notes}")
    assert refused.value.lines == [
        f"sqlite:///{notes}: cannot open the database: not an SQLite database (file is not a database)"
    ]
    assert notes.read_text() == "not a database\n" * 100


def test_the_robots_job_file_is_not_taken_for_a_dispatch_database(tmp_path: Path) -> None:
    jobs = tmp_path / "jobs.sqlite"
    with sqlite3.connect(jobs) as conn:
        conn.execute("CREATE TABLE events (id INTEGER PRIMARY KEY)")
        conn.execute("CREATE TABLE jobs (id INTEGER PRIMARY KEY)")
    conn.close()
    with pytest.raises(MailbotError) as refused:
        open_database(f"sqlite:///{jobs}")
    assert refused.value.lines == [
        f"sqlite:///{jobs}: not a mailbot dispatch database: it has tables (events, jobs)"
        " but no migration revision"
    ]


@pytest.mark.parametrize(
    ("url", "message"),
    [
        (
            "mysql://me:hunter2@db/mail",
            "mysql://me:***@db/mail: not an SQLite or PostgreSQL URL; use sqlite:///",
        ),
        (
            "postgresql+psycopg2://me:hunter2@db/mail",
            "postgresql+psycopg2://me:***@db/mail: not an SQLite or",
        ),
        ("not a url", "'not a url': not a database URL; use sqlite:///FILE or postgresql://"),
        ("sqlite://", "sqlite://: an in-memory database keeps nothing; name a file: sqlite:///FILE"),
        ("sqlite:///:memory:", "sqlite:///:memory:: an in-memory database keeps nothing"),
    ],
)
def test_a_url_mailbot_cannot_use_is_one_line(url: str, message: str) -> None:
    with pytest.raises(MailbotError) as refused:
        open_database(url)
    assert len(refused.value.lines) == 1 and refused.value.lines[0].startswith(message)
    assert "hunter2" not in refused.value.lines[0]


def test_a_directory_is_not_a_database_file(tmp_path: Path) -> None:
    with pytest.raises(MailbotError) as refused:
        open_database(f"sqlite:///{tmp_path}")
    assert refused.value.lines == [f"sqlite:///{tmp_path}: {tmp_path} is a directory, not a database file"]


def test_a_server_that_cannot_be_reached_is_one_line_with_the_password_masked() -> None:
    port = free_port()
    with pytest.raises(MailbotError) as refused:
        open_database(f"postgresql://me:hunter2@127.0.0.1:{port}/mail")
    [line] = refused.value.lines
    assert line.startswith(f"postgresql://me:***@127.0.0.1:{port}/mail: cannot connect: ")
    assert "Connection refused" in line and "hunter2" not in line


def test_a_wrong_password_is_one_line(postgres: PostgresServer) -> None:
    url = postgres.url("postgres", password="wrong-secret")
    with pytest.raises(MailbotError) as refused:
        open_database(url)
    [line] = refused.value.lines
    assert line.startswith(
        f"postgresql://{postgres.role}:***@127.0.0.1:{postgres.port}/postgres: cannot connect:"
    )
    assert "password authentication failed" in line and "wrong-secret" not in line


def test_the_default_database_is_a_file_in_the_users_data_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("MAILBOT_DISPATCH_DB", raising=False)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "data"))
    assert default_url() == f"sqlite:///{tmp_path}/data/mailbot/dispatch.sqlite3"
    monkeypatch.setenv("XDG_DATA_HOME", "relative/ignored")  # the XDG spec: only absolute paths count
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert default_url() == f"sqlite:///{tmp_path}/home/.local/share/mailbot/dispatch.sqlite3"
    monkeypatch.setenv("MAILBOT_DISPATCH_DB", "postgresql://dispatch@db.example/mail")
    assert default_url() == "postgresql://dispatch@db.example/mail"


def test_an_sqlite_file_is_named_as_given(tmp_path: Path) -> None:
    odd = tmp_path / "mail room: 2%"
    odd.mkdir()
    with pytest.raises(MailbotError) as refused:
        open_database(f"sqlite:///{odd}")
    assert refused.value.lines == [f"sqlite:///{odd}: {odd} is a directory, not a database file"]
    with open_database(f"sqlite:///{odd / 'dispatch.sqlite3'}"):
        assert (odd / "dispatch.sqlite3").is_file()
