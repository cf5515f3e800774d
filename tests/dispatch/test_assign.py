"""mailbot/dispatch/assign.py: the robot soonest at the origin among those online, free and
charged enough for the whole trip; none, and why, when no robot can."""

from __future__ import annotations

from functools import cache

import pytest

from mailbot.dispatch.assign import Candidate, choose_robot, trip_m
from mapping import store
from mapping.model import TunnelMap
from trees.battery import MARGIN

CAPACITY_AH = 2.068


@cache
def carleton() -> TunnelMap:
    return store.load("carleton").require_valid()


def robot(serial: str, at: str | None = "UC", battery: float | None = 1.0, **state: bool) -> Candidate:
    return Candidate(serial, state.get("online", True), state.get("busy", False), at, battery)


def test_the_robot_nearest_the_origin_by_route_is_chosen() -> None:
    tmap = carleton()
    robots = [robot("mb-1", at="Loeb"), robot("mb-2", at="UC"), robot("mb-3", at="Robertson")]
    choice, passed = choose_robot(tmap, "Steacie", "Library", robots, capacity_ah=CAPACITY_AH)
    distances = {r.serial: trip_m(tmap, r.at or "", "Steacie", "Library")[0] for r in robots}
    assert choice is not None and choice.serial == min(distances, key=lambda s: distances[s])
    assert choice.to_origin_m == distances[choice.serial] and passed == []
    assert choice.trip_m == pytest.approx(
        choice.to_origin_m + trip_m(tmap, "Steacie", "Steacie", "Library")[1]
    )
    assert choice.needed_fraction > MARGIN  # the trip's own charge, on top of the margin


def test_a_robot_at_the_origin_has_no_way_to_go_and_wins() -> None:
    choice, _ = choose_robot(
        carleton(),
        "UC",
        "Canal",
        [robot("mb-1", at="Steacie"), robot("mb-2", at="UC")],
        capacity_ah=CAPACITY_AH,
    )
    assert choice is not None and choice.serial == "mb-2" and choice.to_origin_m == 0.0


def test_offline_busy_unknown_and_flat_robots_are_passed_over_with_their_reasons() -> None:
    robots = [
        robot("mb-1", online=False),
        robot("mb-2", busy=True),
        robot("mb-3", at=None),
        robot("mb-4", battery=None),
        robot("mb-5", battery=0.26),  # the margin alone is 25 %
        robot("mb-6", at="Steacie", battery=0.9),
    ]
    choice, passed = choose_robot(carleton(), "UC", "Canal", robots, capacity_ah=CAPACITY_AH)
    assert choice is not None and choice.serial == "mb-6"
    reasons = {p.serial: p.reason for p in passed}
    assert list(reasons) == ["mb-1", "mb-2", "mb-3", "mb-4", "mb-5"]
    assert reasons["mb-1"] == "offline" and reasons["mb-2"] == "busy with another request"
    assert "not known" in reasons["mb-3"] and "charge is not known" in reasons["mb-4"]
    assert reasons["mb-5"].startswith("charge 26 % is short of the")


def test_a_robot_with_a_fault_that_stops_it_is_passed_over() -> None:
    faulted = Candidate("mb-1", True, False, "UC", 1.0, faults=("wheel_drop", "bumper_stuck"))
    choice, passed = choose_robot(
        carleton(), "UC", "Canal", [faulted, robot("mb-2", at="Steacie")], capacity_ah=CAPACITY_AH
    )
    assert choice is not None and choice.serial == "mb-2"  # farther, but able
    assert [(p.serial, p.reason) for p in passed] == [("mb-1", "fault: wheel_drop, bumper_stuck")]


def test_with_no_robot_able_the_request_waits() -> None:
    choice, passed = choose_robot(
        carleton(),
        "UC",
        "Canal",
        [robot("mb-1", online=False), robot("mb-2", busy=True)],
        capacity_ah=CAPACITY_AH,
    )
    assert choice is None and [p.serial for p in passed] == ["mb-1", "mb-2"]
    assert choose_robot(carleton(), "UC", "Canal", [], capacity_ah=CAPACITY_AH) == (None, [])


def test_a_tie_goes_to_the_lower_serial_whatever_the_order() -> None:
    robots = [robot("mb-9", at="Steacie"), robot("mb-2", at="Steacie"), robot("mb-5", at="Steacie")]
    for order in (robots, robots[::-1]):
        choice, _ = choose_robot(carleton(), "UC", "Canal", order, capacity_ah=CAPACITY_AH)
        assert choice is not None and choice.serial == "mb-2"


def test_a_longer_trip_needs_more_charge() -> None:
    tmap = carleton()
    near, _ = choose_robot(tmap, "UC", "Canal", [robot("mb-1", at="UC")], capacity_ah=CAPACITY_AH)
    far, _ = choose_robot(tmap, "UC", "Canal", [robot("mb-1", at="Loeb")], capacity_ah=CAPACITY_AH)
    assert near is not None and far is not None
    assert far.trip_m > near.trip_m and far.needed_fraction > near.needed_fraction
