"""The operator dashboard's figures, on a broker busy with a fleet of real-time simulated robots.

    python -m benchmarks.dash [--robots 10] [--seconds 30] [--json]

One private Mosquitto and ``--robots`` ``mailbot run --sim`` services in real time (robot-1…N, each
with its own config and job file, at different stations of carleton, each given a long delivery,
so all publish telemetry at 4 Hz, tree statuses and state as in normal work), and ``mailbot dash
--robot robot-1 --trace FILE`` in an 80×24 tmux terminal. Two windows of ``--seconds`` follow.
In the first the robots go about their deliveries, at their normal rates, and nobody commands
them. In the second the benchmark pauses and resumes robot-1 over MQTT about once a second, and
presses ``e`` in the dashboard (then releases the stop over MQTT) about every third second: a
state change a second to time, far busier than an operator. It reports:

- state latency: for every state message of robot-1 the dashboard showed, painted − published
  (the ``--trace`` lines: the service's ``t``, the dashboard's time after the screen refresh);
  target p95 ≤ 250 ms; split at the time the app took the message from its inbox;
- the dashboard's CPU (``/proc/<pid>/stat`` utime + stime), as a share of one core, over the
  first window (the robots at their normal rates; target < 15 %) and, beside it, the second;
- e-stop latency: from ``tmux send-keys e`` to the ``t`` of the robot's ``accepted`` event for
  that estop (the service's Unix time when it executed it); target p95 ≤ 100 ms. Starting a tmux
  client is part of that on a loaded machine, so the figure from send-keys' return (the key is in
  the dashboard's terminal by then) is given too;
- the messages a second the dashboard receives (counted by a client subscribed as it is), and the
  machine's load average, since N real-time services share the machine's cores with it.

Every process it starts is ended before it exits. It exits 0 whatever the figures; 1, with one
line, when the setup fails (no mosquitto or tmux, a service or the dashboard not coming up).
"""

from __future__ import annotations

import argparse
import contextlib
import getpass
import json
import os
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from paho.mqtt import client as mqtt
from paho.mqtt.enums import CallbackAPIVersion, MQTTProtocolVersion

from mapping import store
from mapping.planner import plan

ROOT = Path(__file__).resolve().parents[1]
MAILBOT = [sys.executable, "-m", "mailbot.cli"]
MOSQUITTO = ("/usr/sbin/mosquitto", "/usr/local/sbin/mosquitto")
TOPICS = "mailbot/v1"
SHOWN = "robot-1"
#: Targets.
STATE_P95_S = 0.250
CPU_SHARE = 0.15
ESTOP_P95_S = 0.100
#: The benchmark's actions on robot-1, one a second, in this order (then again).
CYCLE = ("pause", "resume", "estop")
ANSWER_S = 3.0  # how long an answer may take before the trial counts as missed


class SetupError(Exception):
    """The benchmark could not start what it measures."""


def wait_for(condition: Callable[[], object], timeout_s: float, what: str, interval_s: float = 0.05) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise SetupError(f"{what}: not within {timeout_s:g} s")
        time.sleep(interval_s)


