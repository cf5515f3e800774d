"""What robots publish, as the dashboard reads it (tui/sources.py ``decode``, tui/model.py
``Fleet``): any bytes on any topic are a view updated or a message dropped, never an exception;
whatever the view then holds is safe to put on a terminal; and the replay's record loader
(tui/replay.py) takes a file or names its bad line."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mailbot.errors import MailbotError
from tests.fuzz.conftest import FUZZ, fewer
from tests.fuzz.strategies import ODD, encoded, token_text
from tui.model import MAX_NUMBER, TOPICS, Fleet, describe_event, printable
from tui.replay import RecordPlayer, load
from tui.sources import decode

KEYS = (
    "online", "activity", "job", "faults", "x_m", "y_m", "ir_m", "wall_m", "beacons", "hallway", "leg",
    "kind", "detail", "id", "command", "reason", "what", "do", "path", "nodes", "status", "tip",
    "battery_fraction",
)  # fmt: skip
TOKENS = (
    "{", "}", "[", "]", ",", ":", *(f'"{k}":' for k in KEYS), '"robot-1"', '"delivering"', '"accepted"',
    '"fault"', '"job"', '"junction"', '"selector"', '"behaviour"', '"RRF"', "0", "1", "-1", "1e400", "NaN",
    "true", "false", "null", "0.15", "9" * 400, '"\\u001b]0;pwned\\u0007"', '"\\n"', '"\\ud800"',
    "[" * 30, *ODD,
)  # fmt: skip
VALUES = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8) | st.sampled_from(ODD),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.sampled_from(KEYS), inner, max_size=4),
    max_leaves=12,
)


def strings(value: Any) -> Iterator[str]:
    if isinstance(value, str):
        yield value
    elif isinstance(value, dict):
        for k, v in value.items():
            yield str(k)
            yield from strings(v)
    elif isinstance(value, list | tuple):
        for v in value:
            yield from strings(v)


def numbers(value: Any) -> list[float]:
    if isinstance(value, bool):
        return []
    if isinstance(value, int | float):
        return [value]
    if isinstance(value, dict):
        return [n for v in value.values() for n in numbers(v)]
    if isinstance(value, list | tuple):
        return [n for v in value for n in numbers(v)]
    return []


def taken(fleet: Fleet, topic: str, payload: bytes) -> None:
    """The property: decoded or ignored; applied or dropped; and what is kept is printable."""
    incoming = decode(topic, payload, 0.0)
    if incoming is None:
        return
    before = fleet.dropped
    view = fleet.apply(incoming)
    assert (view is None) == (fleet.dropped == before + 1)
    for robot in fleet.robots.values():
        for text in (
            robot.robot,
            robot.activity,
            *strings(robot.state),
            *strings(robot.telemetry),
            *(line.text for line in robot.log),
            *(robot.tip or "",),
        ):
            assert text.isprintable(), text
        robot.tree()  # rebuilt, or None: never raises
        for number in numbers(robot.state) + numbers(robot.telemetry):
            assert abs(number) <= MAX_NUMBER  # finite, and formattable as a float
        assert all(isinstance(f, dict) for f in robot.faults)


@FUZZ
@given(st.sampled_from(TOPICS), encoded(token_text(TOKENS, 50)))
def test_message_shaped_text_updates_a_view_or_is_dropped(topic: str, payload: bytes) -> None:
    taken(Fleet(), f"mailbot/v1/robot-1/{topic}", payload)


@fewer(2)
@given(st.lists(st.tuples(st.sampled_from(TOPICS), VALUES), min_size=1, max_size=6))
def test_a_stream_of_odd_json_never_breaks_the_views(messages: list[tuple[str, Any]]) -> None:
    fleet = Fleet()
    for topic, value in messages:
        taken(fleet, f"mailbot/v1/robot-1/{topic}", json.dumps(value).encode())


@FUZZ
@given(st.text(max_size=30), st.binary(max_size=100))
def test_any_topic_and_bytes_are_read_or_ignored(topic: str, payload: bytes) -> None:
    taken(Fleet(), topic, payload)


@fewer(4)
@given(st.sampled_from(["accepted", "rejected", "fault", "job", "junction", "other"]), VALUES)
def test_every_event_reads_as_one_printable_line(kind: str, detail: Any) -> None:
    if isinstance(detail, dict):
        line = describe_event(kind, printable(detail), 0.0)
        assert line.text.isprintable()


RECORD_TOKENS = (
    "{", "}", "[", "]", ",", ":", '"t":', '"tree":', '"tree_status":', '"blackboard":', '"battery":',
    '"/perception/pose":', '"/route/plan":', '"/route/junctions":', '"/mission/outcome":', '"x":', '"path":',
    "0", "1", "2.5", "-1", "1e400", "NaN", "null", "true", '"R"', '"-"', "[[0,\"behaviour\",\"Idle\"]]", "\n",
    "\n", "\r\n", *ODD,
)  # fmt: skip


@pytest.fixture(scope="module")
def record_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("records")


@fewer(4)
@given(encoded(token_text(RECORD_TOKENS, 80)))
def test_a_record_file_is_played_or_its_bad_line_named(record_dir: Path, content: bytes) -> None:
    path = record_dir / "run.jsonl"
    path.write_bytes(content)
    try:
        records = load(path)
    except MailbotError as exc:
        assert str(exc).startswith(f"{path}") and "\n" not in str(exc)
        return
    player = RecordPlayer(records)
    fleet = Fleet()
    for i in range(len(records)):
        for message in player.messages(i, 0.0):
            fleet.apply(message)  # the player's own messages may be dropped, never raise
