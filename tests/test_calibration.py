"""Path-loss fitting: recovery of known parameters, CSV errors, plots, and the lineage's own data."""

from __future__ import annotations

import datetime as dt
import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from mailbot.calibration import (
    PathLossFit,
    fit_path_loss,
    plot_fit,
    pooled_std,
    read_ping_log,
    read_rssi_csv,
    segment_by_placement,
)
from mailbot.errors import MailbotError
from tests.conftest import LINEAGE, lineage_file

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
RAW_2021_22 = "2021-22/beacon-testing/distance-experiment-raw-2021-12-03T173101.csv"


def synthetic(
    p1m: float, n: float, sigma: float, seed: int = 0, per_distance: int = 60
) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    d = np.repeat([1.0, 2.5, 4.0, 7.0, 10.0, 15.0], per_distance)
    return d, p1m - 10 * n * np.log10(d) + rng.normal(0, sigma, d.size)


# ------------------------------------------------------------------ fitting


def test_fit_recovers_known_parameters() -> None:
    d, r = synthetic(-65.0, 2.2, 4.0)
    fit = fit_path_loss(d, r)
    assert fit.rssi_at_1m_dbm == pytest.approx(-65.0, abs=3 * fit.rssi_at_1m_stderr_db)
    assert fit.path_loss_exponent == pytest.approx(2.2, abs=3 * fit.path_loss_exponent_stderr)
    assert fit.rssi_at_1m_stderr_db < 0.6
    assert fit.path_loss_exponent_stderr < 0.06
    assert fit.residual_std_db == pytest.approx(4.0, rel=0.1)
    assert fit.within_std_db == pytest.approx(4.0, rel=0.1)
    assert fit.samples == d.size
    assert fit.distances == (1.0, 2.5, 4.0, 7.0, 10.0, 15.0)


def test_exact_data_fit_exactly() -> None:
    d = np.array([1.0, 10.0, 100.0])
    fit = fit_path_loss(d, -60.0 - 20.0 * np.log10(d))
    assert fit.rssi_at_1m_dbm == pytest.approx(-60.0)
    assert fit.path_loss_exponent == pytest.approx(2.0)
    assert fit.residual_std_db == pytest.approx(0.0, abs=1e-9)
    assert fit.within_std_db is None  # no distance was measured twice


def test_weights_count_as_repeated_readings() -> None:
    d = np.array([1.0, 3.0, 10.0, 14.2])
    r = np.array([-68.0, -79.0, -88.0, -90.0])
    weighted = fit_path_loss(d, r, weights=[1, 1, 1, 5])
    repeated = fit_path_loss(np.r_[d, [14.2] * 4], np.r_[r, [-90.0] * 4])
    assert weighted.rssi_at_1m_dbm == pytest.approx(repeated.rssi_at_1m_dbm)
    assert weighted.path_loss_exponent == pytest.approx(repeated.path_loss_exponent)
    assert weighted.residual_std_db == pytest.approx(repeated.residual_std_db)
    plain = fit_path_loss(d, r)
    assert abs(weighted.predict(14.2) + 90.0) < abs(plain.predict(14.2) + 90.0)


def test_predict_and_distance_at_are_inverse() -> None:
    fit = PathLossFit(-69.5, 1.81, 3.4, 10, (1.0, 10.0))
    assert fit.predict(1.0) == -69.5
    assert fit.predict(10.0) == pytest.approx(-87.6)
    assert fit.predict(np.array([1.0, 10.0])) == pytest.approx([-69.5, -87.6])
    assert fit.predict(fit.distance_at(-90.0)) == pytest.approx(-90.0)
    assert fit.config_values() == {"rssi_at_1m_dbm": -69.5, "path_loss_exponent": 1.81}


@pytest.mark.parametrize(
    ("d", "r", "message"),
    [
        ([1.0, 1.0], [-60.0, -61.0], "2 or more distinct"),
        ([1.0, 0.0], [-60.0, -61.0], "positive"),
        ([1.0, 2.0], [-60.0], "must match"),
        ([1.0, 2.0], [-60.0, math.nan], "finite"),
    ],
)
def test_fit_rejects_unusable_data(d: list[float], r: list[float], message: str) -> None:
    with pytest.raises(MailbotError, match=message):
        fit_path_loss(d, r)


def test_pooled_std_ignores_the_level_of_each_group() -> None:
    groups = np.array([1, 1, 1, 2, 2, 2])
    values = np.array([-50.0, -52.0, -54.0, -80.0, -82.0, -84.0])
    assert pooled_std(groups, values) == pytest.approx(2.0)
    assert pooled_std([1, 2], [-50.0, -80.0]) is None


# ------------------------------------------------------------------ CSV


