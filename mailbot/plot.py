"""A picture of one simulated delivery: the tunnels, the planned route, the driven path and events.

The tunnels are drawn as ``mailbot-map render`` draws them (free space, walls, centrelines), the
view zoomed to the route. Built on :class:`matplotlib.figure.Figure` without pyplot, with a fixed
SVG hash salt and no date, so one run always gives the same bytes.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from mailbot.errors import MailbotError
from mailbot.simulation import RunSummary, Trace
from mapping.model import TunnelMap
from mapping.render import DPI, _draw_geometry, save_figure

FORMATS: dict[str, str] = {".png": "png", ".svg": "svg"}
FIGSIZE_IN = (10.0, 7.5)
#: Space around the route and the trajectory, metres.
MARGIN_M = 4.0

_ROUTE, _DRIVEN, _EVENT, _START, _END = "#d62728", "#1f5fbf", "#e07b00", "#2ca02c", "#7b1fa2"


def check_plot_path(path: Path) -> str:
    """The format for ``path`` (by suffix), or a MailbotError: checked before a run starts."""
    fmt = FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise MailbotError(f"{path}: cannot plot to a {path.suffix or 'suffix-less'} file; use .png or .svg")
    if path.is_dir():
        raise MailbotError(f"{path}: cannot write: it is a directory")
    if not path.parent.is_dir():
        raise MailbotError(f"{path}: cannot write: directory {path.parent} does not exist")
    return fmt


def title(summary: RunSummary) -> str:
    clearance = summary.min_clearance_m
    head = f"{summary.origin} → {summary.destination}: {summary.outcome}"
    if not summary.delivered:
        head += f" ({summary.reason})"
    return (
        f"{head}\n{summary.distance_m:.1f} m in {summary.sim_time_s:.1f} s simulated, "
        f"mean {summary.mean_speed_mps:.2f} m/s, {summary.collisions} collisions, "
        f"min clearance {'–' if clearance is None else f'{clearance:.2f} m'}"
    )


def plot_run(tmap: TunnelMap, summary: RunSummary, trace: Trace, path: Path) -> None:
    """Draw one run of ``simulate()`` to ``path`` (PNG or SVG by suffix), atomically."""
    fmt = check_plot_path(path)
    save_figure(lambda: _figure(tmap, summary, trace), path, fmt, salt="mailbot-sim")


def _figure(tmap: TunnelMap, summary: RunSummary, trace: Trace) -> Figure:
    figure = Figure(figsize=FIGSIZE_IN, dpi=DPI, layout="constrained")
    ax = figure.add_subplot()
    _draw_geometry(ax, tmap)
    route = [j for j in summary.path if j in tmap.junctions]
    placed = [(j, tmap.junctions[j].position) for j in route]
    points = [(float(p[0]), float(p[1])) for _, p in placed if p is not None]
    if len(points) >= 2:
        ax.plot(
            [x for x, _ in points],
            [y for _, y in points],
            color=_ROUTE,
            linewidth=4,
            alpha=0.45,
            solid_capstyle="round",
            zorder=2,
            label="planned route",
        )
    for jid, position in placed:
        if position is None:
            continue
        ax.annotate(
            tmap.junctions[jid].label,
            (float(position[0]), float(position[1])),
            xytext=(6, -12),
            textcoords="offset points",
            fontsize=9,
            fontweight="bold",
            zorder=7,
        )
    if trace.xy:
        xs, ys = [x for x, _ in trace.xy], [y for _, y in trace.xy]
        ax.plot(xs, ys, color=_DRIVEN, linewidth=1.4, zorder=4, label="driven")
        ax.plot(
            xs[:1], ys[:1], marker="o", color=_START, markersize=8, linestyle="none", zorder=6, label="start"
        )
        end_label = "end (delivered)" if summary.delivered else "end (failed)"
        ax.plot(
            xs[-1:],
            ys[-1:],
            marker="*",
            color=_END,
            markersize=13,
            linestyle="none",
            zorder=6,
            label=end_label,
        )
    if trace.events:
        ax.plot(
            [x for x, _, _ in trace.events],
            [y for _, y, _ in trace.events],
            marker="D",
            markerfacecolor="none",
            markeredgecolor=_EVENT,
            markeredgewidth=1.6,
            markersize=9,
            linestyle="none",
            zorder=5,
            label="beacon passed",
        )
        for x, y, beacon in trace.events:
            ax.annotate(
                beacon,
                (x, y),
                xytext=(6, 6),
                textcoords="offset points",
                fontsize=8,
                color=_EVENT,
                zorder=7,
            )
    _zoom(ax, points + list(trace.xy) + [(x, y) for x, y, _ in trace.events])
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, color="#eeeeee", linewidth=0.6, zorder=-1)
    ax.legend(loc="best", fontsize=8, framealpha=0.85)
    figure.suptitle(title(summary))
    return figure


def _zoom(ax: Axes, points: list[tuple[float, float]]) -> None:
    """Frame ``points`` (not the whole map), leaving the equal aspect free to widen one axis."""
    finite = [(x, y) for x, y in points if math.isfinite(x) and math.isfinite(y)]
    if not finite:
        return
    xs, ys = [x for x, _ in finite], [y for _, y in finite]
    ax.dataLim.set_points(
        np.array([[min(xs) - MARGIN_M, min(ys) - MARGIN_M], [max(xs) + MARGIN_M, max(ys) + MARGIN_M]])
    )
    ax.margins(0.0)
    ax.autoscale_view()
