"""``mailbot bench delivery``: ``simulate()`` for every ordered pair of a map's stations (or a
seeded sample), every run with the same seed, so a pair's run is what ``mailbot sim`` gives."""

from __future__ import annotations

import argparse
import json

from mailbot import config as robot_config
from mailbot.commands.args import (
    DEFAULT_MAP,
    add_noise_option,
    add_people_options,
    noise_of,
    positive_int,
    seed,
)
from mailbot.commands.bench.common import rate, results_option, run_recorded, workers_option
from mailbot.errors import MailbotError


def register(kinds: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    delivery = kinds.add_parser(
        "delivery",
        help="simulate() for every ordered pair of a map's stations",
        description="One simulated delivery per ordered pair of stations (or --pairs N of them, drawn "
        "by the seed); every run uses --seed, so a pair's run is what `mailbot sim` gives.",
    )
    delivery.add_argument("--map", default=DEFAULT_MAP, metavar="MAP")
    delivery.add_argument("--seed", type=seed, default=0)
    delivery.add_argument("--pairs", type=positive_int, metavar="N", help="N ordered pairs drawn by the seed")
    add_people_options(delivery)
    add_noise_option(delivery)
    workers_option(delivery)
    results_option(delivery, "pairs")
    delivery.add_argument("--json", action="store_true")
    delivery.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from rich.table import Table

    from mailbot.bench.delivery import (
        DeliveryJob,
        delivery_report,
        load_map,
        run_delivery,
        run_problem,
        sample_pairs,
        station_pairs,
    )
    from mailbot.commands.output import data_console
    from mailbot.commands.sim import check_simulable
    from mapping.planner import plan

    tmap = load_map(str(args.map))
    pairs = station_pairs(tmap)
    if not pairs:
        raise MailbotError(f"{args.map}: no two stations with a route between them")
    pairs = sample_pairs(pairs, args.pairs, args.seed)
    for a, b in pairs:
        check_simulable(tmap, plan(tmap, a, b).path)
    noise, config = noise_of(args), robot_config.load()
    jobs = [
        DeliveryJob(str(args.map), a, b, args.seed, noise, args.pedestrians, config, args.crowd)
        for a, b in pairs
    ]
    header = {
        "bench": "delivery",
        "map": str(args.map),
        "seed": args.seed,
        "noise": args.noise,
        "pedestrians": args.pedestrians,
        "crowd": args.crowd,
        "jobs": [[a, b] for a, b in pairs],
    }
    console = data_console()
    runs = run_recorded(
        args,
        header,
        config=config,
        work=run_delivery,
        jobs=jobs,
        check=run_problem,
        console=console,
        noun="deliveries",
    )
    report = delivery_report(runs)
    if args.json:
        print(json.dumps(report))
        return 0
    title = f"delivery on {args.map}: seed {args.seed}, noise {args.noise}"
    if args.pedestrians:
        title += f", {args.pedestrians} pedestrians ({args.crowd})"
    table = Table(title=title, min_width=len(title))
    table.add_column("")
    table.add_column("", justify="right")
    speed = report["mean_speed_mps"]
    table.add_row("pairs", str(report["pairs"]))
    table.add_row("delivered", f"{report['delivered']} ({rate(report['delivered'], report['pairs'])})")
    table.add_row("mean speed", "–" if speed is None else f"{speed:.3f} m/s")
    table.add_row("collisions", str(report["collisions"]))
    table.add_row("person contacts", f"{report['person_contacts']} in {report['runs_touching_people']} runs")
    closest = report["min_person_clearance_m"]
    table.add_row("min clearance to people", "–" if closest is None else f"{closest:.3f} m")
    table.show_header = False
    console.print(table)
    failed = [r for r in runs if r["outcome"] != "delivered"]
    if failed:
        fails = Table(title="failed deliveries")
        for column in ("from", "to", "reason", "distance"):
            fails.add_column(column)
        for r in failed:
            fails.add_row(r["from"], r["to"], r["reason"], f"{r['distance_m']:.1f} m")
        console.print(fails)
    return 0
