"""``mailbot run`` as a process: killed with SIGKILL mid-delivery, stopped with SIGTERM, fed a
command while it was away from the broker, and driving the OI emulator over a real pty (the
hardware-in-the-loop delivery)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import paho.mqtt.client as mqtt
import pytest
import serial

from mailbot.robot import oi
from mailbot.service.jobs import JobState, JobStore
from tests.service.broker import Mosquitto

MAILBOT = [sys.executable, "-m", "mailbot.cli"]


@pytest.fixture
def env(tmp_path: Path) -> dict[str, str]:
    """No user or system config: each test's own file (empty = the defaults)."""
    config = tmp_path / "mailbot.toml"
    config.write_text("")
    return {**os.environ, "MAILBOT_CONFIG": str(config), "PYTHONUNBUFFERED": "1"}


def start(args: list[str], env: dict[str, str], log: Path) -> subprocess.Popen[bytes]:
    with log.open("wb") as out:
        return subprocess.Popen([*MAILBOT, *args], env=env, stdout=out, stderr=subprocess.STDOUT)


def wait_for(condition: object, timeout_s: float, what: str, interval_s: float = 0.02) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if callable(condition) and condition():
            return
        time.sleep(interval_s)
    raise AssertionError(f"{what}: not within {timeout_s} s")


def job_state(path: Path, job_id: int) -> tuple[JobState, int, str | None] | None:
    with JobStore.open(path) as jobs:
        job = jobs.get(job_id)
    return (job.state, job.leg, job.last_junction) if job is not None else None


def add_job(path: Path, destination: str) -> int:
    with JobStore.open(path) as jobs:
        return jobs.add(destination).id


@pytest.fixture
def processes() -> Iterator[list[subprocess.Popen[bytes]]]:
    started: list[subprocess.Popen[bytes]] = []
    yield started
    for process in started:
        if process.poll() is None:
            process.kill()
            process.wait(10)


@pytest.mark.slow
def test_kill_9_mid_delivery_and_a_restart_find_the_job_with_its_state(
    tmp_path: Path, env: dict[str, str], processes: list[subprocess.Popen[bytes]]
) -> None:
    db = tmp_path / "jobs.sqlite"
    job = add_job(db, "Frontenac")  # CTTC → Nicol → Mackenzie/Minto → Frontenac: three legs
    args = ["run", "--sim", "--fast", "--offline", "--at", "CTTC", "--jobs", str(db)]
    first = start(args, env, tmp_path / "first.log")
    processes.append(first)
    wait_for(lambda: (job_state(db, job) or (None, 0, None))[1] >= 1, 120, "the first junction passed")
    first.send_signal(signal.SIGKILL)
    assert first.wait(10) == -signal.SIGKILL
    state, leg, last = job_state(db, job) or (None, 0, None)
    assert state is JobState.RUNNING and leg >= 1 and last is not None  # as the killed process left it

    second = start(args, env, tmp_path / "second.log")
    processes.append(second)
    wait_for(lambda: (job_state(db, job) or (None,))[0] is JobState.PAUSED, 30, "the restart's recovery")
    second.send_signal(signal.SIGTERM)
    assert second.wait(30) == 0
    with JobStore.open(db) as jobs:
        paused = jobs.get(job)
        history = [h[1] for h in jobs.history(job)]
    assert paused is not None
    assert (paused.leg, paused.last_junction) == (leg, last)
    assert f"service restarted mid-delivery (leg {leg} after {last})" in (paused.reason or "")
    assert history == ["queued", "running", "paused"]
    log = (tmp_path / "second.log").read_text()
    assert f"job {job} was running when the service stopped: paused" in log
    assert "Traceback" not in log

    shown = subprocess.run(
        [*MAILBOT, "jobs", "show", str(job), "--jobs", str(db), "--json"], env=env, capture_output=True
    )
    assert shown.returncode == 0
    assert json.loads(shown.stdout)["state"] == "paused"


@pytest.mark.slow
def test_sigterm_mid_delivery_pauses_the_job_and_exits_0(
    tmp_path: Path, env: dict[str, str], processes: list[subprocess.Popen[bytes]]
) -> None:
    db = tmp_path / "jobs.sqlite"
    job = add_job(db, "Frontenac")
    service = start(
        ["run", "--sim", "--offline", "--at", "CTTC", "--jobs", str(db)], env, tmp_path / "run.log"
    )
    processes.append(service)
    wait_for(lambda: (job_state(db, job) or (None,))[0] is JobState.RUNNING, 30, "the job's start")
    service.send_signal(signal.SIGTERM)
    assert service.wait(10) == 0
    log = (tmp_path / "run.log").read_text()
    assert "SIGTERM: stopping" in log and "stopped; the robot is in Passive" in log
    with JobStore.open(db) as jobs:
        paused = jobs.get(job)
    assert paused is not None and paused.state is JobState.PAUSED
    assert paused.reason == "service stopped (SIGTERM)"


