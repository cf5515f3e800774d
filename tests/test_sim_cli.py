"""``mailbot sim`` and ``mailbot bench``: the summary, plots, and how they fail.

The two deliveries (UC → Canal on carleton, same seed, one plotted to PNG and one to SVG) run once
for the module: each takes a few seconds, and every test below reads one of them.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from mailbot import config
from mailbot.cli import main

SUMMARY_KEYS = {
    "outcome",
    "reason",
    "from",
    "to",
    "path",
    "sim_time_s",
    "wall_time_s",
    "distance_m",
    "mean_speed_mps",
    "collisions",
    "min_clearance_m",
    "person_contacts",
    "min_person_clearance_m",
    "songs",
    "junctions",
    "docked",
    "battery_fraction",
}
ACTIONS = ("straight", "left", "right", "u-turn")
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(autouse=True)
def no_user_config(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(config.CONFIG_ENV, str(tmp_path / "absent.toml"))


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@dataclass(frozen=True)
class Delivery:
    code: int
    summary: dict[str, Any]
    plot: Path


def _deliver(plot: Path) -> Delivery:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["sim", "--from", "UC", "--to", "Canal", "--seed", "1", "--json", "--plot", str(plot)])
    return Delivery(code, json.loads(out.getvalue()), plot)


@pytest.fixture(scope="module")
def deliveries(tmp_path_factory: pytest.TempPathFactory) -> tuple[Delivery, Delivery]:
    folder = tmp_path_factory.mktemp("sim")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(config.CONFIG_ENV, str(folder / "absent.toml"))
        return _deliver(folder / "run.png"), _deliver(folder / "run.svg")


@pytest.mark.slow
def test_sim_json_delivers_uc_to_canal(deliveries: tuple[Delivery, Delivery]) -> None:
    first, _ = deliveries
    summary = first.summary
    assert set(summary) == SUMMARY_KEYS
    assert summary["outcome"] == "delivered", summary["reason"]
    assert summary["reason"] == "docked"  # Canal has a dock: the robot ends on its contacts
    assert summary["docked"] is True
    assert first.code == 0
    assert summary["from"] == "UC" and summary["to"] == "Canal"
    assert summary["path"] == ["UC", "Canal"]
    assert summary["collisions"] == 0
    assert summary["junctions"][-1] == {"junction": "Canal", "action": "arrive", "ok": True}


@pytest.mark.slow
def test_sim_same_seed_same_summary(deliveries: tuple[Delivery, Delivery]) -> None:
    first, second = deliveries
    a = {k: v for k, v in first.summary.items() if k != "wall_time_s"}
    b = {k: v for k, v in second.summary.items() if k != "wall_time_s"}
    assert a == b


@pytest.mark.slow
def test_sim_plot_png_and_svg(deliveries: tuple[Delivery, Delivery]) -> None:
    png, svg = deliveries
    assert png.plot.read_bytes().startswith(PNG_SIGNATURE)
    root = ET.fromstring(svg.plot.read_bytes())
    assert root.tag.endswith("svg")
    assert "UC → Canal: delivered" in svg.plot.read_text(encoding="utf-8")
    assert not [p for p in png.plot.parent.iterdir() if p.name.startswith(".")], "temporary files left"


def test_sim_bad_plot_suffix_is_one_line_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, err = run(capsys, "sim", "--from", "UC", "--to", "Canal", "--plot", str(tmp_path / "run.pdf"))
    assert code == 1 and out == ""
    assert err.count("\n") == 1 and ".pdf" in err
    assert list(tmp_path.iterdir()) == []


def test_sim_record_where_nothing_can_be_written_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    """/proc is a directory, so the path looked writable; opening it was an internal error."""
    code, out, err = run(capsys, "sim", "--from", "UC", "--to", "Canal", "--record", "/proc/run.jsonl")
    assert code == 1 and out == ""
    assert err == "/proc/run.jsonl: cannot write the record: No such file or directory\n"


#: Two stations 12 m apart: a delivery of ~2000 ticks (30 s simulated) for the record tests.
TINY_JUNCTIONS = (
    "Junction ID,North Beacon ID,North Junction ID,East Beacon ID,East Junction ID,South Beacon ID,"
    "South Junction ID,West Beacon ID,West Junction ID,Name,X,Y,Bearing,Station,Dock\n"
    "A,none,none,none,B,none,none,none,none,,0,0,,yes,no\n"
    "B,none,none,none,none,none,none,none,A,,12,0,,yes,no\n"
)


@pytest.mark.slow
def test_sim_record_every_thins_the_record(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    tiny = tmp_path / "tiny"
    tiny.mkdir()
    (tiny / "junctions.csv").write_text(TINY_JUNCTIONS, encoding="utf-8")
    (tiny / "hallways.csv").write_text("A,B,Length,Width\nA,B,12,2.5\n", encoding="utf-8")
    records = {}
    for every in (1, 10):
        path = tmp_path / f"every{every}.jsonl"
        code, _, err = run(
            capsys, "sim", "--map", str(tiny), "--json", "--record", str(path), "--record-every", str(every)
        )
        assert code == 0, err
        records[every] = [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines()]
    full, thinned = records[1], records[10]
    assert len(full) > 1000
    assert 0.09 < len(thinned) / len(full) < 0.11
    # The first tick and the last: a replay starts and ends where the run did.
    assert thinned[0]["t"] == full[0]["t"] == 0.0
    assert thinned[-1]["t"] == full[-1]["t"]
    assert thinned[-1] == full[-1] and thinned[-1]["blackboard"]["/mission/outcome"]["delivered"]
    # Between them, every tenth tick, each line as the unthinned record has it.
    assert thinned[: len(full[::10])] == full[::10]
    assert len(thinned) == len(full[::10]) + (len(full) % 10 != 1)


@pytest.mark.parametrize(
    "argv",
    [
        ["--record", "run.jsonl", "--record-every", "0"],
        ["--record", "run.jsonl", "--record-every", "10001"],
        ["--record", "run.jsonl", "--record-every", "ten"],
        ["--record-every", "10"],
        ["--record-every", "1"],  # even the default, said out loud, needs a record to apply to
    ],
)
def test_sim_record_every_usage_errors_exit_2(
    argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exited:
        main(["sim", "--from", "UC", "--to", "Canal", *argv])
    assert exited.value.code == 2
    out, err = capsys.readouterr()
    assert out == ""
    # argparse's usage synopsis, then the one line that says what is wrong.
    [error] = [line for line in err.splitlines() if "error" in line]
    assert error.startswith("mailbot sim: error: argument --record-every: ") and err.endswith(error + "\n")
    assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == []  # nothing ran, nothing was written


@pytest.mark.slow
def test_sim_record_every_without_record_prints_no_traceback(tmp_path: Path) -> None:
    without_debug = {k: v for k, v in os.environ.items() if k != "MAILBOT_DEBUG"}
    result = subprocess.run(
        [sys.executable, "-m", "mailbot.cli", "sim", "--from", "UC", "--to", "Canal", "--record-every", "10"],
        capture_output=True,
        text=True,
        env={**without_debug, config.CONFIG_ENV: str(tmp_path / "absent.toml")},
        timeout=60,
    )
    assert result.returncode == 2 and result.stdout == ""
    assert "Traceback" not in result.stderr
    assert (
        result.stderr.splitlines()[-1] == "mailbot sim: error: argument --record-every: needs --record FILE"
    )


def test_sim_unknown_junction_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "sim", "--from", "Nowhere", "--to", "Canal", "--json")
    assert code == 1 and out == ""
    assert err == "no junction 'Nowhere' in the map\n"


@pytest.mark.slow
def test_sim_unknown_junction_prints_no_traceback(tmp_path: Path) -> None:
    without_debug = {k: v for k, v in os.environ.items() if k != "MAILBOT_DEBUG"}
    result = subprocess.run(
        [sys.executable, "-m", "mailbot.cli", "sim", "--from", "UC", "--to", "Nowhere"],
        capture_output=True,
        text=True,
        env={**without_debug, config.CONFIG_ENV: str(tmp_path / "absent.toml")},
        timeout=60,
    )
    assert result.returncode == 1
    assert "Traceback" not in result.stderr
    assert result.stderr.strip().splitlines() == ["no junction 'Nowhere' in the map"]


def test_sim_usage_errors_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (["--noise", "loud"], ["--max-speed", "0"], ["--pedestrians", "-1"]):
        with pytest.raises(SystemExit) as exited:
            main(["sim", *argv])
        assert exited.value.code == 2
    capsys.readouterr()


def test_sim_same_junction_twice_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(capsys, "sim", "--from", "UC", "--to", "University Centre")
    assert code == 1 and err.count("\n") == 1


@pytest.mark.slow
def test_bench_intersections_json_shape(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "bench", "intersections", "--trials", "8", "--json")
    assert code == 0
    report = json.loads(out)
    assert set(report) == {"trials", "by_action"} and report["trials"] == 8
    assert list(report["by_action"]) == list(ACTIONS)
    for entry in report["by_action"].values():
        assert set(entry) == {"trials", "success"}
        assert 0 <= entry["success"] <= entry["trials"]
    assert sum(e["trials"] for e in report["by_action"].values()) == 8
    assert [e["trials"] for e in report["by_action"].values()] == [2, 2, 2, 2]


def test_bench_trials_depend_on_seed_and_index_only() -> None:
    from mailbot.bench.trials import draw_trials, trial_map, trial_route

    trials = draw_trials(10, 7)
    assert [t.action.value for t in trials] == ["straight"] * 3 + ["left"] * 3 + ["right"] * 2 + [
        "u-turn"
    ] * 2
    assert draw_trials(10, 7) == trials and draw_trials(10, 8) != trials
    for trial in trials:
        assert 1.0 <= trial.width_in_m <= 4.0 and 1.0 <= trial.width_out_m <= 4.0
        route = trial_route(trial_map(trial), trial)
        assert route.steps[0].junction == "J" and route.steps[0].action is trial.action
        assert route.destination == ("E" if trial.action.value == "u-turn" else "X")


def test_noise_choices_are_the_simulators() -> None:
    from mailbot.commands.args import NOISE_CHOICES
    from mailbot.sim.robot import SensorNoise

    assert tuple(n.value for n in SensorNoise) == NOISE_CHOICES


def test_sim_drives_with_the_robots_config(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # The config is read before anything runs: a mistake in it is one line naming the file.
    bad = tmp_path / "mailbot.toml"
    bad.write_text("[wall_follow]\nc_e = -1.0\n", encoding="utf-8")
    monkeypatch.setenv(config.CONFIG_ENV, str(bad))
    for argv in (
        ("sim", "--from", "UC", "--to", "Canal", "--json"),
        ("bench", "intersections", "--trials", "1"),
    ):
        code, out, err = run(capsys, *argv)
        assert code == 1 and out == ""
        assert err.count("\n") == 1 and str(bad) in err and "c_e" in err


def _two_stations(folder: Path, south: str, north: str) -> Path:
    """A 6 m hallway between two stations with the given ids: a delivery of a few seconds."""
    header = (
        "Junction ID,North Beacon ID,North Junction ID,East Beacon ID,East Junction ID,"
        "South Beacon ID,South Junction ID,West Beacon ID,West Junction ID,Name,X,Y,Bearing,Station,Dock"
    )
    (folder / "junctions.csv").write_text(
        f"{header}\n"
        f"{south},none,{north},none,none,none,none,none,none,{south} end,0,0,,yes,no\n"
        f"{north},none,none,none,none,none,{south},none,none,{north} end,0,6,,yes,no\n"
    )
    (folder / "hallways.csv").write_text(f"A,B,Length,Width\n{south},{north},6,1.5\n")
    (folder / "beacons.csv").write_text("")
    return folder


def test_sim_prints_station_names_as_they_are(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # A map's names are data. As Rich markup, "[/x]" stopped the run's table with an internal
    # error after the whole delivery, and "[bold]B" lost its brackets.
    monkeypatch.setenv("COLUMNS", "100")
    folder = _two_stations(tmp_path, "[/x]", "[bold]B")
    code, out, err = run(capsys, "sim", "--map", str(folder), "--from", "[/x]", "--to", "[bold]B")
    assert (code, err) == (0, "")
    lines = [line.strip() for line in out.splitlines()]
    assert lines[0] == "[/x] → [bold]B"
    assert any(line.startswith("│ path") and "[/x] → [bold]B" in line for line in lines)
    assert any(line.startswith("│ junction [bold]B") and "arrive, ok" in line for line in lines)


def test_sim_plots_station_names_as_they_are(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # Two "$" in the plot's title were read as mathtext: "$\frac → B$" failed the save, after the
    # whole delivery had run, with an internal error.
    (tmp_path / "map").mkdir()
    folder = _two_stations(tmp_path / "map", r"$\frac", "B$")
    plot = tmp_path / "run.svg"
    code, out, err = run(
        capsys, "sim", "--map", str(folder), "--from", r"$\frac", "--to", "B$", "--json", "--plot", str(plot)
    )
    assert (code, err) == (0, "")
    assert json.loads(out)["outcome"] == "delivered"
    texts = {
        "".join(t.itertext())
        for t in ET.fromstring(plot.read_bytes()).iter("{http://www.w3.org/2000/svg}text")
    }
    assert r"$\frac → B$: delivered" in texts
