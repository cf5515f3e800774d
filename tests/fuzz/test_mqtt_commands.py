"""MQTT command payloads (mailbot/service/schema.py): any bytes are a command or one line saying
what is wrong, and what a rejection echoes back (its id and command) is fit to echo."""

from __future__ import annotations

import json

from hypothesis import given
from hypothesis import strategies as st

from mailbot.service.schema import (
    COMMAND_KEYS,
    MAX_STRING_CHARS,
    SchemaError,
    command_identity,
    parse_command,
)
from tests.fuzz.conftest import FUZZ, fewer
from tests.fuzz.strategies import ODD, encoded, token_text

FIELDS = ("id", "to", "from", "sender", "recipient", "job", "engaged", "station", "other")
#: Pieces of command payloads: every key and command name, JSON values good and bad.
TOKENS = (
    "{", "}", "[", "]", ",", ":", '"', "{\"command\":", *(f'"{name}"' for name in COMMAND_KEYS),
    *(f'"{key}":' for key in FIELDS),
    '"Canal"', '"UC"', '"req-1"', '""', '" "', "1", "0", "-1", "9223372036854775807", "9223372036854775808",
    "1e400", "NaN", "Infinity", "-Infinity", "true", "false", "null", "1.5", '"\\ud800"', '"\\u001b[2J"',
    '"' + "x" * (MAX_STRING_CHARS + 1) + '"', "[" * 50, "]" * 50, *ODD,
)  # fmt: skip


def parsed_or_refused(payload: bytes) -> None:
    """The property for every payload from outside: a command, or one SchemaError line."""
    identity = command_identity(payload)  # never raises either
    assert identity.command is None or identity.command in COMMAND_KEYS
    assert identity.request_id is None or identity.request_id.isprintable()
    try:
        command = parse_command(payload)
    except SchemaError as exc:
        assert len(exc.lines) == 1 and exc.lines[0].startswith("command: ") and "\n" not in exc.lines[0]
        return
    for name in getattr(command, "__slots__", ()):
        value = getattr(command, name)
        if isinstance(value, str):
            value.encode("utf-8")  # storable in the job file, publishable on the broker
            assert value.isprintable() and len(value) <= MAX_STRING_CHARS
        if isinstance(value, int) and not isinstance(value, bool):
            assert 1 <= value <= 2**63 - 1


@FUZZ
@given(st.binary(max_size=300))
def test_any_bytes_are_a_command_or_one_line(payload: bytes) -> None:
    parsed_or_refused(payload)


@FUZZ
@given(encoded(token_text(TOKENS, 40)))
def test_command_shaped_text_is_a_command_or_one_line(payload: bytes) -> None:
    parsed_or_refused(payload)


@fewer(2)
@given(
    st.sampled_from(sorted(COMMAND_KEYS)),
    st.dictionaries(
        st.sampled_from(["id", "to", "from", "sender", "recipient", "job", "engaged", "station"]),
        st.sampled_from([None, True, 0, 1, -1, 2**63, 1.5, "", "Canal", "x" * 201, [], {}]),
        max_size=4,
    ),
)
def test_command_shaped_json_is_a_command_or_one_line(command: str, fields: dict[str, object]) -> None:
    parsed_or_refused(json.dumps({"command": command, **fields}).encode())
