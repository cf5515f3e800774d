"""The Sharp IR range sensors read through an ADS1115: their profiles and the model of each stage.

The chain is the real one, stage by stage: range → sensor volts (power law, fold below the peak,
flattening beyond the far end) → voltage noise (and, for ``lineage``, the noisy clamp its circuit
showed) → ADS1115 quantisation → the profile's conversion back to metres. The model is neither the
simulator's nor the hardware's: the simulator draws readings from it (``mailbot.sim.ir``), the
ADC driver converts counts with ``counts``/``distance_from_counts``, and perception takes its
distance-dependent measurement noise from ``range_sigma_m`` instead of guessing. Fitting notes and
the comparison with the lineage's measurements are in docs/ir.md.
"""

from __future__ import annotations

import math
import types
from collections.abc import Mapping
from dataclasses import dataclass

ADC_MAX_COUNTS = 32767  # ADS1115 positive full scale (0x7FFF)
ADC_MIN_COUNTS = -32768  # negative full scale (0x8000)


def _curve_volts(profile: IrProfile, range_m: float) -> float:
    return float((profile.range_scale * range_m * 100 / profile.curve_a_cm) ** (1 / profile.curve_b))


@dataclass(frozen=True, slots=True)
class IrProfile:
    """One sensor as simulated, and how its counts are turned back into metres.

    The sensor curve ``d_cm = curve_a_cm · V^curve_b`` holds from ``peak_range_m`` out to
    ``max_range_m``; the conversion ``d_cm = convert_k_cm · counts^convert_b`` is what the robot
    computes. For the datasheet profiles the two are the same fit, so readings are unbiased; for
    ``lineage`` the sensor sees the wall at ``range_scale`` times its true range, which is the bias
    the lineage measured.
    """

    name: str
    min_range_m: float  # valid readings after conversion lie in [min_range_m, max_range_m]
    max_range_m: float  # also where the output starts to flatten towards far_floor_v
    period_s: float  # one new measurement per period
    latency_s: float  # a reading describes the range about this long ago
    full_scale_v: float  # ADS1115 PGA range (±)
    curve_a_cm: float
    curve_b: float
    convert_k_cm: float
    convert_b: float
    peak_range_m: float  # closer than this the voltage falls again (the fold)
    fold_depth: float  # fraction of the peak voltage lost at contact
    far_floor_v: float  # output with nothing in reach
    noise_v: float  # 1σ voltage noise of one reading at perpendicular incidence
    range_scale: float = 1.0
    clamp_v: float = 0.0  # lineage only: the chain never read below this (noisy) voltage
    clamp_noise_v: float = 0.0

    def __post_init__(self) -> None:
        if not 0 < self.peak_range_m <= self.min_range_m < self.max_range_m:
            raise ValueError(f"{self.name}: need 0 < peak_range_m <= min_range_m < max_range_m")
        if not 0 <= self.fold_depth < 1 or self.noise_v < 0 or self.clamp_noise_v < 0:
            raise ValueError(f"{self.name}: fold_depth must be in [0, 1) and noise non-negative")
        if not 0 <= self.far_floor_v < _curve_volts(self, self.max_range_m):
            raise ValueError(f"{self.name}: far_floor_v must lie below the voltage at max_range_m")

    @property
    def lsb_v(self) -> float:
        return self.full_scale_v / 32768


def _sharp(
    name: str,
    a_cm: float,
    b: float,
    *,
    min_range_m: float,
    max_range_m: float,
    period_s: float,
    peak_range_m: float,
    far_floor_v: float,
    noise_v: float = 0.010,
    full_scale_v: float = 4.096,
) -> IrProfile:
    """A datasheet profile: the robot converts with the same power law the sensor follows, so
    readings are unbiased; the output holds the previous period's measurement (latency = period)."""
    return IrProfile(
        name=name,
        min_range_m=min_range_m,
        max_range_m=max_range_m,
        period_s=period_s,
        latency_s=period_s,
        full_scale_v=full_scale_v,
        curve_a_cm=a_cm,
        curve_b=b,
        convert_k_cm=a_cm * (full_scale_v / 32768) ** b,
        convert_b=b,
        peak_range_m=peak_range_m,
        fold_depth=0.7,
        far_floor_v=far_floor_v,
        noise_v=noise_v,
    )


def _lineage() -> IrProfile:
    """The 2021–23 robot: the lineage's own formula, inverted, is the sensor curve (see docs/ir.md)."""
    k_cm, b, full_scale_v = 5187878.0, -1.263763, 2.048
    return IrProfile(
        name="lineage",
        min_range_m=0.10,
        max_range_m=0.80,
        period_s=0.038,
        latency_s=0.038,
        full_scale_v=full_scale_v,
        curve_a_cm=k_cm * (full_scale_v / 32768) ** -b,
        curve_b=b,
        convert_k_cm=k_cm,
        convert_b=b,
        peak_range_m=0.08,
        fold_depth=0.7,
        far_floor_v=0.30,
        noise_v=0.0066,
        range_scale=0.98,
        clamp_v=0.9463,
        clamp_noise_v=0.0550,
    )


