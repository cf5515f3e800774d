"""``mailbot dash`` end to end, driven as an operator drives it: a real Mosquitto, ``mailbot run
--sim --fast`` as a process, and the dashboard in a tmux terminal of 80×24. Keys go in with ``tmux
send-keys``, the screen is read with ``tmux capture-pane``, and what the dashboard claims is checked
against the service's own record: its job file (``mailbot jobs show --json``, ``service_state``)
and its log.

One session (a module fixture, 30–50 s) does it all, in the order an operator would, and
notes what happened; the tests check the notes. The robot starts at Richcraft and is sent to the
Library (Richcraft → Steacie → UC → Azrieli/Tory → Library, 318 m): the first junction comes after
49 m, and the rest is long enough to pause, resume, e-stop and restart the broker before it
arrives, whether the simulated clock runs 3× (a loaded machine) or 20× real time. ``--fast``
speeds up every rate with the clock, so the config asks for 1 telemetry message a (simulated)
second: the dashboard then hears about as many a wall second as from a real robot at 4 Hz.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from mailbot.service.jobs import JobStore
from mailbot.service.memory import remembered_estop
from mapping import store
from tests.service.broker import Mosquitto, mosquitto_binary
from tests.tui.fake import FakeSource
from tui.app import DashApp

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
MAILBOT = [sys.executable, "-m", "mailbot.cli"]
TMUX = "/usr/bin/tmux"
START = "Richcraft"
DESTINATION = "Library"
CONFIG = '[service]\nrobot_id = "robot-1"\ntelemetry_hz = 1.0\n'
#: How long a dashboard may take to end once its terminal has gone.
HANGUP_S = 5.0


# ---------------------------------------------------------------------------------------- helpers


def wait_for(condition: Callable[[], Any], timeout_s: float, what: str, interval_s: float = 0.15) -> Any:
    """``condition()``'s first truthy value, polled; an AssertionError naming ``what`` when none comes."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {timeout_s} s")
        time.sleep(interval_s)


def tail(path: Path, chars: int = 3000) -> str:
    try:
        return path.read_text(errors="replace")[-chars:]
    except FileNotFoundError:
        return "(no file)"