def test_read_csv_with_header_blank_lines_bom_and_crlf(tmp_path: Path) -> None:
    path = tmp_path / "rssi.csv"
    path.write_bytes("\ufeffdistance_m,rssi\r\n1,-60\r\n\r\n 2.5 , -68 \r\n10,-80\r\n".encode())
    d, r = read_rssi_csv(path)
    assert d.tolist() == [1.0, 2.5, 10.0]
    assert r.tolist() == [-60.0, -68.0, -80.0]


def test_read_csv_without_header(tmp_path: Path) -> None:
    path = tmp_path / "rssi.csv"
    path.write_text("1,-60\n10,-80\n")
    assert read_rssi_csv(path)[0].tolist() == [1.0, 10.0]


@pytest.mark.parametrize(
    ("text", "line", "message"),
    [
        ("distance_m,rssi\n1,-60\n2,abc\n", 3, "rssi 'abc' is not a number"),
        ("1,-60\nx,-70\n", 2, "distance 'x' is not a number"),
        ("1,-60\n\n0,-70\n", 3, "distance must be positive"),
        ("1,-60\n-2,-70\n", 2, "distance must be positive"),
        ("1,-60\n2,-70,5\n", 2, "expected 2 columns"),
        ("1,-60\n2\n", 2, "expected 2 columns"),
        ("1,-60\n1,-62\n\n", 2, "at least 2 distinct distances"),
        ("1,-60\n2,65\n", 2, "did you mean -65"),
        ("1,-60\n2,nan\n", 2, "not a number"),
        ("1,-60\n1_000,-70\n", 2, "distance '1_000' is not a number"),  # float() read it as 1000
        ("1,-60\n\u0662,-70\n", 2, "distance '\u0662' is not a number"),  # an Arabic-Indic 2
        ("1,-60\n2,-300\n", 2, "below -127 dBm"),
        ("distance_m,rssi\n\n", 1, "no readings"),
        ("", 1, "no readings"),
    ],
)
def test_csv_problems_name_file_and_line(tmp_path: Path, text: str, line: int, message: str) -> None:
    path = tmp_path / "rssi.csv"
    path.write_text(text)
    with pytest.raises(MailbotError) as caught:
        read_rssi_csv(path)
    first = caught.value.lines[0]
    assert first.startswith(f"{path}:{line}: ")
    assert message in first


def test_every_bad_row_is_reported_at_once(tmp_path: Path) -> None:
    path = tmp_path / "rssi.csv"
    path.write_text("1,-60\n2,x\n3,-70\ny,-80\n")
    with pytest.raises(MailbotError) as caught:
        read_rssi_csv(path)
    assert [line.split(": ")[0] for line in caught.value.lines] == [f"{path}:2", f"{path}:4"]


def test_missing_or_binary_csv(tmp_path: Path) -> None:
    with pytest.raises(MailbotError, match="cannot read"):
        read_rssi_csv(tmp_path / "absent.csv")
    binary = tmp_path / "binary.csv"
    binary.write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(MailbotError, match="not UTF-8"):
        read_rssi_csv(binary)


# ------------------------------------------------------------------ scanner logs


def test_segment_by_placement_labels_and_guards() -> None:
    times = np.arange(0.0, 100.0, 3.0)
    rssi = -np.arange(times.size, dtype=float)
    d, r = segment_by_placement(times, rssi, [(10.0, 1.0), (50.0, 2.5), (80.0, 4.0)], guard_s=6.0)
    # 1 m: 12..42 (44 and 47 fall in the 6 s guard before 50), 2.5 m: 51..72, 4 m: 81..99.
    assert np.sum(d == 1.0) == 11
    assert np.sum(d == 2.5) == 8
    assert np.sum(d == 4.0) == 7
    assert r[0] == -4.0  # the reading at t = 12 s
    with pytest.raises(MailbotError, match="increasing"):
        segment_by_placement(times, rssi, [(50.0, 1.0), (10.0, 2.0)])


def test_read_ping_log(tmp_path: Path) -> None:
    path = tmp_path / "log.csv"
    path.write_text("timestamp,address,rssi\n2021-12-03T17:01:45,EE:16:86:9A:C2:A8,-40\n")
    times, macs, rssi = read_ping_log(path)
    assert times.tolist() == [1638550905.0]  # the log's clock is UTC
    assert macs == ["ee:16:86:9a:c2:a8"]
    assert rssi.tolist() == [-40.0]
    path.write_text("timestamp,address,rssi\nyesterday,EE:16:86:9A:C2:A8,-40\n")
    with pytest.raises(MailbotError, match=f"{path}:2: timestamp"):
        read_ping_log(path)


# ------------------------------------------------------------------ plots


