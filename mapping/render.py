"""Pictures of a tunnel map, optionally with a route, as SVG or PNG files.

A map whose junctions all have positions is drawn to scale from its geometry: free space, walls,
junctions and beacons, in metres. Any other map (the lineage's have no positions) is laid out as
a graph and labelled *schematic*, because distances and directions in it mean nothing.

The figure is built on :class:`matplotlib.figure.Figure` without pyplot, so rendering touches no
global figure state, and with a fixed hash salt and no dates, so one map always gives the same
bytes: a rendered map can be committed and diffed, and tests can compare renders.

A map of more than :data:`BULK_JUNCTIONS` junctions is drawn in bulk: its walls, hallways, sides
leaving the map and markers of each kind as one artist each (matplotlib spends about a
millisecond on every artist it draws, and as much laying out each text), and only the labels
that can be read: a text whose junction lies within :data:`THIN_PT` of one already labelled is
left out (never a route's), and the title says how many are shown.
"""

from __future__ import annotations

import io
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib
import networkx as nx
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import PathPatch
from matplotlib.path import Path as MplPath
from matplotlib.text import Annotation
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from mapping.commit import write_atomically
from mapping.errors import MapError
from mapping.geometry import build_geometry
from mapping.labels import Label, place_labels
from mapping.model import Junction, TunnelMap
from mapping.planner import Route

FORMATS: dict[str, str] = {".svg": "svg", ".png": "png"}
FIGSIZE_IN: tuple[float, float] = (10.0, 7.5)
DPI = 120
#: Past this many junctions a map is drawn in bulk (see the module docstring).
BULK_JUNCTIONS = 200
#: In bulk, a text is shown only when its junction is this far (points) from every labelled one.
THIN_PT = 36.0

_METADATA: dict[str, dict[str, str | None]] = {"svg": {"Date": None}, "png": {}}

_FREE, _WALL, _HALL, _EDGE = "#dde8f0", "#1d2b36", "#8a99a6", "#9aa0a6"
_BEACON, _ROUTE, _START, _END = "#e07b00", "#d62728", "#2ca02c", "#7b1fa2"
# (marker, colour, size, legend text) per (station, dock).
_KINDS: dict[tuple[bool, bool], tuple[str, str, float, str]] = {
    (False, False): ("o", "#3c4650", 6.0, "junction"),
    (True, False): ("s", "#1f5fbf", 9.0, "station"),
    (False, True): ("^", "#1b8a3a", 10.0, "dock"),
    (True, True): ("p", "#6a3d9a", 11.0, "station and dock"),
}
_BEACON_RING: dict[str, Any] = {
    "marker": "D",
    "markerfacecolor": "none",
    "markeredgecolor": _BEACON,
    "markeredgewidth": 1.6,
    "linestyle": "none",
}
_START_RING: dict[str, Any] = {
    "marker": "o",
    "markerfacecolor": "none",
    "markeredgecolor": _START,
    "markeredgewidth": 2.5,
    "linestyle": "none",
}
_END_STAR: dict[str, Any] = {
    "marker": "*",
    "markerfacecolor": "none",
    "markeredgecolor": _END,
    "markeredgewidth": 2.0,
    "linestyle": "none",
}


@dataclass(frozen=True, slots=True)
class _Stub:
    """A side leading out of the mapped area: drawn as a short dashed hallway to nowhere."""

    junction: str
    neighbour: str
    end: tuple[float, float]


def render_map(tmap: TunnelMap, path: Path, route: Route | None = None, title: str | None = None) -> None:
    """Render ``tmap`` to ``path``; the suffix picks the format, and nothing is written on failure."""
    fmt = FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise MapError(
            f"{path}: cannot render a {path.suffix or 'suffix-less'} file; use {' or '.join(FORMATS)}"
        )
    if not path.parent.is_dir():
        raise MapError(f"{path}: cannot write: directory {path.parent} does not exist")
    if path.is_dir():
        raise MapError(f"{path}: cannot write: it is a directory")
    save_figure(lambda: _figure(tmap, route, title), path, fmt, salt="mailbot-map")


