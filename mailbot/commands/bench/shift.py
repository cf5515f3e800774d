"""``mailbot bench shift``: a working day of robots under the dispatcher, with requests over
the stations and people in the tunnels (``mailbot.bench.shift``)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from mailbot import config as robot_config
from mailbot.commands.args import (
    DEFAULT_MAP,
    add_noise_option,
    add_people_options,
    noise_of,
    positive_int,
    seed,
)
from mailbot.commands.bench.common import rate
from mailbot.errors import MailbotError


def register(kinds: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    shift = kinds.add_parser(
        "shift",
        help="a working day: robots under the dispatcher, requests over the stations",
        description="Simulate a shift (mailbot.bench.shift): ROBOTS robots in one world, each the "
        "service `mailbot run` runs, under the dispatcher, with requests arriving at random over "
        "the stations and people in the tunnels. Reports requests delivered, wait and "
        "delivery-time percentiles, utilisation, charging, robots stranded and contacts.",
    )
    shift.add_argument("--map", default=DEFAULT_MAP, metavar="MAP")
    shift.add_argument("--robots", type=positive_int, default=2, metavar="N")
    shift.add_argument("--hours", type=_hours, default=8.0, metavar="H")
    shift.add_argument("--requests-per-hour", type=_rate_per_hour, default=12.0, metavar="R")
    shift.add_argument("--seed", type=seed, default=0)
    add_people_options(shift, pedestrians=4)
    add_noise_option(shift)
    shift.add_argument("--plot", metavar="FILE", help="draw each robot's day to FILE (.png or .svg)")
    shift.add_argument("--json", action="store_true")
    shift.set_defaults(handler=run)


def _hours(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number of hours: {text!r}") from None
    if not 0 < value <= 24:
        raise argparse.ArgumentTypeError(f"hours must be above 0 and at most 24, not {text}")
    return value


def _rate_per_hour(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a rate: {text!r}") from None
    if not 0 <= value <= 600:
        raise argparse.ArgumentTypeError(f"requests per hour must be from 0 to 600, not {text}")
    return value


def run(args: argparse.Namespace) -> int:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
    from rich.table import Table

    from mailbot.bench.delivery import load_map
    from mailbot.bench.shift import ShiftPlan, run_shift, start_places
    from mailbot.commands.output import data_console
    from mailbot.plot import check_plot_path

    plot = Path(args.plot) if args.plot else None
    fmt = check_plot_path(plot) if plot is not None else ""
    tmap = load_map(str(args.map))
    places = len(start_places(tmap))
    if args.robots > places:
        raise MailbotError(
            f"--robots {args.robots}: {args.map} has {places} docks and stations to start robots at,"
            " one to a place"
        )
    plan = ShiftPlan(
        robots=args.robots,
        hours=args.hours,
        requests_per_hour=args.requests_per_hour,
        pedestrians=args.pedestrians,
        crowd=args.crowd,
        seed=args.seed,
        noise=noise_of(args),
    )
    console = data_console(stderr=True)
    with Progress(
        TextColumn("shift"),
        BarColumn(),
        TextColumn("{task.fields[hours]} h of {task.total:.0f} min, {task.fields[ended]} requests ended"),
        TimeElapsedColumn(),
        console=console,
        disable=args.json or not console.is_terminal,
    ) as bar:
        task = bar.add_task("shift", total=plan.hours * 60, hours="0.0", ended="0/0")

        def progress(sim_s: float, total_s: float, ended: int, requests: int) -> None:
            bar.update(
                task,
                completed=min(sim_s, total_s) / 60,
                hours=f"{sim_s / 3600:.1f}",
                ended=f"{ended}/{requests}",
            )

        report = run_shift(tmap, plan, config=robot_config.load(), progress=progress)
    if plot is not None:
        from mailbot.bench.shift_plot import save_timeline

        save_timeline(report, plot, fmt)
    if args.json:
        for robot in report["per_robot"]:
            robot.pop("spans")
        print(json.dumps(report))
        return 0
    out = data_console()
    table = Table(
        title=f"shift on {args.map}: {plan.robots} robots, {plan.hours:g} h, {plan.requests_per_hour:g}/h"
    )
    table.add_column("")
    table.add_column("", justify="right")
    table.show_header = False
    table.add_row("requests", str(report["requests"]))
    table.add_row("delivered", f"{report['delivered']} ({rate(report['delivered'], report['requests'])})")
    for name, key in (("wait for pickup", "wait_s"), ("request to delivery", "delivery_s")):
        p = report[key]
        table.add_row(
            name,
            "–" if p["p50"] is None else f"p50 {p['p50']:.0f} s, p95 {p['p95']:.0f} s, max {p['max']:.0f} s",
        )
    table.add_row("robots stranded", str(report["robots_stranded"]))
    table.add_row(
        "contacts",
        f"{report['robot_contacts']} robot, {report['person_contacts']} person, {report['collisions']} wall",
    )
    factor = report["day_s"] / report["wall_s"] if report["wall_s"] > 0 else 0.0
    table.add_row(
        "day / wall time",
        f"{report['day_s'] / 3600:.2f} h in {report['wall_s']:.0f} s ({factor:.1f}× real time)",
    )
    robot_hours = report["robots"] * report["day_s"] / 3600
    table.add_row(
        "CPU time",
        f"{report['cpu_s']:.0f} s ({report['cpu_s'] / robot_hours:.0f} s a robot-hour)"
        if robot_hours
        else "-",
    )
    out.print(table)
    robots = Table(title="robots")
    for column in ("robot", "delivered", "utilisation", "charging", "battery", "stranded"):
        robots.add_column(column)
    for r in report["per_robot"]:
        battery = "–" if r["battery_fraction"] is None else f"{100 * r['battery_fraction']:.0f} %"
        robots.add_row(
            r["robot"],
            str(r["delivered"]),
            f"{100 * r['utilisation']:.0f} %",
            f"{r['charging_s'] / 60:.0f} min",
            battery,
            "yes" if r["stranded"] else "no",
        )
    out.print(robots)
    return 0
