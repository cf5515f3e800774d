"""Placing text beside junctions so labels, route actions and beacon ids do not collide.

Greedy and measured in pixels on the laid-out figure: each text takes whichever of eight
directions round its junction overlaps least with hallways, markers and texts placed before it.

Each text is measured once (its width and height); where it would land in each direction is
then worked out as matplotlib itself does it for an annotation offset in points, so only the
chosen direction becomes an artist. What each direction overlaps is looked up in spatial
indexes (texts placed so far in a grid of cells, markers and line segments in STR-trees), so a
text costs the same however large the map; the sums come out as the full scans gave them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
from matplotlib.axes import Axes
from matplotlib.backend_bases import RendererBase
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.text import Annotation, Text
from matplotlib.transforms import Bbox, IdentityTransform

# Text sits this far from its junction, clear of the beacon diamond and the start ring.
_OFFSET_PT = 12.0
# Texts keep this clear of other junctions' markers.
_MARGIN_PT = 7.0
# Label directions, most preferred first: upper right keeps text off hallways in most maps.
_DIRECTIONS = tuple(math.radians(a) for a in (45, 135, 315, 225, 90, 0, 270, 180))
# Cells of the index of placed texts, pixels: about a short label's width.
_CELL_PX = 64.0

Rect = tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class Label:
    """A text to place beside a junction; lower tiers are placed first and so get the best spots."""

    at: tuple[float, float]
    text: str
    tier: int
    size: float
    color: str
    weight: str
    box: bool = False
    keep: bool = False  # never thinned out (a route's actions and ends)


def place_labels(
    figure: Figure,
    ax: Axes,
    texts: list[Label],
    segments: list[list[tuple[float, float]]],
    *,
    markers: list[tuple[float, float, float]],
    fixed: list[Annotation],
    thin_pt: float | None = None,
) -> int:
    """Put each text in whichever of eight directions round its junction overlaps least.

    Greedy, labels first, then route actions, then beacon ids: each is measured in pixels
    against the hallways, the markers and every text placed before it. That needs the final
    layout, so the figure is laid out once here and the layout is then frozen.

    With ``thin_pt``, a text whose junction lies within that distance (points) of one already
    kept is left out, unless it is to be kept (:attr:`Label.keep`): on a dense map the texts
    would cover each other. Returns how many texts were placed.
    """
    canvas = FigureCanvasAgg(figure)  # measures text as the PNG will show it (the SVG's metrics match)
    figure.draw_without_rendering()
    figure.set_layout_engine("none")
    renderer: RendererBase = canvas.get_renderer()  # type: ignore[no-untyped-call]
    to_px = ax.transData.transform
    lines = _LineIndex(_in_pixels(to_px, [line for line in segments if len(set(line)) > 1]))
    frame: Rect = (
        float(ax.bbox.extents[0]),
        float(ax.bbox.extents[1]),
        float(ax.bbox.extents[2]),
        float(ax.bbox.extents[3]),
    )
    taken = _RectIndex()
    for artist in fixed:
        taken.add(_rect(artist.get_window_extent()))
    # Other junctions' markers keep a margin, so a text is not read as naming its neighbour.
    others: list[tuple[tuple[float, float], Rect]] = []
    for x, y, size_pt in markers:
        (px, py), half = to_px((x, y)), (size_pt / 2 + _MARGIN_PT) * figure.dpi / 72
        others.append(((x, y), (float(px) - half, float(py) - half, float(px) + half, float(py) + half)))
    marker_tree = shapely.STRtree([shapely.box(*rect) for _, rect in others])
    ordered = sorted(texts, key=lambda t: t.tier)
    if thin_pt is not None:
        ordered = _thinned(ordered, to_px, thin_pt * figure.dpi / 72)
    measure = _Measure(figure, renderer)
    scale = figure.dpi / 72  # an offset in points, as the annotation's transform scales it
    for item in ordered:
        size = measure(item)
        anchor = to_px(item.at)
        inside = _inside(anchor, frame)
        best: tuple[float, float, Rect] | None = None
        for rank, angle in enumerate(_DIRECTIONS):
            rect = _placed(angle, size, anchor, scale) if inside else (0.0, 0.0, 1.0, 1.0)
            height = max(rect[3] - rect[1], 1.0)
            box = shapely.box(*rect)
            clash = sum(_overlap(rect, taken.rects[k]) for k in taken.near(rect)) / height
            clash += (
                sum(
                    _overlap(rect, others[k][1])
                    for k in sorted(marker_tree.query(box).tolist())
                    if others[k][0] != item.at
                )
                / height
            )
            clash += lines.length_in(box)
            clash += (_area(rect) - _overlap(rect, frame)) / height
            cost = clash + 0.5 * rank
            if best is None or cost < best[0]:
                best = (cost, angle, rect)
            if clash == 0:
                break
        assert best is not None
        _annotate(ax, item, best[1])
        taken.add(best[2])
    return len(ordered)


def _thinned(texts: list[Label], to_px: Callable[[Any], Any], spacing_px: float) -> list[Label]:
    """The texts to keep (in their order): every one marked to keep, then each other one whose
    junction is at least ``spacing_px`` from every kept one's. A grid of cells that size finds
    the kept texts near a junction without looking at the rest."""
    cells: dict[tuple[int, int], list[tuple[float, float]]] = {}
    keep = [False] * len(texts)

    def near(p: tuple[float, float]) -> bool:
        cx, cy = math.floor(p[0] / spacing_px), math.floor(p[1] / spacing_px)
        return any(
            math.dist(p, q) < spacing_px
            for dx in (-1, 0, 1)
            for dy in (-1, 0, 1)
            for q in cells.get((cx + dx, cy + dy), ())
        )

    def add(p: tuple[float, float]) -> None:
        cells.setdefault((math.floor(p[0] / spacing_px), math.floor(p[1] / spacing_px)), []).append(p)

    anchors = [(float(x), float(y)) for x, y in to_px(np.array([t.at for t in texts]).reshape(-1, 2))]
    for i, text in enumerate(texts):
        if text.keep:
            keep[i] = True
            add(anchors[i])
    for i in range(len(texts)):
        if not keep[i] and not near(anchors[i]):
            keep[i] = True
            add(anchors[i])
    return [text for text, kept in zip(texts, keep, strict=True) if kept]


def _in_pixels(to_px: Callable[[Any], Any], lines: list[list[tuple[float, float]]]) -> list[np.ndarray]:
    """Each line's points in pixels, all through one call of the transform (a call per line
    costs more than the points do on a big map); the same points as a call per line gives."""
    if not lines:
        return []
    pixels = to_px(np.array([point for line in lines for point in line], dtype=float))
    return np.split(pixels, np.cumsum([len(line) for line in lines])[:-1])


class _Measure:
    """A text's width and height in pixels, as matplotlib lays it out, measured once each."""

    def __init__(self, figure: Figure, renderer: RendererBase) -> None:
        self._renderer = renderer
        # Left and bottom aligned at the origin, its extent is (0, 0, width, height) exactly.
        self._probe = Text(0.0, 0.0, "", ha="left", va="bottom", transform=IdentityTransform())
        self._probe.set_figure(figure)
        self._seen: dict[tuple[str, float, str], tuple[float, float]] = {}

    def __call__(self, item: Label) -> tuple[float, float]:
        key = (item.text, item.size, item.weight)
        if key not in self._seen:
            self._probe.set_text(item.text)
            self._probe.set_fontsize(item.size)
            self._probe.set_fontweight(item.weight)
            extent = self._probe.get_window_extent(self._renderer)
            self._seen[key] = (float(extent.x1), float(extent.y1))
        return self._seen[key]