def save_figure(build: Callable[[], Figure], path: Path, fmt: str, *, salt: str) -> None:
    """Build and save a figure so the same drawing always gives the same bytes, atomically.

    Text stays text in SVG (searchable, selectable); the salt makes clip-path ids reproducible
    and no date is written. Text is never mathtext: a station named ``$x`` is drawn as typed,
    and two ``$`` in a title cannot fail the save. The settings hold only while the figure is
    built and saved.
    """
    with matplotlib.rc_context(
        {
            "svg.hashsalt": salt,
            "svg.fonttype": "none",
            "font.family": "DejaVu Sans",
            "savefig.bbox": "standard",
            "path.simplify": False,
            "text.parse_math": False,
        }
    ):
        figure = build()
        buffer = io.BytesIO()
        figure.savefig(buffer, format=fmt, dpi=DPI, metadata=_METADATA[fmt])
    write_atomically({path: buffer.getvalue()})


def _figure(tmap: TunnelMap, route: Route | None, title: str | None) -> Figure:
    figure = Figure(figsize=FIGSIZE_IN, dpi=DPI, layout="constrained")
    ax = figure.add_subplot()
    junctions = list(tmap.junctions.values())
    placed = [j for j in junctions if j.position is not None]
    to_scale = bool(junctions) and len(placed) == len(junctions)
    bulk = len(junctions) > BULK_JUNCTIONS
    if to_scale:
        positions = {j.id: _xy(j) for j in junctions}
        stubs = _scaled_stubs(tmap, positions)
        walls = _draw_geometry(ax, tmap, bulk)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.grid(True, color="#eeeeee", linewidth=0.6, zorder=-1)
    else:
        positions, stubs = _schematic_layout(tmap)
        walls = []
        _draw_schematic_hallways(ax, tmap, positions)
        ax.set_xticks([])
        ax.set_yticks([])
    ax.set_aspect("equal", adjustable="datalim")
    ax.margins(0.1)
    if not junctions:
        ax.text(0.5, 0.5, "no junctions", transform=ax.transAxes, ha="center", va="center", color=_EDGE)
    size = 9.0 if len(junctions) <= 20 else 7.0 if len(junctions) <= 50 else 5.5
    fixed = _draw_stubs(ax, stubs, positions, size, bulk)
    if route is not None:
        _draw_route(ax, route, positions)
    texts, markers = _draw_junctions(ax, tmap, positions, route, size, bulk=bulk)
    head = _title(tmap, route, title, to_scale, len(junctions) - len(placed))
    figure.suptitle(head)
    figure.legend(handles=_legend(tmap, route, stubs), loc="outside lower center", ncols=4, frameon=False)
    segments = [[positions[a], positions[b]] for a, b in tmap.graph.edges]
    segments += [[positions[stub.junction], stub.end] for stub in stubs] + walls
    shown = place_labels(
        figure, ax, texts, segments, markers=markers, fixed=fixed, thin_pt=THIN_PT if bulk else None
    )
    if shown < len(texts):
        # The layout is frozen by now: the note lengthens the title's first line, adds none.
        first, _, rest = head.partition("\n")
        note = f" ({shown} of {len(texts)} labels shown: the rest would cover each other)"
        figure.suptitle(first + note + ("\n" + rest if rest else ""))
    return figure


def _xy(junction: Junction) -> tuple[float, float]:
    assert junction.position is not None
    return (float(junction.position[0]), float(junction.position[1]))


def _title(tmap: TunnelMap, route: Route | None, title: str | None, to_scale: bool, unplaced: int) -> str:
    head = title or "tunnel map"
    count = len(tmap.junctions)
    if not to_scale and count:
        head += (
            " — schematic (no positions)"
            if unplaced == count
            else (f" — schematic ({unplaced} of {count} junctions have no position)")
        )
    if route is not None:
        length = f"{route.length_m:g} m" if route.length_m is not None else "length unknown"
        head += f"\nroute {_label(tmap, route.origin)} → {_label(tmap, route.destination)}, {length}"
    return head


