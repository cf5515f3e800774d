"""Tuning the wall-follow gains: scenarios, scoring, the search, and the config section they go to."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest

from mailbot import config
from mailbot.config import Config, WallFollowConfig
from mailbot.errors import MailbotError
from mailbot.tuning.scenarios import Run, Scenario, headline_step, run, scenario_set
from mailbot.tuning.scoring import CONTACT_PENALTY, itae, overshoot, score, settle_time
from mailbot.tuning.search import BOUNDS, Objective, gains_of, tune, vector_of

CONFIG = Config()
#: Gains well inside the search's bounds that follow a wall briskly (close to what tuning finds).
BRISK = WallFollowConfig(c_e=144.0, c_a=19.2, max_curvature=10.0)
#: Sluggish and underdamped: ω 1/m, ζ 0.3, the curvature held to 1/m.
BAD = WallFollowConfig(c_e=1.0, c_a=0.6, max_curvature=1.0)


def short(scenario: Scenario, seconds: float = 1.2) -> Scenario:
    return replace(scenario, duration_s=seconds)


def test_the_same_gains_score_the_same() -> None:
    step = short(headline_step(0.35, 0.15))
    first, second = run(step, BRISK, CONFIG), run(step, BRISK, CONFIG)
    assert first.distance_m == second.distance_m
    assert score(first) == score(second)
    # Another seed is another set of sensor draws: the runs differ, if only a little.
    other = run(replace(step, seed=99), BRISK, CONFIG)
    assert other.distance_m != first.distance_m
    assert itae(other) == pytest.approx(itae(first), rel=0.2)


def test_wall_contact_costs_more_than_any_error() -> None:
    into = Scenario(
        "5 cm out, 30° towards the wall", 0.35, 0.05, 0.15, 1.5, seed=3, angle_rad=math.radians(30)
    )
    crashed, avoided = score(run(into, BAD, CONFIG)), score(run(into, BRISK, CONFIG))
    assert crashed.contacts >= 1 and avoided.contacts == 0
    assert crashed.total >= crashed.itae + CONTACT_PENALTY
    assert crashed.total > avoided.total + CONTACT_PENALTY / 2


def test_the_step_is_scored_from_the_true_distance_after_the_warm_up() -> None:
    step = short(headline_step(0.35, 0.15))
    result = run(step, BRISK, CONFIG)
    assert step.start_m == pytest.approx(0.23) and step.setpoint_m == 0.15
    assert result.t[0] == pytest.approx(0.0, abs=1e-9)
    assert result.distance_m[0] == pytest.approx(0.23, abs=0.005)  # held during the warm-up
    assert all(result.visible)
    assert result.distance_m[-1] == pytest.approx(0.15, abs=0.01)


def test_settle_time_and_overshoot_of_a_known_response() -> None:
    step = Scenario("step", 0.35, 0.23, 0.15, 1.0, seed=0)
    result = Run(step, t=[0.0, 0.1, 0.2, 0.3, 0.4, 0.5])
    result.distance_m = [0.23, 0.17, 0.155, 0.138, 0.145, 0.151]
    assert settle_time(result) == pytest.approx(0.4)  # 0.138 lies outside the ±1 cm band
    assert overshoot(result) == pytest.approx(0.012)
    result.distance_m[-1] = 0.139
    assert settle_time(result) is None
    rising = Run(replace(step, start_m=0.10), t=[0.0, 0.1], distance_m=[0.10, 0.153])
    assert overshoot(rising) == pytest.approx(0.003)


def test_the_scenario_set_covers_what_the_issue_asks_for() -> None:
    scenarios = scenario_set(0.35, 0.15)
    assert scenarios[0] == headline_step(0.35, 0.15)
    assert len({s.seed for s in scenarios}) == len(scenarios)
    assert {s.speed_mps for s in scenarios} >= {0.35, 0.21, 0.455}
    assert any(s.latency_ticks > 0 for s in scenarios)
    assert any(s.angle_rad > 0 for s in scenarios) and any(s.angle_rad < 0 for s in scenarios)
    gap = next(s for s in scenarios if s.gap_m > 0)
    crossed = run(gap, BRISK, CONFIG)
    assert not all(crossed.visible) and crossed.visible[-1]  # lost at the gap, found after it
    assert score(crossed).contacts == 0


def test_search_coordinates_round_trip() -> None:
    x = vector_of(WallFollowConfig())
    assert x[0] == pytest.approx(math.sqrt(6.0)) and x[1] == pytest.approx(4.9 / (2 * math.sqrt(6.0)))
    again = gains_of(x, 0.15)
    assert (again.c_e, again.c_a, again.max_curvature) == pytest.approx((6.0, 4.9, 4.0))
    assert vector_of(WallFollowConfig(c_e=1e4, c_a=1e-3, max_curvature=100.0)).tolist() == [
        BOUNDS[0][1],
        BOUNDS[1][0],
        BOUNDS[2][1],
    ]


def test_a_short_search_beats_a_deliberately_bad_start() -> None:
    objective = Objective((short(headline_step(0.35, 0.15)),), CONFIG, 0.15)
    bad = objective(vector_of(BAD))
    result = tune(objective, budget_s=30.0, seed=1, start=BAD, popsize=3, max_generations=2)
    assert result.generations == 2 and result.evaluations == 3 * 9
    assert result.stopped == "generations"
    assert result.score == pytest.approx(objective(vector_of(result.gains)))
    assert result.score < 0.5 * bad


def test_the_budget_stops_the_search() -> None:
    objective = Objective((short(headline_step(0.35, 0.15)),), CONFIG, 0.15)
    result = tune(objective, budget_s=0.05, popsize=3, max_generations=50)
    # The initial population is always scored; the first generation would not have fitted.
    assert result.stopped == "budget"
    assert (result.generations, result.evaluations) == (0, 9)
    assert math.isfinite(result.score)


def test_two_workers_find_what_one_does() -> None:
    objective = Objective((short(headline_step(0.35, 0.15), 0.6),), CONFIG, 0.15)
    one = tune(objective, budget_s=60.0, seed=3, popsize=3, max_generations=1)
    two = tune(objective, budget_s=60.0, seed=3, popsize=3, max_generations=1, workers=2)
    assert (one.gains, one.score) == (two.gains, two.score)


# ---------------------------------------------------------------------------- the config section


def test_config_defaults_are_the_hand_set_gains() -> None:
    assert Config().wall_follow == WallFollowConfig()


def test_wall_follow_section_round_trips(tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    path.write_text('[ir]\nprofile = "gp2y0a21"\n')
    values = {"setpoint_m": 0.15, "c_e": 130.071, "c_a": 19.474, "max_curvature": 7.912}
    config.update(path, "wall_follow", values)
    loaded = config.load(path)
    assert loaded.wall_follow == WallFollowConfig(**values)
    assert loaded.ir.profile == "gp2y0a21"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("c_e = -1.0", "[wall_follow] c_e: must be a positive number, not -1.0"),
        ("max_curvature = 0", "[wall_follow] max_curvature: must be a positive number, not 0.0"),
        ("c_a = nan", "[wall_follow] c_a: must be a positive number, not nan"),
        ('c_a = "stiff"', "[wall_follow] c_a: expected a number, not 'stiff'"),
    ],
)
def test_bad_gains_in_the_config_are_one_line_naming_the_file(
    tmp_path: Path, text: str, message: str
) -> None:
    path = tmp_path / "robot.toml"
    path.write_text(f"[wall_follow]\n{text}\n")
    with pytest.raises(MailbotError) as caught:
        config.load(path)
    assert caught.value.lines == [f"{path}: {message}"]


def test_simulate_drives_with_the_configs_gains(monkeypatch: pytest.MonkeyPatch) -> None:
    from mailbot import simulation, stack
    from mapping import store

    seen: list[WallFollowConfig] = []

    class Built(Exception):
        pass

    def capture(ctx: object) -> None:
        seen.append(ctx.gains)  # type: ignore[attr-defined]
        raise Built

    monkeypatch.setattr(stack, "create_root", capture)
    tmap = store.load("carleton").require_valid()
    tuned = WallFollowConfig(0.14, 100.0, 18.0, 6.0)
    for cfg in (Config(), Config(wall_follow=tuned)):
        with pytest.raises(Built):
            simulation.simulate(tmap, "UC", "Canal", config=cfg)
    assert seen == [WallFollowConfig(), WallFollowConfig(0.14, 100.0, 18.0, 6.0)]