PROFILES: Mapping[str, IrProfile] = types.MappingProxyType(
    {
        "gp2y0a41": _sharp(
            "gp2y0a41",
            12.08,
            -1.058,
            min_range_m=0.04,
            max_range_m=0.30,
            period_s=0.0165,
            peak_range_m=0.036,
            far_floor_v=0.25,
        ),
        "gp2y0a21": _sharp(
            "gp2y0a21",
            29.988,
            -1.173,
            min_range_m=0.10,
            max_range_m=0.80,
            period_s=0.038,
            peak_range_m=0.08,
            far_floor_v=0.35,
        ),
        "lineage": _lineage(),
    }
)


def volts(profile: IrProfile, range_m: float | None) -> float:
    """Noise-free sensor output for a surface at ``range_m`` along the beam (None: nothing in reach).

    Below the peak the voltage falls quadratically towards ``(1 - fold_depth)`` of the peak at
    contact, so a very near wall looks far; beyond ``max_range_m`` it decays exponentially to
    ``far_floor_v`` with the slope of the curve at the knee, so the output stays continuous.
    """
    if range_m is None:
        return profile.far_floor_v
    d = max(range_m, 0.0)
    if d < profile.peak_range_m:
        peak = _curve_volts(profile, profile.peak_range_m)
        return peak * (1 - profile.fold_depth * (1 - d / profile.peak_range_m) ** 2)
    if d <= profile.max_range_m:
        return _curve_volts(profile, d)
    knee, floor = _curve_volts(profile, profile.max_range_m), profile.far_floor_v
    decay_m = (knee - floor) * abs(profile.curve_b) * profile.max_range_m / knee
    return floor + (knee - floor) * math.exp(-(d - profile.max_range_m) / decay_m)


def counts(profile: IrProfile, volts: float) -> int:
    """ADS1115 conversion code: round to the nearest LSB and clip to the int16 full scale."""
    code = math.floor(volts / profile.lsb_v + 0.5)
    return max(ADC_MIN_COUNTS, min(ADC_MAX_COUNTS, code))


def distance_from_counts(profile: IrProfile, counts: int) -> float:
    """The robot's conversion to metres; ``inf`` for a non-positive code (no return at all)."""
    if counts <= 0:
        return math.inf
    return float(profile.convert_k_cm * float(counts) ** profile.convert_b / 100)


def _reading_at_volts(profile: IrProfile, volts: float) -> float:
    """The robot's conversion of ``volts`` taken as an unrounded ADC code (for expectations)."""
    return float(profile.convert_k_cm * (volts / profile.lsb_v) ** profile.convert_b / 100)


def noise_v(profile: IrProfile, incidence_rad: float) -> float:
    """Less light comes back from an inclined wall, so the noise grows as 1/√cos(incidence)."""
    if not abs(incidence_rad) < math.pi / 2:
        raise ValueError(f"incidence {incidence_rad} rad: the beam does not reach the surface")
    return profile.noise_v / math.sqrt(math.cos(incidence_rad))


def range_sigma_m(profile: IrProfile, distance_m: float, incidence_rad: float = 0.0) -> float:
    """Expected 1σ of one reading about its mean for a surface at ``distance_m`` along the beam.

    Linearised: σ_d = |b|·d·σ_V/V at the mean voltage, so it grows roughly as d². It describes
    spread only: where ``lineage`` clamps (far) or clips (near), readings are wrong with a small σ,
    and the σ given is the clamp's or the clip's.
    """
    v, sigma_v = volts(profile, distance_m), noise_v(profile, incidence_rad)
    if v < profile.clamp_v:
        v, sigma_v = profile.clamp_v, profile.clamp_noise_v
    v = min(v, profile.full_scale_v)
    sigma_v = math.hypot(sigma_v, profile.lsb_v / math.sqrt(12))
    reading_m = _reading_at_volts(profile, v)
    return float(abs(profile.convert_b) * reading_m * sigma_v / v)


def near_limit_m(profile: IrProfile) -> float:
    """The reading of a full-scale ADC code: at or below it a reading says only "this close or
    closer" (``lineage``'s 2.048 V range reads 10.2 cm for every wall from 5 to 10 cm). Zero when
    the profile's range ends before the ADC's does."""
    full_scale = distance_from_counts(profile, ADC_MAX_COUNTS)
    return full_scale if full_scale >= profile.min_range_m else 0.0


def far_limit_m(profile: IrProfile, clamp_sigmas: float = 2.5) -> float:
    """The farthest reading that measures a range.

    Where the chain clamps (``lineage`` never reads below ``clamp_v``, about 27 cm), a reading near
    the clamp says only "this far or further": a wall at 40 cm and one at 76 cm both read 27 cm.
    Readings beyond the clamp's level plus ``clamp_sigmas`` of its noise are taken as that, and a
    profile without a clamp measures out to ``max_range_m``.
    """
    if profile.clamp_v <= 0:
        return profile.max_range_m
    v = profile.clamp_v + clamp_sigmas * profile.clamp_noise_v
    return min(profile.max_range_m, _reading_at_volts(profile, v))
