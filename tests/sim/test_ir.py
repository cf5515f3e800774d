"""The simulated IR chain against the lineage's measurements (docs/ir.md) and the Sharp datasheets."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from mailbot.errors import MailbotError
from mailbot.ir import (
    ADC_MAX_COUNTS,
    ADC_MIN_COUNTS,
    PROFILES,
    counts,
    distance_from_counts,
    range_sigma_m,
    volts,
)
from mailbot.sim.ir import IrSensor, probe

N = 2000
LINEAGE = PROFILES["lineage"]
A41 = PROFILES["gp2y0a41"]
A21 = PROFILES["gp2y0a21"]
# Distances well inside each datasheet profile's valid range (m).
INSIDE = {"gp2y0a41": (0.05, 0.08, 0.12, 0.18, 0.24, 0.28), "gp2y0a21": (0.12, 0.20, 0.30, 0.45, 0.60, 0.70)}


def stats(distance_m: float, profile: str, angle_deg: float = 0.0) -> tuple[float, float, int]:
    """(mean, std, valid) of the standard N=2000, seed-0 probe; fails if nothing was valid."""
    result = probe(distance_m, angle_deg, profile=profile, samples=N, seed=0)
    mean, std, valid = result["mean_m"], result["std_m"], result["valid"]
    assert isinstance(mean, float)
    assert isinstance(std, float)
    assert isinstance(valid, int)
    return mean, std, valid


# ------------------------------------------------------------------ lineage (docs/ir.md)


def test_lineage_15_cm_reads_14_70_with_a_tight_spread() -> None:
    mean, std, valid = stats(0.15, "lineage")
    assert valid == N
    assert mean == pytest.approx(0.1470, abs=0.0005)
    assert 0.0004 <= std <= 0.0016


def test_lineage_30_cm_reads_27_25_with_a_wide_spread() -> None:
    mean, std, valid = stats(0.30, "lineage")
    assert valid == N
    assert mean == pytest.approx(0.2725, abs=0.006)
    assert 0.012 <= std <= 0.024


def test_lineage_76_cm_saturates_near_27_cm_and_is_still_valid() -> None:
    mean, _, valid = stats(0.76, "lineage")
    assert valid == N  # valid but wrong, as on the real robot
    assert mean == pytest.approx(0.269, abs=0.008)


def test_lineage_open_floor_reads_like_a_wall_at_27_cm() -> None:
    sensor = IrSensor(LINEAGE, np.random.default_rng(3))
    readings = [sensor.read(None) for _ in range(N)]
    valid = [r for r in readings if r is not None]
    assert len(valid) == N  # the 2022–23 code's "both < 0.225 m" lost-wall test was needed for this
    assert float(np.mean(valid)) == pytest.approx(0.27, abs=0.008)


def test_lineage_5_cm_clips_the_adc_and_reads_10_2_cm() -> None:
    assert counts(LINEAGE, volts(LINEAGE, 0.05)) == ADC_MAX_COUNTS
    sensor = IrSensor(LINEAGE, np.random.default_rng(1))
    readings = [sensor.read(0.05) for _ in range(500)]
    assert all(r is not None and r == pytest.approx(0.102, abs=0.0005) for r in readings)


def test_lineage_formula_examples_reproduce() -> None:
    examples = {25000: 0.144, 20000: 0.190, 15000: 0.274, 10000: 0.457, 32767: 0.102}
    for raw, metres in examples.items():
        assert distance_from_counts(LINEAGE, raw) == pytest.approx(metres, abs=0.0005)


# ------------------------------------------------------------------ datasheet profiles


@pytest.mark.parametrize("profile", ["gp2y0a41", "gp2y0a21"])
def test_datasheet_profiles_are_unbiased_inside_their_range(profile: str) -> None:
    for distance in INSIDE[profile]:
        mean, _, valid = stats(distance, profile)
        assert valid >= 0.99 * N
        assert mean == pytest.approx(distance, rel=0.02)


@pytest.mark.parametrize("profile", ["gp2y0a41", "gp2y0a21"])
def test_noise_grows_with_distance(profile: str) -> None:
    stds = [stats(distance, profile)[1] for distance in INSIDE[profile]]
    assert all(near < far for near, far in itertools.pairwise(stds))
    assert stds[-1] > 5 * stds[0]  # roughly d²: far more than proportional


@pytest.mark.parametrize(("profile", "far_m"), [("gp2y0a41", 0.6), ("gp2y0a21", 1.5)])
def test_readings_are_invalid_well_beyond_range(profile: str, far_m: float) -> None:
    result = probe(far_m, profile=profile, samples=N, seed=0)
    assert result["valid"] == 0
    assert result["mean_m"] is None
    assert result["std_m"] is None
    sensor = IrSensor(PROFILES[profile], np.random.default_rng(0))
    assert all(sensor.read(None) is None for _ in range(500))


def test_far_output_flattens_near_the_datasheet_floor() -> None:
    assert 0.3 <= volts(A21, 1.5) <= 0.4
    assert volts(A21, 0.8) == pytest.approx(volts(A21, 0.8 + 1e-9), abs=1e-6)  # continuous at the knee
    assert volts(A21, 1.0) < volts(A21, 0.9) < volts(A21, 0.8)


@pytest.mark.parametrize(("profile", "near_m"), [("gp2y0a41", 0.015), ("gp2y0a21", 0.03)])
def test_a_wall_closer_than_the_peak_reads_farther_than_it_is(profile: str, near_m: float) -> None:
    p = PROFILES[profile]
    assert volts(p, near_m) < volts(p, p.peak_range_m)
    mean, _, valid = stats(near_m, profile)
    assert valid == N  # the fold makes it look like a valid, farther wall
    assert mean > max(2 * near_m, p.min_range_m)


# ------------------------------------------------------------------ ADS1115


def test_counts_are_rounded_integers_clipped_to_int16() -> None:
    lsb = A41.lsb_v
    assert lsb == pytest.approx(125e-6)
    assert LINEAGE.lsb_v == pytest.approx(62.5e-6)
    assert counts(A41, 1000.4 * lsb) == 1000
    assert counts(A41, 1000.6 * lsb) == 1001
    assert isinstance(counts(A41, 1.234), int)
    assert counts(A41, 4.5) == ADC_MAX_COUNTS == 32767
    assert counts(LINEAGE, 2.1) == ADC_MAX_COUNTS
    assert counts(A41, -5.0) == ADC_MIN_COUNTS
    assert distance_from_counts(A41, 0) == math.inf


def test_readings_are_conversions_of_whole_counts() -> None:
    sensor = IrSensor(A21, np.random.default_rng(7))
    for _ in range(100):
        reading = sensor.read(0.35)
        assert reading is not None
        code = (reading * 100 / A21.convert_k_cm) ** (1 / A21.convert_b)
        assert code == pytest.approx(round(code), abs=1e-6)


# ------------------------------------------------------------------ noise model for perception


@pytest.mark.parametrize("profile", ["gp2y0a41", "gp2y0a21"])
def test_range_sigma_matches_the_empirical_spread(profile: str) -> None:
    for distance in INSIDE[profile]:
        _, std, _ = stats(distance, profile)
        assert range_sigma_m(PROFILES[profile], distance) == pytest.approx(std, rel=0.3)


def test_lineage_range_sigma_follows_the_signal_near_and_the_clamp_far() -> None:
    for distance in (0.12, 0.15, 0.20, 0.50, 0.76):
        _, std, _ = stats(distance, "lineage")
        assert range_sigma_m(LINEAGE, distance) == pytest.approx(std, rel=0.3)


def test_incidence_measures_along_the_beam_and_adds_noise() -> None:
    mean, std, _ = stats(0.10, "gp2y0a41", angle_deg=45.0)
    assert mean == pytest.approx(0.10 / math.cos(math.radians(45)), rel=0.02)
    _, std_straight, _ = stats(0.10 / math.cos(math.radians(45)), "gp2y0a41")
    assert std > 1.1 * std_straight
    with pytest.raises(ValueError, match="does not reach"):
        IrSensor(A41, np.random.default_rng(0)).read(0.1, math.pi / 2)


# ------------------------------------------------------------------ probe and profiles


def test_probe_returns_exactly_the_documented_keys() -> None:
    result = probe(0.15, profile="lineage", samples=10, seed=0)
    assert list(result) == ["samples", "valid", "mean_m", "std_m"]
    assert result["samples"] == 10
    assert result["valid"] == 10


def test_probe_is_a_function_of_its_seed() -> None:
    assert probe(0.2, 10.0, "gp2y0a21", 300, 5) == probe(0.2, 10.0, "gp2y0a21", 300, 5)
    assert probe(0.2, 10.0, "gp2y0a21", 300, 5) != probe(0.2, 10.0, "gp2y0a21", 300, 6)
    first, second = (IrSensor(A41, np.random.default_rng(9)) for _ in range(2))
    assert [first.read(0.2) for _ in range(50)] == [second.read(0.2) for _ in range(50)]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"distance_m": 0.1, "profile": "gp2y0a02"}, "known: gp2y0a41, gp2y0a21, lineage"),
        ({"distance_m": 0.0}, "distance"),
        ({"distance_m": -0.1}, "distance"),
        ({"distance_m": math.nan}, "distance"),
        ({"distance_m": 0.1, "samples": 0}, "samples"),
        ({"distance_m": 0.1, "angle_deg": 80.0}, "angle"),
        ({"distance_m": 0.1, "angle_deg": -85.0}, "angle"),
    ],
)
def test_probe_rejects_bad_arguments_in_one_line(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(MailbotError, match=message) as caught:
        probe(**kwargs)  # type: ignore[arg-type]
    assert len(caught.value.lines) == 1
    assert "\n" not in str(caught.value)


def test_profiles_are_read_only_and_carry_their_timing() -> None:
    with pytest.raises(TypeError):
        PROFILES["mine"] = A41  # type: ignore[index]
    with pytest.raises(dataclasses.FrozenInstanceError):
        A41.noise_v = 0.0  # type: ignore[misc]
    assert (A41.period_s, A21.period_s, LINEAGE.period_s) == (0.0165, 0.038, 0.038)
    assert all(p.latency_s >= p.period_s for p in PROFILES.values())
    assert (A41.min_range_m, A41.max_range_m, A21.min_range_m, A21.max_range_m) == (0.04, 0.30, 0.10, 0.80)
    assert A41.full_scale_v == A21.full_scale_v == 4.096
    assert LINEAGE.full_scale_v == 2.048


def test_limits_of_what_a_reading_measures() -> None:
    from mailbot.ir import PROFILES, far_limit_m, near_limit_m

    lineage = PROFILES["lineage"]
    assert 0.20 < far_limit_m(lineage) < 0.25  # the clamp reads ~27 cm; its noise reaches down to ~23
    assert near_limit_m(lineage) == pytest.approx(0.102, abs=0.001)  # 2.048 V full scale
    for name in ("gp2y0a41", "gp2y0a21"):
        assert far_limit_m(PROFILES[name]) == PROFILES[name].max_range_m
        assert near_limit_m(PROFILES[name]) == 0.0
