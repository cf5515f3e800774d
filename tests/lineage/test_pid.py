"""The 2022–23 PID class as written."""

from __future__ import annotations

import pytest

from mailbot.lineage.pid import LineagePid


def test_proportional_only_as_the_robot_ran_it() -> None:
    pid = LineagePid(1.1, 0.0, 0.0, 0.0, setpoint=0.15, sample_time=0.07)
    pid.update(0.10, 0.076)
    assert pid.output == pytest.approx(1.1 * 0.05)
    pid.update(0.20, 0.152)
    assert pid.output == pytest.approx(-1.1 * 0.05)


def test_an_update_sooner_than_the_sample_time_keeps_the_last_output() -> None:
    pid = LineagePid(1.1, 0.0, 0.0, 0.0, setpoint=0.15, sample_time=0.07)
    pid.update(0.10, 0.076)
    pid.update(0.30, 0.100)  # 24 ms later: not computed
    assert pid.output == pytest.approx(1.1 * 0.05)


def test_the_integral_is_clamped_to_twenty() -> None:
    pid = LineagePid(0.0, 1.0, 0.0, 0.0, setpoint=100.0, sample_time=0.0)
    for k in range(1, 6):
        pid.update(0.0, float(k))
    assert pid.output == pytest.approx(20.0)
