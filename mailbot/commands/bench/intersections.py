"""``mailbot bench intersections``: one randomised junction per trial (hallway widths and
lengths, the robot's offset from the wall and its heading), for each action the planner can ask
for. A trial succeeds when the robot delivers to the junction beyond with no collision."""

from __future__ import annotations

import argparse
import functools
import json

from mailbot import config as robot_config
from mailbot.commands.args import add_noise_option, count, noise_of, seed
from mailbot.commands.bench.common import rate, results_option, run_recorded, workers_option


def register(kinds: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    inter = kinds.add_parser(
        "intersections",
        help="randomised single junctions, per action",
        description="Randomised single junctions (widths, lengths, start offset and heading), split "
        "evenly over straight, left, right and u-turn. Success: delivered with no collision.",
    )
    inter.add_argument("--trials", type=count(1, 100_000), default=500, metavar="N")
    inter.add_argument("--seed", type=seed, default=0)
    add_noise_option(inter)
    workers_option(inter)
    results_option(inter, "trials")
    inter.add_argument("--json", action="store_true")
    inter.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from rich.table import Table

    from mailbot.bench.trials import draw_trials, intersections_report, run_trial, trial_problem
    from mailbot.commands.output import data_console

    trials = draw_trials(args.trials, args.seed)
    console = data_console()
    header = {
        "bench": "intersections",
        "seed": args.seed,
        "noise": args.noise,
        "jobs": [str(t.action) for t in trials],
    }
    config = robot_config.load()
    work = functools.partial(run_trial, noise=noise_of(args), config=config)
    runs = run_recorded(
        args,
        header,
        config=config,
        work=work,
        jobs=trials,
        check=trial_problem,
        console=console,
        noun="junction trials",
    )
    report = intersections_report(trials, runs)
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
            action, str(entry["trials"]), str(entry["success"]), rate(entry["success"], entry["trials"])
        )
    table.add_section()
    table.add_row("all", str(report["trials"]), str(total), rate(total, report["trials"]))
    console.print(table)
    return 0
