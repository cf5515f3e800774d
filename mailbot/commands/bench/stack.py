"""``mailbot bench stack``: one delivery with people about, timed: the whole stack's real-time
factor on one core, and with ``--profile`` where its time goes (``mailbot.bench.speed``)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from mailbot import config as robot_config
from mailbot.commands.args import DEFAULT_MAP, add_noise_option, add_people_options, noise_of, seed


def register(kinds: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    stack = kinds.add_parser(
        "stack",
        help="the whole stack's real-time factor on one core",
        description="One simulated delivery in this process (the world, the robot, perception, the "
        "tree and the runner), timed: simulated seconds per CPU second and per wall second. "
        "--profile adds where the CPU time goes, by package (a second run, under cProfile).",
    )
    stack.add_argument("--map", default=DEFAULT_MAP, metavar="MAP")
    stack.add_argument("--from", dest="origin", default="Steacie", metavar="A")
    stack.add_argument("--to", dest="destination", default="Library", metavar="B")
    stack.add_argument("--seed", type=seed, default=1)
    add_people_options(stack, pedestrians=4)
    add_noise_option(stack)
    stack.add_argument("--profile", action="store_true", help="also profile a second run")
    stack.add_argument("--json", action="store_true")
    stack.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from rich.table import Table

    from mailbot.bench.delivery import load_map
    from mailbot.bench.speed import profiled_delivery, timed_delivery
    from mailbot.commands.output import data_console
    from mailbot.commands.sim import check_simulable, endpoints
    from mapping.planner import plan

    tmap = load_map(str(args.map))
    origin, destination = endpoints(tmap, args.origin, args.destination)
    check_simulable(tmap, plan(tmap, origin, destination).path)
    options = {
        "seed": args.seed,
        "noise": noise_of(args),
        "pedestrians": args.pedestrians,
        "crowd": args.crowd,
        "config": robot_config.load(),
    }
    report: dict[str, Any] = timed_delivery(tmap, origin, destination, **options).to_json()
    report |= {
        "seed": args.seed,
        "pedestrians": args.pedestrians,
        "crowd": args.crowd,
        "tree_every": options["config"].loop.tree_every,
    }
    if args.profile:
        shares, top = profiled_delivery(tmap, origin, destination, **options)
        report |= {"profile_shares": shares, "profile_top": top}
    if args.json:
        print(json.dumps(report))
        return 0
    console = data_console()
    title = f"stack speed: {origin} → {destination}, seed {args.seed}, {args.pedestrians} pedestrians"
    table = Table(title=title, show_header=False, min_width=len(title))
    table.add_column("")
    table.add_column("", justify="right")
    table.add_row("outcome", report["outcome"])
    table.add_row("the tree ticks", f"every {report['tree_every']} frame(s) ([loop] tree_every)")
    table.add_row("simulated", f"{report['sim_time_s']:.1f} s ({report['ticks']} ticks)")
    table.add_row("CPU", f"{report['cpu_s']:.1f} s ({report['cpu_ms_per_tick']:.3f} ms a tick)")
    table.add_row("wall", f"{report['wall_s']:.1f} s")
    table.add_row("real time × (CPU)", f"{report['realtime_cpu']:.1f}")
    table.add_row("real time × (wall)", f"{report['realtime_wall']:.1f}")
    console.print(table)
    if args.profile:
        parts = Table(title="where the CPU time goes (cProfile, own time)")
        parts.add_column("part")
        parts.add_column("share", justify="right")
        for name, share in report["profile_shares"].items():
            parts.add_row(name, f"{100 * share:.1f} %")
        console.print(parts)
        functions = Table(title="the 15 functions with the most own time")
        for column in ("function", "calls", "share"):
            functions.add_column(column, justify="left" if column == "function" else "right")
        for row in report["profile_top"]:
            functions.add_row(row["function"], str(row["calls"]), f"{100 * row['share']:.1f} %")
        console.print(functions)
    return 0
