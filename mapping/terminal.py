"""Plain-text views of a map for the terminal: a character drawing, an adjacency listing, a route.

Everything here returns uncoloured text with no line longer than the width asked for, so it reads
the same over SSH to the robot, in a log, or in a test; a caller may add colour. A map whose
junctions all have positions is drawn on a character grid; any other map has no geometry worth
drawing, so its sides are listed instead.
"""

from __future__ import annotations

import math
import string
import textwrap
from collections.abc import Iterable

from mapping.formats import format_number
from mapping.model import SIDES, Junction, Side, TunnelMap
from mapping.planner import Route

ROUTE_CHAR = "#"
EDGE_CHAR = "."
_KEY_ALPHABET = string.ascii_uppercase + string.ascii_lowercase + string.digits


def junction_keys(tmap: TunnelMap) -> dict[str, str]:
    """One-character keys (A-Z, a-z, 0-9) in file order; past 62 junctions, keys of as many
    capitals as it takes to give each its own (two up to 676 junctions, three up to 17,576)."""
    ids = list(tmap.junctions)
    if len(ids) <= len(_KEY_ALPHABET):
        return {jid: _KEY_ALPHABET[i] for i, jid in enumerate(ids)}
    letters = string.ascii_uppercase
    n = len(letters)
    size = 2
    while n**size < len(ids):
        size += 1
    return {
        jid: "".join(letters[i // n**place % n] for place in range(size - 1, -1, -1))
        for i, jid in enumerate(ids)
    }


def draw(tmap: TunnelMap, route: Route | None = None, width: int = 78, height: int = 22) -> str:
    """The map on a ``width`` by ``height`` character grid, then a legend; a listing without positions.

    Characters are about twice as tall as wide, so a metre takes twice as many columns as rows.
    Route hallways are drawn last, in ``#``, so they stay visible where hallways cross. Below 10
    columns nothing is legible, so narrower widths are treated as 10.
    """
    width = max(width, 10)
    junctions = list(tmap.junctions.values())
    if not junctions:
        return "(no junctions)"
    if any(j.position is None for j in junctions):
        missing = sum(j.position is None for j in junctions)
        head = (
            "no positions"
            if missing == len(junctions)
            else f"{missing} of {len(junctions)} junctions have no position"
        )
        lines = [_fit(f"{head}: adjacency instead of a drawing", width), *_adjacency(tmap, width)]
    else:
        keys = junction_keys(tmap)
        lines = [*_grid(tmap, keys, route, width, max(height, 3)), "", *_legend(tmap, keys, width)]
    if route is not None:
        lines += _wrap(f"route {' → '.join(route.path)}, {_length(route)}", width, "  ")
    return "\n".join(lines)


# ------------------------------------------------------------------- grid


def _grid(tmap: TunnelMap, keys: dict[str, str], route: Route | None, width: int, height: int) -> list[str]:
    keylen = max(len(k) for k in keys.values())
    # Leave room round the edge for the dots of sides that leave the mapped area.
    stubs = any(other not in tmap.junctions for j in tmap.junctions.values() for _, other in j.neighbours())
    pad_c, pad_r = (3, 1) if stubs and width >= 30 and height >= 8 else (0, 0)
    inner = _cells(tmap, width - keylen + 1 - 2 * pad_c, height - 2 * pad_r)
    cells = {jid: (col + pad_c, row + pad_r) for jid, (col, row) in inner.items()}
    grid = [[" "] * width for _ in range(height)]
    on_route: set[frozenset[str]] = set()
    if route is not None:
        on_route = {frozenset(pair) for pair in zip(route.path, route.path[1:], strict=False)}
    for junction in tmap.junctions.values():
        for side, other in junction.neighbours():
            if other not in tmap.junctions:
                _stub(grid, cells[junction.id], junction, side)
    edges = sorted(tmap.graph.edges, key=lambda e: frozenset(e) in on_route)
    for a, b in edges:
        char = ROUTE_CHAR if frozenset((a, b)) in on_route else None
        for col, row, slope in _line(cells[a], cells[b]):
            grid[row][col] = char or slope
    for jid, (col, row) in cells.items():
        for i, ch in enumerate(keys[jid]):
            if col + i < width:
                grid[row][col + i] = ch
    lines = ["".join(row).rstrip() for row in grid]
    while lines and not lines[-1]:
        lines.pop()
    while lines and not lines[0]:
        lines.pop(0)
    return lines


def _cells(tmap: TunnelMap, cols: int, rows: int) -> dict[str, tuple[int, int]]:
    """Grid cells for the junctions, nudged apart where two would share a cell."""
    points = {jid: j.position for jid, j in tmap.junctions.items() if j.position is not None}
    xs = [p[0] for p in points.values()]
    ys = [p[1] for p in points.values()]
    span_x, span_y = max(xs) - min(xs), max(ys) - min(ys)
    scales = [
        (cols - 1) / span_x if span_x > 0 else math.inf,
        2 * (rows - 1) / span_y if span_y > 0 else math.inf,
    ]
    scale = min(scales) if min(scales) < math.inf else 0.0
    cells: dict[str, tuple[int, int]] = {}
    taken: set[tuple[int, int]] = set()
    min_x, max_y = min(xs), max(ys)  # once: recomputed per junction they made the layout quadratic
    for jid, (x, y) in points.items():
        col, row = round((x - min_x) * scale), round((max_y - y) * scale / 2)
        near = sorted(
            (
                (c, r)
                for c in range(max(0, col - 2), min(cols, col + 3))
                for r in range(max(0, row - 1), min(rows, row + 2))
            ),
            key=lambda cell: (abs(cell[0] - col) + 2 * abs(cell[1] - row), cell),
        )
        cell = next((c for c in near if c not in taken), (col, row))
        cells[jid] = cell
        taken.add(cell)
    return cells


def _line(start: tuple[int, int], end: tuple[int, int]) -> Iterable[tuple[int, int, str]]:
    """Bresenham's cells strictly between two junction cells, with the character for the slope."""
    (c0, r0), (c1, r1) = start, end
    dc, dr = abs(c1 - c0), -abs(r1 - r0)
    sc, sr = (1 if c1 > c0 else -1), (1 if r1 > r0 else -1)
    angle = math.degrees(math.atan2(2 * abs(r1 - r0), abs(c1 - c0)))  # as seen: rows are twice as tall
    slope = "-" if angle < 22.5 else "|" if angle > 67.5 else ("\\" if sc == sr else "/")
    err, col, row = dc + dr, c0, r0
    while (col, row) != (c1, r1):
        doubled = 2 * err
        if doubled >= dr:
            err += dr
            col += sc
        if doubled <= dc:
            err += dc
            row += sr
        if (col, row) != (c1, r1):
            yield col, row, slope


def _stub(grid: list[list[str]], cell: tuple[int, int], junction: Junction, side: Side) -> None:
    """A few dots along the side that leaves the mapped area, where nothing else is drawn."""
    ux, uy = junction.side_direction(side)
    end = (cell[0] + round(3 * ux), cell[1] - round(1.5 * uy))
    for col, row in [(c, r) for c, r, _ in _line(cell, end)] + [end] if end != cell else []:
        if 0 <= row < len(grid) and 0 <= col < len(grid[row]) and grid[row][col] == " ":
            grid[row][col] = EDGE_CHAR


def _legend(tmap: TunnelMap, keys: dict[str, str], width: int) -> list[str]:
    rows = [
        (keys[j.id], j.id, j.name or "", _flags(j), _beacon_text(tmap, j.id)) for j in tmap.junctions.values()
    ]
    widths = [max(len(row[i]) for row in rows) for i in range(4)]
    return [
        _fit("  ".join(cell.ljust(w) for cell, w in zip(row[:4], widths, strict=True)) + "  " + row[4], width)
        for row in rows
    ]


# ---------------------------------------------------------------- listings


def _adjacency(tmap: TunnelMap, width: int) -> list[str]:
    """One line per junction: id, name, flags, then ``N→x E→y …`` for the sides that lead anywhere."""
    idw = max(len(j.id) for j in tmap.junctions.values())
    lines = []
    for j in tmap.junctions.values():
        head = " ".join(part for part in (j.id.ljust(idw), j.name or "", _flags(j)) if part)
        sides = " ".join(f"{side.value}→{other}" for side, other in j.neighbours()) or "(no hallways)"
        lines += _wrap(f"{head}  {sides}", width, " " * (idw + 2))
    return lines


def describe(tmap: TunnelMap, width: int = 78) -> str:
    """Every junction with what each side leads to, so a map can be checked against the tunnels."""
    hallways = tmap.graph.number_of_edges()
    lines = [
        _fit(
            f"{_count(len(tmap.junctions), 'junction')}, {_count(hallways, 'hallway')}, "
            f"{_count(len(tmap.beacons), 'beacon')} listed",
            width,
        )
    ]
    for j in tmap.junctions.values():
        name = f'"{j.name}"' if j.name else ""
        head = " ".join(part for part in (j.id, name, _flags(j), _beacon_text(tmap, j.id, mac=True)) if part)
        if j.position is not None:
            head += f"  at ({format_number(j.position[0])}, {format_number(j.position[1])})"
        lines += _wrap(head, width, "    ")
        sides = [side for side in SIDES if not j.exit(side).is_empty]
        for side in sides:
            lines += _wrap(_side_text(tmap, j, side), width, "        ")
        if not sides:
            lines.append("  (no hallways)")
    return "\n".join(lines)


def _side_text(tmap: TunnelMap, junction: Junction, side: Side) -> str:
    exit_ = junction.exit(side)
    other = tmap.junctions.get(exit_.neighbour) if exit_.neighbour is not None else None
    if exit_.neighbour is None:
        target = "nothing"
    elif other is None:
        target = f"{exit_.neighbour} (edge of the mapped area)"
    else:
        target = exit_.neighbour + (f' "{other.name}"' if other.name else "")
    parts = [f"  {side.value} → {target}"]
    if other is not None:
        if not tmap.graph.has_edge(junction.id, other.id):
            parts.append(f"(no side of {other.id} leads back)")
        hallway = tmap.hallway(junction.id, other.id)
        length, wide = (hallway.length_m, hallway.width_m) if hallway is not None else (None, None)
        size = [
            f"{format_number(v)} m {what}" for v, what in ((length, "long"), (wide, "wide")) if v is not None
        ]
        if size:
            parts.append(", ".join(size))
    if exit_.beacon is not None:
        parts.append(f"beacon {exit_.beacon}")
    return "  ".join(parts)


def describe_route(route: Route, tmap: TunnelMap | None = None, width: int = 78) -> str:
    """The steps as the robot takes them, with junction names when the map is given."""

    def name(jid: str) -> str:
        junction = tmap.junctions.get(jid) if tmap is not None else None
        return f'{jid} "{junction.name}"' if junction is not None and junction.name else jid

    if len(route.path) == 1:
        return "\n".join(_wrap(f"already at {name(route.origin)}; {_length(route)}", width, "  "))
    start = f"from {name(route.origin)}"
    if route.depart is not None:
        start += f", leave by {route.depart.word}"
    lines = _wrap(start, width, "  ")
    names = [name(step.junction) for step in route.steps]
    namew = max((len(n) for n in names), default=0)
    for step, label in zip(route.steps, names, strict=True):
        beacon = f"beacon {step.beacon}" if step.beacon is not None else "no beacon"
        lines.append(_fit(f"  {label.ljust(namew)}  {str(step.action).ljust(8)}  {beacon}", width))
    lines.append(_fit(f"total {_length(route)}", width))
    return "\n".join(lines)


# ----------------------------------------------------------------- helpers


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'' if n == 1 else 's'}"


def _flags(junction: Junction) -> str:
    return " ".join(flag for flag, on in (("[station]", junction.station), ("[dock]", junction.dock)) if on)


def _beacon_text(tmap: TunnelMap, jid: str, mac: bool = False) -> str:
    beacon = tmap.junction_beacon(jid)
    if beacon is None:
        return ""
    address = tmap.beacons.get(beacon) if mac else None
    return f"beacon {beacon}" + (f" ({address})" if address else "")


def _length(route: Route) -> str:
    return f"{format_number(route.length_m)} m" if route.length_m is not None else "length unknown"


def _fit(line: str, width: int) -> str:
    line = line.rstrip()
    return line if len(line) <= width else line[: width - 1] + "…"


#: What textwrap turns into spaces (or tab stops) before wrapping; a line without them that fits
#: comes out of textwrap as it went in, less trailing spaces, which :func:`_fit` drops anyway.
_REWRITTEN_WHITESPACE = frozenset("\t\n\x0b\x0c\r")


def _wrap(text: str, width: int, indent: str) -> list[str]:
    """Wrap at spaces only, keeping ``N→x`` pairs and names whole where they fit."""
    if len(text) <= width and _REWRITTEN_WHITESPACE.isdisjoint(text):
        return [_fit(text, width)]  # most lines fit; textwrap costs most of a big map's listing
    wrapped = textwrap.wrap(text, width, subsequent_indent=indent, break_on_hyphens=False) or [""]
    return [_fit(line, width) for line in wrapped]
