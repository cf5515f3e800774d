"""Simulator and perception benchmarks (issue 3).

    python -m benchmarks.perception speed   [--seconds 300] [--repeat 5] [--json]
    python -m benchmarks.perception wall    [--runs 5] [--json]
    python -m benchmarks.perception beacon  [--passes 60] [--json]

``speed``: the simulated Create 2 on the bundled carleton map with perception running, driven
open loop 15 cm from the right wall down the Canal–Nicol hallway, hearing both beacons;
simulated seconds per wall-clock second.
``wall``: wall-estimate error against ground truth while weaving along a straight wall, for each
IR profile at 0.2, 0.35 and 0.45 m/s, on a flat wall and on one of 0.25 m facets displaced by
5 mm (truth: the wall's mean line). Errors are over ticks where the estimate is marked visible.
``beacon``: passes by a beacon at the seed's drop-out rate (12.4 %), at a random lateral offset
and speed, with the world's spatial fading (3 dB over about 1 m) on top of per-packet noise;
error = distance along the path between where the robot was at the reported ``peak_t`` and its
true closest approach.

Targets: wall RMSE ≤ 1.0 cm at 0.35 m/s with gp2y0a41; median closest-approach error ≤ 1.0 m;
speed ≥ 200× real time. Every run is seeded, so the figures repeat exactly.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from dataclasses import replace
from typing import Any

import numpy as np
from shapely.geometry import LineString, MultiLineString, Polygon

from mailbot.clock import SimClock
from mailbot.config import BleConfig, Config, IrConfig
from mailbot.messages import BeaconEventKind, DriveCommand
from mailbot.perception.pipeline import Perception
from mailbot.sim.robot import SimRobot, TruePose
from mailbot.sim.world import World
from mapping import store
from mapping.geometry import build_geometry
from mapping.model import Exit, Hallway, Junction, Side, TunnelMap, hallway_key

STEP_S = 0.015
SPEEDS = (0.2, 0.35, 0.45)
PROFILES = ("gp2y0a41", "gp2y0a21", "lineage")
#: The seed's consistency factor averaged over people / no people: 87.6 % received.
SEED_RECEPTION = 0.876


def _speed_run(seconds: float) -> tuple[float, float, int, int]:
    """(wall seconds, CPU seconds, beacon packets, collisions) for one seeded run."""
    tmap = store.load("carleton").require_valid()
    world = World(tmap, fading_rng=np.random.default_rng(1))
    # Canal–Nicol (100 m, a beacon at each end): 300 s at 0.3 m/s stays inside it.
    x, y, heading = world.geometry.hallway_pose("Canal", "Nicol", 3.0, 0.17 + 0.15)
    clock, config = SimClock(), Config()
    robot = SimRobot(world, clock, np.random.default_rng(0), start=TruePose(x, y, heading), config=config)
    robot.start()
    robot.full()
    perception = Perception(config, tmap.beacon_macs(), profile=robot.ir_profile)
    robot.drive(DriveCommand(0.3, 0.0))
    packets = 0
    wall0, cpu0 = time.perf_counter(), time.process_time()
    for _ in range(round(seconds / STEP_S)):
        clock.advance(STEP_S)
        frame = robot.read()
        packets += len(frame.beacons)
        perception.update(frame)
    return time.perf_counter() - wall0, time.process_time() - cpu0, packets, robot.collisions


def speed(seconds: float, repeat: int) -> dict[str, Any]:
    """Best and median of ``repeat`` identical runs: the machine is shared, so single runs vary
    by ±30 %; the best run is the one least disturbed (as timeit reports)."""
    runs = [_speed_run(seconds) for _ in range(repeat)]
    sim_s = round(seconds / STEP_S) * STEP_S
    walls = sorted(r[0] for r in runs)
    return {
        "sim_s": sim_s,
        "runs": repeat,
        "real_time_factor_best": sim_s / walls[0],
        "real_time_factor_median": sim_s / statistics.median(walls),
        "cpu_real_time_factor_best": sim_s / min(r[1] for r in runs),
        "tick_us_best": walls[0] / round(seconds / STEP_S) * 1e6,
        "beacon_packets": runs[0][2],
        "collisions": runs[0][3],
    }


def _straight_wall(length: float = 60.0, width: float = 2.0) -> TunnelMap:
    a = Junction("A", position=(0.0, 0.0)).with_exit(Side.E, Exit(None, "B"))
    b = Junction("B", position=(length, 0.0)).with_exit(Side.W, Exit(None, "A"))
    return TunnelMap(
        junctions={"A": a, "B": b}, hallways={hallway_key("A", "B"): Hallway("A", "B", length, width)}
    )


def _rough_world(tmap: TunnelMap, roughness_m: float, seed: int) -> World:
    """The straight hallway with its right wall (y = -1) made of 0.25 m facets, each displaced by
    N(0, roughness): tiles, paint and conduit, which a real tunnel wall has and a map does not."""
    geometry = build_geometry(tmap)
    if roughness_m == 0:
        return World(tmap, geometry)
    rng = np.random.default_rng(1000 + seed)
    minx, _, maxx, _ = geometry.free_space.bounds
    xs = np.arange(minx, maxx + 0.25, 0.25)
    wall = [(float(x), -1.0 + float(rng.normal(0, roughness_m))) for x in xs]
    free = Polygon([*wall, (maxx, 1.0), (minx, 1.0)])
    walls = MultiLineString([LineString(free.exterior.coords)])
    return World(tmap, replace(geometry, free_space=free, walls=walls))


def wall(runs: int) -> list[dict[str, Any]]:
    tmap = _straight_wall()
    rows = []
    for profile, roughness in [(p, 0.0) for p in PROFILES] + [(p, 0.005) for p in PROFILES]:
        setpoint = 0.15 if profile != "gp2y0a21" else 0.25
        for v in SPEEDS:
            d_err: list[float] = []
            a_err: list[float] = []
            ticks = visible = 0
            for run in range(runs):
                config = Config(ir=IrConfig(profile=profile))
                clock = SimClock()
                y0 = -1.0 + 0.17 + setpoint
                robot = SimRobot(
                    _rough_world(tmap, roughness, run),
                    clock,
                    np.random.default_rng(run),
                    start=TruePose(2.0, y0, 0.0),
                    config=config,
                )
                robot.start()
                robot.full()
                perception = Perception(config, {}, profile=robot.ir_profile)
                # Steered on the ground truth (this measures the estimate, not a controller): hold
                # the setpoint while weaving ±3° at 0.25 Hz, so the angle is exercised too.
                duration = 40.0 / v
                for k in range(round(duration / STEP_S)):
                    t = k * STEP_S
                    pose = robot.truth
                    gap = pose.y + 1.0 - 0.17 - setpoint
                    wanted = math.radians(3.0) * math.sin(2 * math.pi * 0.25 * t) - max(
                        -0.2, min(0.2, 2.0 * gap)
                    )
                    robot.drive(DriveCommand(v, 4.0 * (wanted - pose.heading)))
                    clock.advance(STEP_S)
                    estimate = perception.update(robot.read()).wall
                    if t < 1.0:
                        continue  # the filter's start-up
                    ticks += 1
                    if estimate.visible:
                        visible += 1
                        pose = robot.truth
                        d_err.append(estimate.distance_m - (pose.y + 1.0 - 0.17))
                        a_err.append(estimate.angle_rad - (-pose.heading))
            rows.append(
                {
                    "profile": profile,
                    "wall_roughness_mm": roughness * 1000,
                    "speed_mps": v,
                    "setpoint_m": setpoint,
                    "rmse_cm": 100 * math.sqrt(statistics.fmean(e * e for e in d_err)) if d_err else None,
                    "angle_rmse_deg": math.degrees(math.sqrt(statistics.fmean(e * e for e in a_err)))
                    if a_err
                    else None,
                    "visible": visible / ticks if ticks else 0.0,
                }
            )
    return rows


def beacon(passes: int) -> dict[str, Any]:
    """Drive past a beacon in the middle of a 40 m hallway."""
    a = Junction("A", position=(0.0, 0.0)).with_exit(Side.E, Exit("X", "X"))
    x = (
        Junction("X", position=(20.0, 0.0))
        .with_exit(Side.W, Exit(None, "A"))
        .with_exit(Side.E, Exit(None, "B"))
    )
    b = Junction("B", position=(40.0, 0.0)).with_exit(Side.W, Exit("X", "X"))
    tmap = TunnelMap(
        junctions={"A": a, "X": x, "B": b},
        hallways={
            hallway_key("A", "X"): Hallway("A", "X", 20.0, 3.0),
            hallway_key("X", "B"): Hallway("X", "B", 20.0, 3.0),
        },
        beacons={"X": "d0:6a:d2:02:42:eb"},
    )
    rng = np.random.default_rng(12345)
    errors, missed, repeated = [], 0, 0
    for run in range(passes):
        ble = replace(BleConfig(), reception=SEED_RECEPTION)
        config = Config(ble=ble)
        clock = SimClock()
        offset = float(rng.uniform(0.3, 1.3))  # lateral distance from the beacon
        v = float(rng.uniform(0.2, 0.45))
        world = World(tmap, fading_rng=np.random.default_rng(5000 + run))
        robot = SimRobot(
            world, clock, np.random.default_rng(run), start=TruePose(4.0, -offset, 0.0), config=config
        )
        robot.start()
        robot.full()
        perception = Perception(config, tmap.beacon_macs(), profile=robot.ir_profile)
        robot.drive(DriveCommand(v, 0.0))
        trail: list[tuple[float, float]] = []
        peaks: list[float] = []
        while robot.truth.x < 36.0:
            clock.advance(STEP_S)
            state = perception.update(robot.read())
            trail.append((clock.now(), robot.truth.x))
            for event in state.events:
                if event.kind is BeaconEventKind.CLOSEST and event.peak_t is not None:
                    peaks.append(event.peak_t)
        if not peaks:
            missed += 1
            continue
        repeated += len(peaks) > 1
        peak = peaks[-1]  # the pass the robot ends up believing in: the last one reported
        times = np.array([t for t, _ in trail])
        xs = np.array([p for _, p in trail])
        errors.append(abs(float(np.interp(peak, times, xs)) - 20.0))
    return {
        "passes": passes,
        "reception": SEED_RECEPTION,
        "missed": missed,
        "passes_with_repeated_closest": repeated,
        "median_error_m": statistics.median(errors) if errors else None,
        "p90_error_m": float(np.percentile(errors, 90)) if errors else None,
        "max_error_m": max(errors) if errors else None,
    }


def _table(title: str, rows: list[dict[str, Any]]) -> None:
    from rich.console import Console
    from rich.table import Table

    def cell(value: object) -> str:
        return f"{value:.3f}" if isinstance(value, float) else str(value)

    table = Table(title=title)
    if len(rows) == 1:  # one result: a row per figure reads better than one wide row
        table.add_column("figure")
        table.add_column("value", justify="right")
        for key, value in rows[0].items():
            table.add_row(key, cell(value))
    else:
        for key in rows[0]:
            table.add_column(key, justify="right")
        for row in rows:
            table.add_row(*(cell(v) for v in row.values()))
    Console().print(table)


def main() -> None:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.perception", description=__doc__.splitlines()[0]
    )
    sub = parser.add_subparsers(dest="which", required=True)
    s = sub.add_parser("speed")
    s.add_argument("--seconds", type=float, default=300.0)
    s.add_argument("--repeat", type=int, default=5)
    w = sub.add_parser("wall")
    w.add_argument("--runs", type=int, default=5)
    b = sub.add_parser("beacon")
    b.add_argument("--passes", type=int, default=60)
    for p in (s, w, b):
        p.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if args.which == "speed":
        result: Any = speed(args.seconds, args.repeat)
        rows = [result]
    elif args.which == "wall":
        result = rows = wall(args.runs)
    else:
        result = beacon(args.passes)
        rows = [result]
    if args.json:
        print(json.dumps(result))
    else:
        _table(f"perception benchmark: {args.which}", rows)


if __name__ == "__main__":
    main()
