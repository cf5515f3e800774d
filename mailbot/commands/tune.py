"""``mailbot tune``: tune the wall-follow gains in the simulator and store them in the config.

Differential evolution over the gains, scored on a fixed scenario set (mailbot.tuning); a
progress bar with the best score so far on a terminal, a table of the default and the tuned
figures (or one JSON object with ``--json``), a plot of the step responses with ``--plot``, the
gains in the config's ``[wall_follow]`` with ``--write-config``. Every argument is checked before
the search starts, so a mistake costs no time and writes nothing.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mailbot.commands.args import MAX_SPEED_LIMIT, positive_int, seed
from mailbot.errors import MailbotError

if TYPE_CHECKING:
    from rich.console import Console
    from rich.table import Table

    from mailbot.tuning.report import Evaluation
    from mailbot.tuning.search import Result

#: Seconds of search by default: with the scoring before and after, a run stays under a minute.
DEFAULT_BUDGET_S = 45.0
DEFAULT_SPEED_MPS = 0.35
#: The set steps from 5 cm inside the setpoint to 8 cm outside it.
SETPOINT_RANGE_M = (0.06, 0.5)


def register(verbs: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    tune = verbs.add_parser(
        "tune",
        help="tune the wall-follow gains in the simulator",
        description="Tune the wall-follow gains by differential evolution on simulated offset steps, "
        "angled starts, a wall gap, latency and other speeds (docs/tuning.md).",
    )
    tune.add_argument("--profile", metavar="P", help="IR profile (default: the config's)")
    tune.add_argument(
        "--speed", type=float, default=DEFAULT_SPEED_MPS, metavar="V", help="m/s (default 0.35)"
    )
    tune.add_argument(
        "--setpoint", type=float, metavar="D", help="wall distance to hold, m (default: the config's)"
    )
    tune.add_argument(
        "--budget",
        type=float,
        default=DEFAULT_BUDGET_S,
        metavar="SECONDS",
        help=f"time for the search (default {DEFAULT_BUDGET_S:g})",
    )
    tune.add_argument("--seed", type=seed, default=0, help="the search's seed (the scenarios' are fixed)")
    tune.add_argument(
        "--workers", type=positive_int, default=1, metavar="W", help="processes to score in (default 1)"
    )
    tune.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    tune.add_argument("--plot", metavar="FILE", help="draw the step responses to FILE.png or FILE.svg")
    tune.add_argument(
        "--write-config",
        nargs="?",
        const="",
        metavar="CONFIG",
        help="store the tuned gains in the config's [wall_follow] (default: the robot's config file)",
    )
    tune.set_defaults(handler=_tune)


def _check(args: argparse.Namespace) -> None:
    if not (math.isfinite(args.budget) and args.budget > 0):
        raise MailbotError(f"--budget must be a positive number of seconds, not {args.budget:g}")
    if not (math.isfinite(args.speed) and 0 < args.speed <= MAX_SPEED_LIMIT):
        raise MailbotError(f"--speed must be above 0 and at most {MAX_SPEED_LIMIT} m/s, not {args.speed:g}")
    low, high = SETPOINT_RANGE_M
    if args.setpoint is not None and not (math.isfinite(args.setpoint) and low <= args.setpoint <= high):
        raise MailbotError(f"--setpoint must be between {low} and {high} m, not {args.setpoint:g}")


def _tune(args: argparse.Namespace) -> int:
    from mailbot import config
    from mailbot.commands.output import data_console
    from mailbot.config import WallFollowConfig
    from mailbot.ir import PROFILES
    from mailbot.tuning.report import config_values, evaluate, rounded, summary
    from mailbot.tuning.scenarios import scenario_set
    from mailbot.tuning.search import Objective, tune

    began = time.perf_counter()
    _check(args)
    plot_path = Path(args.plot) if args.plot else None
    if plot_path is not None:
        from mailbot.plot import check_plot_path

        check_plot_path(plot_path)
    target = None
    if args.write_config is not None:
        target = Path(args.write_config) if args.write_config else config.default_path()
    robot = config.load(target)
    profile = args.profile or robot.ir.profile
    if profile not in PROFILES:
        raise MailbotError(f"unknown IR profile {profile!r} (known: {', '.join(PROFILES)})")
    robot = replace(robot, ir=replace(robot.ir, profile=profile))
    setpoint = args.setpoint if args.setpoint is not None else robot.wall_follow.setpoint_m
    scenarios = scenario_set(args.speed, setpoint)
    console = data_console()

    with _bar(None if args.json else console, args.budget) as progress:
        result = tune(
            Objective(scenarios, robot, setpoint),
            budget_s=args.budget,
            seed=args.seed,
            workers=args.workers,
            progress=progress,
        )
    default = evaluate(replace(WallFollowConfig(), setpoint_m=setpoint), scenarios, robot)
    tuned = evaluate(rounded(result.gains), scenarios, robot)
    if plot_path is not None:
        from mailbot.tuning.plot import plot_steps

        plot_steps(
            list(zip(default.runs[:2], tuned.runs[:2], strict=True)), default.gains, tuned.gains, plot_path
        )
    if target is not None:
        config.update(target, "wall_follow", config_values(tuned.gains))
    figures = {
        **summary(default, tuned),
        "elapsed_s": round(time.perf_counter() - began, 2),
        "profile": profile,
        "speed_mps": args.speed,
        "evaluations": result.evaluations,
        "generations": result.generations,
        "stopped": result.stopped,
        "config": str(target) if target is not None else None,
        "plot": str(plot_path) if plot_path is not None else None,
    }
    if args.json:
        print(json.dumps(figures))
        return 0
    console.print(_table(figures, default, tuned, result))
    if plot_path is not None:
        console.print(f"plot: {plot_path}")
    if target is not None:
        values = ", ".join(f"{k} = {v}" for k, v in config_values(tuned.gains).items())
        console.print(f"wrote [wall_follow] {values} to {target}")
    return 0


@contextmanager
def _bar(console: Console | None, budget_s: float) -> Iterator[Callable[[float, float, int], None] | None]:
    """A Rich bar over the budget with the best score so far; none off a terminal. It refreshes
    from the search's own progress calls, with no refresh thread, so worker processes are forked
    from a process with one thread."""
    if console is None or not console.is_terminal:
        yield None
        return
    from rich import progress as rp

    with rp.Progress(
        rp.TextColumn("tuning"),
        rp.BarColumn(),
        rp.TextColumn("best {task.fields[best]}"),
        rp.TextColumn("{task.fields[evaluations]} scored"),
        rp.TimeElapsedColumn(),
        console=console,
        auto_refresh=False,
    ) as bar:
        task = bar.add_task("tuning", total=budget_s, best="–", evaluations=0)

        def progress(elapsed_s: float, best: float, evaluations: int) -> None:
            bar.update(task, completed=min(elapsed_s, budget_s), best=f"{best:.4f}", evaluations=evaluations)
            bar.refresh()

        yield progress
        bar.update(task, completed=budget_s)
        bar.refresh()


def _table(figures: dict[str, Any], default: Evaluation, tuned: Evaluation, result: Result) -> Table:
    from rich.table import Table

    def settle(value: float | None) -> str:
        return "not settled" if value is None else f"{value:.2f} s"

    headline = tuned.headline.scenario
    table = Table(title=f"wall follow, {figures['profile']}, {headline.speed_mps:.2f} m/s")
    for column in ("", "default", "tuned"):
        table.add_column(column, justify="left" if not column else "right")
    for name in ("c_e", "c_a", "max_curvature"):
        table.add_row(name, f"{getattr(default.gains, name):.3f}", f"{getattr(tuned.gains, name):.3f}")
    table.add_section()
    table.add_row(f"{headline.name}: ITAE", f"{figures['itae_default']:.4f}", f"{figures['itae_tuned']:.4f}")
    table.add_row("  settles (±1 cm)", settle(figures["settle_s_default"]), settle(figures["settle_s"]))
    table.add_row(
        "  overshoot",
        f"{100 * figures['overshoot_m_default']:.1f} cm",
        f"{100 * figures['overshoot_m']:.1f} cm",
    )
    table.add_row(
        f"all {len(tuned.runs)} scenarios: ITAE",
        f"{figures['set_itae_default']:.4f}",
        f"{figures['set_itae_tuned']:.4f}",
    )
    table.add_row("  score", f"{figures['set_score_default']:.4f}", f"{figures['set_score_tuned']:.4f}")
    table.add_row("  contacts", str(default.total.contacts), str(tuned.total.contacts))
    table.add_section()
    table.add_row(
        "search",
        "",
        f"{result.evaluations} scored, {result.generations} generations, {figures['elapsed_s']:.1f} s",
    )
    return table
