"""``mailbot bench``: success rates over many simulated runs (the machinery is ``mailbot.bench``).

* ``intersections``: one randomised junction per trial (hallway widths and lengths, the robot's
  offset from the wall and its heading), for each action the planner can ask for. A trial
  succeeds when the robot delivers to the junction beyond with no collision.
* ``delivery``: ``simulate()`` for every ordered pair of a map's stations (or a seeded sample).
* ``stack``: one delivery with people about, timed: the whole stack's real-time factor on one
  core, and with ``--profile`` where its time goes (``mailbot.bench.speed``).

Runs go to a process pool (``--workers``); every trial's numbers come from the seed and the
trial's index alone, so the results do not depend on the number of workers or their timing.
Both drive with the robot's config (``mailbot.config.load()``: its IR profile, radio fit and
tuned gains); without a config file, the defaults, which is what docs/autonomy.md measured.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mailbot import config as robot_config
from mailbot.commands.args import (
    DEFAULT_MAP,
    add_noise_option,
    add_people_options,
    count,
    noise_of,
    positive_int,
    seed,
)
from mailbot.errors import MailbotError

if TYPE_CHECKING:
    from rich.console import Console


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
    inter.add_argument("--trials", type=count(1, 100_000), default=500, metavar="N")
    inter.add_argument("--seed", type=seed, default=0)
    add_noise_option(inter)
    _workers_option(inter)
    _results_option(inter, "trials")
    inter.add_argument("--json", action="store_true")
    inter.set_defaults(handler=_intersections)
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
    _workers_option(delivery)
    _results_option(delivery, "pairs")
    delivery.add_argument("--json", action="store_true")
    delivery.set_defaults(handler=_delivery)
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
    stack.set_defaults(handler=_stack)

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
    _workers_option(lineage)
    _results_option(lineage, "runs")
    lineage.add_argument("--json", action="store_true")
    lineage.set_defaults(handler=_lineage)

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
    shift.set_defaults(handler=_shift)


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


def _workers_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--workers",
        type=positive_int,
        default=os.cpu_count() or 1,
        metavar="W",
        help="processes to run in (default: one per CPU)",
    )


def _results_option(parser: argparse.ArgumentParser, jobs: str) -> None:
    parser.add_argument(
        "--results",
        type=Path,
        metavar="FILE",
        help=f"append each run to FILE as a JSON line as it ends; when FILE holds part of the same "
        f"measurement (same code, options and {jobs}), run only the {jobs} it lacks",
    )


def _run_recorded(
    args: argparse.Namespace,
    header: dict[str, Any],
    *,
    config: robot_config.Config,
    work: Callable[[Any], dict[str, Any]],
    jobs: Sequence[Any],
    check: Callable[[dict[str, Any]], str | None],
    console: Console,
    noun: str,
) -> list[dict[str, Any]]:
    """``work`` over the ``jobs`` that ``--results`` does not hold yet, each run written there as
    it ends; every job's run, in order. ``header`` gains the hash of ``config`` (the one the
    jobs drive with) and the code's."""
    from mailbot.bench.pool import run_all
    from mailbot.bench.results import ResultsFile, code_identity

    header = {**header, "config": hashlib.sha256(repr(config).encode()).hexdigest()[:16], **code_identity()}
    with ResultsFile(args.results, header, check) as results:
        todo = results.pending()
        run_all(
            work,
            [jobs[i] for i in todo],
            args.workers,
            console=None if args.json else console,
            description=f"{len(todo)} of {len(jobs)} {noun}",
            on_result=lambda k, run: results.add(todo[k], run),
        )
        return results.runs()


def _intersections(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from mailbot.bench.trials import draw_trials, intersections_report, run_trial, trial_problem

    trials = draw_trials(args.trials, args.seed)
    console = Console()
    header = {
        "bench": "intersections",
        "seed": args.seed,
        "noise": args.noise,
        "jobs": [str(t.action) for t in trials],
    }
    config = robot_config.load()
    work = functools.partial(run_trial, noise=noise_of(args), config=config)
    runs = _run_recorded(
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
            action, str(entry["trials"]), str(entry["success"]), _rate(entry["success"], entry["trials"])
        )
    table.add_section()
    table.add_row("all", str(report["trials"]), str(total), _rate(total, report["trials"]))
    console.print(table)
    return 0


def _delivery(args: argparse.Namespace) -> int:
    from rich.console import Console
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
    console = Console()
    runs = _run_recorded(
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
    table.add_row("delivered", f"{report['delivered']} ({_rate(report['delivered'], report['pairs'])})")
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


def _rate(k: int, n: int) -> str:
    return f"{100 * k / n:.1f} %" if n else "–"


def _lineage(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from mailbot.bench import lineage, lineage_report

    jobs = lineage.draw_jobs(args.runs, args.seed)
    console = Console()
    header = {
        "bench": "lineage",
        "seed": args.seed,
        "jobs": [f"{j.controller}/{j.scenario}/{j.run}" for j in jobs],
    }
    config = robot_config.load()
    runs = _run_recorded(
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


def _stack(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from mailbot.bench.delivery import load_map
    from mailbot.bench.speed import profiled_delivery, timed_delivery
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
    console = Console()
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


def _shift(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
    from rich.table import Table

    from mailbot.bench.delivery import load_map
    from mailbot.bench.shift import ShiftPlan, run_shift, start_places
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
    console = Console(stderr=True)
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
    out = Console()
    table = Table(
        title=f"shift on {args.map}: {plan.robots} robots, {plan.hours:g} h, {plan.requests_per_hour:g}/h"
    )
    table.add_column("")
    table.add_column("", justify="right")
    table.show_header = False
    table.add_row("requests", str(report["requests"]))
    table.add_row("delivered", f"{report['delivered']} ({_rate(report['delivered'], report['requests'])})")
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
