"""Simulated Sharp IR range sensors: readings drawn from the sensor model in ``mailbot.ir``.

Each reading goes through the model's stages with the noise drawn from an injected generator, so
the wall follower sees what the hardware would. ``probe`` is ``mailbot probe ir``'s statistics.
"""

from __future__ import annotations

import math
import statistics

import numpy as np

from mailbot.errors import MailbotError
from mailbot.ir import PROFILES, IrProfile, counts, distance_from_counts, noise_v, volts

MAX_PROBE_ANGLE_DEG = 80.0  # beyond this the spot smears along the wall and no model here holds


class IrSensor:
    """One simulated sensor; every random draw comes from the injected generator."""

    __slots__ = ("_next", "_normals", "_rng", "profile")

    def __init__(self, profile: IrProfile, rng: np.random.Generator) -> None:
        self.profile = profile
        self._rng = rng
        self._normals: list[float] = []
        self._next = 0

    def _normal(self) -> float:
        """The next standard normal draw, taken from the generator in blocks (one call per draw
        costs more than the rest of a reading)."""
        if self._next >= len(self._normals):
            self._normals = self._rng.standard_normal(512).tolist()
            self._next = 0
        self._next += 1
        return self._normals[self._next - 1]

    def read_volts(self, true_range_m: float | None, incidence_rad: float = 0.0) -> float:
        """The sensor's output voltage for one reading, noise included: what the ADC's pin sees.

        Incidence adds noise (see ``noise_v``) but no bias: triangulation measures the range along
        the beam. Two normal draws per reading for ``lineage``, one otherwise, whatever the range.
        """
        p = self.profile
        v = volts(p, true_range_m) + noise_v(p, incidence_rad) * self._normal()
        if p.clamp_v > 0:
            v = max(v, p.clamp_v + p.clamp_noise_v * self._normal())
        return v

    def read(self, true_range_m: float | None, incidence_rad: float = 0.0) -> float | None:
        """One converted reading in metres, or None when it falls outside the profile's range."""
        p = self.profile
        reading_m = distance_from_counts(p, counts(p, self.read_volts(true_range_m, incidence_rad)))
        return reading_m if p.min_range_m <= reading_m <= p.max_range_m else None


def probe(
    distance_m: float, angle_deg: float = 0.0, profile: str = "gp2y0a41", samples: int = 1000, seed: int = 0
) -> dict[str, float | int | None]:
    """Statistics of ``samples`` readings of a flat wall ``distance_m`` away (perpendicular),
    the beam meeting it at ``angle_deg``; mean and std (population) are over the valid readings."""
    if profile not in PROFILES:
        raise MailbotError(f"unknown IR profile {profile!r} (known: {', '.join(PROFILES)})")
    if not (math.isfinite(distance_m) and distance_m > 0):
        raise MailbotError(f"distance must be a positive number of metres, not {distance_m}")
    if not abs(angle_deg) < MAX_PROBE_ANGLE_DEG:
        raise MailbotError(f"angle must be within ±{MAX_PROBE_ANGLE_DEG:g}°, not {angle_deg}")
    if isinstance(samples, bool) or samples < 1:
        raise MailbotError(f"samples must be at least 1, not {samples}")
    sensor = IrSensor(PROFILES[profile], np.random.default_rng(seed))
    incidence = math.radians(angle_deg)
    beam_m = distance_m / math.cos(incidence)
    valid = [r for _ in range(samples) if (r := sensor.read(beam_m, incidence)) is not None]
    mean_m = statistics.fmean(valid) if valid else None
    std_m = statistics.pstdev(valid) if valid else None  # exact: 0.0 when every reading agrees
    return {"samples": samples, "valid": len(valid), "mean_m": mean_m, "std_m": std_m}
