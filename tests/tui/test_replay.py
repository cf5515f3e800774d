"""``mailbot dash --replay`` (tui/replay.py): a bad record is one error naming its line, a real
``mailbot sim --record`` file becomes the messages a live robot would have published, and the
player thread plays, steps, seeks and changes speed.

The real record (a delivery A → B on a two-station map, every 20th tick) is simulated once for the
module: it takes a few seconds, so every test that reads it is marked slow.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pytest

from mailbot.errors import MailbotError
from mailbot.simulation import simulate
from mapping.store import load as load_map
from tests.polling import wait_until
from trees import snapshot
from trees.keys import Outcome, OutcomeReason
from tui.model import Fleet, Incoming
from tui.replay import ROBOT, SPEEDS, RecordPlayer, ReplaySource, load
from tui.sources import Inbox

SHAPE = [[0, "selector", "Root"], [1, "behaviour", "A"], [1, "behaviour", "B"]]


def line(t: Any = 0.0, **more: Any) -> dict[str, Any]:
    return {"t": t, "tree_status": "RFR", "blackboard": {}, **more}


def first(t: Any = 0.0, **more: Any) -> dict[str, Any]:
    return line(t, tree=SHAPE, **more)


def write(path: Path, *lines: dict[str, Any] | str) -> Path:
    path.write_text(
        "".join((item if isinstance(item, str) else json.dumps(item)) + "\n" for item in lines),
        encoding="utf-8",
    )
    return path


def load_error(path: Path) -> str:
    with pytest.raises(MailbotError) as raised:
        load(path)
    message = str(raised.value)
    assert "\n" not in message, "an error is one line"
    return message


# -- load: what a record must hold ------------------------------------------------------------------


def test_load_reads_every_line_and_skips_blank_ones(tmp_path: Path) -> None:
    path = write(tmp_path / "run.jsonl", first(0.0), "", line(0.5), "   ", line(0.5), line(1.0))
    assert load(path) == [first(0.0), line(0.5), line(0.5), line(1.0)]  # the same t twice is fine


@pytest.mark.parametrize(
    ("lines", "number", "problem"),
    [
        pytest.param([first(), line(0.1), "{not json"], 3, "not a JSON object", id="not-json-at-line-3"),
        pytest.param([first(), "", "nope"], 3, "not a JSON object", id="blank-lines-count"),
        pytest.param([first(), "[1, 2]"], 2, "not a JSON object", id="a-list"),
        pytest.param([first(), '"t"'], 2, "not a JSON object", id="a-string"),
        pytest.param([first(), "[" * 100000], 2, "not a JSON object", id="nested-too-deep"),
        pytest.param([first(), {"tree_status": "RFR", "blackboard": {}}], 2, "no time t", id="no-t"),
        pytest.param([first(), '{"t": NaN, "tree_status": "R", "blackboard": {}}'], 2, "no time t", id="nan"),
        pytest.param(
            [first(), '{"t": Infinity, "tree_status": "R", "blackboard": {}}'], 2, "no time t", id="inf"
        ),
        pytest.param([first(), line(1e10)], 2, "no time t", id="huge"),
        pytest.param([first(), line("1.0")], 2, "no time t", id="t-a-string"),
        pytest.param([first(), line(True)], 2, "no time t", id="t-a-bool"),
        pytest.param([first(t=5.0), line(4.0)], 2, "t 4.0 goes back from 5.0", id="backwards"),
        pytest.param([line(0.0)], 1, "the first line has no tree shape", id="first-without-tree"),
        pytest.param([line(0.0, tree="Root")], 1, "the first line has no tree shape", id="tree-not-a-list"),
        pytest.param([{"t": 0.0, "tree": SHAPE, "blackboard": {}}], 1, "no tree_status", id="no-status"),
        pytest.param([first(), {"t": 1.0, "blackboard": {}}], 2, "no tree_status", id="no-status-later"),
        pytest.param([first(), line(1.0, tree_status=3)], 2, "no tree_status", id="status-a-number"),
        pytest.param([{"t": 0.0, "tree": SHAPE, "tree_status": "R"}], 1, "no blackboard", id="no-blackboard"),
        pytest.param([first(), line(1.0, blackboard=[])], 2, "no blackboard", id="blackboard-a-list"),
    ],
)
def test_load_names_the_bad_line(tmp_path: Path, lines: list[Any], number: int, problem: str) -> None:
    path = write(tmp_path / "run.jsonl", *lines)
    message = load_error(path)
    assert message.startswith(f"{path}:{number}: {problem}"), message


def test_load_empty_file_is_one_error(tmp_path: Path) -> None:
    for text in ("", "\n\n  \n"):
        path = tmp_path / "empty.jsonl"
        path.write_text(text, encoding="utf-8")
        assert load_error(path) == f"{path}: the record is empty"


def test_load_non_utf8_file_is_one_error(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    path.write_bytes(json.dumps(first()).encode() + b"\n\xff\xfe\n")
    assert load_error(path).startswith(f"{path}: not a record: not UTF-8 text")


@pytest.mark.parametrize("name", ["missing.jsonl", "folder"])
def test_load_unreadable_path_is_one_error(tmp_path: Path, name: str) -> None:
    (tmp_path / "folder").mkdir()
    path = tmp_path / name
    assert load_error(path).startswith(f"{path}: cannot read the record: ")


# -- the player on a record made by hand ------------------------------------------------------------

DELIVERED = {"delivered": True, "reason": "delivered", "detail": ""}


def board(junctions: list[str], outcome: dict[str, Any] | None = None) -> dict[str, Any]:
    return {
        "/route/plan": {"origin": "A", "destination": "C", "path": ["A", "B", "C"]},
        "/route/junctions": [{"junction": j, "action": "straight", "ok": True} for j in junctions],
        "/mission/outcome": outcome,
        "/perception/pose": {"x": 1.0, "y": 2.0, "heading": 0.0, "hallway": ["A", "B"]},
    }


HAND_MADE = [
    first(0.0, blackboard=board([])),
    line(1.0, blackboard=board(["B"])),
    line(2.0, blackboard=board(["B"])),
    line(3.0, blackboard=board(["B", "C"], DELIVERED)),
    line(4.0, blackboard=board(["B", "C"], DELIVERED)),
]


def _event_in_words(event: Mapping[str, Any]) -> str:
    if event["kind"] == "junction":
        return f"passed {event['detail']['passed']}"
    return f"{event['kind']} {event['detail']['job']['state']}"


def test_player_tells_each_junction_and_the_outcome_once() -> None:
    player = RecordPlayer(HAND_MADE)
    played = [player.messages(i, 0.0) for i in range(len(HAND_MADE))]
    told = [[_event_in_words(m.payload) for m in messages if m.topic == "events"] for messages in played]
    assert told == [["job running"], ["passed B"], [], ["passed C", "job delivered"], []]
    states = [next(m.payload for m in messages if m.topic == "state") for messages in played]
    assert [s["activity"] for s in states] == ["delivering"] * 3 + ["idle"] * 2
    assert [s["job"]["state"] for s in states] == ["running"] * 3 + ["delivered"] * 2


def test_player_started_over_tells_everything_again() -> None:
    player = RecordPlayer(HAND_MADE)
    once = [player.messages(i, 0.0) for i in range(len(HAND_MADE))]
    player.start_over()
    again = [player.messages(i, 0.0) for i in range(len(HAND_MADE))]
    assert again == once


# -- a real record ----------------------------------------------------------------------------------

#: Two stations 12 m apart (as tests/test_sim_cli.py): a delivery of ~30 s simulated.
TINY_JUNCTIONS = (
    "Junction ID,North Beacon ID,North Junction ID,East Beacon ID,East Junction ID,South Beacon ID,"
    "South Junction ID,West Beacon ID,West Junction ID,Name,X,Y,Bearing,Station,Dock\n"
    "A,none,none,none,B,none,none,none,none,,0,0,,yes,no\n"
    "B,none,none,none,none,none,none,none,A,,12,0,,yes,no\n"
)


@pytest.fixture(scope="module")
def record(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, bool]:
    """A record of one delivery A → B, every 20th tick; and whether the run delivered."""
    folder = tmp_path_factory.mktemp("replay")
    tiny = folder / "tiny"
    tiny.mkdir()
    (tiny / "junctions.csv").write_text(TINY_JUNCTIONS, encoding="utf-8")
    (tiny / "hallways.csv").write_text("A,B,Length,Width\nA,B,12,2.5\n", encoding="utf-8")
    path = folder / "run.jsonl"
    summary = simulate(load_map(tiny).require_valid(), "A", "B", seed=1, record=path, record_every=20)
    return path, summary.delivered


@pytest.fixture
def records(record: tuple[Path, bool]) -> list[dict[str, Any]]:
    return load(record[0])


def play_all(records: list[dict[str, Any]]) -> list[list[Incoming]]:
    player = RecordPlayer(records)
    return [player.messages(i, 100.0 + i) for i in range(len(records))]


@pytest.mark.slow
def test_load_accepts_a_simulated_record(record: tuple[Path, bool]) -> None:
    path, _ = record
    records = load(path)
    assert records == [json.loads(text) for text in path.read_text(encoding="utf-8").splitlines()]
    assert len(records) > 20
    assert "tree" in records[0] and records[0]["t"] == 0.0


@pytest.mark.slow
def test_first_record_is_a_robot_coming_online_with_its_tree_and_route(records: list[dict[str, Any]]) -> None:
    messages = RecordPlayer(records).messages(0, 123.0)
    assert [m.topic for m in messages] == [
        "connection",
        "tree",
        "tree_status",
        "telemetry",
        "events",
        "state",
    ]
    assert {m.robot for m in messages} == {ROBOT}
    assert {m.received for m in messages} == {123.0}
    connection, tree, status, _, job, state = messages
    assert connection.payload["connectionState"] == "ONLINE"
    assert tree.payload["nodes"] == records[0]["tree"]
    assert status.payload["status"] == records[0]["tree_status"]
    assert job.payload["kind"] == "job"
    assert job.payload["detail"]["path"] == ["A", "B"]
    assert job.payload["detail"]["job"]["state"] == "running"
    assert state.payload["activity"] == "delivering"
    assert state.payload["job"]["destination"] == "B"


@pytest.mark.slow
def test_later_records_have_no_tree_and_no_connection(records: list[dict[str, Any]]) -> None:
    for messages in play_all(records)[1:]:
        topics = [m.topic for m in messages]
        assert "tree" not in topics and "connection" not in topics
        assert topics[:2] == ["tree_status", "telemetry"] and topics[-1] == "state"


@pytest.mark.slow
def test_telemetry_pose_is_the_records_pose(records: list[dict[str, Any]]) -> None:
    for record, messages in zip(records, play_all(records), strict=True):
        [telemetry] = [m.payload for m in messages if m.topic == "telemetry"]
        pose = record["blackboard"]["/perception/pose"]
        assert (telemetry["x_m"], telemetry["y_m"]) == (pose["x"], pose["y"])
        assert telemetry["t"] == record["t"]
        assert telemetry["ir_m"] == record["blackboard"]["/perception/state"]["ir_m"]


@pytest.mark.slow
def test_replayed_run_ends_delivered_and_idle(
    record: tuple[Path, bool], records: list[dict[str, Any]]
) -> None:
    _, delivered = record
    assert delivered, "the tiny map's delivery failed: the checks below need one that delivers"
    played = play_all(records)
    [last_state] = [m.payload for m in played[-1] if m.topic == "state"]
    assert last_state["job"]["state"] == "delivered"
    assert last_state["activity"] == "idle"
    # The outcome is told once, as a job event, when it first appears.
    events = [m.payload for messages in played for m in messages if m.topic == "events"]
    outcomes = [
        e["detail"]["job"]["state"] for e in events if e["kind"] == "job" and "path" not in e["detail"]
    ]
    assert outcomes == ["delivered"]
    # Each junction passed is one event, however many records repeat the list.
    passed = [e["detail"]["passed"] for e in events if e["kind"] == "junction"]
    assert passed, "the run passed no junction"
    assert passed == [j["junction"] for j in records[-1]["blackboard"]["/route/junctions"]]


@pytest.mark.slow
def test_the_model_reads_every_replayed_message(records: list[dict[str, Any]]) -> None:
    fleet = Fleet()
    for messages in play_all(records):
        for message in messages:
            fleet.apply(message)
    assert fleet.dropped == 0
    view = fleet.robots[ROBOT]
    assert view.online is True and view.activity == "idle"
    assert view.path == ["A", "B"]
    tree = view.tree()
    assert tree is not None and snapshot.statuses(tree) == records[-1]["tree_status"]
    assert len(view.ir_front) == len(records)


@pytest.mark.slow
def test_replayed_job_reason_is_the_runs_outcome(records: list[dict[str, Any]]) -> None:
    outcome = records[-1]["blackboard"]["/mission/outcome"]
    text = Outcome(outcome["delivered"], OutcomeReason(outcome["reason"]), outcome["detail"]).text
    [last_state] = [m.payload for m in play_all(records)[-1] if m.topic == "state"]
    assert last_state["job"]["reason"] == text


# -- ReplaySource -----------------------------------------------------------------------------------


def statuses(messages: list[Incoming]) -> list[str]:
    return [m.payload["status"] for m in messages if m.topic == "tree_status"]


def replay_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name == "mailbot-replay"]


@pytest.fixture
def started(record: tuple[Path, bool], records: list[dict[str, Any]]) -> Any:
    """A source on the real record, started at ``speed`` on an inbox: ``(source, inbox)``."""
    sources: list[ReplaySource] = []

    def start(speed: float) -> tuple[ReplaySource, Inbox]:
        source = ReplaySource(record[0], records, speed=speed)
        inbox = Inbox()
        source.start(inbox)
        sources.append(source)
        return source, inbox

    yield start
    for source in sources:
        source.close()


@pytest.mark.slow
def test_replay_plays_every_record_in_order_at_its_speed(started: Any, records: list[dict[str, Any]]) -> None:
    began = time.monotonic()
    source, inbox = started(50.0)
    wait_until(lambda: source.index == len(records) - 1, 10, "the last record played")
    elapsed = time.monotonic() - began
    assert elapsed >= 0.8 * (records[-1]["t"] - records[0]["t"]) / 50.0, "played faster than its speed"
    messages = inbox.drain()
    assert statuses(messages) == [r["tree_status"] for r in records]
    assert [m.payload["t"] for m in messages if m.topic == "tree_status"] == [r["t"] for r in records]
    assert source.description.endswith(f"{records[-1]['t']:.1f}/{records[-1]['t']:.1f} s ×50")
    time.sleep(0.1)
    assert inbox.drain() == [] and source.index == len(records) - 1  # at the end it waits


@pytest.mark.slow
def test_step_pauses_and_advances_one_record(started: Any, records: list[dict[str, Any]]) -> None:
    source, inbox = started(0.01)  # a record per 30 s: only the controls move it
    wait_until(lambda: source.index == 0, 5, "the first record played")
    inbox.drain()
    source.step()
    assert source.index == 1 and source.playing is False
    assert statuses(inbox.drain()) == [records[1]["tree_status"]]
    assert "⏸" in source.description
    source.step()
    assert source.index == 2
    time.sleep(0.3)  # paused: nothing more comes
    assert statuses(inbox.drain()) == [records[2]["tree_status"]]
    assert source.index == 2
    source.toggle()
    assert (source.playing, "▶" in source.description) == (True, True)


@pytest.mark.slow
def test_seek_forward_plays_the_records_between_at_once(started: Any, records: list[dict[str, Any]]) -> None:
    source, inbox = started(0.01)  # a record per 30 s: only the controls move it
    wait_until(lambda: source.index == 0, 5, "the first record played")
    source.toggle()  # paused: only the seeks move it
    inbox.drain()
    source.seek(5.0)
    at = source.index
    assert records[at]["t"] <= 5.0 < records[at + 1]["t"]
    assert statuses(inbox.drain()) == [r["tree_status"] for r in records[1 : at + 1]]
    source.seek(1e9)
    assert source.index == len(records) - 1
    assert statuses(inbox.drain()) == [r["tree_status"] for r in records[at + 1 :]]


@pytest.mark.slow
def test_seek_back_resets_the_views_and_replays_from_the_start(
    started: Any, records: list[dict[str, Any]]
) -> None:
    source, inbox = started(0.01)  # a record per 30 s: only the controls move it
    wait_until(lambda: source.index == 0, 5, "the first record played")
    source.toggle()
    source.seek(1e9)
    fleet = Fleet()
    for message in inbox.drain():
        fleet.apply(message)
    assert fleet.robots[ROBOT].activity == "idle"
    source.seek(-1e9)
    assert source.index == 0
    messages = inbox.drain()
    reset, *again = messages
    assert (reset.robot, reset.topic, dict(reset.payload)) == (None, "reset", {})
    assert [m.topic for m in again] == ["connection", "tree", "tree_status", "telemetry", "events", "state"]
    for message in messages:
        fleet.apply(message)
    view = fleet.robots[ROBOT]
    assert view.activity == "delivering" and len(view.ir_front) == 1 and view.path == ["A", "B"]
    # Started over: the junctions passed are told again when the record reaches them.
    source.seek(1e9)
    assert sum(m.payload.get("kind") == "junction" for m in inbox.drain()) == len(
        records[-1]["blackboard"]["/route/junctions"]
    )


def test_seek_back_from_the_first_record_does_not_reset(tmp_path: Path) -> None:
    source = ReplaySource(tmp_path / "run.jsonl", [first(0.0), line(100.0)], speed=1.0)
    inbox = Inbox()
    source.start(inbox)
    try:
        wait_until(lambda: source.index == 0, 2, "the first record played")
        assert next(m.topic for m in inbox.drain()) == "connection"
        source.seek(-1e9)
        assert source.index == 0 and inbox.drain() == []  # already there: no reset, nothing again
        source.seek(150.0)
        assert source.index == 1 and statuses(inbox.drain()) == ["RFR"]
    finally:
        source.close()


def test_faster_moves_through_the_speeds_and_clamps(tmp_path: Path) -> None:
    source = ReplaySource(tmp_path / "run.jsonl", [first(0.0)], speed=1.0)
    seen = []
    for steps in (1, -1, -1, -1, -1, 100, 1, -2):
        source.faster(steps)
        seen.append(source.speed)
    assert seen == [2.0, 1.0, 0.5, 0.25, 0.25, SPEEDS[-1], SPEEDS[-1], SPEEDS[-3]]
    assert tuple(sorted(SPEEDS)) == SPEEDS and SPEEDS[-1] == 50.0
    source.speed = 3.0  # not one of SPEEDS: from the nearest
    source.faster(1)
    assert source.speed == 5.0


def test_replay_takes_no_commands(tmp_path: Path) -> None:
    source = ReplaySource(tmp_path / "run.jsonl", [first(0.0)])
    assert source.commands is False
    with pytest.raises(MailbotError, match="no commands"):
        source.send(ROBOT, {"command": "pause"})


def test_close_ends_the_players_thread(tmp_path: Path) -> None:
    before = replay_threads()
    source = ReplaySource(tmp_path / "run.jsonl", [first(0.0), line(100.0)], speed=1.0)
    inbox = Inbox()
    source.start(inbox)
    wait_until(lambda: source.index == 0, 2, "the first record played")
    [thread] = [t for t in replay_threads() if t not in before]
    began = time.monotonic()
    source.close()
    assert not thread.is_alive()
    assert time.monotonic() - began < 1.0  # woken, not timed out
    assert math.isclose(inbox.drain()[0].payload["t"], 0.0)


def test_a_services_record_replays_one_job_per_run(tmp_path: Path) -> None:
    """``mailbot run --record``: each run of the service has its own tree, so its own job in the replay."""
    from mailbot.clock import SimClock
    from mailbot.config import Config
    from mailbot.runner import Recorder
    from mailbot.service import schema
    from mailbot.service.jobs import JobStore
    from mailbot.service.memory import Place
    from mailbot.service.service import Service
    from mailbot.sim.robot import SensorNoise
    from mailbot.sim.station import robot_at_station
    from mapping import store
    from tui.model import Fleet

    tmap = store.load("carleton").require_valid()
    clock = SimClock()
    sim = robot_at_station(tmap, "CTTC", seed=1, clock=clock, noise=SensorNoise.NOMINAL)
    path = tmp_path / "service.jsonl"
    recorder = Recorder.to_file(path, every=10)
    with JobStore.open(tmp_path / "jobs.sqlite") as jobs:
        service = Service(sim, clock, Config(), tmap, jobs, at=Place(station="CTTC"), recorder=recorder)
        for destination in ("Robertson", "Nicol"):
            jobs.add(destination)
            end = clock.now() + 4.0
            while clock.now() < end:
                service.step()
            service.execute(schema.Cancel())
        recorder.close()
    records = load(path)
    assert sum("tree" in r for r in records) == 2
    player, fleet = RecordPlayer(records), Fleet()
    for i in range(len(records)):
        for message in player.messages(i, 0.0):
            fleet.apply(message)
    view = fleet.robots["replay"]
    assert [j["destination"] for _, j in sorted(view.jobs.items())] == ["Robertson", "Nicol"]
    assert view.path[0] == "CTTC" and view.path[-1] == "Nicol"
