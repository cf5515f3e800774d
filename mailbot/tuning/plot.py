"""The step responses of the default and the tuned gains, side by side, one panel per step.

Drawn as ``mailbot.plot`` draws a run: a :class:`matplotlib.figure.Figure` without pyplot, saved
with a fixed SVG hash salt and no date, so the same runs always give the same bytes.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from matplotlib.figure import Figure

from mailbot.config import WallFollowConfig
from mailbot.tuning.scenarios import Run
from mailbot.tuning.scoring import SETTLE_BAND_M, itae, settle_time
from mapping.render import DPI, save_figure

FIGSIZE_IN = (11.0, 4.8)
_DEFAULT, _TUNED, _SETPOINT, _BAND = "#8c8c8c", "#1f5fbf", "#d62728", "#fbe3e3"


def plot_steps(
    steps: Sequence[tuple[Run, Run]], default: WallFollowConfig, tuned: WallFollowConfig, path: Path
) -> None:
    """Each (default run, tuned run) pair in a panel of its own, to ``path`` (PNG or SVG)."""
    from mailbot.plot import check_plot_path

    fmt = check_plot_path(path)
    save_figure(lambda: _figure(steps, default, tuned), path, fmt, salt="mailbot-tune")


def _label(name: str, gains: WallFollowConfig, run: Run) -> str:
    settle = settle_time(run)
    settled = "not settled" if settle is None else f"settles in {settle:.2f} s"
    return (
        f"{name}: c_e {gains.c_e:.1f}, c_a {gains.c_a:.2f}, κmax {gains.max_curvature:.1f}\n"
        f"ITAE {itae(run):.4f} m·s², {settled}"
    )


def _figure(steps: Sequence[tuple[Run, Run]], default: WallFollowConfig, tuned: WallFollowConfig) -> Figure:
    figure = Figure(figsize=FIGSIZE_IN, dpi=DPI, layout="constrained")
    axes = figure.subplots(1, len(steps), squeeze=False)[0]
    for ax, (before, after) in zip(axes, steps, strict=True):
        s = after.scenario
        setpoint_cm = 100 * s.setpoint_m
        ax.axhspan(
            setpoint_cm - 100 * SETTLE_BAND_M, setpoint_cm + 100 * SETTLE_BAND_M, color=_BAND, zorder=0
        )
        ax.axhline(setpoint_cm, color=_SETPOINT, linewidth=1.0, linestyle="--", label="setpoint ± 1 cm")
        for run, name, gains, colour in (
            (before, "default", default, _DEFAULT),
            (after, "tuned", tuned, _TUNED),
        ):
            ax.plot(
                run.t,
                [100 * d for d in run.distance_m],
                color=colour,
                linewidth=1.6,
                label=_label(name, gains, run),
            )
            settle = settle_time(run)
            if settle is not None:
                ax.axvline(settle, color=colour, linewidth=0.8, linestyle=":")
        ax.set_title(f"{s.name} at {s.speed_mps:.2f} m/s ({s.noise} sensor noise)")
        ax.set_xlabel("time since the step (s)")
        ax.set_ylabel("right edge to wall, true (cm)")
        ax.grid(True, color="#eeeeee", linewidth=0.6, zorder=-1)
        ax.legend(loc="best", fontsize=8, framealpha=0.85)
    figure.suptitle("Wall-follow step responses, simulated")
    return figure
