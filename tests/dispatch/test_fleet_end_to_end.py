"""The fleet as deployed: a real Mosquitto with the shipped config and ACL over TLS, two simulated
robots' services (`mailbot run --sim --fast`) and the dispatcher (`mailbot dispatch`), each a
process with its own account. Ten requests, half from `mailbot request add` and half from an
operator over MQTT, are all delivered."""

from __future__ import annotations

import contextlib
import json
import os
import socket
import sqlite3
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import select

from mailbot.dispatch.database import open_database
from mailbot.dispatch.models import Assignment, Request, RequestState
from tests.service.broker import Mosquitto, free_port
from tests.service.secure_broker import PASSWORDS, Pki
from tests.service.test_broker_security import Client, access, pki, secure

__all__ = ["pki", "secure"]  # the fixtures, shared with test_broker_security

REPO = Path(__file__).resolve().parents[2]
#: Short hops in the triangle Library, TunnelJunction, Azrieli/Tory (50.6, 50.6 and 87.6 m), so
#: that whichever robot is free is never far from the next pickup.
REQUESTS = [
    ("Library", "TunnelJunction"),
    ("Azrieli/Tory", "TunnelJunction"),
    ("TunnelJunction", "Library"),
    ("TunnelJunction", "Azrieli/Tory"),
    ("Library", "TunnelJunction"),
    ("Azrieli/Tory", "TunnelJunction"),
    ("TunnelJunction", "Library"),
    ("TunnelJunction", "Azrieli/Tory"),
    ("Library", "Azrieli/Tory"),
    ("Azrieli/Tory", "TunnelJunction"),
]


def _config(directory: Path, secure: Mosquitto, pki: Pki, account: str, service: str = "") -> Path:
    password = directory / f"{account}.password"
    password.write_text(PASSWORDS[account] + "\n")
    password.chmod(0o600)
    config = directory / f"{account}.toml"
    config.write_text(
        f'{service}[broker]\nhost = "127.0.0.1"\nport = {secure.port}\nusername = "{account}"\n'
        f'password_file = "{password}"\nca_file = "{pki.ca}"\n'
    )
    return config