@pytest.mark.parametrize("suffix", [".png", ".svg"])
def test_plot_is_written(tmp_path: Path, suffix: str) -> None:
    d, r = synthetic(-69.5, 1.81, 5.0, per_distance=20)
    fit = fit_path_loss(d, r)
    path = tmp_path / f"fit{suffix}"
    plot_fit(fit, d, r, path)
    data = path.read_bytes()
    if suffix == ".png":
        assert data.startswith(PNG_SIGNATURE)
    else:
        texts = "".join(ET.fromstring(data).itertext())
        assert "residual σ" in texts
        assert "14.2 m" in texts
    assert not list(tmp_path.glob(".*.tmp"))


def test_plot_failures_leave_nothing_behind(tmp_path: Path) -> None:
    d, r = synthetic(-69.5, 1.81, 5.0, per_distance=5)
    fit = fit_path_loss(d, r)
    with pytest.raises(MailbotError, match=r"use \.png or \.svg"):
        plot_fit(fit, d, r, tmp_path / "fit.pdf")
    with pytest.raises(MailbotError, match="does not exist"):
        plot_fit(fit, d, r, tmp_path / "missing" / "fit.png")
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ the lineage's data


def test_lineage_2021_22_run_fits_within_stated_bounds() -> None:
    """docs/ble.md: the E4:87 hallway run gives n = 2.0 ± 0.5 and P1m −58 ± 4 dBm (a hotter receiver)."""
    times, macs, rssi = read_ping_log(lineage_file(RAW_2021_22))
    assert set(macs) == {"e4:87:91:3d:1e:d7"}
    local = ["12:31:16", "12:32:02", "12:34:00", "12:35:27", "12:36:53", "12:37:45", "12:38:34", "12:39:31"]
    distances = [1.0, 2.5, 4.0, 5.5, 7.0, 8.5, 10.0, 11.5]
    # experiment.txt's clock is local (EST), the log's UTC, 5 h ahead.
    utc = [dt.datetime.fromisoformat(f"2021-12-03T{clock}+00:00").timestamp() + 5 * 3600 for clock in local]
    d, r = segment_by_placement(times, rssi, list(zip(utc, distances, strict=True)))
    fit = fit_path_loss(d, r)
    assert fit.path_loss_exponent == pytest.approx(2.0, abs=0.5)
    assert fit.rssi_at_1m_dbm == pytest.approx(-58.0, abs=4.0)
    assert fit.within_std_db == pytest.approx(5.2, abs=1.0)


def test_lineage_default_fit_is_reproduced() -> None:
    """The defaults proposed in docs/ble.md come out of benchmarks.ble_fit unchanged."""
    lineage_file("2021-22/beacon-testing/experiment.txt")
    from benchmarks.ble_fit import analyse

    result = analyse(LINEAGE)
    defaults = result["defaults"]
    assert isinstance(defaults, dict)
    assert defaults["rssi_at_1m_dbm"] == -69.5
    assert defaults["path_loss_exponent"] == 1.81
    assert defaults["packet_sigma_db"] == 5.2
    fits = result["fits"]
    assert isinstance(fits, dict)
    assert fits["+ 2021-22 experiment (chosen)"]["rssi_at_14_2_m_dbm"] == pytest.approx(-90.0, abs=1.0)
    assert (
        fits["2023-24 without d0:6a"]["residual_std_db"] < fits["2023-24 all eight"]["residual_std_db"] / 1.5
    )


@pytest.mark.parametrize(
    ("rows", "message"),
    [
        # Flat RSSI: an exponent near 0 overflowed the -90 dBm range into an internal error.
        ("1,-60\n2,-60\n4,-60\n", "the fitted path-loss exponent is"),
        ("1,-90\n2,-85\n4,-80\n8,-75\n", "below 0.5: the RSSI does not fall with distance"),
        ("1e300,-60\n2,-66\n", "distance must be positive metres, at most 1000 m, not 1e300"),
    ],
)
def test_degenerate_rssi_data_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], rows: str, message: str
) -> None:
    from mailbot.cli import main

    path = tmp_path / "walk.csv"
    path.write_text("distance_m,rssi\n" + rows)
    code = main(["calibrate", "rssi", str(path), "--json", "--no-plot"])
    out, err = capsys.readouterr()
    assert code == 1 and out == "" and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1 and message in err


def test_a_fit_that_never_reaches_minus_90_dbm_says_null_not_infinity() -> None:
    fit = fit_path_loss(np.array([1.0, 2.0, 4.0]), np.array([-60.0, -60.0 - 1e-13, -60.0 - 2e-13]))
    summary = fit.as_dict()
    assert summary["range_at_minus_90_dbm_m"] is None
    json.dumps(summary, allow_nan=False)  # valid JSON: no Infinity
