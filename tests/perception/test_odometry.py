"""Odometry from wrapping 16-bit encoder counts."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mailbot.config import RobotGeometry
from mailbot.messages import count_delta
from mailbot.perception.odometry import Odometry

GEOMETRY = RobotGeometry()
COUNTS_PER_M = 1 / GEOMETRY.metres_per_count


def wrap(n: int) -> int:
    return (n + 32768) % 65536 - 32768


@given(start=st.integers(-32768, 32767), step=st.integers(-32767, 32767))
def test_count_delta_survives_the_wrap(start: int, step: int) -> None:
    assert count_delta(wrap(start + step), start) == step


def test_straight_and_spin() -> None:
    odometry = Odometry(GEOMETRY)
    odometry.update(32000, 32000)
    n = round(1.0 * COUNTS_PER_M)
    odometry.update(wrap(32000 + n), wrap(32000 + n))  # 1 m straight, across the wrap
    pose = odometry.pose
    assert pose.x_m == pytest.approx(1.0, abs=1e-3) and pose.y_m == pytest.approx(0.0)
    spin = round(math.pi * GEOMETRY.wheel_base_m / 2 * COUNTS_PER_M)  # half a turn, wheels opposite
    odometry.update(wrap(32000 + n - spin), wrap(32000 + n + spin))
    assert abs(odometry.pose.heading_rad) == pytest.approx(math.pi, abs=0.01)
    assert odometry.pose.x_m == pytest.approx(1.0, abs=1e-3)
    assert odometry.pose.travelled_m == pytest.approx(1.0, abs=1e-3)


def test_first_reading_only_sets_the_reference() -> None:
    odometry = Odometry(GEOMETRY)
    assert odometry.update(12345, -20000) == (0.0, 0.0)
    assert odometry.pose.x_m == 0.0
