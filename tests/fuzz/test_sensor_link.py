"""The emulator's sensor link (mailbot/robot/sensor_link.py): any line is a tick of finite,
bounded readings or a ValueError the link counts and skips."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from mailbot.robot.sensor_link import MAX_LINK_VOLTS, parse_tick
from tests.fuzz.conftest import FUZZ
from tests.fuzz.strategies import ODD, token_text

TOKENS = (
    '{"volts":', '"beacons":', '"t":', "{", "}", "[", "]", ",", ":",
    "1.25", "0", "-6.5", "6.1", "1e400", "NaN",
    "Infinity", "-Infinity", "true", "null", '"aa:bb:cc:dd:ee:ff"', '""', "-70", "[" * 40, "]" * 40, *ODD,
)  # fmt: skip


def tick_or_value_error(line: str) -> None:
    try:
        volts, beacons = parse_tick(line)
    except ValueError:
        return
    assert all(math.isfinite(v) and abs(v) <= MAX_LINK_VOLTS for v in volts)
    assert all(isinstance(mac, str) and math.isfinite(rssi) for mac, rssi in beacons)


@FUZZ
@given(st.binary(max_size=200).map(lambda b: b.decode("utf-8", "replace")) | token_text(TOKENS, 50))
def test_any_line_is_a_tick_or_a_value_error(line: str) -> None:
    tick_or_value_error(line)
