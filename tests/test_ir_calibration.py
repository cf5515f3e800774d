"""IR calibration: the power-law fit, the fold, CSV errors, the config keys and ``mailbot calibrate ir``."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from mailbot import config, ir
from mailbot.cli import main
from mailbot.errors import MailbotError
from mailbot.ir_calibration import fit_ir, monotonic_mask, read_ir_csv

A41 = ir.PROFILES["gp2y0a41"]
A41_DISTANCES = (0.04, 0.06, 0.08, 0.10, 0.13, 0.16, 0.20, 0.25, 0.30)
FOLD_DISTANCES = (0.01, 0.02, 0.03)  # all nearer than the A41's 3.6 cm peak


@pytest.fixture(autouse=True)
def no_user_config(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(config.CONFIG_ENV, str(tmp_path / "absent.toml"))
    monkeypatch.chdir(tmp_path)  # the default plot lands here, not in the checkout


def measured(
    profile: ir.IrProfile,
    distances: tuple[float, ...],
    sigma_v: float = 0.005,
    repeats: int = 5,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    d = np.repeat(np.asarray(distances), repeats)
    v = np.array([ir.volts(profile, float(x)) for x in d]) + rng.normal(0, sigma_v, d.size)
    return d, v


def write_csv(path: Path, rows: list[str]) -> Path:
    path.write_text("\n".join(rows) + "\n")
    return path


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


# ------------------------------------------------------------------ the fit


@pytest.mark.parametrize("name", ["gp2y0a41", "gp2y0a21"])
def test_fit_recovers_the_datasheet_curve(name: str) -> None:
    profile = ir.PROFILES[name]
    distances = tuple(np.linspace(profile.min_range_m, profile.max_range_m, 8).tolist())
    d, v = measured(profile, distances)
    fit = fit_ir(d, v, profile)
    assert fit.a_cm == pytest.approx(profile.curve_a_cm, rel=0.02)
    assert fit.b == pytest.approx(profile.curve_b, abs=0.02)
    assert fit.residual_rms_cm < 0.01 * profile.max_range_m * 100
    assert fit.samples == d.size and fit.dropped_samples == 0
    assert fit.distances == pytest.approx(distances)
    assert fit.warnings == ()


def test_fit_recovers_a_unit_that_differs_from_the_datasheet() -> None:
    unit = dataclasses.replace(A41, curve_a_cm=13.4, curve_b=-1.12)
    d, v = measured(unit, A41_DISTANCES, sigma_v=0.002, seed=3)
    fit = fit_ir(d, v, A41)
    assert fit.a_cm == pytest.approx(13.4, rel=0.01)
    assert fit.b == pytest.approx(-1.12, abs=0.01)
    exact = fit_ir(*measured(unit, A41_DISTANCES, sigma_v=0.0), A41)
    assert (exact.a_cm, exact.b) == (pytest.approx(13.4, rel=1e-9), pytest.approx(-1.12, rel=1e-9))
    assert exact.residual_rms_cm == pytest.approx(0.0, abs=1e-9)


def test_points_on_the_fold_are_dropped_and_counted() -> None:
    clean_d, clean_v = measured(A41, A41_DISTANCES)
    fold_d, fold_v = measured(A41, FOLD_DISTANCES, seed=1)
    d, v = np.r_[fold_d, clean_d], np.r_[fold_v, clean_v]
    # 3 cm reads higher than 4 cm (3.08 V against 2.84 V): the highest mean lies short of the true
    # peak, so it goes with the two nearer distances
    fit = fit_ir(d, v, A41)
    assert fit.dropped_samples == fold_d.size and fit.dropped_distances == 3
    assert fit.distances[0] == 0.04
    clean = fit_ir(clean_d, clean_v, A41)
    assert (fit.a_cm, fit.b) == (clean.a_cm, clean.b)
    assert fit.b == pytest.approx(A41.curve_b, abs=0.02)


def test_without_a_fold_the_nearest_distance_is_kept() -> None:
    d, v = measured(A41, A41_DISTANCES)
    assert monotonic_mask(d, v).all()
    assert monotonic_mask([0.01, 0.02, 0.05, 0.1], [2.0, 3.0, 2.5, 1.2]).tolist() == [
        False,
        False,
        True,
        True,
    ]


def test_thin_data_is_fitted_with_warnings() -> None:
    d, v = measured(A41, (0.05, 0.07, 0.09))  # 3 distances over 4 of the 26 cm valid span
    fit = fit_ir(d, v, A41, "rear")
    assert len(fit.warnings) == 2
    assert "only 3 distinct distances" in fit.warnings[0] and fit.warnings[0].startswith("rear: ")
    assert "less than half" in fit.warnings[1] and "0.05–0.09 m" in fit.warnings[1]


def test_rising_volts_are_refused_as_a_swapped_file() -> None:
    d = np.array([0.05, 0.10, 0.20, 0.30])
    with pytest.raises(
        MailbotError,
        match=r"^walk.csv:5: the front sensor's voltage is highest at 0.3 m, which leaves 0 distance",
    ):
        fit_ir(d, d * 10, A41, source="walk.csv:5")


# ------------------------------------------------------------------ reading the CSV


def test_header_is_optional_and_sensor_names_may_be_indices(tmp_path: Path) -> None:
    with_header = write_csv(tmp_path / "a.csv", ["distance_m,volts", "0.1,1.2", "", "0.2,0.6"])
    bare = write_csv(tmp_path / "b.csv", ["0.1,1.2", "0.2,0.6"])
    for path in (with_header, bare):
        readings = read_ir_csv(path, "rear")
        assert list(readings) == ["rear"]
        assert readings["rear"].distances_m.tolist() == [0.1, 0.2]
        assert readings["rear"].volts.tolist() == [1.2, 0.6]
    both = write_csv(tmp_path / "c.csv", ["0,0.1,1.2", "1,0.1,1.3", "Front,0.2,0.6", "rear,0.2,0.7"])
    readings = read_ir_csv(both)
    assert list(readings) == ["front", "rear"]
    assert readings["rear"].volts.tolist() == [1.3, 0.7] and readings["rear"].last_line == 4
    assert list(read_ir_csv(both, "front")) == ["front"]


def test_rows_without_a_sensor_need_one_named(tmp_path: Path) -> None:
    path = write_csv(tmp_path / "a.csv", ["distance_m,volts", "0.1,1.2", "0.2,0.6"])
    with pytest.raises(MailbotError) as caught:
        read_ir_csv(path)
    assert caught.value.lines == [
        f"{path}:2: the rows name no sensor; say whose they are with --sensor front or --sensor rear"
    ]


BAD_FILES = [
    (["distance_m,volts", "0.1,1.2", "ten,0.6"], 3, "distance 'ten' is not a number"),
    (["0.1,1.2", "-0.2,0.6"], 2, "distance must be positive metres, not -0.2"),
    (["0.1,1.2", "0.2,5.5"], 2, "volts 5.5 is outside 0–5 V"),
    (["0.1,1.2", "0.2,-0.1"], 2, "volts -0.1 is outside 0–5 V"),
    (["0.1,1.2", "0.2,x"], 2, "volts 'x' is not a number"),
    (["0.1,1.2", "0.2,0.6,7"], 2, "expected 2 columns"),
    (["sensor,distance_m,volts", "front,0.1,1.2", "middle,0.2,0.6"], 3, "sensor 'middle' is not front, rear"),
    (["distance_m,volts", "0.1,1.2", "0.1,1.21"], 3, "too few rows"),
    (["distance_m,volts"], 1, "no readings"),
]


@pytest.mark.parametrize(("rows", "line", "message"), BAD_FILES)
def test_a_bad_file_is_one_line_naming_file_and_line_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], rows: list[str], line: int, message: str
) -> None:
    data = write_csv(tmp_path / "walk.csv", rows)
    target = tmp_path / "robot.toml"
    target.write_text(
        '# hand-written\n[ir]\nprofile = "gp2y0a41"\nfront_fit_a_cm = 12.0\nfront_fit_b = -1.0\n'
    )
    before = target.read_bytes()
    code, out, err = run(
        capsys, "calibrate", "ir", str(data), "--sensor", "front", "--write-config", str(target)
    )
    assert code == 1 and out == ""
    assert err.count("\n") == 1 and err.startswith(f"{data}:{line}: ") and message in err
    assert target.read_bytes() == before
    assert not (tmp_path / "walk-fit.png").exists()


# ------------------------------------------------------------------ the command and the config


def both_sensors_csv(path: Path) -> Path:
    front_d, front_v = measured(A41, FOLD_DISTANCES + A41_DISTANCES, seed=1)
    rear_d, rear_v = measured(dataclasses.replace(A41, curve_a_cm=13.0, curve_b=-1.1), A41_DISTANCES, seed=2)
    rows = ["sensor,distance_m,volts"]
    rows += [f"front,{d:g},{v:.4f}" for d, v in zip(front_d, front_v, strict=True)]
    rows += [f"1,{d:g},{v:.4f}" for d, v in zip(rear_d, rear_v, strict=True)]
    return write_csv(path, rows)


def test_calibrate_ir_writes_both_sensors_to_the_config(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = both_sensors_csv(tmp_path / "walk.csv")
    target = tmp_path / "robot.toml"
    target.write_text('[ir]\nprofile = "gp2y0a41"\n[ble]\nreception = 0.8\n')
    code, out, err = run(capsys, "calibrate", "ir", str(data), "--write-config", str(target), "--json")
    assert code == 0, err
    result = json.loads(out)
    assert result["config"] == str(target) and result["plot"] == "walk-fit.png"
    assert (tmp_path / "walk-fit.png").read_bytes().startswith(b"\x89PNG")
    front, rear = result["sensors"]["front"], result["sensors"]["rear"]
    assert front["dropped_samples"] == 15 and front["range_m"] == [0.04, 0.3]
    assert rear["dropped_samples"] == 0 and rear["samples"] == 45
    loaded = config.load(target)
    assert loaded.ir.profile == "gp2y0a41" and loaded.ble.reception == 0.8
    assert (loaded.ir.front_fit_a_cm, loaded.ir.front_fit_b) == (front["a_cm"], front["b"])
    assert loaded.ir.front_fit_a_cm == pytest.approx(A41.curve_a_cm, rel=0.02)
    assert loaded.ir.rear_fit_a_cm == pytest.approx(13.0, rel=0.02)
    assert loaded.ir.rear_fit_b == pytest.approx(-1.1, abs=0.02)
    assert loaded.ir.sensor_fit(1) == (loaded.ir.rear_fit_a_cm, loaded.ir.rear_fit_b)
    assert "[ir]\n" in target.read_text() and "front_fit_b = " in target.read_text()


def test_calibrate_ir_one_sensor_leaves_the_other_alone(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    d, v = measured(A41, (0.05, 0.07, 0.09))
    data = write_csv(tmp_path / "rear.csv", [f"{x:g},{y:.4f}" for x, y in zip(d, v, strict=True)])
    target = tmp_path / "robot.toml"
    target.write_text("[ir]\nfront_fit_a_cm = 12.5\nfront_fit_b = -1.07\n")
    code, out, err = run(
        capsys, "calibrate", "ir", str(data), "--sensor", "rear", "--no-plot", "--write-config", str(target)
    )
    assert code == 0, err
    assert out.startswith("rear: d = ") and "0.05–0.09 m" in out and f"to {target}" in out
    assert err.count("warning: rear: ") == 2
    loaded = config.load(target).ir
    assert loaded.sensor_fit(0) == (12.5, -1.07)
    assert loaded.sensor_fit(1) is not None
    assert not (tmp_path / "rear-fit.png").exists()


@pytest.mark.parametrize(
    ("keys", "message"),
    [
        ({"front_fit_a_cm": 12.0, "front_fit_b": 0.5}, "[ir] front_fit_b: must be negative"),
        ({"rear_fit_a_cm": 12.0}, "[ir] rear_fit_b: must be negative"),
        ({"rear_fit_a_cm": -1.0, "rear_fit_b": -1.0}, "[ir] rear_fit_a_cm: must be a non-negative number"),
        ({"front_fit_b": -1.0}, "[ir] front_fit_b: is set but front_fit_a_cm is 0"),
        ({"front_fit_a_cm": float("inf"), "front_fit_b": -1.0}, "[ir] front_fit_a_cm:"),
    ],
)
def test_config_rejects_half_or_impossible_fits(keys: dict[str, float], message: str) -> None:
    with pytest.raises(MailbotError) as caught:
        config.from_dict({"ir": keys}, "robot.toml")
    assert len(caught.value.lines) == 1
    assert caught.value.lines[0].startswith(f"robot.toml: {message}")


def test_an_uncalibrated_config_has_no_fits() -> None:
    assert config.Config().ir.sensor_fit(0) is None and config.Config().ir.sensor_fit(1) is None
    assert config.Config().ir.sensor_fit(2) is None