def _label(tmap: TunnelMap, jid: str) -> str:
    junction = tmap.junctions.get(jid)
    return junction.label if junction is not None else jid


# ------------------------------------------------------------------- to scale


def _draw_geometry(ax: Axes, tmap: TunnelMap, bulk: bool = False) -> list[list[tuple[float, float]]]:
    """Free space, walls and centrelines; returns the walls, which texts should keep off.
    (``mailbot.plot`` draws its trajectory plots' tunnels with it too.)"""
    geometry = build_geometry(tmap)
    walls = [[(float(x), float(y)) for x, y in wall.coords] for wall in geometry.walls.geoms]
    free = geometry.free_space
    for polygon in [free] if isinstance(free, Polygon) else list(free.geoms):
        if polygon.is_empty:
            continue
        patch = PathPatch(_polygon_path(polygon), facecolor=_FREE, edgecolor="none", zorder=0)
        if bulk:
            # add_patch finds the limits by walking every vertex as a Bezier curve; a polygon's
            # bounds are those limits, and a big map's free space has tens of thousands.
            ax.add_artist(patch)
            minx, miny, maxx, maxy = polygon.bounds
            ax.update_datalim([(minx, miny), (maxx, maxy)])
        else:
            ax.add_patch(patch)
    centrelines = [[(float(x), float(y)) for x, y in line.coords] for line in geometry.centrelines.values()]
    if bulk:
        ax.add_collection(LineCollection(walls, colors=_WALL, linewidths=1.1, zorder=1))
        ax.add_collection(LineCollection(centrelines, colors=_HALL, linewidths=0.6, linestyles=":", zorder=1))
        return walls
    for wall in walls:
        ax.plot([x for x, _ in wall], [y for _, y in wall], color=_WALL, linewidth=1.1, zorder=1)
    for line in centrelines:
        ax.plot(
            [x for x, _ in line], [y for _, y in line], color=_HALL, linewidth=0.6, linestyle=":", zorder=1
        )
    return walls


def _polygon_path(polygon: Polygon) -> MplPath:
    """A matplotlib path with the polygon's holes, oriented so either fill rule leaves them empty."""
    polygon = orient(polygon, 1.0)
    vertices: list[tuple[float, float]] = []
    codes: list[int] = []
    for ring in [polygon.exterior, *polygon.interiors]:
        coords = [(float(x), float(y)) for x, y in ring.coords]
        vertices += coords
        codes += [int(MplPath.MOVETO)] + [int(MplPath.LINETO)] * (len(coords) - 2) + [int(MplPath.CLOSEPOLY)]
    return MplPath(vertices, codes)


def _scaled_stubs(tmap: TunnelMap, positions: dict[str, tuple[float, float]]) -> list[_Stub]:
    xs = [p[0] for p in positions.values()]
    ys = [p[1] for p in positions.values()]
    reach = max(1.0, 0.06 * max(max(xs) - min(xs), max(ys) - min(ys)))
    stubs = []
    for junction in tmap.junctions.values():
        for side, other in junction.neighbours():
            if other not in tmap.junctions:
                ux, uy = junction.side_direction(side)
                x, y = positions[junction.id]
                stubs.append(_Stub(junction.id, other, (x + reach * ux, y + reach * uy)))
    return stubs


# ------------------------------------------------------------------ schematic


