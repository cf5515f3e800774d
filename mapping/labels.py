"""Placing text beside junctions so labels, route actions and beacon ids do not collide.

Greedy and measured in pixels on the laid-out figure: each text takes whichever of eight
directions round its junction overlaps least with hallways, markers and texts placed before it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import shapely
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.text import Annotation
from matplotlib.transforms import Bbox
from shapely.geometry import MultiLineString

# Text sits this far from its junction, clear of the beacon diamond and the start ring.
_OFFSET_PT = 12.0
# Texts keep this clear of other junctions' markers.
_MARGIN_PT = 7.0
# Label directions, most preferred first: upper right keeps text off hallways in most maps.
_DIRECTIONS = tuple(math.radians(a) for a in (45, 135, 315, 225, 90, 0, 270, 180))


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


def place_labels(
    figure: Figure,
    ax: Axes,
    texts: list[Label],
    segments: list[list[tuple[float, float]]],
    *,
    markers: list[tuple[float, float, float]],
    fixed: list[Annotation],
) -> None:
    """Put each text in whichever of eight directions round its junction overlaps least.

    Greedy, labels first, then route actions, then beacon ids: each is measured in pixels
    against the hallways, the markers and every text placed before it. That needs the final
    layout, so the figure is laid out once here and the layout is then frozen.
    """
    FigureCanvasAgg(figure)  # measures text as the PNG will show it (the SVG's metrics match)
    figure.draw_without_rendering()
    figure.set_layout_engine("none")
    to_px = ax.transData.transform
    lines = MultiLineString([to_px(line) for line in segments if len(set(line)) > 1])
    frame = tuple(float(v) for v in ax.bbox.extents)
    taken = [_rect(artist.get_window_extent()) for artist in fixed]
    # Other junctions' markers keep a margin, so a text is not read as naming its neighbour.
    others: list[tuple[tuple[float, float], tuple[float, float, float, float]]] = []
    for x, y, size_pt in markers:
        (px, py), half = to_px((x, y)), (size_pt / 2 + _MARGIN_PT) * figure.dpi / 72
        others.append(((x, y), (float(px) - half, float(py) - half, float(px) + half, float(py) + half)))
    for item in sorted(texts, key=lambda t: t.tier):
        best: tuple[float, Annotation, tuple[float, float, float, float]] | None = None
        for rank, angle in enumerate(_DIRECTIONS):
            artist = _annotate(ax, item, angle)
            rect = _rect(artist.get_window_extent())
            height = max(rect[3] - rect[1], 1.0)
            clash = sum(_overlap(rect, other) for other in taken) / height
            clash += sum(_overlap(rect, other) for at, other in others if at != item.at) / height
            clash += float(shapely.box(*rect).intersection(lines).length) if not lines.is_empty else 0.0
            clash += (_area(rect) - _overlap(rect, frame)) / height
            cost = clash + 0.5 * rank
            if best is None or cost < best[0]:
                if best is not None:
                    best[1].remove()
                best = (cost, artist, rect)
            else:
                artist.remove()
            if clash == 0:
                break
        assert best is not None
        taken.append(best[2])


def _rect(extent: Bbox) -> tuple[float, float, float, float]:
    return (float(extent.x0), float(extent.y0), float(extent.x1), float(extent.y1))


def _area(rect: tuple[float, float, float, float]) -> float:
    return (rect[2] - rect[0]) * (rect[3] - rect[1])


def _overlap(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    width = min(a[2], b[2]) - max(a[0], b[0])
    height = min(a[3], b[3]) - max(a[1], b[1])
    return width * height if width > 0 and height > 0 else 0.0


def _annotate(ax: Axes, item: Label, angle: float) -> Annotation:
    dx, dy = math.cos(angle), math.sin(angle)
    ha = "left" if dx > 0.3 else "right" if dx < -0.3 else "center"
    va = "bottom" if dy > 0.3 else "top" if dy < -0.3 else "center"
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
