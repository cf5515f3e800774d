"""Plain-text views of a map for the terminal: a character drawing, an adjacency listing, a route.

Everything here returns uncoloured text with no line longer than the width asked for, so it reads
the same over SSH to the robot, in a log, or in a test; a caller may add colour. A map whose
junctions all have positions is drawn on a character grid; any other map has no geometry worth
drawing, so its sides are listed instead.

A drawing may show the robot, as ``@``, at a position in map metres: the frame of
:attr:`Junction.position`, which is also the frame of :mod:`mapping.geometry` (its hallway
centrelines run between the junction positions and each junction's square is centred on its
position), so a simulated or localised pose goes in as it is.
"""

from __future__ import annotations

import math
import string
import textwrap
from collections.abc import Collection, Iterable
from dataclasses import dataclass

from mapping.formats import format_number
from mapping.model import SIDES, Junction, Side, TunnelMap
from mapping.planner import Route

ROUTE_CHAR = "#"
EDGE_CHAR = "."
ROBOT_CHAR = "@"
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


def draw(
    tmap: TunnelMap,
    route: Route | None = None,
    width: int = 78,
    height: int = 22,
    *,
    robot: tuple[float, float] | None = None,
    grid_only: bool = False,
) -> str:
    """The map on a ``width`` by ``height`` character grid, then a legend; a listing without positions.

    Characters are about twice as tall as wide, so a metre takes twice as many columns as rows.
    Route hallways are drawn last, in ``#``, so they stay visible where hallways cross. Below 10
    columns nothing is legible, so narrower widths are treated as 10. A route may be a single
    junction (the robot is at its destination): no hallway is marked.

    ``robot`` is the robot's position in map metres (the frame of :attr:`Junction.position`),
    drawn as ``@`` on top of hallways and routes but never over a junction's key: see
    :func:`_robot_cell` for where it goes then, and for a position outside the map. It must be
    finite (ValueError otherwise); a map drawn as a listing has nowhere to show it, so there it
    is left out. ``grid_only`` gives the drawing alone (or the listing that stands in for it),
    without the legend and the route sentence; :func:`legend` gives the legend.
    """
    if robot is not None and not all(math.isfinite(v) for v in robot):
        raise ValueError(f"robot position {robot} is not finite")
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
        lines = _grid(tmap, keys, route, width, max(height, 3), robot=robot)
        if not grid_only:
            lines += ["", *_legend(tmap, keys, width)]
    if route is not None and not grid_only:
        lines += _wrap(f"route {' → '.join(route.path)}, {_length(route)}", width, "  ")
    return "\n".join(lines)


def legend(tmap: TunnelMap, width: int = 78) -> list[str]:
    """The lines :func:`draw` prints under the grid: each junction's key, id, name, flags and
    beacon, in file order, none longer than ``width`` (treated as 10 when narrower, as there)."""
    if not tmap.junctions:
        return []
    return _legend(tmap, junction_keys(tmap), max(width, 10))


# ------------------------------------------------------------------- grid


def _grid(
    tmap: TunnelMap,
    keys: dict[str, str],
    route: Route | None,
    width: int,
    height: int,
    *,
    robot: tuple[float, float] | None = None,
) -> list[str]:
    keylen = max(len(k) for k in keys.values())
    # Leave room round the edge for the dots of sides that leave the mapped area.
    stubs = any(other not in tmap.junctions for j in tmap.junctions.values() for _, other in j.neighbours())
    pad_c, pad_r = (3, 1) if stubs and width >= 30 and height >= 8 else (0, 0)
    points = {jid: j.position for jid, j in tmap.junctions.items() if j.position is not None}
    cols, rows = width - keylen + 1 - 2 * pad_c, height - 2 * pad_r
    projection = _Projection.fit(points.values(), cols, rows, pad_c, pad_r)
    cells = _cells(points, projection, cols, rows)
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
    key_cells: dict[tuple[int, int], tuple[float, float]] = {}  # each key's cells: its junction's position
    for jid, (col, row) in cells.items():
        for i, ch in enumerate(keys[jid]):
            if col + i < width:
                grid[row][col + i] = ch
                key_cells[col + i, row] = points[jid]
    if robot is not None:
        col, row = _robot_cell(projection, robot, key_cells, width, height)
        grid[row][col] = ROBOT_CHAR
    lines = ["".join(row).rstrip() for row in grid]
    while lines and not lines[-1]:
        lines.pop()
    while lines and not lines[0]:
        lines.pop(0)
    return lines


@dataclass(frozen=True, slots=True)
class _Projection:
    """Map metres to grid cells: ``scale`` columns (and half as many rows) a metre, the map's
    top-left corner (least x, greatest y) on cell ``(col0, row0)``; y grows up, rows down."""

    min_x: float
    max_y: float
    scale: float
    col0: int = 0
    row0: int = 0

    @classmethod
    def fit(
        cls, points: Collection[tuple[float, float]], cols: int, rows: int, col0: int = 0, row0: int = 0
    ) -> _Projection:
        """The largest scale that puts every point in ``cols`` by ``rows`` cells from the corner."""
        xs = [p[0] for p in points]
        ys = [p[1] for p in points]
        span_x, span_y = max(xs) - min(xs), max(ys) - min(ys)
        scales = [
            (cols - 1) / span_x if span_x > 0 else math.inf,
            2 * (rows - 1) / span_y if span_y > 0 else math.inf,
        ]
        scale = min(scales) if min(scales) < math.inf else 0.0
        # Once per drawing: the bounds recomputed per junction made the layout quadratic.
        return cls(min(xs), max(ys), scale, col0, row0)

    def offset(self, x: float, y: float) -> tuple[float, float]:
        """Columns right of and rows below the corner, unrounded (``col0``/``row0`` not added)."""
        return (x - self.min_x) * self.scale, (self.max_y - y) * self.scale / 2

    def cell(self, x: float, y: float) -> tuple[int, int]:
        """The grid cell (column, row) of a point; off the grid for a point outside the box fitted."""
        # Rounded before the corner is added, so a cell never depends on the padding's parity.
        col = round((x - self.min_x) * self.scale)
        row = round((self.max_y - y) * self.scale / 2)
        return col + self.col0, row + self.row0


