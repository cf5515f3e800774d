"""``mailbot bench``: success rates over many simulated runs.

* ``intersections``: one randomised junction per trial (hallway widths and lengths, the robot's
  offset from the wall and its heading), for each action the planner can ask for. A trial
  succeeds when the robot delivers to the junction beyond with no collision.
* ``delivery``: ``simulate()`` for every ordered pair of a map's stations (or a seeded sample).

Runs go to a process pool (``--workers``); every trial's numbers come from the seed and the
trial's index alone, so the results do not depend on the number of workers or their timing.
Both drive with the robot's config (``mailbot.config.load()``: its IR profile, radio fit and
tuned gains); without a config file, the defaults, which is what docs/autonomy.md measured.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import math
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar

from mailbot import config as robot_config
from mailbot.commands.sim import DEFAULT_MAP, add_noise_option, noise_of, non_negative_int, positive_int
from mailbot.errors import MailbotError

if TYPE_CHECKING:
    from rich.console import Console

    from mailbot.config import Config
    from mailbot.sim.robot import SensorNoise, TruePose
    from mapping.model import Side, TunnelMap
    from mapping.planner import Action, Route

#: The actions a trial asks for, in report order (mapping.planner.Action's values).
ACTIONS: tuple[str, ...] = ("straight", "left", "right", "u-turn")
WIDTH_RANGE_M = (1.0, 4.0)
LENGTH_RANGE_M = (8.0, 12.0)
#: The robot's right edge starts this far from the entry hallway's right wall.
GAP_RANGE_M = (0.05, 0.30)
HEADING_OFF_DEG = 15.0
#: The robot starts this far before the edge of the junction's square.
BEFORE_RANGE_M = (2.0, 4.0)
#: A trial that has not delivered after this much simulated time has failed.
TRIAL_LIMIT_S = 120.0
_MACS = {"E": "02:00:00:00:00:0e", "J": "02:00:00:00:00:0a", "X": "02:00:00:00:00:0f"}

T = TypeVar("T")


def register(verbs: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    bench = verbs.add_parser(
        "bench",
        help="success rates over many simulated runs",
        description="Success rates over many simulated runs.",
    )
    kinds = bench.add_subparsers(dest="bench", required=True, metavar="BENCH")
    inter = kinds.add_parser(
        "intersections",
        help="randomised single junctions, per action",
        description="Randomised single junctions (widths, lengths, start offset and heading), split "
        "evenly over straight, left, right and u-turn. Success: delivered with no collision.",
    )
    inter.add_argument("--trials", type=positive_int, default=500, metavar="N")
    inter.add_argument("--seed", type=int, default=0)
    add_noise_option(inter)
    _workers_option(inter)
    inter.add_argument("--json", action="store_true")
    inter.set_defaults(handler=_intersections)
    delivery = kinds.add_parser(
        "delivery",
        help="simulate() for every ordered pair of a map's stations",
        description="One simulated delivery per ordered pair of stations (or --pairs N of them, drawn "
        "by the seed); every run uses --seed, so a pair's run is what `mailbot sim` gives.",
    )
    delivery.add_argument("--map", default=DEFAULT_MAP, metavar="MAP")
    delivery.add_argument("--seed", type=int, default=0)
    delivery.add_argument("--pairs", type=positive_int, metavar="N", help="N ordered pairs drawn by the seed")
    delivery.add_argument("--pedestrians", type=non_negative_int, default=0, metavar="K")
    add_noise_option(delivery)
    _workers_option(delivery)
    delivery.add_argument("--json", action="store_true")
    delivery.set_defaults(handler=_delivery)


def _workers_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--workers",
        type=positive_int,
        default=os.cpu_count() or 1,
        metavar="W",
        help="processes to run in (default: one per CPU)",
    )


# ---------------------------------------------------------------------------- intersection trials


@dataclass(frozen=True, slots=True)
class Trial:
    """One randomised junction: J at (0, 0), bearing 0, entered from E, left towards X."""

    index: int
    action: Action
    entered: Side  # J's side the robot comes in by (E lies beyond it)
    leaving: Side  # J's side it leaves by (the entered side for a u-turn: back to E)
    width_in_m: float
    width_out_m: float
    length_in_m: float
    length_out_m: float
    gap_m: float  # the robot's right edge to the entry hallway's right wall
    heading_off_rad: float
    before_m: float  # start this far before J's square
    sim_seed: int

    @property
    def u_turn(self) -> bool:
        return self.action.value == "u-turn"

    @property
    def square_m(self) -> float:
        return self.width_in_m if self.u_turn else max(self.width_in_m, self.width_out_m)


def split(n: int, parts: int) -> list[int]:
    """``n`` as evenly as possible over ``parts``, the first ones taking the remainder."""
    return [n // parts + (1 if i < n % parts else 0) for i in range(parts)]


def leaving_side(entered: Side, action: Action) -> Side:
    from mapping.model import SIDES
    from mapping.planner import turn

    return next(side for side in SIDES if turn(entered, side) is action)


def draw_trials(n: int, seed: int) -> list[Trial]:
    """``n`` trials split evenly over the actions; trial ``i`` is drawn from (seed, i) alone."""
    import numpy as np

    from mapping.model import SIDES
    from mapping.planner import Action

    trials: list[Trial] = []
    for name, count in zip(ACTIONS, split(n, len(ACTIONS)), strict=True):
        action = Action(name)
        for _ in range(count):
            index = len(trials)
            rng = np.random.default_rng([seed & 0xFFFFFFFF, index])
            entered = SIDES[int(rng.integers(4))]
            trials.append(
                Trial(
                    index=index,
                    action=action,
                    entered=entered,
                    leaving=leaving_side(entered, action),
                    width_in_m=round(float(rng.uniform(*WIDTH_RANGE_M)), 3),
                    width_out_m=round(float(rng.uniform(*WIDTH_RANGE_M)), 3),
                    length_in_m=round(float(rng.uniform(*LENGTH_RANGE_M)), 3),
                    length_out_m=round(float(rng.uniform(*LENGTH_RANGE_M)), 3),
                    gap_m=float(rng.uniform(*GAP_RANGE_M)),
                    heading_off_rad=math.radians(float(rng.uniform(-HEADING_OFF_DEG, HEADING_OFF_DEG))),
                    before_m=float(rng.uniform(*BEFORE_RANGE_M)),
                    sim_seed=int(rng.integers(2**31)),
                )
            )
    return trials


def _at(side: Side, distance: float) -> tuple[float, float]:
    """The point ``distance`` from J through ``side`` (J's bearing is 0: N = +y, E = +x)."""
    from mapping.model import Junction

    dx, dy = Junction("J").side_direction(side)
    return (round(dx * distance, 6) + 0.0, round(dy * distance, 6) + 0.0)


def trial_map(trial: Trial) -> TunnelMap:
    """E —— J (—— X): hallways from J through the trial's sides; a u-turn's J is a dead end."""
    from mapping.model import Junction, TunnelMap

    tmap = TunnelMap(beacons=dict(_MACS))
    tmap.add_junction(Junction("E", "entry", _at(trial.entered, trial.length_in_m), station=True))
    tmap.add_junction(Junction("J", "junction", (0.0, 0.0)))
    tmap.link(
        "J",
        trial.entered,
        "E",
        beacon="E",
        back_beacon="J",
        length_m=trial.length_in_m,
        width_m=trial.width_in_m,
    )
    if not trial.u_turn:
        tmap.add_junction(Junction("X", "exit", _at(trial.leaving, trial.length_out_m), station=True))
        tmap.link(
            "J",
            trial.leaving,
            "X",
            beacon="X",
            back_beacon="J",
            length_m=trial.length_out_m,
            width_m=trial.width_out_m,
        )
    return tmap


def trial_route(tmap: TunnelMap, trial: Trial) -> Route:
    """E → J → X; for a u-turn E → J → E, which the planner never gives (it is never shortest)."""
    from mapping.planner import Action, Route, Step, expected_beacon, plan

    if not trial.u_turn:
        route = plan(tmap, "E", "X")
    else:
        back = trial.entered.opposite  # E's side towards J, by which the robot comes home
        steps = (
            Step("J", Action.U_TURN, expected_beacon(tmap, "J", trial.entered), trial.entered, trial.entered),
            Step("E", Action.ARRIVE, expected_beacon(tmap, "E", back), back, None),
        )
        route = Route("E", "E", ("E", "J", "E"), steps, 2 * trial.length_in_m, back)
    if route.steps[0].action is not trial.action:
        raise AssertionError(
            f"trial {trial.index}: route asks for {route.steps[0].action}, not {trial.action}"
        )
    return route


def trial_start(tmap: TunnelMap, trial: Trial, body_radius_m: float) -> TruePose:
    from mailbot.sim.robot import TruePose
    from mailbot.sim.world import World

    along = trial.length_in_m - trial.square_m / 2 - trial.before_m
    x, y, heading = World(tmap).hallway_pose("E", "J", along, body_radius_m + trial.gap_m)
    return TruePose(x, y, heading + trial.heading_off_rad)


def run_trial(trial: Trial, noise: SensorNoise, config: Config | None = None) -> dict[str, Any]:
    """One trial's summary (that of ``simulate()``) with the trial's action and success."""
    from mailbot.config import Config
    from mailbot.simulation import simulate

    config = config or Config()
    tmap = trial_map(trial)
    route = trial_route(tmap, trial)
    start = trial_start(tmap, trial, config.robot.body_radius_m)
    options: dict[str, Any] = {"seed": trial.sim_seed, "noise": noise, "config": config}
    options["max_sim_s"] = TRIAL_LIMIT_S
    summary = simulate(tmap, route.origin, route.destination, start=start, route=route, **options)
    success = summary["outcome"] == "delivered" and summary["collisions"] == 0
    return {"trial": trial.index, "action": str(trial.action), "success": success, "summary": summary}


def intersections_report(trials: Sequence[Trial], results: Sequence[dict[str, Any]]) -> dict[str, Any]:
    by_action: dict[str, dict[str, int]] = {a: {"trials": 0, "success": 0} for a in ACTIONS}
    for result in results:
        entry = by_action[result["action"]]
        entry["trials"] += 1
        entry["success"] += int(bool(result["success"]))
    return {"trials": len(trials), "by_action": by_action}


def _intersections(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    trials = draw_trials(args.trials, args.seed)
    console = Console()
    results = run_all(
        functools.partial(_trial_job, noise=noise_of(args), config=robot_config.load()),
        trials,
        args.workers,
        console=None if args.json else console,
        description=f"{len(trials)} junction trials",
    )
    report = intersections_report(trials, results)
    if args.json:
        print(json.dumps(report))
        return 0
    title = f"intersections: {report['trials']} trials, seed {args.seed}, noise {args.noise}"
    table = Table(title=title, min_width=len(title))
    for column in ("action", "trials", "success", "rate"):
        table.add_column(column, justify="left" if column == "action" else "right")
    total = sum(e["success"] for e in report["by_action"].values())
    for action, entry in report["by_action"].items():
        table.add_row(
            action, str(entry["trials"]), str(entry["success"]), _rate(entry["success"], entry["trials"])
        )
    table.add_section()
    table.add_row("all", str(report["trials"]), str(total), _rate(total, report["trials"]))
    console.print(table)
    return 0


def _trial_job(trial: Trial, noise: SensorNoise, config: Config) -> dict[str, Any]:
    return run_trial(trial, noise, config)


def _rate(k: int, n: int) -> str:
    return f"{100 * k / n:.1f} %" if n else "–"


# ---------------------------------------------------------------------------- delivery pairs


def station_pairs(tmap: TunnelMap) -> list[tuple[str, str]]:
    """Every ordered pair of distinct stations, in file order, that has a route."""
    from mapping.errors import MapError
    from mapping.planner import plan

    stations = [j.id for j in tmap.junctions.values() if j.station]
    pairs = []
    for a in stations:
        for b in stations:
            if a == b:
                continue
            try:
                plan(tmap, a, b)
            except MapError:
                continue
            pairs.append((a, b))
    return pairs


@functools.lru_cache(maxsize=4)
def _load(ref: str) -> TunnelMap:
    from mapping import store

    return store.load(ref).require_valid()


@dataclass(frozen=True, slots=True)
class DeliveryJob:
    map_ref: str
    origin: str
    destination: str
    seed: int
    noise: SensorNoise
    pedestrians: int
    config: Config

    def __call__(self) -> dict[str, Any]:
        from mailbot.simulation import simulate

        return simulate(
            _load(self.map_ref),
            self.origin,
            self.destination,
            seed=self.seed,
            noise=self.noise,
            pedestrians=self.pedestrians,
            config=self.config,
        )


def _delivery_job(job: DeliveryJob) -> dict[str, Any]:
    return job()


def delivery_report(runs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    delivered = [r for r in runs if r["outcome"] == "delivered"]
    speeds = [float(r["mean_speed_mps"]) for r in delivered]
    return {
        "pairs": len(runs),
        "delivered": len(delivered),
        "mean_speed_mps": round(sum(speeds) / len(speeds), 3) if speeds else None,
        "collisions": sum(int(r["collisions"]) for r in runs),
        "runs": list(runs),
    }


def _delivery(args: argparse.Namespace) -> int:
    import numpy as np
    from rich.console import Console
    from rich.table import Table

    from mailbot.commands.sim import check_simulable
    from mapping.planner import plan

    tmap = _load(str(args.map))
    pairs = station_pairs(tmap)
    if not pairs:
        raise MailbotError(f"{args.map}: no two stations with a route between them")
    if args.pairs is not None and args.pairs < len(pairs):
        chosen = np.random.default_rng(args.seed & 0xFFFFFFFF).choice(len(pairs), args.pairs, replace=False)
        pairs = [pairs[i] for i in sorted(int(i) for i in chosen)]
    for a, b in pairs:
        check_simulable(tmap, plan(tmap, a, b).path)
    noise, config = noise_of(args), robot_config.load()
    jobs = [DeliveryJob(str(args.map), a, b, args.seed, noise, args.pedestrians, config) for a, b in pairs]
    console = Console()
    runs = run_all(
        _delivery_job,
        jobs,
        args.workers,
        console=None if args.json else console,
        description=f"{len(jobs)} deliveries",
    )
    report = delivery_report(runs)
    if args.json:
        print(json.dumps(report))
        return 0
    title = f"delivery on {args.map}: seed {args.seed}, noise {args.noise}"
    table = Table(title=title, min_width=len(title))
    table.add_column("")
    table.add_column("", justify="right")
    speed = report["mean_speed_mps"]
    table.add_row("pairs", str(report["pairs"]))
    table.add_row("delivered", f"{report['delivered']} ({_rate(report['delivered'], report['pairs'])})")
    table.add_row("mean speed", "–" if speed is None else f"{speed:.3f} m/s")
    table.add_row("collisions", str(report["collisions"]))
    table.show_header = False
    console.print(table)
    failed = [r for r in runs if r["outcome"] != "delivered"]
    if failed:
        fails = Table(title="failed deliveries")
        for column in ("from", "to", "reason", "distance"):
            fails.add_column(column)
        for r in failed:
            fails.add_row(r["from"], r["to"], str(r["reason"]), f"{r['distance_m']:.1f} m")
        console.print(fails)
    return 0


# ---------------------------------------------------------------------------- running jobs


def run_all(
    work: Callable[[T], dict[str, Any]],
    items: Sequence[T],
    workers: int,
    *,
    console: Console | None,
    description: str,
) -> list[dict[str, Any]]:
    """``work`` over ``items``, in ``workers`` processes; results in the order of ``items``.

    Every job is submitted before the progress bar starts its refresh thread, so the pool's
    worker processes are forked from a process with one thread.
    """
    results: list[dict[str, Any] | None] = [None] * len(items)
    workers = max(1, min(workers, len(items)))
    if workers == 1:
        with _bar(console, description, len(items)) as advance:
            for i, item in enumerate(items):
                results[i] = work(item)
                advance()
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures: dict[Future[dict[str, Any]], int] = {
                pool.submit(work, item): i for i, item in enumerate(items)
            }
            try:
                with _bar(console, description, len(items)) as advance:
                    for future in as_completed(futures):
                        results[futures[future]] = future.result()
                        advance()
            except BaseException:
                for future in futures:
                    future.cancel()
                raise
    return [r for r in results if r is not None]


@contextlib.contextmanager
def _bar(console: Console | None, description: str, total: int) -> Iterator[Callable[[], None]]:
    """A Rich progress bar over ``total`` runs, shown only on a terminal; yields ``advance()``."""
    if console is None or not console.is_terminal:
        yield lambda: None
        return
    from rich import progress as rp

    with rp.Progress(
        rp.TextColumn("{task.description}"),
        rp.BarColumn(),
        rp.MofNCompleteColumn(),
        rp.TimeRemainingColumn(),
        console=console,
    ) as bar:
        task = bar.add_task(description, total=total)
        yield lambda: bar.advance(task)
