"""``mailbot bench shift`` (mailbot/bench/shift.py): the day's requests come from the seed, and a
short day with two robots under the dispatcher delivers what it is asked."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mailbot import config
from mailbot.bench.shift import ShiftPlan, arrivals, run_shift, start_places
from mailbot.cli import main
from mapping import store

STATIONS = ["A", "B", "C", "D"]


def test_requests_arrive_as_a_poisson_process_from_the_seed() -> None:
    plan = ShiftPlan(robots=1, hours=100.0, requests_per_hour=10.0, seed=3)
    day = arrivals(plan, STATIONS)
    assert day == arrivals(plan, STATIONS)
    assert day != arrivals(ShiftPlan(robots=1, hours=100.0, requests_per_hour=10.0, seed=4), STATIONS)
    assert 1000 - 3 * 32 < len(day) < 1000 + 3 * 32  # mean 1000, sd √1000
    times = [t for t, _, _ in day]
    assert times == sorted(times) and times[0] > 0 and times[-1] < 100 * 3600
    assert all(a != b and {a, b} <= set(STATIONS) for _, a, b in day)
    assert arrivals(ShiftPlan(robots=1, hours=8.0, requests_per_hour=0.0), STATIONS) == []


@pytest.mark.slow
def test_a_short_day_with_two_robots_delivers_every_request() -> None:
    """The robots start on the first two docks (Canal, Mackenzie/Minto); one hallway from each, so
    that the day is a few simulated minutes. The second request comes while the first robot is
    busy: the other takes it."""
    tmap = store.load("carleton").require_valid()
    plan = ShiftPlan(robots=2, hours=0.05, requests_per_hour=0.0, seed=2, dwell_s=5.0)
    report = run_shift(tmap, plan, requests=[(1.0, "Canal", "UC"), (20.0, "Mackenzie/Minto", "Frontenac")])
    assert report["requests"] == 2
    assert report["states"] == {"delivered": report["requests"]}
    assert report["robot_contacts"] == 0 and report["collisions"] == 0
    assert report["robots_stranded"] == 0
    assert (
        report["delivery_s"]["p50"] is not None and report["delivery_s"]["max"] >= report["delivery_s"]["p50"]
    )
    assert [r["delivered"] for r in report["per_robot"]] == [1, 1]
    assert all(0.0 <= r["utilisation"] <= 1.0 for r in report["per_robot"])
    # Each request's own day: who took it, and when, in order.
    first, second = report["per_request"]
    assert (first["from"], first["to"], first["robots"]) == ("Canal", "UC", ["mb-1"])
    assert (second["from"], second["to"], second["robots"]) == ("Mackenzie/Minto", "Frontenac", ["mb-2"])
    for r in (first, second):
        assert r["state"] == "delivered" and r["reason"] is None
        assert r["requested_s"] <= r["assigned_s"] <= r["picked_up_s"] < r["delivered_s"] <= report["day_s"]
    assert first["requested_s"] == pytest.approx(1.0, abs=0.1)
    assert second["requested_s"] == pytest.approx(20.0, abs=0.1)
    slowest = max(r["delivered_s"] - r["requested_s"] for r in (first, second))
    assert slowest == pytest.approx(report["delivery_s"]["max"], abs=0.2)  # each rounded to 0.1 s


@pytest.mark.slow
def test_a_robot_low_after_a_delivery_is_sent_to_a_dock_and_charges_there() -> None:
    """One robot on Canal's dock at half charge takes Canal → Nicol (the trip needs less). At
    Nicol, idle below 60 %, the dispatcher sends it to the nearest free dock, Canal again, with a
    startCharging: it docks and takes charge before the day ends."""
    tmap = store.load("carleton").require_valid()
    plan = ShiftPlan(robots=1, hours=0.2, requests_per_hour=0.0, seed=2, dwell_s=5.0, charge_fraction=0.5)
    report = run_shift(tmap, plan, requests=[(1.0, "Canal", "Nicol")])
    assert report["states"] == {"delivered": 1}
    [robot] = report["per_robot"]
    assert robot["on_dock"] and robot["charging_s"] > 0
    orders = [(a, b) for a, b, what in robot["spans"] if what == "order"]
    charges = [(a, b) for a, b, what in robot["spans"] if what == "charging"]
    assert len(orders) == 2  # the request's order, then the trip to the dock
    assert charges and charges[-1][0] >= orders[-1][0]  # charging after it reached the dock
    assert report["robot_contacts"] == 0 and report["collisions"] == 0 and report["robots_stranded"] == 0


def test_robots_start_on_the_docks_then_at_the_other_stations_one_to_a_place() -> None:
    tmap = store.load("carleton").require_valid()
    places = start_places(tmap)
    docks = sorted(j.id for j in tmap.junctions.values() if j.dock)
    assert places[: len(docks)] == docks
    assert len(set(places)) == len(places) == len([j for j in tmap.junctions.values() if j.station])
    with pytest.raises(ValueError, match="only 15 places"):
        run_shift(tmap, ShiftPlan(robots=16, hours=0.01, requests_per_hour=0.0))


@pytest.mark.slow
def test_more_robots_than_docks_start_at_stations_and_the_one_there_takes_its_request() -> None:
    """Six robots and four docks: before, robots five and six were put on the first two docks
    again, on top of robots one and two, and pushed against them until their bumpers faulted."""
    tmap = store.load("carleton").require_valid()
    plan = ShiftPlan(robots=6, hours=0.03, requests_per_hour=0.0, seed=2, dwell_s=5.0)
    report = run_shift(tmap, plan, requests=[(1.0, "CTTC", "Nicol")])
    assert report["states"] == {"delivered": 1}
    assert [r["delivered"] for r in report["per_robot"]] == [0, 0, 0, 0, 0, 1]  # mb-6, at CTTC
    assert report["robot_contacts"] == 0 and report["collisions"] == 0 and report["robots_stranded"] == 0


def test_bench_shift_reports_its_wall_and_cpu_time(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A day of 36 s with no requests: one robot stands on its dock until the day's end is next
    checked, once a simulated minute. The CPU time is the cost figure to compare, since other work
    on the cores stretches the wall time."""
    monkeypatch.setenv(config.CONFIG_ENV, str(tmp_path / "absent.toml"))
    argv = ["bench", "shift", "--robots", "1", "--hours", "0.01", "--requests-per-hour", "0"]
    assert main([*argv, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["requests"] == 0 and report["per_request"] == []
    assert report["day_s"] == pytest.approx(60.0, abs=0.1)
    assert report["cpu_s"] > 0 and report["wall_s"] > 0
    assert main(argv) == 0
    table = capsys.readouterr().out
    assert "CPU time" in table and "a robot-hour" in table


def test_bench_shift_refuses_more_robots_than_places_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(config.CONFIG_ENV, str(tmp_path / "absent.toml"))
    assert main(["bench", "shift", "--robots", "99", "--hours", "0.01"]) != 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--robots 99" in err