def running(pid: int) -> bool:
    """Alive, and not a zombie waiting for its parent."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return False
    return stat.rsplit(")", 1)[1].split()[0] not in ("Z", "X")


class Terminal:
    """A tmux server of its own (``-L``, no user config) with one session running ``command``."""

    def __init__(self, command: str, env: dict[str, str], width: int = 80, height: int = 24) -> None:
        self.socket = f"mailbot-e2e-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        self.session = "dash"
        self.env = env
        self.pid = -1
        try:
            # remain-on-exit: a dashboard that dies leaves its last screen (and any traceback) to read.
            self.tmux(
                "new-session", "-d", "-s", self.session, "-x", str(width), "-y", str(height),
                "-c", str(REPO), command, ";", "set-option", "-w", "remain-on-exit", "on",
            )  # fmt: skip
            self.pid = int(self.tmux("list-panes", "-t", self.session, "-F", "#{pane_pid}").split()[0])
        except BaseException:
            self.close()
            raise

    def tmux(self, *args: str, check: bool = True) -> str:
        done = subprocess.run(
            [TMUX, "-L", self.socket, "-f", "/dev/null", *args],
            env=self.env,
            capture_output=True,
            text=True,
            timeout=10,
        )
        if check and done.returncode != 0:
            raise AssertionError(f"tmux {' '.join(args)}: {done.stderr.strip()}")
        return done.stdout

    def screen(self, escapes: bool = False) -> str:
        """What the terminal shows now (with ``escapes``, its colours and attributes too)."""
        return self.tmux("capture-pane", "-p", *(["-e"] if escapes else []), "-t", self.session, check=False)

    def keys(self, *keys: str) -> None:
        """Key names as tmux knows them (``Enter``, ``Down``) or single characters."""
        for key in keys:
            literal = ["-l"] if len(key) == 1 else []
            self.tmux("send-keys", "-t", self.session, *literal, key)

    def hang_up(self) -> None:
        """The terminal goes away, as when an SSH connection drops."""
        self.tmux("kill-session", "-t", self.session, check=False)

    def close(self) -> None:
        self.tmux("kill-server", check=False)
        # tmux leaves the socket file behind.
        (Path(self.env.get("TMUX_TMPDIR") or "/tmp") / f"tmux-{os.getuid()}" / self.socket).unlink(
            missing_ok=True
        )
        # A dashboard that outlives its terminal is ended here (the pid is checked to still be it).
        if self.pid > 0 and running(self.pid) and b"dash" in Path(f"/proc/{self.pid}/cmdline").read_bytes():
            os.kill(self.pid, signal.SIGKILL)


class Scene:
    """Everything the session started, and what a failure message shows of it."""

    def __init__(self, directory: Path, broker: Mosquitto, env: dict[str, str]) -> None:
        self.broker = broker
        self.env = env
        self.db = directory / "jobs.sqlite"
        self.service_log = directory / "service.log"
        self.config = directory / "mailbot.toml"
        self.record = directory / "run.jsonl"
        self.terminal: Terminal | None = None
        self.service: subprocess.Popen[bytes] | None = None

    def start_service(self, at: str) -> None:
        with self.service_log.open("wb") as out:
            self.service = subprocess.Popen(
                [
                    *MAILBOT, "run", "--sim", "--fast", "--broker", f"127.0.0.1:{self.broker.port}",
                    "--config", str(self.config), "--jobs", str(self.db), "--at", at,
                    "--record", str(self.record), "--record-every", "10",
                ],
                env=self.env, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            )  # fmt: skip

    def start_dashboard(self) -> Terminal:
        dash = [*MAILBOT, "dash", "--broker", f"127.0.0.1:{self.broker.port}", "--robot", "robot-1"]
        # exec: the pane's process is the dashboard itself (the pane's pid is the dashboard's).
        self.terminal = Terminal("exec " + shlex.join(["env", "TERM=xterm-256color", *dash]), self.env)
        return self.terminal

    def report(self, what: str) -> str:
        screen = self.terminal.screen() if self.terminal is not None else "(no terminal)"
        return (
            f"{what}\n--- screen ---\n{screen}\n--- service log ---\n{tail(self.service_log)}"
            f"\n--- broker log ---\n{tail(self.broker.log_path, 1200)}"
        )

    def wait_screen(self, pattern: str, timeout_s: float = 15.0, *, gone: bool = False) -> str:
        """The screen, once ``pattern`` (a regular expression) is on it (or, ``gone``, is not)."""
        terminal = self.terminal
        assert terminal is not None

        def shown() -> str | None:
            screen = terminal.screen()
            return screen if (re.search(pattern, screen) is None) == gone else None

        what = f"{pattern!r} {'gone from' if gone else 'on'} the screen"
        try:
            return str(wait_for(shown, timeout_s, what))
        except AssertionError as exc:
            raise AssertionError(self.report(str(exc))) from None

    def check(self, condition: bool, what: str) -> None:
        if not condition:
            raise AssertionError(self.report(what))

    def job(self, job_id: int = 1) -> dict[str, Any]:
        """``mailbot jobs show N --json``: the job as the service recorded it, with its history."""
        shown = subprocess.run(
            [*MAILBOT, "jobs", "show", str(job_id), "--jobs", str(self.db), "--json"],
            env=self.env,
            capture_output=True,
            text=True,
            timeout=60,
        )
        self.check(shown.returncode == 0, f"jobs show: {shown.stderr}")
        return dict(json.loads(shown.stdout))

    def leg(self, job_id: int = 1) -> int:
        with JobStore.open(self.db) as jobs:
            job = jobs.get(job_id)
        return job.leg if job is not None else -1

    def estop_remembered(self) -> bool:
        with JobStore.open(self.db) as jobs:
            return remembered_estop(jobs)

    def stop(self) -> None:
        try:
            if self.terminal is not None:
                self.terminal.close()
        finally:
            if self.service is not None and self.service.poll() is None:
                self.service.send_signal(signal.SIGTERM)
                try:
                    self.service.wait(15)
                except subprocess.TimeoutExpired:
                    self.service.kill()
                    self.service.wait(10)


def station_downs(station: str) -> tuple[int, str]:
    """How many Downs from the top of the "to" list reach ``station``, and its label: from the
    dashboard's own list (``DashApp._stations``, sorted by name)."""
    stations = DashApp(FakeSource(), store.load("carleton").require_valid())._stations
    index = [sid for sid, _ in stations].index(station)
    return index, stations[index][1]


def highlighted(screen_with_escapes: str, label: str) -> bool:
    """Is ``label`` the highlighted option of the focused list (drawn bold)?"""
    return re.search(r"\x1b\[1m(?:\x1b\[[0-9;]*m)*" + re.escape(label), screen_with_escapes) is not None


# ---------------------------------------------------------------------------------------- the session


