"""The figures a tuning run reports: the default and the tuned gains on the same scenarios.

The headline figures (ITAE, settling time, overshoot) are those of the set's first scenario, the
8 cm step at the speed tuned for, which is what the issue's targets are stated for; the set's
totals show what the search itself minimised.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from mailbot.config import Config, WallFollowConfig
from mailbot.tuning.scenarios import Run, Scenario, run
from mailbot.tuning.scoring import Score, itae, overshoot, settle_time, total

#: Gains are stored (and then re-scored) to this many decimals: what is reported is what is written.
DECIMALS = 3


@dataclass(frozen=True, slots=True)
class Evaluation:
    gains: WallFollowConfig
    runs: tuple[Run, ...]
    total: Score

    @property
    def headline(self) -> Run:
        return self.runs[0]


def evaluate(gains: WallFollowConfig, scenarios: Sequence[Scenario], config: Config) -> Evaluation:
    runs = tuple(run(s, gains, config) for s in scenarios)
    return Evaluation(gains, runs, total(runs))


def rounded(gains: WallFollowConfig) -> WallFollowConfig:
    return WallFollowConfig(
        *(round(v, DECIMALS) for v in (gains.setpoint_m, gains.c_e, gains.c_a, gains.max_curvature))
    )


def config_values(gains: WallFollowConfig) -> dict[str, float]:
    """The ``[wall_follow]`` keys of the config for ``gains``."""
    return {
        "setpoint_m": gains.setpoint_m,
        "c_e": gains.c_e,
        "c_a": gains.c_a,
        "max_curvature": gains.max_curvature,
    }


def summary(default: Evaluation, tuned: Evaluation) -> dict[str, Any]:
    """The ``--json`` figures: headline step of each, and the whole set's ITAE and score."""
    settle = settle_time(tuned.headline)
    settle_default = settle_time(default.headline)
    return {
        "gains": config_values(tuned.gains),
        "itae_default": round(itae(default.headline), 5),
        "itae_tuned": round(itae(tuned.headline), 5),
        "settle_s": None if settle is None else round(settle, 3),
        "overshoot_m": round(overshoot(tuned.headline), 4),
        "settle_s_default": None if settle_default is None else round(settle_default, 3),
        "overshoot_m_default": round(overshoot(default.headline), 4),
        "set_itae_default": round(default.total.itae, 5),
        "set_itae_tuned": round(tuned.total.itae, 5),
        "set_score_default": round(default.total.total, 5),
        "set_score_tuned": round(tuned.total.total, 5),
        "contacts_tuned": tuned.total.contacts,
    }
