"""mailbot/bench/speed.py and ``bench stack``: the real-time factor is simulated over CPU seconds,
and profiled time is counted to the package each source file is in."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mailbot import config
from mailbot.bench.speed import OTHER, PARTS, part_of
from mailbot.cli import main


@pytest.mark.parametrize(
    ("filename", "part"),
    [
        ("/x/.venv/lib/python3.11/site-packages/py_trees/composites.py", PARTS["py_trees"]),
        ("/work/main/trees/keys.py", PARTS["trees"]),
        ("/work/main/mailbot/sim/world.py", PARTS["mailbot/sim"]),
        ("/work/main/mailbot/perception/wall.py", PARTS["mailbot/perception"]),
        ("/work/main/mailbot/runner.py", PARTS["mailbot"]),
        ("/work/main/mapping/geometry.py", PARTS["mapping"]),
        ("/x/site-packages/numpy/core/fromnumeric.py", PARTS["numpy"]),
        # A checkout inside a folder named like a package: the nearest package decides.
        ("/home/mailbot/trees/wall_follow.py", PARTS["trees"]),
        ("/srv/trees/mailbot/runner.py", PARTS["mailbot"]),
        ("/usr/lib/python3.11/enum.py", OTHER),
        ("~", OTHER),
    ],
)
def test_profiled_time_counts_to_the_nearest_package(filename: str, part: str) -> None:
    assert part_of(filename) == part


@pytest.mark.slow
def test_bench_stack_reports_the_real_time_factor_and_where_time_goes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(config.CONFIG_ENV, str(tmp_path / "absent.toml"))
    argv = [
        "bench",
        "stack",
        "--from",
        "Steacie",
        "--to",
        "Richcraft",
        "--pedestrians",
        "0",
        "--profile",
        "--json",
    ]
    assert main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["outcome"] == "delivered" and report["pedestrians"] == 0
    assert report["tree_every"] == 3  # no config file: the tree every third frame
    assert report["ticks"] == round(report["sim_time_s"] / 0.015)
    assert report["realtime_cpu"] == pytest.approx(report["sim_time_s"] / report["cpu_s"], rel=0.01)
    assert report["cpu_ms_per_tick"] == pytest.approx(1000 * report["cpu_s"] / report["ticks"], rel=0.01)
    shares = report["profile_shares"]
    assert sum(shares.values()) == pytest.approx(1.0, abs=0.01)
    # A real py_trees tree ran: its library and our subtrees both took time.
    assert shares[PARTS["py_trees"]] > 0.05 and shares[PARTS["trees"]] > 0.02
    assert shares[PARTS["mailbot/sim"]] > 0.02
    assert len(report["profile_top"]) == 15


def test_bench_stack_names_a_junction_it_does_not_know(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(config.CONFIG_ENV, str(tmp_path / "absent.toml"))
    assert main(["bench", "stack", "--from", "Atlantis"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Atlantis" in err


@pytest.mark.slow
def test_bench_stack_table_names_the_loop_setting(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The table a person reads says how often the tree ticks and which setting sets it (Rich
    once swallowed "[loop]" as markup)."""
    monkeypatch.setenv(config.CONFIG_ENV, str(tmp_path / "absent.toml"))
    argv = ["bench", "stack", "--from", "Steacie", "--to", "Richcraft", "--pedestrians", "0"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "every 3 frame(s) ([loop] tree_every)" in out
    assert "delivered" in out and "real time × (CPU)" in out