def _schematic_layout(tmap: TunnelMap) -> tuple[dict[str, tuple[float, float]], list[_Stub]]:
    """Kamada-Kawai per connected component, packed left to right in file order.

    Laying out components together would fling them apart; lengths shape the layout only when
    all are known, since a mix of metres and guesses distorts it more than hop counts do.
    """
    lengths = tmap.lengths_known and tmap.graph.number_of_edges() > 0
    graph = nx.Graph()
    graph.add_nodes_from(tmap.junctions)
    for a, b, data in tmap.graph.edges(data=True):
        graph.add_edge(a, b, w=float(data["length_m"]) if lengths else 1.0)
    mean = sum(w for _, _, w in graph.edges(data="w")) / graph.number_of_edges() if graph.edges else 1.0
    for junction in tmap.junctions.values():
        for _, other in junction.neighbours():
            if other not in tmap.junctions:
                graph.add_edge(("edge", junction.id, other), junction.id, w=0.6 * mean)
    order = {node: i for i, node in enumerate(graph.nodes)}
    components = sorted(
        (sorted(c, key=order.__getitem__) for c in nx.connected_components(graph)), key=lambda c: order[c[0]]
    )
    layout: dict[object, tuple[float, float]] = {}
    offset = 0.0
    for nodes in components:
        sub = graph.subgraph(nodes)
        raw = nx.kamada_kawai_layout(sub, weight="w") if len(nodes) > 1 else {nodes[0]: (0.0, 0.0)}
        xs = [float(raw[n][0]) for n in nodes]
        ys = [float(raw[n][1]) for n in nodes]
        span = max(max(xs) - min(xs), max(ys) - min(ys)) or 1.0
        scale = math.sqrt(len(nodes)) / span
        for node, x, y in zip(nodes, xs, ys, strict=True):
            layout[node] = (
                offset + (x - min(xs)) * scale,
                (y - min(ys)) * scale - (max(ys) - min(ys)) * scale / 2,
            )
        offset += (max(xs) - min(xs)) * scale + 1.0
    positions = {jid: layout[jid] for jid in tmap.junctions}
    stubs = [_Stub(node[1], node[2], layout[node]) for node in graph.nodes if isinstance(node, tuple)]
    return positions, stubs


def _draw_schematic_hallways(ax: Axes, tmap: TunnelMap, positions: dict[str, tuple[float, float]]) -> None:
    """Hallways as lines, each end lettered with its side: in a schematic the sides are the truth."""
    for a, b, data in tmap.graph.edges(data=True):
        (xa, ya), (xb, yb) = positions[a], positions[b]
        ax.plot([xa, xb], [ya, yb], color=_HALL, linewidth=2.0, zorder=1, solid_capstyle="round")
        for end, (x0, y0), (x1, y1) in ((a, (xa, ya), (xb, yb)), (b, (xb, yb), (xa, ya))):
            side = data["sides"][end]
            ax.text(
                x0 + 0.22 * (x1 - x0),
                y0 + 0.22 * (y1 - y0),
                side.value,
                fontsize=6.5,
                color="#5f6b76",
                ha="center",
                va="center",
                zorder=4,
                bbox={"boxstyle": "circle,pad=0.15", "facecolor": "white", "edgecolor": "none"},
            )


# ------------------------------------------------------------------ overlays


def _draw_stubs(
    ax: Axes, stubs: list[_Stub], positions: dict[str, tuple[float, float]], size: float, bulk: bool
) -> list[Annotation]:
    artists = []
    if bulk and stubs:
        lines = [[positions[stub.junction], stub.end] for stub in stubs]
        ax.add_collection(LineCollection(lines, colors=_EDGE, linewidths=1.2, linestyles="--", zorder=1))
        ends = [stub.end for stub in stubs]
        ax.plot(
            [x for x, _ in ends],
            [y for _, y in ends],
            marker="x",
            color=_EDGE,
            markersize=5,
            linestyle="none",
            zorder=2,
        )
    for stub in stubs:
        (x0, y0), (x1, y1) = positions[stub.junction], stub.end
        if not bulk:
            ax.plot([x0, x1], [y0, y1], color=_EDGE, linewidth=1.2, linestyle="--", zorder=1)
            ax.plot([x1], [y1], marker="x", color=_EDGE, markersize=5, zorder=2)
        artists.append(
            ax.annotate(
                stub.neighbour,
                (x1, y1),
                xytext=(0, -4),
                textcoords="offset points",
                fontsize=size - 2,
                color=_EDGE,
                ha="center",
                va="top",
                zorder=2,
            )
        )
    return artists


