"""Differential evolution over the wall-follow gains, inside a time budget.

The search runs in the law's natural coordinates rather than its raw gains: the natural
frequency ω = √c_e (1/m, per metre driven), the damping ratio ζ = c_a / (2√c_e) and the
curvature limit. A response's speed and its overshoot then depend on one coordinate each, which
is what a population search finds its way along best. The shipped defaults are ω 2.45/m, ζ 1.0.

DE's population is always scored whole (``updating="deferred"``), so one seed gives the same
candidates whether they are scored in one process or several. The budget is held a generation
at a time: one that would not end in the time left (going by the last one) is not scored and the
search stops, so a result also depends on how many generations the machine managed (the report
says how many).
"""

from __future__ import annotations

import math
import multiprocessing
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from mailbot.config import Config, WallFollowConfig
from mailbot.tuning.scenarios import Scenario, run
from mailbot.tuning.scoring import total

#: (low, high) for ω (1/m), ζ and the curvature limit (1/m).
BOUNDS: tuple[tuple[float, float], ...] = ((1.0, 16.0), (0.3, 2.0), (1.0, 12.0))
POPSIZE = 6  # DE's multiplier: 6 × 3 coordinates = 18 candidates per generation
MAX_GENERATIONS = 100

Vector = npt.NDArray[np.float64]
#: ``progress(elapsed_s, best_score, evaluations)``, after each evaluation.
Progress = Callable[[float, float, int], None]


def gains_of(x: Sequence[float] | Vector, setpoint_m: float) -> WallFollowConfig:
    omega, zeta, max_curvature = (float(v) for v in x)
    return WallFollowConfig(setpoint_m, omega * omega, 2.0 * zeta * omega, max_curvature)


def vector_of(gains: WallFollowConfig) -> Vector:
    """``gains`` in the search's coordinates, held inside its bounds."""
    omega = math.sqrt(gains.c_e)
    x = np.array([omega, gains.c_a / (2.0 * omega), gains.max_curvature])
    clipped: Vector = np.clip(x, [lo for lo, _ in BOUNDS], [hi for _, hi in BOUNDS])
    return clipped


@dataclass(frozen=True, slots=True)
class Objective:
    """The scenario set's total score for a point of the search (picklable, for the workers)."""

    scenarios: tuple[Scenario, ...]
    config: Config
    setpoint_m: float

    def __call__(self, x: Vector) -> float:
        gains = gains_of(x, self.setpoint_m)
        return total([run(s, gains, self.config) for s in self.scenarios]).total


@dataclass(frozen=True, slots=True)
class Result:
    gains: WallFollowConfig
    score: float
    evaluations: int
    generations: int
    elapsed_s: float
    stopped: str  # "budget", "converged" or "generations"


class _Evaluator:
    """The map DE scores its population with, in this process or a pool's; it reports every score
    and holds the budget: a generation that would not end in time is not scored (its candidates
    get an infinite score, so none replaces a member) and the search is told to stop."""

    def __init__(self, workers: int, budget_s: float, progress: Progress | None) -> None:
        self._pool = multiprocessing.get_context("fork").Pool(workers) if workers > 1 else None
        self._budget_s = budget_s
        self._progress = progress
        self._started = time.perf_counter()
        self._generation_s = 0.0  # how long the latest generation took to score
        self.best = math.inf
        self.evaluations = 0
        self.generations = -1  # the first call scores the initial population
        self.out_of_time = False

    def elapsed_s(self) -> float:
        return time.perf_counter() - self._started

    def __call__(self, func: Callable[[Any], float], points: Iterable[Any]) -> Iterator[float]:
        if self.generations >= 0 and self.elapsed_s() + self._generation_s > self._budget_s:
            self.out_of_time = True
        if self.out_of_time:
            yield from (math.inf for _ in points)
            return
        began = time.perf_counter()
        scores = self._pool.imap(func, points) if self._pool is not None else map(func, points)
        for value in scores:
            self.evaluations += 1
            self.best = min(self.best, value)
            if self._progress is not None:
                self._progress(self.elapsed_s(), self.best, self.evaluations)
            yield value
        self._generation_s = time.perf_counter() - began
        self.generations += 1

    def close(self) -> None:
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()


def tune(
    objective: Objective,
    *,
    budget_s: float,
    seed: int = 0,
    workers: int = 1,
    start: WallFollowConfig | None = None,
    popsize: int = POPSIZE,
    max_generations: int = MAX_GENERATIONS,
    progress: Progress | None = None,
) -> Result:
    """The best gains DE finds in ``budget_s`` seconds (the initial population is always scored).

    ``start`` joins the initial population (the defaults, unless given): the result is never
    worse than it.
    """
    from scipy.optimize import differential_evolution

    evaluator = _Evaluator(workers, budget_s, progress)

    def callback(intermediate_result: Any) -> None:
        if evaluator.out_of_time:
            raise StopIteration

    start = start or replace(WallFollowConfig(), setpoint_m=objective.setpoint_m)
    try:
        found = differential_evolution(
            objective,
            BOUNDS,
            popsize=popsize,
            maxiter=max_generations,
            seed=np.random.default_rng(seed),  # ``rng`` from scipy 1.15 on; ``seed`` works in all
            callback=callback,
            polish=False,
            init="latinhypercube",
            x0=vector_of(start),
            updating="deferred",
            workers=evaluator,
        )
    finally:
        evaluator.close()
    stopped = "converged"
    if evaluator.out_of_time:
        stopped = "budget"
    elif evaluator.generations >= max_generations:
        stopped = "generations"
    return Result(
        gains_of(found.x, objective.setpoint_m),
        float(found.fun),
        evaluator.evaluations,
        evaluator.generations,
        evaluator.elapsed_s(),
        stopped,
    )