def _alignment(angle: float) -> tuple[float, float, str, str]:
    dx, dy = math.cos(angle), math.sin(angle)
    ha = "left" if dx > 0.3 else "right" if dx < -0.3 else "center"
    va = "bottom" if dy > 0.3 else "top" if dy < -0.3 else "center"
    return dx, dy, ha, va


def _placed(angle: float, size: tuple[float, float], anchor: np.ndarray, scale: float) -> Rect:
    """Where :func:`_annotate`'s text for ``angle`` lands, in pixels: the same arithmetic as
    matplotlib's ``Text._get_layout`` (unrotated, one line) and ``Annotation`` offset in points,
    so the rectangle is the one ``get_window_extent`` would give."""
    dx, dy, ha, va = _alignment(angle)
    width, height = size
    xmin, xmax, ymin, ymax = 0, width, -height, 0  # the text's box about its own origin
    offsetx = xmin if ha == "left" else xmax if ha == "right" else (xmin + xmax) / 2
    offsety = ymin if va == "bottom" else ymax if va == "top" else (ymin + ymax) / 2
    x0, y0 = xmin - offsetx, ymin - offsety
    x1, y1 = x0 + width, y0 + height
    # Affine2D().scale(dpi / 72).translate(*anchor) applied to the offset (a*x + b*y + e).
    u, v = _OFFSET_PT * dx, _OFFSET_PT * dy
    tx = scale * u + 0.0 * v + float(anchor[0])
    ty = 0.0 * u + scale * v + float(anchor[1])
    return (x0 + tx, y0 + ty, x1 + tx, y1 + ty)


