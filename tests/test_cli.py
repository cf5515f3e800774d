"""The ``mailbot`` command line: probes, calibration, and how it fails."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from mailbot import config
from mailbot.cli import main


@pytest.fixture(autouse=True)
def no_user_config(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(config.CONFIG_ENV, str(tmp_path / "absent.toml"))


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_probe_ir_json(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(
        capsys, "probe", "ir", "--distance", "0.15", "--profile", "lineage", "--samples", "500", "--json"
    )
    assert code == 0
    result = json.loads(out)
    assert set(result) == {"samples", "valid", "mean_m", "std_m"}
    assert result["samples"] == 500 and result["valid"] == 500
    assert result["mean_m"] == pytest.approx(0.147, abs=0.0005)


def test_probe_beacon_json_and_people(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "probe", "beacon", "--distance", "5", "--samples", "4000", "--json")
    clear = json.loads(out)
    assert code == 0 and set(clear) == {"pings", "received", "rssi_mean", "rssi_std"}
    _, out, _ = run(capsys, "probe", "beacon", "--distance", "5", "--samples", "4000", "--people", "--json")
    people = json.loads(out)
    assert people["received"] < clear["received"] and people["rssi_mean"] < clear["rssi_mean"]


def test_probe_reads_the_config_it_is_given(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "robot.toml"
    path.write_text("[ble]\nrssi_at_1m_dbm = -50.0\npath_loss_exponent = 2.0\n")
    _, out, _ = run(
        capsys, "probe", "beacon", "--distance", "1", "--samples", "4000", "--config", str(path), "--json"
    )
    assert json.loads(out)["rssi_mean"] == pytest.approx(-50.0, abs=0.5)


def test_bad_values_are_one_line_and_exit_1(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(capsys, "probe", "ir", "--distance", "-1")
    assert code == 1 and err.count("\n") == 1
    code, _, err = run(capsys, "probe", "ir", "--distance", "0.1", "--profile", "sharp")
    assert code == 1 and "unknown IR profile 'sharp'" in err


def test_calibrate_rssi_fits_plots_and_writes_the_config(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rows = ["distance_m,rssi"] + [
        f"{d},{-60 - 20 * math.log10(d) + e}" for d in (1, 2, 4, 8) for e in (-1, 1)
    ]
    data = tmp_path / "walk.csv"
    data.write_text("\n".join(rows) + "\n")
    target = tmp_path / "robot.toml"
    plot = tmp_path / "fit.png"
    code, out, err = run(
        capsys, "calibrate", "rssi", str(data), "--plot", str(plot), "--write-config", str(target), "--json"
    )
    assert code == 0, err
    result = json.loads(out)
    assert result["rssi_at_1m_dbm"] == pytest.approx(-60.0, abs=0.01)
    assert result["path_loss_exponent"] == pytest.approx(2.0, abs=0.001)
    assert plot.read_bytes().startswith(b"\x89PNG")
    written = config.load(target).ble
    assert (written.rssi_at_1m_dbm, written.path_loss_exponent) == (-60.0, 2.0)


def test_calibrate_rssi_bad_file_names_the_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = tmp_path / "walk.csv"
    data.write_text("distance_m,rssi\n1,-60\ntwo,-70\n")
    target = tmp_path / "robot.toml"
    code, _, err = run(capsys, "calibrate", "rssi", str(data), "--no-plot", "--write-config", str(target))
    assert code == 1
    assert f"{data}:3:" in err
    assert not target.exists()


def test_no_traceback_reaches_the_user(tmp_path: Path) -> None:
    for argv in (["probe", "ir"], ["calibrate", "rssi", str(tmp_path / "missing.csv")], ["frobnicate"]):
        done = subprocess.run([sys.executable, "-m", "mailbot.cli", *argv], capture_output=True, text=True)
        assert done.returncode in (1, 2), argv
        assert "Traceback" not in done.stderr


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (("sim", "--seed", "-1"), "argument --seed: must be 0 or more, not -1"),  # was an internal error
        (("sim", "--seed", str(2**40)), f"argument --seed: must be at most {2**32 - 1}"),
        (("sim", "--pedestrians", "100000"), "argument --pedestrians: must be from 0 to 200"),
        (("bench", "intersections", "--trials", "1000000000"), "argument --trials: must be from 1 to 100000"),
        (("bench", "delivery", "--seed", "-5"), "argument --seed: must be 0 or more"),
        (
            ("sim", "--crowd", "rowdy"),
            "argument --crowd: invalid choice: 'rowdy' (choose from 'calm', 'busy')",
        ),
        (("bench", "delivery", "--crowd", "x"), "argument --crowd: invalid choice: 'x'"),
        (
            ("probe", "ir", "--distance", "0.2", "--samples", "10000000000"),
            "argument --samples: must be from 1",
        ),
        (("probe", "beacon", "--distance", "2", "--seed", "x"), "argument --seed: not a whole number: 'x'"),
        (("emulate", "--seed", "-2"), "argument --seed: must be 0 or more"),
        (("tune", "--seed", "-3"), "argument --seed: must be 0 or more"),
        (("run", "--sim", "--seed", "-4"), "argument --seed: must be 0 or more"),
        (("jobs", "list", "--limit", "0"), "argument --limit: must be from 1 to 10000"),
    ],
)
def test_out_of_range_numbers_are_usage_errors_not_hangs(
    capsys: pytest.CaptureFixture[str], argv: tuple[str, ...], message: str
) -> None:
    with pytest.raises(SystemExit) as exited:
        main(list(argv))
    out, err = capsys.readouterr()
    assert exited.value.code == 2 and out == ""
    assert message in err.strip().splitlines()[-1] and "Traceback" not in err


@pytest.mark.parametrize(
    ("text", "address"),
    [
        ("broker.local", ("broker.local", 1883)),
        ("broker.local:8883", ("broker.local", 8883)),
        ("127.0.0.1:1884", ("127.0.0.1", 1884)),
        ("[::1]:1885", ("::1", 1885)),  # an IPv6 broker used not to parse
        ("[fd00::5]", ("fd00::5", 1883)),
        ("::1", ("::1", 1883)),
    ],
)
def test_broker_addresses(text: str, address: tuple[str, int]) -> None:
    from mailbot.commands.run import parse_broker

    assert parse_broker(text, 1883) == address


@pytest.mark.parametrize(
    "text", ["host:0", "host:99999", "host:x", "[::1", "[::1]x", ":1883", "[]:1883", "", "ho\nst:1883", "a b"]
)
def test_bad_broker_addresses_are_one_line(text: str) -> None:
    from mailbot.commands.run import parse_broker
    from mailbot.errors import MailbotError

    with pytest.raises(MailbotError) as caught:
        parse_broker(text, 1883)
    assert len(caught.value.lines) == 1 and caught.value.lines[0].startswith("--broker: ")


def test_the_service_refuses_a_config_env_that_names_no_file(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """``mailbot run`` used to drive on the defaults when $MAILBOT_CONFIG had a typo in it."""
    code = main(["run", "--sim", "--offline", "--jobs", str(tmp_path / "jobs.sqlite")])
    out, err = capsys.readouterr()
    assert out == ""
    assert code == 1
    assert err == f"{tmp_path / 'absent.toml'}: no such config file (named by $MAILBOT_CONFIG)\n"
    assert not (tmp_path / "jobs.sqlite").exists()  # nothing started, nothing written


def test_ctrl_c_is_one_line_not_a_traceback(capsys: pytest.CaptureFixture[str]) -> None:
    from mapping.errors import run_verb

    def interrupted() -> int:
        raise KeyboardInterrupt

    assert run_verb("mailbot-map", interrupted) == 130
    assert capsys.readouterr().err == "mailbot-map: interrupted\n"
