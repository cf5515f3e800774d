"""Map tooling at scale: load + validate, ``show`` and ``render`` on generated grid maps.

    python -m benchmarks.map_scale [--sizes 500 2000 5000] [--only load show render] [--json]

Each map is a grid of ``n`` junctions, 10 m apart, in rows of ``ceil(sqrt(n))`` (the last row
partial), every junction with a beacon and a hallway length and width: deterministic, and valid.
``load`` is :func:`mapping.store.load` with ``require_valid``; ``show`` is what ``mailbot-map
show`` prints (the drawing and the listing); ``render`` writes a PNG into a temporary directory.
Each figure is the best of ``--repeat`` runs (1 by default: the render of 5000 junctions is the
slow one).

Targets (5000 junctions): load + validate under 3 s, show under 2 s, render under 15 s.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from mapping import store
from mapping.formats import Dialect, write_beacons, write_hallways, write_junctions
from mapping.model import Exit, Hallway, Junction, TunnelMap

SPACING_M = 10.0
SIZES = (500, 2000, 5000)
STAGES = ("load", "show", "render")
TARGETS_S = {"load": 3.0, "show": 2.0, "render": 15.0}  # at 5000 junctions


def grid_map(directory: Path, count: int) -> None:
    """Write a valid map of ``count`` junctions on a grid (see the module docstring)."""
    cols = math.ceil(math.sqrt(count))
    cells = {(i // cols, i % cols): f"r{i // cols}c{i % cols}" for i in range(count)}
    junctions: list[Junction] = []
    hallways: list[Hallway] = []
    beacons: dict[str, str] = {}
    for index, ((r, c), here) in enumerate(cells.items()):
        exits = [Exit(), Exit(), Exit(), Exit()]
        for side, (dr, dc) in enumerate(((1, 0), (0, 1), (-1, 0), (0, -1))):  # N E S W
            there = cells.get((r + dr, c + dc))
            if there is not None:
                exits[side] = Exit(f"b{there}", there)
        junctions.append(
            Junction(
                here,
                name=f"Hall {here}" if index % 10 == 0 else None,
                position=(c * SPACING_M, r * SPACING_M),
                station=(r + c) % 7 == 0,
                dock=index % 97 == 0,
                exits=(exits[0], exits[1], exits[2], exits[3]),
            )
        )
        beacons[f"b{here}"] = ":".join(f"{b:02x}" for b in (0xD0, 0x6A, *index.to_bytes(4, "big")))
        for dr, dc in ((1, 0), (0, 1)):
            there = cells.get((r + dr, c + dc))
            if there is not None:
                hallways.append(Hallway(here, there, SPACING_M + (index % 3) * 0.5, 2.0 + (index % 5) * 0.4))
    (directory / store.JUNCTIONS_FILE).write_bytes(write_junctions(junctions, Dialect(), extended=True))
    (directory / store.BEACONS_FILE).write_bytes(write_beacons(beacons, Dialect(header=False)))
    (directory / store.HALLWAYS_FILE).write_bytes(write_hallways(hallways, Dialect()))


def _timed(action: Callable[[], object]) -> float:
    start = time.perf_counter()
    action()
    return time.perf_counter() - start


def _show(tmap: TunnelMap) -> str:
    from mapping.terminal import describe, draw

    return draw(tmap) + "\n\n" + describe(tmap)


def run(count: int, stages: tuple[str, ...], repeat: int) -> dict[str, float | int]:
    from mapping.render import render_map

    figures: dict[str, float | int] = {"junctions": count}
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(tmp)
        grid_map(directory, count)
        tmap = store.load(directory).require_valid()
        figures["hallways"] = tmap.graph.number_of_edges()
        actions: dict[str, Callable[[], object]] = {
            "load": lambda: store.load(directory).require_valid(),
            "show": lambda: _show(tmap),
            "render": lambda: render_map(tmap, directory / "map.png", title="benchmark"),
        }
        for stage in stages:
            if stage != "load":
                tmap = store.load(directory).require_valid()  # a fresh map: no cached graph
            figures[f"{stage}_s"] = min(_timed(actions[stage]) for _ in range(repeat))
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.map_scale", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--sizes", type=int, nargs="+", default=list(SIZES), metavar="N")
    parser.add_argument("--only", nargs="+", choices=STAGES, default=list(STAGES), metavar="STAGE")
    parser.add_argument("--repeat", type=int, default=1, help="runs per figure; the best is kept")
    parser.add_argument("--json", action="store_true", help="one JSON object per size")
    args = parser.parse_args()
    stages = tuple(s for s in STAGES if s in args.only)
    rows = [run(n, stages, max(1, args.repeat)) for n in args.sizes]
    if args.json:
        for row in rows:
            print(json.dumps(row))
        return
    from rich.console import Console
    from rich.table import Table

    table = Table(title="map tooling at scale (seconds; targets at 5000 junctions)")
    table.add_column("junctions", justify="right")
    table.add_column("hallways", justify="right")
    for stage in stages:
        table.add_column(f"{stage} (< {TARGETS_S[stage]:g} s)", justify="right")
    for row in rows:
        table.add_row(
            str(row["junctions"]), str(row["hallways"]), *(f"{float(row[f'{s}_s']):.3f}" for s in stages)
        )
    Console().print(table)


if __name__ == "__main__":
    main()