@pytest.fixture
def processes() -> Iterator[list[subprocess.Popen[bytes]]]:
    started: list[subprocess.Popen[bytes]] = []
    yield started
    for process in started:
        process.terminate()
    for process in started:
        try:
            process.wait(10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(5)


def _start(processes: list[subprocess.Popen[bytes]], log: Path, *args: str) -> None:
    with log.open("wb") as out:
        processes.append(
            subprocess.Popen(
                [sys.executable, "-m", "mailbot.cli", *args],
                cwd=REPO,
                stdout=out,
                stderr=subprocess.STDOUT,
                env={**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONPATH": str(REPO)},
            )
        )


@pytest.mark.slow
def test_ten_requests_across_two_robots_through_the_broker_are_all_delivered(
    tmp_path: Path, secure: Mosquitto, pki: Pki, processes: list[subprocess.Popen[bytes]]
) -> None:
    db = f"sqlite:///{tmp_path / 'dispatch.sqlite3'}"
    # Two corners of the triangle (leaving a dock is tested in tests/bench/test_shift.py).
    for robot, at in (("robot-1", "Library"), ("robot-2", "Azrieli/Tory")):
        service = f'[service]\nrobot_id = "{robot}"\nstation_dwell_s = 5.0\n'
        config = _config(tmp_path, secure, pki, robot, service)
        _start(
            processes, tmp_path / f"{robot}.log",
            "run", "--sim", "--fast", "--at", at, "--seed", robot[-1],
            "--config", str(config), "--jobs", str(tmp_path / f"{robot}-jobs.sqlite"),
        )  # fmt: skip
    _start(
        processes, tmp_path / "dispatch.log",
        "dispatch", "--config", str(_config(tmp_path, secure, pki, "dispatcher")), "--db", db,
    )  # fmt: skip
    # Half the requests from the command line, on the dispatcher's database ...
    for origin, destination in REQUESTS[:5]:
        subprocess.run(
            [sys.executable, "-m", "mailbot.cli", "request", "add", "--from", origin, "--to", destination,
             "--sender", "Ann", "--recipient", "Bo", "--db", db],
            cwd=REPO, check=True, capture_output=True, timeout=60,
        )  # fmt: skip
    # ... and half from an operator over MQTT, each answered with the request it became.
    operator = Client(secure, access(secure, pki, "operator"))
    try:
        operator.subscribe("mailbot/v1/dispatch/answer/operator")
        for k, (origin, destination) in enumerate(REQUESTS[5:]):
            ask = {"id": f"op-{k}", "from": origin, "to": destination, "sender": "Cy", "recipient": "Di"}
            operator.publish("mailbot/v1/dispatch/request/operator", json.dumps(ask))
        deadline = time.monotonic() + 60
        while len(operator.on("mailbot/v1/dispatch/answer/operator")) < 5 and time.monotonic() < deadline:
            time.sleep(0.1)
        answers = operator.on("mailbot/v1/dispatch/answer/operator")
        assert [a["id"] for a in answers] == [f"op-{k}" for k in range(5)], _logs(tmp_path)
        assert all(a["accepted"] for a in answers)
        bad = {"id": "op-bad", "from": "CTTC", "to": "Atlantis", "sender": "Cy", "recipient": "Di"}
        operator.publish("mailbot/v1/dispatch/request/operator", json.dumps(bad))
    finally:
        pass
    deadline = time.monotonic() + 1200  # wall time: a guard for a loaded machine, not a target
    states: dict[str, int] = {}
    with open_database(db) as database:
        while time.monotonic() < deadline:
            with database.transaction() as session:
                requests = session.scalars(select(Request).order_by(Request.id)).all()
                states = {}
                for r in requests:
                    states[r.state.value] = states.get(r.state.value, 0) + 1
            if states.get("delivered") == len(REQUESTS):
                break
            for process in processes:
                assert process.poll() is None, _logs(tmp_path)
            time.sleep(1.0)
        assert states == {"delivered": len(REQUESTS)}, f"{states}\n{_logs(tmp_path)}"
        with database.transaction() as session:
            robots = {a.robot_serial for a in session.scalars(select(Assignment))}
            assert robots == {"robot-1", "robot-2"}  # both carried mail
            assert all(r.state is RequestState.DELIVERED for r in session.scalars(select(Request)))
    refused = [a for a in operator.on("mailbot/v1/dispatch/answer/operator") if a["id"] == "op-bad"]
    assert refused and refused[0]["accepted"] is False and "Atlantis" in refused[0]["reason"]
    operator.close()


def _logs(directory: Path) -> str:
    parts: list[Any] = []
    for log in sorted(directory.glob("*.log")):
        parts.append(f"--- {log.name}\n" + "\n".join(log.read_text(errors="replace").splitlines()[-30:]))
    return "\n".join(parts)


class Wifi:
    """A TCP relay between a robot and the broker that can be cut and restored, as wifi is: cut,
    the robot's connection drops and new ones are refused; restored, it connects again."""

    def __init__(self, upstream_port: int) -> None:
        self.upstream_port = upstream_port
        self.port = free_port()
        self._pairs: list[socket.socket] = []
        self._listener: socket.socket | None = None
        self._lock = threading.Lock()
        self.restore()

    def restore(self) -> None:
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind(("127.0.0.1", self.port))
        listener.listen(8)
        self._listener = listener
        threading.Thread(target=self._accept, args=(listener,), daemon=True).start()

    def cut(self) -> None:
        with self._lock:
            listener, self._listener = self._listener, None
            pairs, self._pairs = self._pairs, []
        if listener is not None:
            with contextlib.suppress(OSError):
                listener.shutdown(socket.SHUT_RDWR)  # wakes the thread in accept(): close alone may not
            listener.close()
        for sock in pairs:
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)
            sock.close()

    def _accept(self, listener: socket.socket) -> None:
        while True:
            try:
                robot, _ = listener.accept()
            except OSError:
                return
            broker = socket.create_connection(("127.0.0.1", self.upstream_port))
            with self._lock:
                self._pairs += [robot, broker]
            for a, b in ((robot, broker), (broker, robot)):
                threading.Thread(target=self._pipe, args=(a, b), daemon=True).start()

    @staticmethod
    def _pipe(source: socket.socket, sink: socket.socket) -> None:
        try:
            while data := source.recv(65536):
                sink.sendall(data)
        except OSError:
            pass
        finally:
            for sock in (source, sink):
                with contextlib.suppress(OSError):
                    sock.shutdown(socket.SHUT_RDWR)


def _remembered(jobs: Path) -> Any:
    """Where the robot's service last recorded it (its job file), read without disturbing it."""
    with contextlib.closing(sqlite3.connect(f"file:{jobs}?mode=ro", uri=True, timeout=5)) as conn:
        row = conn.execute("SELECT value FROM service_state WHERE key = 'place'").fetchone()
    return None if row is None else json.loads(row[0])


def _request_states(database: Any) -> list[str]:
    with database.transaction() as session:
        return [r.state.value for r in session.scalars(select(Request).order_by(Request.id))]


def _add(db: str, origin: str, destination: str) -> None:
    subprocess.run(
        [sys.executable, "-m", "mailbot.cli", "request", "add", "--from", origin, "--to", destination,
         "--sender", "Ann", "--recipient", "Bo", "--db", db],
        cwd=REPO, check=True, capture_output=True, timeout=60,
    )  # fmt: skip


def _until(condition: Any, timeout_s: float, what: str, directory: Path) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = condition()
        if got:
            return got
        time.sleep(0.2)
    raise AssertionError(f"not within {timeout_s} s: {what}\n{_logs(directory)}")


@pytest.mark.slow
def test_a_robot_out_of_wifi_finishes_its_order_and_takes_the_next_when_back(
    tmp_path: Path, secure: Mosquitto, pki: Pki, processes: list[subprocess.Popen[bytes]]
) -> None:
    db = f"sqlite:///{tmp_path / 'dispatch.sqlite3'}"
    wifi = Wifi(secure.port)
    jobs = tmp_path / "robot-1-jobs.sqlite"
    service = '[service]\nrobot_id = "robot-1"\nstation_dwell_s = 5.0\n'
    config = _config(tmp_path, secure, pki, "robot-1", service)
    config.write_text(config.read_text().replace(f"port = {secure.port}", f"port = {wifi.port}"))
    _start(
        processes, tmp_path / "robot-1.log",
        "run", "--sim", "--fast", "--at", "Robertson", "--config", str(config), "--jobs", str(jobs),
    )  # fmt: skip
    _start(
        processes, tmp_path / "dispatch.log",
        "dispatch", "--config", str(_config(tmp_path, secure, pki, "dispatcher")), "--db", db,
    )  # fmt: skip
    with open_database(db) as database:
        _add(db, "Robertson", "Nicol")  # picked up where it stands, then two hallways
        _until(
            lambda: _request_states(database) == ["underway"], 120, "the first request under way", tmp_path
        )
        wifi.cut()
        # Out of wifi: it drives its released order to the end, alone.
        at_nicol = {"station": "Nicol", "behind": None, "ahead": None}
        _until(lambda: _remembered(jobs) == at_nicol, 300, "the robot at Nicol", tmp_path)
        # It was out of wifi all along: the dispatcher has not heard it deliver.
        assert _request_states(database) == ["underway"]
        # A request made while it is away waits for it (the dispatcher heard its last will) ...
        _add(db, "Nicol", "CTTC")
        time.sleep(3.0)
        assert _request_states(database) == ["underway", "queued"]
        # ... and reaches it when it is back; the first is reported delivered then too.
        wifi.restore()
        _until(lambda: _request_states(database)[0] == "delivered", 60, "the first delivered", tmp_path)
        _until(
            lambda: _request_states(database) == ["delivered", "delivered"], 300, "both delivered", tmp_path
        )
    wifi.cut()