@dataclass
class Session:
    """What one operator session did and saw."""

    failure: str | None = None  # the first thing that went wrong, with the screen and logs
    reached: dict[str, float] = field(default_factory=dict)  # each stage completed: when (s)
    history: list[tuple[str, str | None]] = field(default_factory=list)  # the job file's, for job 1
    log: str = ""  # the service's, once the commands were carried out
    hangup_end_s: float | None = None  # how long the dashboard took to end after its terminal went
    hangup_report: str = ""  # the screen and logs just before the terminal went
    service_ran: bool = False  # the service was still up when the dashboard's terminal went
    seconds: float = 0.0
    t0: float = field(default_factory=time.monotonic)

    def done(self, stage: str) -> None:
        self.reached[stage] = time.monotonic() - self.t0


def operate(scene: Scene, session: Session) -> None:
    """An operator's session, stage by stage (``session.reached``); any surprise raises."""
    scene.start_service(START)
    terminal = scene.start_dashboard()
    scene.wait_screen(r"robot-1 idle", 60)
    session.done("up")

    # d: the delivery dialog. From: the highlighted first choice, "(where it is)"; to: the Library.
    terminal.keys("d")
    scene.wait_screen(r"New delivery")
    terminal.keys("Enter")
    scene.wait_screen(r"now pick TO")
    downs, label = station_downs(DESTINATION)
    terminal.keys(*["Down"] * downs)
    try:
        wait_for(lambda: highlighted(terminal.screen(escapes=True), label), 5, f"{label} highlighted")
    except AssertionError as exc:
        raise AssertionError(scene.report(str(exc))) from None
    terminal.keys("Enter")
    screen = scene.wait_screen(r"deliver accepted: job 1")
    scene.check("sent deliver to Library" in screen, "the request in the events panel")
    scene.wait_screen(r"robot-1 delivering")
    session.done("delivering")

    # Past the first junction, p pauses: the screen and the job file both say so.
    scene.wait_screen(r"passed \S+ \(leg [1-9]", 75)
    scene.check(scene.leg() >= 1, "the job file's leg after the first junction")
    session.done("first junction")
    terminal.keys("p")
    scene.wait_screen(r"pause accepted: job 1")
    screen = scene.wait_screen(r"robot-1 paused")
    scene.check("job 1 paused" in screen, "the job's pause in the events panel")
    job = scene.job()
    scene.check((job["state"], job["reason"]) == ("paused", "paused by command"), f"the job file: {job}")

    # r resumes.
    terminal.keys("r")
    scene.wait_screen(r"resume accepted: job 1")
    scene.wait_screen(r"robot-1 delivering")
    session.done("paused and resumed")

    # e: the e-stop, at once; the service keeps it in its job file before it acts.
    terminal.keys("e")
    scene.wait_screen(r"E-STOP engaged", 10)
    scene.wait_screen(r"robot-1 estop")
    scene.check(scene.estop_remembered(), "the job file's e-stop")
    # E asks first; y releases.
    terminal.keys("E")
    scene.wait_screen(r"Release the e-stop of robot-1\?")
    terminal.keys("y")
    scene.wait_screen(r"estop accepted: e-stop released")
    scene.wait_screen(r"E-STOP engaged", gone=True)
    scene.wait_screen(r"robot-1 delivering")
    scene.check(not scene.estop_remembered(), "the job file's e-stop, released")
    session.history = [(state, reason) for _, state, reason in scene.job()["history"]]
    session.log = tail(scene.service_log, 1_000_000)
    session.done("e-stop engaged and released")

    # The broker goes away: the banner says so. It comes back on the same port: the banner goes,
    # the robot is online again, and a command goes through and is answered.
    scene.broker.stop()
    scene.wait_screen(r"OFFLINE", 15)
    scene.broker.start()
    screen = scene.wait_screen(r"OFFLINE", 20, gone=True)
    scene.check(re.search(r"● robot-1 \w+", screen.splitlines()[0]) is not None, "robot-1 online again")
    terminal.keys("e")
    scene.wait_screen(r"estop accepted: e-stop engaged", 30)
    scene.wait_screen(r"E-STOP engaged")
    terminal.keys("E")
    scene.wait_screen(r"Release the e-stop of robot-1\?")
    terminal.keys("y")
    scene.wait_screen(r"E-STOP engaged", gone=True)
    session.done("reconnected")

    # The terminal goes away (the operator's SSH connection drops): the dashboard should end.
    scene.check(running(terminal.pid), "the dashboard before its terminal went")
    session.hangup_report = scene.report("the dashboard's end after its terminal went away")
    terminal.hang_up()
    gone = time.monotonic()
    try:
        wait_for(lambda: not running(terminal.pid), HANGUP_S, "the dashboard's end")
        session.hangup_end_s = time.monotonic() - gone
    except AssertionError:
        session.hangup_end_s = None
    session.done("hung up")
    scene.check(scene.service is not None and scene.service.poll() is None, "the service still running")
    session.service_ran = True

    # Afterwards: the run replayed from the service's record (`mailbot run --record`).
    scene.stop()
    replay = [*MAILBOT, "dash", "--replay", str(scene.record), "--speed", "50"]
    terminal = scene.terminal = Terminal(
        "exec " + shlex.join(["env", "TERM=xterm-256color", *replay]), scene.env
    )
    scene.wait_screen(r"replay delivering .* replay run\.jsonl ▶", 30)
    scene.wait_screen(rf"→ {DESTINATION}", 10)  # the route on the replayed map
    scene.wait_screen(r"passed \S+ \(leg", 30)  # the junctions, as they were passed
    terminal.keys("space")
    scene.wait_screen(r"replay run\.jsonl ⏸")
    time.sleep(1.2)  # the top line shows the paused time once the next redraw is in
    paused_at = re.search(r"⏸ ([0-9.]+)/", terminal.screen())
    scene.check(paused_at is not None, "the replay's time, paused")
    assert paused_at is not None
    terminal.keys("Left")

    def taken_back() -> bool:
        now = re.search(r"⏸ ([0-9.]+)/", terminal.screen())
        return now is not None and float(now[1]) <= float(paused_at[1]) - 9.9

    try:
        wait_for(taken_back, 10, "the replay 10 s back, still paused")
    except AssertionError as exc:
        raise AssertionError(scene.report(str(exc))) from None
    session.done("replayed")


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Session]:
    binary = mosquitto_binary()
    if binary is None:
        pytest.skip("mosquitto not installed: apt-get install mosquitto")
    if not Path(TMUX).is_file():
        pytest.skip(f"{TMUX} not installed")
    directory = tmp_path_factory.mktemp("dash-e2e")
    broker = Mosquitto(directory / "broker", binary)
    env = {k: v for k, v in os.environ.items() if k not in ("TMUX", "TMUX_PANE")}
    env |= {"MAILBOT_CONFIG": str(directory / "mailbot.toml"), "PYTHONUNBUFFERED": "1"}
    env["TERM"] = "xterm-256color"
    scene = Scene(directory, broker, env)
    scene.config.write_text(CONFIG)
    result = Session()
    broker.start()
    try:
        operate(scene, result)
    except AssertionError as exc:
        result.failure = str(exc)
    finally:
        try:
            scene.stop()
        finally:
            broker.stop()
    result.seconds = time.monotonic() - result.t0
    yield result