# ------------------------------------------------------------------------------ the processes


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def port_open(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return True
    except OSError:
        return False


def start_broker(directory: Path, port: int) -> subprocess.Popen[bytes]:
    """A private Mosquitto on ``port`` (loopback, anonymous, nothing kept on disk)."""
    binary = shutil.which("mosquitto") or next((c for c in MOSQUITTO if Path(c).is_file()), None)
    if binary is None:
        raise SetupError("mosquitto is not installed (apt-get install mosquitto)")
    # As root, mosquitto would switch to the user "mosquitto": stay this user instead.
    user = f"user {getpass.getuser()}\n" if os.geteuid() == 0 else ""
    conf = directory / "mosquitto.conf"
    conf.write_text(f"listener {port} 127.0.0.1\nallow_anonymous true\npersistence false\n{user}")
    with (directory / "mosquitto.log").open("wb") as log:
        broker = subprocess.Popen(
            [binary, "-c", str(conf)], stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL
        )
    try:
        wait_for(lambda: port_open(port) or broker.poll() is not None, 10, "mosquitto listening")
        if broker.poll() is not None:
            raise SetupError(f"mosquitto exited with {broker.returncode}")
    except BaseException:
        end(broker)
        raise
    return broker


def start_service(directory: Path, robot: str, at: str, port: int) -> subprocess.Popen[bytes]:
    """``mailbot run --sim`` in real time as ``robot``, with a config and a job file of its own."""
    home = directory / robot
    home.mkdir()
    config = home / "mailbot.toml"
    config.write_text(f'[service]\nrobot_id = "{robot}"\n')
    command = [
        *MAILBOT, "run", "--sim", "--broker", f"127.0.0.1:{port}", "--config", str(config),
        "--jobs", str(home / "jobs.sqlite"), "--at", at,
    ]  # fmt: skip
    env = {**os.environ, "MAILBOT_CONFIG": str(config), "PYTHONUNBUFFERED": "1"}
    with (home / "service.log").open("wb") as log:
        return subprocess.Popen(
            command, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL
        )


def end(process: subprocess.Popen[bytes], timeout_s: float = 10.0) -> None:
    """SIGTERM, then SIGKILL if it has not ended within ``timeout_s``."""
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
    try:
        process.wait(timeout_s)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


def pid_running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False
    return state not in ("Z", "X")


class Terminal:
    """``command`` in a tmux session of its own (private server, no user config)."""

    def __init__(self, command: str, width: int, height: int) -> None:
        binary = shutil.which("tmux")
        if binary is None:
            raise SetupError("tmux is not installed")
        self.binary = binary
        self.socket = f"mailbot-bench-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        self.env = {k: v for k, v in os.environ.items() if k not in ("TMUX", "TMUX_PANE")}
        self.env["TERM"] = "xterm-256color"
        self.pid = -1
        try:
            self.tmux(
                "new-session", "-d", "-s", "dash", "-x", str(width), "-y", str(height), "-c", str(ROOT),
                command,
            )  # fmt: skip
            self.pid = int(self.tmux("list-panes", "-t", "dash", "-F", "#{pane_pid}").split()[0])
        except BaseException:
            self.close()
            raise

    def tmux(self, *args: str) -> str:
        done = subprocess.run(
            [self.binary, "-L", self.socket, "-f", "/dev/null", *args],
            check=False,
            env=self.env,
            capture_output=True,
            text=True,
            timeout=10,
        )
        if done.returncode != 0:
            raise SetupError(f"tmux {args[0]}: {done.stderr.strip()}")
        return done.stdout

    def screen(self) -> str:
        try:
            return self.tmux("capture-pane", "-p", "-t", "dash")
        except SetupError:
            return ""

    def key(self, key: str) -> None:
        self.tmux("send-keys", "-t", "dash", "-l", key)

    def cpu_s(self) -> float:
        """The dashboard's user + system CPU seconds so far."""
        fields = Path(f"/proc/{self.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def close(self) -> None:
        with contextlib.suppress(SetupError, subprocess.TimeoutExpired):
            self.tmux("kill-server")
        # tmux leaves the socket file behind.
        (Path(self.env.get("TMUX_TMPDIR") or "/tmp") / f"tmux-{os.getuid()}" / self.socket).unlink(
            missing_ok=True
        )
        # A dashboard whose terminal went can outlive it (a Textual hang-up race): end it by pid.
        deadline = time.monotonic() + 3
        while self.pid > 0 and pid_running(self.pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        if self.pid > 0 and pid_running(self.pid):
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, signal.SIGKILL)


# ------------------------------------------------------------------------------ the broker's view


class Watcher:
    """A client subscribed as the dashboard is (``mailbot/v1/+/#``, commands aside): it counts the
    messages, keeps robot-1's events and each robot's connection, and sends the benchmark's commands."""

    def __init__(self, port: int) -> None:
        self._lock = threading.Lock()
        self.counts: Counter[str] = Counter()
        self.counting = False
        self.online: set[str] = set()
        self.events: list[tuple[float, dict[str, Any]]] = []  # (received, payload) of every robot
        self._ids = iter(range(1, 1_000_000))
        client = mqtt.Client(
            CallbackAPIVersion.VERSION2,
            client_id=f"mailbot-bench-{os.getpid()}",
            protocol=MQTTProtocolVersion.MQTTv5,
        )
        client.on_message = self._on_message
        client.connect("127.0.0.1", port, keepalive=10)
        client.subscribe(f"{TOPICS}/+/#", qos=1)
        client.loop_start()
        self.client = client

    def _on_message(self, client: mqtt.Client, userdata: Any, message: mqtt.MQTTMessage) -> None:
        parts = message.topic.split("/")
        if len(parts) != 4 or parts[3] == "command":
            return
        robot, topic = parts[2], parts[3]
        try:
            payload = json.loads(message.payload)
        except ValueError:
            payload = None
        with self._lock:
            if self.counting:
                self.counts[topic] += 1
            if topic == "connection" and isinstance(payload, dict):
                (self.online.add if payload.get("online") else self.online.discard)(robot)
            if topic == "events" and isinstance(payload, dict):
                self.events.append((time.time(), {**payload, "robot": robot}))

    def count(self, on: bool) -> dict[str, int]:
        """Start counting afresh (``on``), or stop; the counts by topic so far."""
        with self._lock:
            counts = dict(self.counts)
            if on:
                self.counts.clear()
            self.counting = on
        return counts

    def send(self, robot: str, command: dict[str, Any]) -> str:
        request = f"bench-{next(self._ids)}"
        payload = json.dumps({**command, "id": request})
        self.client.publish(f"{TOPICS}/{robot}/command", payload, qos=1)
        return request

    def answer(self, match: Callable[[dict[str, Any]], bool], after: float = 0.0) -> dict[str, Any] | None:
        """The first ``accepted``/``rejected`` event received after ``after`` for which ``match``."""
        with self._lock:
            events = list(self.events)
        for received, event in events:
            if received >= after and event.get("kind") in ("accepted", "rejected") and match(event):
                return event
        return None

    def wait_answer(
        self, match: Callable[[dict[str, Any]], bool], after: float = 0.0, timeout_s: float = ANSWER_S
    ) -> dict[str, Any] | None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            found = self.answer(match, after)
            if found is not None:
                return found
            time.sleep(0.005)
        return None

    def close(self) -> None:
        self.client.loop_stop()
        self.client.disconnect()


def answering(request: str) -> Callable[[dict[str, Any]], bool]:
    return lambda event: event.get("detail", {}).get("id") == request


# ------------------------------------------------------------------------------ the benchmark


@dataclass
class Fleet:
    directory: Path
    port: int
    broker: subprocess.Popen[bytes] | None = None
    services: list[subprocess.Popen[bytes]] | None = None
    watcher: Watcher | None = None
    terminal: Terminal | None = None

    def close(self) -> None:
        closers: list[Callable[[], None]] = []
        if self.terminal is not None:
            closers.append(self.terminal.close)
        if self.watcher is not None:
            closers.append(self.watcher.close)
        closers.append(self._end_services)
        broker = self.broker
        if broker is not None:
            closers.append(lambda: end(broker))
        for closer in closers:
            try:
                closer()
            except Exception as exc:  # every part must be ended, whatever one of them did
                print(f"benchmarks.dash: while stopping: {exc}", file=sys.stderr)

    def _end_services(self) -> None:
        services = self.services or []
        for service in services:
            if service.poll() is None:
                service.send_signal(signal.SIGTERM)
        for service in services:
            end(service, 15)


def deliveries(robots: int) -> list[tuple[str, str]]:
    """(start, destination) for each robot: distinct stations while they last, each sent to the
    station farthest from it, so every robot is still delivering when the window ends."""
    tmap = store.load("carleton").require_valid()
    stations = sorted(j.id for j in tmap.junctions.values() if j.station)
    pairs = []
    for i in range(robots):
        start = stations[i % len(stations)]
        farthest = max(
            (s for s in stations if s != start), key=lambda s: plan(tmap, start, s).length_m or 0.0
        )
        pairs.append((start, farthest))
    return pairs


def percentiles(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"p50": None, "p95": None, "max": None}
    array = np.asarray(values)
    return {
        "p50": float(np.percentile(array, 50)),
        "p95": float(np.percentile(array, 95)),
        "max": float(array.max()),
    }


def run(robots: int, seconds: float, width: int = 80, height: int = 24) -> dict[str, Any]:
    if shutil.which("tmux") is None:  # before anything starts
        raise SetupError("tmux is not installed")
    with tempfile.TemporaryDirectory(prefix="mailbot-bench-dash-") as tmp:
        fleet = Fleet(Path(tmp), free_port())
        try:
            return _measure(fleet, robots, seconds, width, height)
        finally:
            fleet.close()


def _measure(fleet: Fleet, robots: int, seconds: float, width: int, height: int) -> dict[str, Any]:
    directory, port = fleet.directory, fleet.port
    fleet.broker = start_broker(directory, port)
    fleet.watcher = watcher = Watcher(port)
    pairs = deliveries(robots)
    names = [f"robot-{i + 1}" for i in range(robots)]
    fleet.services = [
        start_service(directory, name, at, port) for name, (at, _) in zip(names, pairs, strict=True)
    ]

    def all_online() -> bool:
        dead = [n for n, s in zip(names, fleet.services or [], strict=True) if s.poll() is not None]
        if dead:
            log = (directory / dead[0] / "service.log").read_text(errors="replace").strip().splitlines()
            raise SetupError(f"{dead[0]}'s service exited: {log[-1] if log else 'no output'}")
        return watcher.online >= set(names)

    wait_for(all_online, 60 + 10 * robots, f"{robots} services online")
    for name, (_, destination) in zip(names, pairs, strict=True):
        request = watcher.send(name, {"command": "deliver", "to": destination})
        event = watcher.wait_answer(answering(request), timeout_s=30)
        if event is None or event["kind"] != "accepted":
            raise SetupError(f"{name}: the delivery to {destination} was not accepted: {event}")

    trace = directory / "trace.txt"
    trace.touch()
    dash = [*MAILBOT, "dash", "--broker", f"127.0.0.1:{port}", "--robot", SHOWN, "--trace", str(trace)]
    fleet.terminal = terminal = Terminal(
        "exec " + shlex.join(["env", "TERM=xterm-256color", *dash]), width, height
    )
    # Up once it has painted a state of robot-1 (a line in the trace).
    try:
        wait_for(lambda: trace.stat().st_size > 0, 120, f"the dashboard showing {SHOWN}'s state")
    except SetupError as exc:
        top = terminal.screen().partition("\n")[0].strip()
        raise SetupError(f"{exc}; its top line: {top or '(nothing)'}") from None
    time.sleep(2.0)  # the retained messages and the first redraws are not the steady state

    # The first window: the robots at their normal rates, nobody commanding them (the CPU target).
    load_before = os.getloadavg()
    quiet0, quiet_mono0 = terminal.cpu_s(), time.monotonic()
    time.sleep(seconds)
    quiet_cpu = (terminal.cpu_s() - quiet0) / (time.monotonic() - quiet_mono0)

    # The second: robot-1 paused or resumed every second and e-stopped every third, for the
    # latencies (and the CPU an operator this busy costs, reported beside the target's).
    cpu0, wall0, mono0 = terminal.cpu_s(), time.time(), time.monotonic()
    watcher.count(True)
    estop: list[float] = []
    keying: list[float] = []
    from_pty: list[float] = []  # from send-keys' return: the key is in the dashboard's terminal
    missed = 0
    answered: Counter[str] = Counter()
    step = 0
    while True:
        slot = mono0 + step
        if slot >= mono0 + seconds:
            break
        time.sleep(max(0.0, slot - time.monotonic()))
        action = CYCLE[step % len(CYCLE)]
        step += 1
        if action != "estop":
            request = watcher.send(SHOWN, {"command": action})
            event = watcher.wait_answer(answering(request))
            answered[f"{action} {event['kind'] if event else 'unanswered'}"] += 1
            continue
        pressed = time.time()
        terminal.key("e")
        keying.append(time.time() - pressed)  # tmux's own share of the figure
        event = watcher.wait_answer(
            lambda e: (
                e.get("robot") == SHOWN
                and e["kind"] == "accepted"
                and e.get("detail", {}).get("command") == "estop"
                and e["detail"].get("estop") is True
                and str(e["detail"].get("id", "")).startswith("dash-")
            ),
            after=pressed,
        )
        if event is None or not isinstance(event.get("t"), int | float):
            missed += 1
        else:
            estop.append(float(event["t"]) - pressed)
            from_pty.append(float(event["t"]) - pressed - keying[-1])
        release = watcher.send(SHOWN, {"command": "estop", "engaged": False})
        watcher.wait_answer(answering(release))
    time.sleep(max(0.0, mono0 + seconds - time.monotonic()))
    window = time.monotonic() - mono0
    cpu = terminal.cpu_s() - cpu0
    wall1 = wall0 + window
    load_after = os.getloadavg()
    counts = watcher.count(False)
    time.sleep(0.5)  # the last paints reach the trace

    top_line = terminal.screen().partition("\n")[0].rstrip()
    latencies, taken, painting = [], [], []
    for line in trace.read_text().splitlines():
        try:
            published, received, painted = (float(x) for x in line.split())
        except ValueError:
            continue
        if wall0 <= received <= wall1:
            latencies.append(painted - published)
            taken.append(received - published)
            painting.append(painted - received)
    state = percentiles(latencies)
    stop = percentiles(estop)
    received_total = sum(counts.values())
    return {
        "robots": robots,
        "seconds": round(window, 1),
        "terminal": f"{width}x{height}",
        "states_shown": len(latencies),
        "state_latency_p50_ms": _ms(state["p50"]),
        "state_latency_p95_ms": _ms(state["p95"]),
        "state_latency_max_ms": _ms(state["max"]),
        # Of which: published → taken by the app (broker, paho, the app's queue), and taken → painted.
        "state_taken_p95_ms": _ms(percentiles(taken)["p95"]),
        "state_painting_p95_ms": _ms(percentiles(painting)["p95"]),
        "dash_cpu_share": round(quiet_cpu, 3),
        "dash_cpu_share_commanded": round(cpu / window, 3),
        "estop_trials": len(estop) + missed,
        "estop_missed": missed,
        "estop_latency_p50_ms": _ms(stop["p50"]),
        "estop_latency_p95_ms": _ms(stop["p95"]),
        "estop_latency_max_ms": _ms(stop["max"]),
        "send_keys_p50_ms": _ms(percentiles(keying)["p50"]),
        "estop_from_terminal_p95_ms": _ms(percentiles(from_pty)["p95"]),
        "messages_per_s": round(received_total / window, 1),
        "messages_by_topic": counts,
        "commands_answered": dict(answered),
        "load_1min_before": round(load_before[0], 2),
        "load_1min_after": round(load_after[0], 2),
        "cores": os.cpu_count(),
        "top_line": top_line,
        "pass": {
            "state_latency_p95": state["p95"] is not None and state["p95"] <= STATE_P95_S,
            "dash_cpu": quiet_cpu < CPU_SHARE,
            "estop_latency_p95": stop["p95"] is not None and stop["p95"] <= ESTOP_P95_S and not missed,
        },
    }


def _ms(seconds: float | None) -> float | None:
    return None if seconds is None else round(1000 * seconds, 1)


def _table(result: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    verdicts = result["pass"]

    def verdict(key: str) -> str:
        return "[green]PASS[/]" if verdicts[key] else "[bold red]FAIL[/]"

    def ms(value: float | None) -> str:
        return "–" if value is None else f"{value:.0f} ms"

    table = Table(
        title=f"mailbot dash on {result['robots']} real-time robots, {result['terminal']}, "
        f"{result['seconds']:g} s (load {result['load_1min_before']:.1f} → "
        f"{result['load_1min_after']:.1f} on {result['cores']} cores)"
    )
    table.add_column("figure")
    table.add_column("value", justify="right")
    table.add_column("target", justify="right")
    table.add_column("", justify="center")
    rows: list[tuple[str, str, str, str]] = [
        (
            f"state latency p50 / max ({result['states_shown']} shown)",
            f"{ms(result['state_latency_p50_ms'])} / {ms(result['state_latency_max_ms'])}",
            "",
            "",
        ),
        (
            "state latency p95 (painted − published)",
            ms(result["state_latency_p95_ms"]),
            f"≤ {STATE_P95_S * 1000:.0f} ms",
            verdict("state_latency_p95"),
        ),
        (
            "  published→taken / taken→painted, p95",
            f"{ms(result['state_taken_p95_ms'])} / {ms(result['state_painting_p95_ms'])}",
            "",
            "",
        ),
        (
            "dashboard CPU (one core), robots at their rates",
            f"{100 * result['dash_cpu_share']:.1f} %",
            f"< {100 * CPU_SHARE:.0f} %",
            verdict("dash_cpu"),
        ),
        (
            "  with a command a second and an e-stop every 3 s",
            f"{100 * result['dash_cpu_share_commanded']:.1f} %",
            "",
            "",
        ),
        (
            f"e-stop p50 / max ({result['estop_trials']} trials, {result['estop_missed']} missed)",
            f"{ms(result['estop_latency_p50_ms'])} / {ms(result['estop_latency_max_ms'])}",
            "",
            "",
        ),
        (
            "e-stop latency p95 (key → executed)",
            ms(result["estop_latency_p95_ms"]),
            f"≤ {ESTOP_P95_S * 1000:.0f} ms",
            verdict("estop_latency_p95"),
        ),
        ("  of which tmux send-keys itself, p50", ms(result["send_keys_p50_ms"]), "", ""),
        ("  from the key in the terminal, p95", ms(result["estop_from_terminal_p95_ms"]), "", ""),
        ("messages received", f"{result['messages_per_s']:.1f} /s", "", ""),
        ("load average (1 min), after", f"{result['load_1min_after']:.2f}", "", ""),
    ]
    for row in rows:
        table.add_row(*row)
    Console().print(table)


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.dash", description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=10, metavar="N", help="simulated services (default 10)")
    parser.add_argument("--seconds", type=float, default=30.0, help="the measured window (default 30)")
    parser.add_argument("--json", action="store_true", help="one JSON object")
    args = parser.parse_args()
    if args.robots < 1 or args.seconds <= 0:
        parser.error("--robots must be at least 1 and --seconds above 0")
    try:
        result = run(args.robots, args.seconds)
    except SetupError as exc:
        print(f"benchmarks.dash: {exc}", file=sys.stderr)
        raise SystemExit(1) from None
    if args.json:
        print(json.dumps(result))
    else:
        _table(result)


if __name__ == "__main__":
    main()
