"""mailbot/light_bumper.py: the signal curve both ways. Perception takes whatever the serial link
gives (a 16-bit field), so every value must come out as a gap in reach, or nothing."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mailbot import light_bumper


@given(st.integers(-(2**31), 2**31))
def test_any_reading_is_a_gap_in_reach_or_nothing(reading: int) -> None:
    gap = light_bumper.gap_m(reading)
    assert gap is None or (math.isfinite(gap) and 0.0 <= gap <= light_bumper.REACH_M)


@pytest.mark.parametrize("gap", [0.0, 0.01, 0.05, 0.1, 0.14, 0.2, 0.25])
def test_a_gap_comes_back_from_its_signal(gap: float) -> None:
    back = light_bumper.gap_m(light_bumper.signal(gap))
    assert back is not None
    assert back == pytest.approx(gap, abs=0.01)  # whole counts: coarser far out


def test_nothing_in_reach_reads_idle_and_says_nothing() -> None:
    for gap in (None, math.inf, math.nan, light_bumper.REACH_M + 0.01, 5.0):
        assert light_bumper.signal(gap) == light_bumper.IDLE
    assert light_bumper.gap_m(light_bumper.IDLE) is None
    assert light_bumper.gap_m(0) is None


def test_nearer_is_stronger() -> None:
    gaps = [i / 100 for i in range(31)]
    signals = [light_bumper.signal(g) for g in gaps]
    assert signals == sorted(signals, reverse=True)
    assert signals[0] == light_bumper.MAX_SIGNAL