def _inside(point: np.ndarray, frame: Rect) -> bool:
    """Whether an annotated point is in the axes (outside, matplotlib gives a unit extent)."""
    return frame[0] <= float(point[0]) <= frame[2] and frame[1] <= float(point[1]) <= frame[3]


class _RectIndex:
    """Rectangles in insertion order, found by the grid cells they cover."""

    def __init__(self) -> None:
        self.rects: list[Rect] = []
        self._cells: dict[tuple[int, int], list[int]] = {}

    @staticmethod
    def _cover(rect: Rect) -> Iterator[tuple[int, int]]:
        for i in range(math.floor(rect[0] / _CELL_PX), math.floor(rect[2] / _CELL_PX) + 1):
            for j in range(math.floor(rect[1] / _CELL_PX), math.floor(rect[3] / _CELL_PX) + 1):
                yield (i, j)

    def add(self, rect: Rect) -> None:
        index = len(self.rects)
        self.rects.append(rect)
        for cell in self._cover(rect):
            self._cells.setdefault(cell, []).append(index)

    def near(self, rect: Rect) -> list[int]:
        """Every rectangle that may overlap ``rect``, in insertion order (so sums over them add
        up exactly as a scan of all would: the others add 0)."""
        found: set[int] = set()
        for cell in self._cover(rect):
            found.update(self._cells.get(cell, ()))
        return sorted(found)


class _LineIndex:
    """Polylines split into segments in an STR-tree, for the length of them inside a box."""

    def __init__(self, polylines: list[np.ndarray]) -> None:
        pieces = [
            shapely.linestrings(np.stack([line[:-1], line[1:]], axis=1))
            for line in polylines
            if len(line) > 1
        ]
        segments = np.concatenate(pieces) if pieces else np.empty(0, dtype=object)
        self._segments = segments[~shapely.is_empty(segments) & (shapely.length(segments) > 0)]
        self._tree = shapely.STRtree(self._segments)

    def length_in(self, box: shapely.Polygon) -> float:
        near = np.sort(self._tree.query(box))
        if len(near) == 0:
            return 0.0
        return float(sum(shapely.length(shapely.intersection(self._segments[near], box)).tolist()))


def _rect(extent: Bbox) -> Rect:
    return (float(extent.x0), float(extent.y0), float(extent.x1), float(extent.y1))


def _area(rect: Rect) -> float:
    return (rect[2] - rect[0]) * (rect[3] - rect[1])


def _overlap(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    width = min(a[2], b[2]) - max(a[0], b[0])
    height = min(a[3], b[3]) - max(a[1], b[1])
    return width * height if width > 0 and height > 0 else 0.0


def _annotate(ax: Axes, item: Label, angle: float) -> Annotation:
    dx, dy, ha, va = _alignment(angle)
    # A boxed text is a route action; the others get a faint backing so walls do not cut them.
    bbox = {"boxstyle": "round,pad=0.2", "facecolor": "white", "edgecolor": item.color, "alpha": 0.85}
    if not item.box:
        bbox = {"boxstyle": "round,pad=0.1", "facecolor": "white", "edgecolor": "none", "alpha": 0.7}
    return ax.annotate(
        item.text,
        item.at,
        xytext=(_OFFSET_PT * dx, _OFFSET_PT * dy),
        textcoords="offset points",
        fontsize=item.size,
        color=item.color,
        fontweight=item.weight,
        ha=ha,
        va=va,
        zorder=7,
        bbox=bbox,
    )