def _cells(
    points: dict[str, tuple[float, float]], projection: _Projection, cols: int, rows: int
) -> dict[str, tuple[int, int]]:
    """Grid cells for the junctions, nudged apart (within ``cols`` by ``rows`` from the corner)
    where two would share a cell."""
    cells: dict[str, tuple[int, int]] = {}
    taken: set[tuple[int, int]] = set()
    left, top = projection.col0, projection.row0
    right, bottom = left + cols, top + rows
    for jid, (x, y) in points.items():
        col, row = projection.cell(x, y)
        near = sorted(
            (
                (c, r)
                for c in range(max(left, col - 2), min(right, col + 3))
                for r in range(max(top, row - 1), min(bottom, row + 2))
            ),
            key=lambda cell: (abs(cell[0] - col) + 2 * abs(cell[1] - row), cell),
        )
        cell = next((c for c in near if c not in taken), (col, row))
        cells[jid] = cell
        taken.add(cell)
    return cells


def _robot_cell(
    projection: _Projection,
    robot: tuple[float, float],
    keys: dict[tuple[int, int], tuple[float, float]],
    width: int,
    height: int,
) -> tuple[int, int]:
    """Where ``@`` goes for the robot at ``robot`` (map metres), given the cells holding keys
    (each with the position of the junction whose key it is).

    The cell the position maps to, by the junctions' own scale, clamped into the grid (so a
    position outside the map's bounding box, past any padding, sits on the grid's edge). When a
    junction's key holds that cell, the first free cell past the key in the direction the robot is
    from that junction (one of eight, seen with rows twice as tall as columns; to the right when
    the robot is on the junction's very position), which is the hallway the robot is on when it
    has just left or nearly reached the junction; when that runs into another key or off the grid,
    the free cell nearest the position. Only on a grid that is all keys does ``@`` cover one.
    """
    fc, fr = projection.offset(*robot)
    col = min(max(round(fc) + projection.col0, 0), width - 1)
    row = min(max(round(fr) + projection.row0, 0), height - 1)
    junction = keys.get((col, row))
    if junction is None:
        return col, row
    jc, jr = projection.offset(*junction)
    across, down = fc - jc, 2 * (fr - jr)
    if across == down == 0:
        across = 1.0
    angle = math.degrees(math.atan2(abs(down), abs(across)))
    sc = (1 if across > 0 else -1) if angle < 67.5 else 0
    sr = (1 if down > 0 else -1) if angle > 22.5 else 0
    keylen = max(_run(keys, col, row, 1) + _run(keys, col, row, -1) - 1, 1)
    for step in range(1, keylen + 1):
        c, r = col + step * sc, row + step * sr
        if not (0 <= c < width and 0 <= r < height):
            break
        if (c, r) not in keys:
            return c, r
    point = (min(max(fc + projection.col0, 0), width - 1), min(max(fr + projection.row0, 0), height - 1))
    return _nearest_free(keys, (col, row), point, width, height)


def _run(keys: Collection[tuple[int, int]], col: int, row: int, step: int) -> int:
    """How many key cells in a row from ``(col, row)`` (included) going ``step`` along the row."""
    n = 0
    while (col + n * step, row) in keys:
        n += 1
    return n


def _nearest_free(
    keys: Collection[tuple[int, int]],
    centre: tuple[int, int],
    point: tuple[float, float],
    width: int,
    height: int,
) -> tuple[int, int]:
    """The grid cell without a key nearest ``point`` (rows count double; ties to the upper, then
    the left one), searched in rings round ``centre``, the cell within half a cell of ``point``;
    ``centre`` itself when every cell has a key."""
    col, row = centre
    best: tuple[float, int, int] | None = None
    for radius in range(1, max(width, height) + 1):
        if best is not None and radius - 0.5 > best[0]:
            break  # every cell of this ring and beyond is at least radius - 0.5 from the point
        for c in range(max(col - radius, 0), min(col + radius, width - 1) + 1):
            edge = abs(c - col) == radius
            for r in range(row - radius, row + radius + 1) if edge else (row - radius, row + radius):
                if 0 <= r < height and (c, r) not in keys:
                    candidate = (math.hypot(c - point[0], 2 * (r - point[1])), r, c)
                    if best is None or candidate < best:
                        best = candidate
    return (best[2], best[1]) if best is not None else centre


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
            f"{counted(len(tmap.junctions), 'junction')}, {counted(hallways, 'hallway')}, "
            f"{counted(len(tmap.beacons), 'beacon')} listed",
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


def counted(n: int, noun: str) -> str:
    """ "1 beacon", "2 beacons": a count with its noun."""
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
