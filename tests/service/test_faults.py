"""Faults begin and end with what the robot reads, once each."""

from __future__ import annotations

from dataclasses import replace

from mailbot.messages import BaseSensors, ChargingState, SensorFrame
from mailbot.service.faults import BUMPER_STUCK_S, FaultWatch

BASE = BaseSensors(0, 0, battery_charge_ah=2.0, battery_capacity_ah=2.5)


def frame(t: float, **base: object) -> SensorFrame:
    return SensorFrame(t, replace(BASE, **base))  # type: ignore[arg-type]


def codes(faults: list) -> list[str]:  # type: ignore[type-arg]
    return [f.code for f in faults]


def test_a_cliff_begins_once_and_ends_once() -> None:
    watch = FaultWatch()
    assert watch.update(frame(0)) == ([], [])
    began, ended = watch.update(frame(0.015, cliff=True))
    assert codes(began) == ["cliff"] and ended == []
    assert watch.update(frame(0.03, cliff=True)) == ([], [])  # still on: not again
    assert list(watch.active) == ["cliff"]
    began, ended = watch.update(frame(0.045))
    assert began == [] and codes(ended) == ["cliff"]
    assert watch.active == {}


def test_a_bumper_is_stuck_only_after_five_seconds() -> None:
    watch = FaultWatch()
    watch.update(frame(10.0, bump_left=True))
    assert watch.update(frame(10.0 + BUMPER_STUCK_S - 0.1, bump_left=True)) == ([], [])
    began, _ = watch.update(frame(10.0 + BUMPER_STUCK_S, bump_left=True))
    assert codes(began) == ["bumper_stuck"]
    _, ended = watch.update(frame(16.0))
    assert codes(ended) == ["bumper_stuck"]


def test_battery_low_unless_charging_and_a_charging_fault() -> None:
    watch = FaultWatch()
    began, _ = watch.update(frame(0, battery_charge_ah=0.3, wheel_drop_left=True))
    assert codes(began) == ["wheel_drop", "battery_low"]
    _, ended = watch.update(frame(1, battery_charge_ah=0.3, charging_state=ChargingState.FULL_CHARGING))
    assert codes(ended) == ["wheel_drop", "battery_low"]
    began, _ = watch.update(frame(2, charging_state=ChargingState.FAULT))
    assert codes(began) == ["charging_fault"]
    assert "dock" in watch.active["charging_fault"].do


def test_a_failed_job_is_a_fault_until_the_next_run() -> None:
    watch = FaultWatch()
    watch.job_ended(4, delivered=False, reason="timeout")
    began, _ = watch.update(frame(0))
    assert codes(began) == ["job_failed"] and "job 4 failed: timeout" in began[0].what
    watch.run_started()
    _, ended = watch.update(frame(1))
    assert codes(ended) == ["job_failed"]
    watch.job_ended(5, delivered=True, reason="delivered")
    assert watch.update(frame(2)) == ([], [])
