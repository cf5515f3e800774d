"""What a run is worth: ITAE, penalties for wall contact and saturation, step-response figures.

ITAE (∫ t·|e| dt, e the true distance error) weighs an error by how late it still is, so a slow
tail or a noise-driven weave costs more than the first, unavoidable error of a step. Contact with
the wall costs more than any error a run can collect; saturation a little, so that of two
equally fast responses the one that does not bang the curvature or the wheels against their
limits wins.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from mailbot.runner import PERIOD_S
from mailbot.tuning.scenarios import Run

#: A run's cost per contact with a wall: more than a whole run's worth of ITAE.
CONTACT_PENALTY = 1.0
#: Cost per second of saturated command (m·s per s).
SATURATION_PENALTY = 0.002
#: The settling band of the issue's target: ±1 cm.
SETTLE_BAND_M = 0.01


@dataclass(frozen=True, slots=True)
class Score:
    itae: float
    contacts: int
    saturated_s: float

    @property
    def total(self) -> float:
        return self.itae + CONTACT_PENALTY * self.contacts + SATURATION_PENALTY * self.saturated_s


def itae(run: Run) -> float:
    """∫ t·|d − setpoint| dt over the scored part of the run, in m·s²."""
    setpoint = run.scenario.setpoint_m
    return math.fsum(t * abs(d - setpoint) for t, d in zip(run.t, run.distance_m, strict=True)) * PERIOD_S


def score(run: Run) -> Score:
    return Score(itae(run), run.contacts, sum(run.saturated) * PERIOD_S)


def total(runs: Sequence[Run]) -> Score:
    scores = [score(r) for r in runs]
    return Score(
        math.fsum(s.itae for s in scores), sum(s.contacts for s in scores), sum(s.saturated_s for s in scores)
    )


def settle_time(run: Run, band_m: float = SETTLE_BAND_M) -> float | None:
    """Time from the step until the distance stays within ``band_m`` of the setpoint to the end of
    the run; None when it is outside the band at the end."""
    setpoint = run.scenario.setpoint_m
    settled: float | None = None
    for t, d in zip(run.t, run.distance_m, strict=True):
        if abs(d - setpoint) > band_m:
            settled = None
        elif settled is None:
            settled = t
    return settled


def overshoot(run: Run) -> float:
    """How far the distance went past the setpoint, beyond where the step started it (m, ≥ 0)."""
    s = run.scenario
    towards = math.copysign(1.0, s.setpoint_m - s.start_m)
    return max(0.0, *((d - s.setpoint_m) * towards for d in run.distance_m))
