"""``mailbot sim``: one simulated delivery between two junctions of a map.

On a terminal a progress bar follows the run and a table sums it up; ``--json`` prints the summary
``simulate()`` returns, and nothing else, on stdout. Exit 0 when the mail was delivered, 1 when the
delivery failed (the reason goes to stderr) or the arguments name something that does not exist,
2 for malformed arguments.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from mailbot.commands.args import (
    DEFAULT_MAP,
    add_noise_option,
    add_people_options,
    add_record_options,
    noise_of,
    record_path,
    seed,
    speed,
)
from mailbot.errors import MailbotError

if TYPE_CHECKING:
    from rich.console import Console
    from rich.table import Table

    from mailbot.simulation import RunSummary
    from mapping.model import TunnelMap

#: The ``progress`` callback of ``simulate()``: (distance driven, route length), metres.
Progress = Callable[[float, float], None]


def register(verbs: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    sim = verbs.add_parser(
        "sim",
        help="simulate one delivery",
        description="Simulate one delivery between two junctions of a map (default: its first two "
        "stations). Exit 0 when delivered, 1 when the delivery failed.",
    )
    sim.add_argument("--map", default=DEFAULT_MAP, metavar="MAP", help="map directory, CSV or bundled name")
    sim.add_argument("--from", dest="origin", metavar="A", help="start junction (id or name)")
    sim.add_argument("--to", dest="destination", metavar="B", help="destination junction (id or name)")
    sim.add_argument("--seed", type=seed, default=0)
    add_noise_option(sim)
    add_people_options(sim)
    sim.add_argument("--max-speed", type=speed, default=0.45, metavar="V", help="m/s (default 0.45)")
    sim.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    sim.add_argument("--plot", metavar="FILE", help="draw the run to FILE.png or FILE.svg")
    add_record_options(sim)
    sim.set_defaults(handler=_sim, usage_error=sim.error)


def endpoints(tmap: TunnelMap, origin: str | None, destination: str | None) -> tuple[str, str]:
    """Junction ids for --from/--to; a missing one is the map's first station (in file order) not
    already taken."""
    a = tmap.junction(origin).id if origin is not None else None
    b = tmap.junction(destination).id if destination is not None else None
    stations = [j.id for j in tmap.junctions.values() if j.station]
    if a is None:
        a = next((s for s in stations if s != b), None)
    if b is None:
        b = next((s for s in stations if s != a), None)
    if a is None or b is None:
        raise MailbotError("the map has fewer than two stations: give --from and --to")
    if a == b:
        raise MailbotError(f"--from and --to are both {a!r}: nothing to deliver")
    return a, b


def check_simulable(tmap: TunnelMap, path: tuple[str, ...]) -> None:
    unplaced = [jid for jid in path if tmap.junctions[jid].position is None]
    if unplaced:
        raise MailbotError(
            f"junction {unplaced[0]!r} has no position: the simulator needs a map drawn to scale "
            "(X and Y for every junction on the route)"
        )


def _sim(args: argparse.Namespace) -> int:
    from mailbot import config as robot_config
    from mailbot.commands.output import data_console
    from mailbot.simulation import Trace, simulate
    from mailbot.stack import route_length_m
    from mapping import store
    from mapping.geometry import build_geometry
    from mapping.planner import plan

    record = record_path(args)
    plot_path = Path(args.plot) if args.plot else None
    if plot_path is not None:
        from mailbot.plot import check_plot_path

        check_plot_path(plot_path)
    config = robot_config.load()  # the robot's own: its IR profile, radio fit and tuned gains
    tmap = store.load(args.map).require_valid()
    origin, destination = endpoints(tmap, args.origin, args.destination)
    route = plan(tmap, origin, destination)
    check_simulable(tmap, route.path)
    trace = Trace() if plot_path is not None else None
    console = data_console()

    def run(progress: Progress | None) -> RunSummary:
        return simulate(
            tmap,
            origin,
            destination,
            seed=args.seed,
            noise=noise_of(args),
            pedestrians=args.pedestrians,
            crowd=args.crowd,
            max_speed=args.max_speed,
            config=config,
            record=record,
            record_every=args.record_every or 1,
            progress=progress,
            trace=trace,
        )

    if args.json:
        summary = run(None)
    else:
        summary = _with_bar(
            console, f"delivering {origin} → {destination}", route_length_m(route, build_geometry(tmap)), run
        )
    if plot_path is not None and trace is not None:
        from mailbot.plot import plot_run

        plot_run(tmap, summary, trace, plot_path)
    if args.json:
        print(json.dumps(summary.to_json()))
    else:
        console.print(summary_table(summary))
        if plot_path is not None:
            console.print(f"plot: {plot_path}")
        if record is not None:
            console.print(f"record: {record}")
    if not summary.delivered:
        print(f"mailbot sim: delivery failed: {summary.reason}", file=sys.stderr)
        return 1
    return 0


def _with_bar(
    console: Console, description: str, length: float, run: Callable[[Progress | None], RunSummary]
) -> RunSummary:
    """Run with a progress bar of distance driven against route length (none off a terminal)."""
    from rich import progress as rp

    with rp.Progress(
        rp.TextColumn("{task.description}", markup=False),
        rp.BarColumn(),
        rp.TextColumn("{task.fields[driven]:.0f} / {task.total:.0f} m"),
        rp.TimeRemainingColumn(),
        console=console,
        disable=not console.is_terminal,
    ) as bar:
        task = bar.add_task(description, total=max(length, 1.0), driven=0.0)

        def progress(travelled: float, length: float) -> None:
            bar.update(task, total=length, completed=min(travelled, length), driven=travelled)

        summary = run(progress)
        bar.update(task, driven=summary.distance_m)
        if summary.delivered:
            bar.update(task, completed=bar.tasks[0].total)
    return summary


def _metres(value: float | None) -> str:
    return "–" if value is None else f"{value:.3f} m"


def summary_table(summary: RunSummary) -> Table:
    from rich.table import Table
    from rich.text import Text

    outcome = Text(summary.outcome, style="green" if summary.delivered else "red")
    table = Table(title=f"{summary.origin} → {summary.destination}", show_header=False)
    table.add_column("", style="bold")
    table.add_column("")
    rows: list[tuple[str, str | Text]] = [
        ("outcome", outcome),
        ("reason", summary.reason),
        ("path", " → ".join(summary.path)),
        ("sim time", f"{summary.sim_time_s:.1f} s"),
        ("wall time", f"{summary.wall_time_s:.2f} s"),
        ("distance", f"{summary.distance_m:.1f} m"),
        ("mean speed", f"{summary.mean_speed_mps:.3f} m/s"),
        ("collisions", str(summary.collisions)),
        ("min clearance", _metres(summary.min_clearance_m)),
        ("person contacts", str(summary.person_contacts)),
        ("min clearance to people", _metres(summary.min_person_clearance_m)),
        ("on a dock", "yes" if summary.docked else "no"),
    ]
    if summary.battery_fraction is not None:
        rows.append(("battery", f"{summary.battery_fraction:.0%}"))
    for report in summary.junctions:
        ok = Text("ok", style="green") if report.get("ok") else Text("not ok", style="red")
        rows.append((f"junction {report.get('junction')}", Text.assemble(f"{report.get('action')}, ", ok)))
    for key, value in rows:
        table.add_row(key, value)
    return table