def _draw_route(ax: Axes, route: Route, positions: dict[str, tuple[float, float]]) -> None:
    xs = [positions[j][0] for j in route.path]
    ys = [positions[j][1] for j in route.path]
    ax.plot(
        xs,
        ys,
        color=_ROUTE,
        linewidth=5,
        alpha=0.75,
        solid_capstyle="round",
        solid_joinstyle="round",
        zorder=3,
    )
    ax.plot(xs[:1], ys[:1], markersize=17, zorder=6, **_START_RING)
    ax.plot(xs[-1:], ys[-1:], markersize=20, zorder=6, **_END_STAR)


def _draw_junctions(
    ax: Axes,
    tmap: TunnelMap,
    positions: dict[str, tuple[float, float]],
    route: Route | None,
    size: float,
    *,
    bulk: bool,
) -> tuple[list[Label], list[tuple[float, float, float]]]:
    """Markers now; the texts to place (label, route action, beacon id) and the markers' sizes.
    In bulk, the markers of a kind (and the beacon rings round them) are one artist."""
    actions = {step.junction: str(step.action) for step in route.steps} if route is not None else {}
    if route is not None and route.depart is not None:
        actions.setdefault(route.origin, f"leave {route.depart.value}")
    on_route = set(route.path) if route is not None else set()
    texts: list[Label] = []
    markers: list[tuple[float, float, float]] = []
    rings: dict[float, list[tuple[float, float]]] = {}
    kinds: dict[tuple[bool, bool], list[tuple[float, float]]] = {}
    for junction in tmap.junctions.values():
        x, y = positions[junction.id]
        kind = (junction.station, junction.dock)
        msize = _KINDS[kind][2]
        beacon = tmap.junction_beacon(junction.id)
        if beacon is not None:
            if bulk:
                rings.setdefault(msize + 7, []).append((x, y))
            else:
                ax.plot([x], [y], markersize=msize + 7, zorder=4, **_BEACON_RING)
            texts.append(Label((x, y), beacon, 2, size - 1, _BEACON, "normal"))
        if bulk:
            kinds.setdefault(kind, []).append((x, y))
        else:
            _plot_markers(ax, [(x, y)], kind)
        markers.append((x, y, msize + 7 if beacon is not None else msize))
        keep = junction.id in on_route
        texts.append(Label((x, y), junction.label, 0, size, "#111111", "bold", keep=keep))
        if junction.id in actions:
            texts.append(Label((x, y), actions[junction.id], 1, size, _ROUTE, "bold", box=True, keep=True))
    for ring_size, points in rings.items():
        ax.plot(
            [x for x, _ in points], [y for _, y in points], markersize=ring_size, zorder=4, **_BEACON_RING
        )
    for kind, points in kinds.items():
        _plot_markers(ax, points, kind)
    return texts, markers


def _plot_markers(ax: Axes, points: list[tuple[float, float]], kind: tuple[bool, bool]) -> None:
    marker, colour, msize, _ = _KINDS[kind]
    ax.plot(
        [x for x, _ in points],
        [y for _, y in points],
        marker=marker,
        markersize=msize,
        color=colour,
        markeredgecolor="white",
        markeredgewidth=0.8,
        linestyle="none",
        zorder=5,
    )


def _legend(tmap: TunnelMap, route: Route | None, stubs: list[_Stub]) -> list[Line2D]:
    kinds = {(j.station, j.dock) for j in tmap.junctions.values()}
    handles = [
        Line2D([], [], marker=marker, color=colour, markersize=msize, linestyle="none", label=text)
        for kind, (marker, colour, msize, text) in _KINDS.items()
        if kind in kinds
    ]
    if any(tmap.junction_beacon(jid) is not None for jid in tmap.junctions):
        handles.append(Line2D([], [], markersize=12, label="beacon (id in orange)", **_BEACON_RING))
    if stubs:
        handles.append(Line2D([], [], color=_EDGE, linestyle="--", marker="x", label="edge of mapped area"))
    if route is not None:
        handles += [
            Line2D([], [], color=_ROUTE, linewidth=5, alpha=0.75, label="route (action in box)"),
            Line2D([], [], markersize=12, label="start", **_START_RING),
            Line2D([], [], markersize=14, label="destination", **_END_STAR),
        ]
    return handles
