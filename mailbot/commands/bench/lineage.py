"""``mailbot bench lineage``: the lineage's control laws and ours on the same simulated robot,
sensors and seeds (``mailbot.bench.lineage``), and the table that sets them side by side."""

from __future__ import annotations

import argparse
import functools
import json
from typing import Any

from mailbot import config as robot_config
from mailbot.commands.args import count, seed
from mailbot.commands.bench.common import results_option, run_recorded, workers_option


def register(kinds: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    lineage = kinds.add_parser(
        "lineage",
        help="the lineage's wall following and junctions beside ours",
        description="The lineage's control laws (mailbot.lineage: the 2022–23 PID and the 2021–22 "
        "thresholds, as written) and ours on the same simulated robot, sensors and seeds, under "
        "the lineage sensor profile and wheel slip: the seed's 4.04 m speed section, a 20 m "
        "hallway started 10–15 cm from the wall, and a crossing taken right, straight and left. "
        "Reports each one's speed, lost walls, ITAE and junction successes, and ours over theirs.",
    )
    lineage.add_argument("--runs", type=count(1, 10_000), default=20, metavar="N", help="runs per scenario")
    lineage.add_argument("--seed", type=seed, default=0)
    workers_option(lineage)
    results_option(lineage, "runs")
    lineage.add_argument("--json", action="store_true")
    lineage.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from rich.table import Table

    from mailbot.bench import lineage, lineage_report
    from mailbot.commands.output import data_console

    jobs = lineage.draw_jobs(args.runs, args.seed)
    console = data_console()
    header = {
        "bench": "lineage",
        "seed": args.seed,
        "jobs": [f"{j.controller}/{j.scenario}/{j.run}" for j in jobs],
    }
    config = robot_config.load()
    runs = run_recorded(
        args,
        header,
        config=config,
        work=functools.partial(lineage.run_job, config=config),
        jobs=jobs,
        check=lineage_report.lineage_problem,
        console=console,
        noun="runs",
    )
    report = lineage_report.lineage_report(runs, args.runs, args.seed)
    if args.json:
        print(json.dumps(report))
        return 0
    title = f"lineage: {args.runs} runs a scenario, seed {args.seed}, lineage sensors and slip"
    table = Table(title=title, min_width=len(title))
    for column in ("", *(e["name"] for e in report["controllers"].values())):
        table.add_column(column, justify="left" if not column else "right")
    entries = list(report["controllers"].values())
    ratios = report["speed_ratio"]
    for scenario, label in (("section", "4.04 m section"), ("hallway", "20 m hallway")):
        table.add_row(f"{label}: speed m/s", *(_speed(e[scenario]) for e in entries))
        table.add_row(
            "  runs the wall was lost",
            *(f"{e[scenario]['wall_lost_runs']}/{e[scenario]['runs']}" for e in entries),
        )
        table.add_row(
            "  runs disrupted (lost, contact or short)",
            *(f"{e[scenario]['disrupted_runs']}/{e[scenario]['runs']}" for e in entries),
        )
        table.add_row("  ours ÷ this", "", *(f"{ratios[c][scenario]}×" for c in list(ratios)))
    table.add_row("lost walls per metre", *(f"{e['lost_per_m']}" for e in entries))
    table.add_row(
        f"ITAE, first {lineage.ITAE_WINDOW_S:g} s (m·s²)",
        *(f"{e['hallway'].get('itae_mean')}" for e in entries),
    )
    table.add_row("starts (cm) it followed from, 4.04 m", *(_followed_from(e["band"]) for e in entries))
    table.add_row(
        "wall contacts, straight runs",
        *(str(e["section"]["collisions"] + e["hallway"]["collisions"]) for e in entries),
    )
    table.add_section()
    for turn in lineage.JUNCTIONS:
        cells = []
        for e in entries:
            j = e["junctions"].get(turn)
            cells.append(f"{j['success']}/{j['trials']}" if j else "cannot")
        table.add_row(f"crossing: {turn}", *cells)
    console.print(table)
    return 0


def _followed_from(band: dict[str, dict[str, int]]) -> str:
    """The band's starts (cm) from which every run followed the wall; "none" when there are none."""
    return ", ".join(gap for gap, k in band.items() if k["runs"] and k["followed"] == k["runs"]) or "none"


def _speed(entry: dict[str, Any]) -> str:
    if entry["speed_mean"] is None:
        return "–"
    spread = f" ± {entry['speed_sd']:.3f}" if entry["speed_sd"] is not None else ""
    return f"{entry['speed_mean']:.3f}{spread}"
