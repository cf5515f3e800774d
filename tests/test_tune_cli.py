"""``mailbot tune``: its JSON, the config it writes, the plot, and how bad arguments fail."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from mailbot import config
from mailbot.cli import main
from mailbot.config import WallFollowConfig
from mailbot.tuning import scenarios

KEYS = {"gains", "itae_default", "itae_tuned", "settle_s", "overshoot_m", "elapsed_s"}


@pytest.fixture(autouse=True)
def user_config(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    path = tmp_path / "user" / "mailbot.toml"
    monkeypatch.setenv(config.CONFIG_ENV, str(path))
    return path


@pytest.fixture
def short_set(monkeypatch: pytest.MonkeyPatch) -> None:
    """Two brief steps in place of the whole set, for tests of the command rather than the tuning."""
    real = scenarios.scenario_set

    def brief(speed_mps: float, setpoint_m: float) -> tuple[scenarios.Scenario, ...]:
        return tuple(replace(s, duration_s=0.6) for s in real(speed_mps, setpoint_m)[:2])

    monkeypatch.setattr(scenarios, "scenario_set", brief)


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(["tune", *argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.slow
def test_json_plot_and_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "robot.toml"
    target.write_text('[ir]\nprofile = "gp2y0a21"\n')
    plot = tmp_path / "steps.svg"
    argv = ("--budget", "1", "--profile", "gp2y0a41", "--json", "--plot", str(plot))
    code, out, err = run(capsys, *argv, "--write-config", str(target))
    assert code == 0, err
    figures = json.loads(out)
    assert set(figures) >= KEYS
    assert set(figures["gains"]) == {"setpoint_m", "c_e", "c_a", "max_curvature"}
    assert figures["gains"]["setpoint_m"] == 0.15 and figures["profile"] == "gp2y0a41"
    # The defaults are in the first generation, so the tuned gains are never worse on the set.
    assert figures["set_score_tuned"] <= figures["set_score_default"]
    assert figures["itae_default"] == pytest.approx(0.145, rel=0.1)
    # How long a full run takes is a benchmark figure (docs/tuning.md), not a test's: this one only
    # checks that the one-second budget stopped the search.
    assert figures["elapsed_s"] > 0 and figures["stopped"] == "budget"
    assert plot.read_text().startswith("<?xml")
    written = config.load(target)
    assert written.wall_follow == WallFollowConfig(**figures["gains"])
    assert written.ir.profile == "gp2y0a21"  # --profile tunes for a sensor, it does not change the robot's


def test_write_config_defaults_to_the_robots_file(
    short_set: None, user_config: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, err = run(capsys, "--budget", "0.1", "--setpoint", "0.12", "--write-config")
    assert code == 0, err
    assert "wrote [wall_follow]" in out
    assert user_config.is_file() and config.load().wall_follow.setpoint_m == 0.12


def test_setpoint_comes_from_the_config(
    short_set: None, user_config: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    user_config.parent.mkdir()
    user_config.write_text("[wall_follow]\nsetpoint_m = 0.13\n")
    code, out, _ = run(capsys, "--budget", "0.1", "--json")
    assert code == 0 and json.loads(out)["gains"]["setpoint_m"] == 0.13


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (("--budget", "-5"), "--budget must be a positive number of seconds, not -5"),
        (("--budget", "nan"), "--budget must be a positive number of seconds, not nan"),
        (("--profile", "sharp"), "unknown IR profile 'sharp' (known: gp2y0a41, gp2y0a21, lineage)"),
        (("--speed", "0.9"), "--speed must be above 0 and at most 0.5 m/s, not 0.9"),
        (("--setpoint", "0.02"), "--setpoint must be between 0.06 and 0.5 m, not 0.02"),
        (("--plot", "steps.txt"), "steps.txt: cannot plot to a .txt file; use .png or .svg"),
    ],
)
def test_bad_arguments_are_one_line_and_write_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: tuple[str, ...], message: str
) -> None:
    target = tmp_path / "robot.toml"
    plot = tmp_path / "steps.png"
    extra = () if "--plot" in argv else ("--plot", str(plot))
    code, out, err = run(capsys, *argv, *extra, "--json", "--write-config", str(target))
    assert code == 1
    assert out == "" and err == f"{message}\n"
    assert not target.exists() and not plot.exists()


def test_a_bad_config_is_one_line_naming_the_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "robot.toml"
    target.write_text("[wall_follow]\nc_e = -2\n")
    before = target.read_bytes()
    code, _, err = run(capsys, "--budget", "1", "--write-config", str(target))
    assert code == 1
    assert err == f"{target}: [wall_follow] c_e: must be a positive number, not -2.0\n"
    assert target.read_bytes() == before


def test_usage_errors_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as caught:
        main(["tune", "--budget", "soon"])
    assert caught.value.code == 2
    assert "invalid float value: 'soon'" in capsys.readouterr().err
