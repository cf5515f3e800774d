"""Planner benchmark: load + validate a generated grid map, then route corner to corner.

    python -m benchmarks.planner [--side 100] [--repeat 20] [--json]

Targets (issue 2): on a 10,000-junction map, load + validate under 2 s, a route under 50 ms.
The first route after loading also builds the planner's sparse-matrix index; it is timed apart.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from mapping import store
from mapping.formats import Dialect, write_hallways, write_junctions
from mapping.model import Exit, Hallway, Junction
from mapping.planner import plan

SPACING_M = 10.0


def grid_map(directory: Path, side: int, seed: int = 0) -> tuple[str, str]:
    """Write a side×side grid (hallways 10–13 m long, 2–4 m wide); returns its two far corners."""
    rng = np.random.default_rng(seed)

    def jid(r: int, c: int) -> str:
        return f"r{r}c{c}"

    junctions = []
    hallways = []
    for r in range(side):
        for c in range(side):
            here = jid(r, c)
            exits = [Exit(), Exit(), Exit(), Exit()]
            for index, (dr, dc) in enumerate(((1, 0), (0, 1), (-1, 0), (0, -1))):  # N E S W
                rr, cc = r + dr, c + dc
                if 0 <= rr < side and 0 <= cc < side:
                    exits[index] = Exit(f"b{jid(rr, cc)}", jid(rr, cc))
            junctions.append(
                Junction(
                    here,
                    position=(c * SPACING_M, r * SPACING_M),
                    station=(r + c) % 7 == 0,
                    exits=(exits[0], exits[1], exits[2], exits[3]),
                )
            )
            for dr, dc in ((1, 0), (0, 1)):
                if r + dr < side and c + dc < side:
                    length = SPACING_M + float(rng.uniform(0, 3))
                    hallways.append(
                        Hallway(here, jid(r + dr, c + dc), round(length, 2), float(rng.uniform(2, 4)))
                    )
    (directory / store.JUNCTIONS_FILE).write_bytes(write_junctions(junctions, Dialect(), extended=True))
    (directory / store.HALLWAYS_FILE).write_bytes(write_hallways(hallways, Dialect()))
    return jid(0, 0), jid(side - 1, side - 1)


def run(side: int, repeat: int) -> dict[str, float | int]:
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(tmp)
        origin, destination = grid_map(directory, side)
        loads = []
        for _ in range(3):
            start = time.perf_counter()
            loaded = store.load(directory)
            loads.append(time.perf_counter() - start)
        tmap = loaded.require_valid()
        routes = []
        for _ in range(repeat):
            start = time.perf_counter()
            route = plan(tmap, origin, destination)
            routes.append(time.perf_counter() - start)
    return {
        "junctions": len(tmap.junctions),
        "hallways": tmap.graph.number_of_edges(),
        "load_validate_s": min(loads),
        "first_route_ms": routes[0] * 1e3,
        "route_ms_median": statistics.median(routes[1:] or routes) * 1e3,
        "route_ms_max": max(routes) * 1e3,
        "route_hops": len(route.path) - 1,
        "route_length_m": route.length_m or 0.0,
    }


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.planner", description=__doc__.splitlines()[0])
    parser.add_argument("--side", type=int, default=100, help="grid side (junctions = side²)")
    parser.add_argument("--repeat", type=int, default=20, help="corner-to-corner routes to time")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    figures = run(args.side, args.repeat)
    if args.json:
        print(json.dumps(figures))
        return
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"planner benchmark: {args.side}×{args.side} grid")
    table.add_column("figure")
    table.add_column("value", justify="right")
    table.add_column("target", justify="right")
    targets = {
        "load_validate_s": "< 2 s",
        "first_route_ms": "< 50 ms",
        "route_ms_median": "< 50 ms",
        "route_ms_max": "< 50 ms",
    }
    for key, value in figures.items():
        table.add_row(key, f"{value:.3f}" if isinstance(value, float) else str(value), targets.get(key, ""))
    Console().print(table)


if __name__ == "__main__":
    main()
