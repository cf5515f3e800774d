"""The shift's timeline: one row per robot, its orders and its charging over the day
(``mailbot bench shift --plot``). Built without pyplot and saved by ``mapping.render.save_figure``,
so one report always gives the same bytes."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

from mapping.render import save_figure

COLOURS = {"order": "#1f5fbf", "charging": "#2ca02c"}


def timeline_figure(report: dict[str, Any]) -> Figure:
    robots = report["per_robot"]
    figure = Figure(figsize=(10.0, 1.2 + 0.6 * len(robots)))
    axes = figure.add_subplot()
    hours = 1 / 3600.0
    for row, robot in enumerate(robots):
        for what, colour in COLOURS.items():
            spans = [(a * hours, (b - a) * hours) for a, b, kind in robot["spans"] if kind == what]
            axes.broken_barh(
                spans, (row - 0.35 if what == "order" else row + 0.05, 0.3), color=colour, label=what
            )
    axes.set_yticks(range(len(robots)), [r["robot"] for r in robots])
    axes.set_xlabel("hours into the shift")
    axes.set_xlim(0, report["day_s"] * hours)
    axes.axvline(report["hours"], color="#888888", linestyle="--", linewidth=1)
    handles, labels = axes.get_legend_handles_labels()
    unique = dict(zip(labels, handles, strict=True))
    axes.legend(unique.values(), unique.keys(), loc="upper right")
    axes.set_title(
        f"{report['robots']} robots, {report['requests_per_hour']:g} requests/h, "
        f"{report['delivered']}/{report['requests']} delivered"
    )
    figure.tight_layout()
    return figure


def save_timeline(report: dict[str, Any], path: Path, fmt: str) -> None:
    save_figure(lambda: timeline_figure(report), path, fmt, salt="mailbot-shift")
