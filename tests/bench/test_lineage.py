"""``mailbot bench lineage``: the same draws for every controller, the judging on the true pose,
the report, and real runs of the lineage's controllers and ours."""

from __future__ import annotations

import json
import math

import pytest

from mailbot.bench import lineage
from mailbot.bench.lineage import Judge, LineageJob, draw_jobs, run_job
from mailbot.bench.lineage_report import lineage_problem, lineage_report
from mailbot.cli import main
from mailbot.sim.robot import TruePose


def job(controller: str = "pid", scenario: str = "section", run: int = 0) -> LineageJob:
    return next(
        j for j in draw_jobs(run + 1, 0) if (j.controller, j.scenario, j.run) == (controller, scenario, run)
    )


def test_every_controller_drives_the_same_draws_and_the_thresholds_only_turn_right() -> None:
    jobs = draw_jobs(3, 7)
    assert jobs == draw_jobs(3, 7)
    for scenario in lineage.SCENARIOS:
        for run in range(3):
            same = {
                (j.gap_m, j.heading_off_rad, j.before_m, j.sim_seed)
                for j in jobs
                if (j.scenario, j.run) == (scenario, run)
            }
            assert len(same) == 1
    assert {j.scenario for j in jobs if j.controller == "thresholds"} == {
        "section",
        "hallway",
        "band",
        "right",
    }
    assert [j.gap_m for j in jobs if (j.controller, j.scenario) == ("pid", "band")] == [0.05, 0.08, 0.10]
    assert all(j.gap_m == 0.15 and j.heading_off_rad == 0.0 for j in jobs if j.scenario == "section")
    assert all(0.10 <= j.gap_m <= 0.15 for j in jobs if j.scenario != "band")


def test_the_judge_times_the_section_and_scores_the_hallway_on_the_true_pose() -> None:
    radius = 0.17
    section = Judge(job(scenario="section"), radius)
    x0 = section.start_x
    for k in range(1, 300):
        t = k * 0.1
        if section.pose(t, TruePose(x0 + 0.2 * t, -1.0 + radius + 0.15, 0.0)):
            break
    result = section.result(collisions=0)
    assert result["finished"] and result["speed_mps"] == pytest.approx(0.2, abs=0.01)
    hallway = Judge(job(scenario="hallway"), radius)
    for k in range(1, 201):  # 5 cm too far out all the way: ITAE = 0.05 · t²/2 over 20 s
        hallway.pose(k * 0.1, TruePose(hallway.start_x + 0.02 * k, -1.0 + radius + 0.20, 0.0))
    assert hallway.result(collisions=0)["itae"] == pytest.approx(0.05 * 20.0**2 / 2, rel=0.02)


def test_a_junction_counts_only_in_the_exit_hallway_and_without_contact() -> None:
    right = Judge(job(scenario="right"), 0.17)
    assert not right.pose(10.0, TruePose(0.5, 3.0, 0.0))  # north, not east: not the right's exit
    assert right.pose(12.0, TruePose(2.6, -0.5, 0.0))  # 1.6 m past the 2 m square, in the east branch
    assert right.result(collisions=0)["success"] and not right.result(collisions=1)["success"]


def test_lost_walls_count_only_in_the_measured_part() -> None:
    judge = Judge(job(scenario="section"), 0.17)
    judge.wall(True)
    judge.wall(False)
    judge.pose(30.0, TruePose(judge.start_x + 5.0, -0.6, 0.0))  # past the section's end
    judge.wall(True)
    judge.wall(False)
    assert judge.result(collisions=0)["lost_events"] == 1


def test_the_report_gives_speeds_lost_walls_and_ours_over_theirs() -> None:
    runs = []
    for c, speed, lost in (("ours", 0.42, 0), ("pid", 0.20, 2), ("thresholds", 0.21, 0)):
        for scenario in lineage.STRAIGHT:
            metres = 4.04 if scenario == "section" else 20.0
            row = {
                "controller": c,
                "scenario": scenario,
                "run": 0,
                "finished": True,
                "time_s": metres / speed,
                "collisions": 0,
                "lost_events": lost,
                "metres": metres,
                "speed_mps": speed,
            }
            if scenario == "hallway":
                row["itae"] = 1.0
            runs.append(row)
        band = {"controller": c, "scenario": "band", "run": 0, "finished": c != "thresholds", "time_s": 20.0}
        runs.append(
            band | {"collisions": 0, "lost_events": 0, "metres": 4.04, "speed_mps": 0.2, "gap_m": 0.05}
        )
        runs.append(
            {
                "controller": c,
                "scenario": "right",
                "run": 0,
                "finished": True,
                "time_s": 20.0,
                "collisions": 0,
                "lost_events": 0,
                "success": c != "thresholds",
            }
        )
    report = lineage_report(runs, 1, 0)
    pid = report["controllers"]["pid"]
    assert pid["section"]["wall_lost_runs"] == 1 and pid["section"]["disrupted_runs"] == 1
    assert report["controllers"]["ours"]["hallway"]["disrupted_runs"] == 0
    assert pid["lost_per_m"] == pytest.approx(4 / 24.04, abs=1e-4)
    assert report["speed_ratio"]["pid"]["hallway"] == 2.1
    assert report["controllers"]["thresholds"]["junctions"] == {"right": {"trials": 1, "success": 0}}
    assert report["controllers"]["pid"]["band"]["5"] == {"runs": 1, "followed": 1}
    assert report["controllers"]["thresholds"]["band"]["5"] == {"runs": 1, "followed": 0}
    assert report["controllers"]["pid"]["band"]["30"] == {"runs": 0, "followed": 0}
    assert all(lineage_problem(r) is None for r in runs)
    assert (
        lineage_problem({"controller": "pid", "scenario": "right", "lost_events": 0, "collisions": 0})
        is not None
    )


@pytest.mark.parametrize("controller", ["pid", "thresholds"])
def test_the_lineage_runs_the_section_at_its_field_speed(controller: str) -> None:
    result = run_job(job(controller, "section"))
    assert result["finished"] and result["collisions"] == 0
    assert 0.17 <= result["speed_mps"] <= 0.21  # the field: 0.196 ± 0.004 m/s (seed §3.2)


@pytest.mark.slow
def test_ours_runs_the_section_more_than_twice_as_fast_without_losing_the_wall() -> None:
    ours, pid = run_job(job("ours", "section")), run_job(job("pid", "section"))
    assert ours["finished"] and ours["lost_events"] == 0 and ours["collisions"] == 0
    assert ours["speed_mps"] >= 2 * pid["speed_mps"]


@pytest.mark.slow
def test_the_command_prints_both_side_by_side(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "lineage", "--runs", "1", "--workers", "1", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report["controllers"]) == {"ours", "pid", "thresholds"}
    for entry in report["controllers"].values():
        assert entry["section"]["runs"] == 1 and entry["hallway"]["runs"] == 1
        assert math.isfinite(entry["section"]["speed_mean"])
    assert report["speed_ratio"]["pid"]["section"] >= 2.0