@pytest.mark.slow
@pytest.mark.parametrize(
    ("args", "config", "message"),
    [
        (["--sensors", "/tmp/x.sock"], "", "--sensors needs --port"),
        (["--fast"], "", "--fast needs --sim"),
        (["--sim", "--broker", "localhost:99999"], "", "--broker: port must be 1–65535"),
        (["--sim", "--at", "Atlantis"], "", "--at:"),
        (["--sim"], "[broker]\nport = 0\n", "[broker] port: must be 1–65535"),
        (["--sim"], "[service]\nbroker_host = 'pi'\n", "[service] broker_host: moved to [broker] host"),
        (["--sim"], "[broker]\nusername = 'robot-1'\n", "[broker] username: needs password_file"),
        (["--sim"], "[service]\nrobot_id = 'a\\u0000b'\n", "[service] robot_id: must be 1–64 letters"),
        (["--sim"], f"[service]\nrobot_id = '{'r' * 65}'\n", "[service] robot_id: must be 1–64 letters"),
        (["--sim"], "[service]\nspeed = 1\n", "unknown key 'speed'"),
        (["--sim"], "[service\n", "invalid TOML"),
    ],
)
def test_bad_arguments_and_config_give_one_line(
    tmp_path: Path, env: dict[str, str], args: list[str], config: str, message: str
) -> None:
    Path(env["MAILBOT_CONFIG"]).write_text(config)
    result = subprocess.run(
        [*MAILBOT, "run", "--offline", "--jobs", str(tmp_path / "j.sqlite"), *args]
        if "--broker" not in args
        else [*MAILBOT, "run", "--jobs", str(tmp_path / "j.sqlite"), *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr
    assert "Traceback" not in result.stderr + result.stdout


@pytest.mark.slow
def test_a_command_sent_while_the_service_was_away_arrives_when_it_reconnects(
    tmp_path: Path, env: dict[str, str], broker: Mosquitto, processes: list[subprocess.Popen[bytes]]
) -> None:
    db = tmp_path / "jobs.sqlite"
    args = [
        "run",
        "--sim",
        "--fast",
        "--at",
        "CTTC",
        "--jobs",
        str(db),
        "--broker",
        f"127.0.0.1:{broker.port}",
    ]
    states: list[dict[str, object]] = []
    watcher = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id="watcher")
    watcher.on_message = lambda c, u, m: states.append({"topic": m.topic, **json.loads(m.payload)})
    watcher.connect("127.0.0.1", broker.port)
    watcher.subscribe([("mailbot/v1/robot-1/#", 1), ("uagv/v2/mailbot/robot-1/connection", 1)])
    watcher.loop_start()
    try:
        first = start(args, env, tmp_path / "first.log")
        processes.append(first)
        wait_for(
            lambda: any(
                s["topic"].endswith("/connection") and s.get("connectionState") == "ONLINE" for s in states
            ),
            30,
            "the service's connection",
        )
        first.send_signal(signal.SIGKILL)
        first.wait(10)
        # While it is away, a sender asks for a delivery at QoS 1.
        command = json.dumps({"command": "deliver", "id": "req-7", "to": "Robertson"})
        watcher.publish("mailbot/v1/robot-1/command", command, qos=1).wait_for_publish(5)
        with JobStore.open(db) as jobs:
            assert jobs.jobs() == []  # nothing has taken it yet
        second = start(args, env, tmp_path / "second.log")
        processes.append(second)
        wait_for(lambda: bool(JobStore.open(db).jobs()), 30, "the queued command taken on reconnection")
        with JobStore.open(db) as jobs:
            (job,) = jobs.jobs()
        assert (job.destination, job.request_id) == ("Robertson", "req-7")
        wait_for(lambda: (job_state(db, job.id) or (None,))[0] is JobState.DELIVERED, 120, "the delivery")
        wait_for(
            lambda: any(s["topic"].endswith("/events") and s.get("kind") == "job" for s in states),
            10,
            "job events",
        )
        second.send_signal(signal.SIGTERM)
        assert second.wait(30) == 0
    finally:
        watcher.loop_stop()
        watcher.disconnect()
    retained = [s for s in states if s["topic"].endswith("/state")]
    assert retained and retained[-1]["activity"] in ("idle", "charging")


@pytest.mark.slow
def test_hardware_in_the_loop_delivery_over_the_oi_emulator(
    tmp_path: Path, env: dict[str, str], processes: list[subprocess.Popen[bytes]]
) -> None:
    """`mailbot emulate` on a pty and `mailbot run --port` with the real driver, in real time:
    CTTC to Robertson (about 50 m), then SIGTERM leaves the robot in Passive."""
    device, sensors, db = tmp_path / "create2", tmp_path / "sensors.sock", tmp_path / "jobs.sqlite"
    emulator = start(
        ["emulate", "--at", "CTTC", "--seed", "5", "--link", str(device), "--sensors", str(sensors)],
        env,
        tmp_path / "emulate.log",
    )
    processes.append(emulator)
    wait_for(lambda: device.is_symlink() and sensors.exists(), 30, "the emulator's device")
    job = add_job(db, "Robertson")
    service = start(
        [
            "run",
            "--port",
            str(device),
            "--sensors",
            str(sensors),
            "--offline",
            "--at",
            "CTTC",
            "--jobs",
            str(db),
        ],
        env,
        tmp_path / "run.log",
    )
    processes.append(service)
    wait_for(
        lambda: (job_state(db, job) or (None,))[0] not in (JobState.QUEUED, JobState.RUNNING),
        360,
        "the delivery",
        interval_s=0.5,
    )
    assert (job_state(db, job) or (None,))[0] is JobState.DELIVERED, (tmp_path / "run.log").read_text()
    service.send_signal(signal.SIGTERM)
    assert service.wait(30) == 0
    # The robot, asked over its own OI, is in Passive (packet 35: 1) with both wheels' requested
    # velocities (41, 42) at zero. Robertson has no dock, so it stands in the station's lane.
    with serial.Serial(os.path.realpath(device), oi.DEFAULT_BAUD, timeout=1.0) as port:
        port.reset_input_buffer()
        port.write(oi.query_list((35, 41, 42)))
        reply = port.read(5)
    assert reply == bytes([1, 0, 0, 0, 0]), reply
    emulator.send_signal(signal.SIGTERM)
    assert emulator.wait(30) == 0
    log = (tmp_path / "run.log").read_text()
    assert "job 1 delivered" in log and "Traceback" not in log