def need(session: Session, stage: str) -> None:
    if stage not in session.reached:
        pytest.skip(f"the session did not get as far as {stage!r}: see the first test")


# ---------------------------------------------------------------------------------------- the tests


def test_an_operator_delivers_pauses_resumes_and_stops_a_robot_through_the_dashboard(
    session: Session,
) -> None:
    """Every stage on screen as it should be (``operate``), and the service's record agrees."""
    assert session.failure is None, session.failure
    stages = ", ".join(f"{stage} {t:.0f} s" for stage, t in session.reached.items())
    print(f"the session took {session.seconds:.1f} s: {stages}")
    expected = [
        ("queued", None),
        ("running", f"driving to {DESTINATION}"),
        ("paused", "paused by command"),
        ("running", "resumed by command"),
    ]
    assert session.history[: len(expected)] == expected, session.history
    log = session.log
    assert f"job 1: {START} → {DESTINATION} via" in log, log
    assert "e-stop engaged" in log and log.index("e-stop engaged") < log.index("e-stop released"), log
    assert not re.search(r"refused|rejected|Traceback|ERROR", log), log


def test_the_dashboard_ends_when_its_terminal_goes_away(session: Session) -> None:
    need(session, "hung up")
    assert session.hangup_end_s is not None, f"still running {HANGUP_S} s later\n{session.hangup_report}"


def test_the_run_is_replayed_afterwards_from_the_services_record(session: Session) -> None:
    """``mailbot run --record`` then ``mailbot dash --replay``: the run on screen again, paused and
    taken back 10 s by keyboard."""
    need(session, "replayed")
    assert session.service_ran


def test_the_service_log_names_every_command_it_carried_out(session: Session) -> None:
    """Someone reading the journal must see that the mail was paused, and when: each command the
    service carried out (deliver, pause, resume, e-stop, release) has its line."""
    need(session, "e-stop engaged and released")
    lines = session.log.splitlines()
    missing = [
        word
        for word in (r"\bdeliver", r"\bpause", r"\bresum", r"e-stop engaged", r"e-stop released")
        if not any(re.search(word, line, re.IGNORECASE) for line in lines)
    ]
    assert not missing, f"no log line for {missing}:\n{session.log}"
