"""Fitting one Sharp IR sensor's own power law ``d_cm = a_cm · V^b`` to measured volts.

Units differ enough that the datasheet curve is centimetres off at the far end, so each sensor
is measured against a ruler and fitted on its own. The power law is a straight line in log-log
space; distance is regressed on volts (not the other way round) because the robot predicts
distance from volts, so that is the error the fit should make small. Only the monotonic branch
fits the law: nearer than the peak the output falls again (the fold, see docs/ir.md), and those
points are dropped and counted. ``mailbot calibrate ir`` runs these functions; the fit ends up
in the config's ``[ir]`` keys that ``mailbot.robot.ads1115.IrReader`` converts with.

Input: ``distance_m,volts`` rows for one sensor, or ``sensor,distance_m,volts`` rows for both
(``front``/``rear`` or ``0``/``1``), a header optional.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from mailbot.calibration import MAX_PROBLEMS, FloatArray, is_number, parse_number, read_text
from mailbot.errors import MailbotError
from mailbot.ir import IrProfile, volts

if TYPE_CHECKING:
    from matplotlib.figure import Figure

SENSORS = ("front", "rear")
#: A Sharp sensor runs from 5 V and cannot put out more; anything above is a mistyped reading.
MAX_VOLTS = 5.0
#: Fewer distinct distances than this leave the exponent poorly pinned down.
MIN_GOOD_DISTANCES = 4
#: A fit over less than this fraction of the profile's valid range is extrapolated for the rest.
MIN_GOOD_COVERAGE = 0.5

_SENSOR_NAMES = {"front": "front", "rear": "rear", "0": "front", "1": "rear"}


@dataclass(frozen=True, slots=True)
class IrReadings:
    """One sensor's rows; ``last_line`` is where a complaint about the whole set points."""

    distances_m: FloatArray
    volts: FloatArray
    last_line: int


@dataclass(frozen=True, slots=True)
class IrFit:
    """A fitted ``d_cm = a_cm · V^b`` for one sensor and what it rests on.

    ``distances`` are the distinct distances used, ascending; ``dropped_samples`` readings at
    ``dropped_distances`` distances were on the fold (see :func:`monotonic_mask`).
    ``residual_rms_cm`` is the RMS of predicted minus true distance over the readings used.
    """

    sensor: str
    a_cm: float
    b: float
    residual_rms_cm: float
    samples: int
    distances: tuple[float, ...]
    dropped_samples: int = 0
    dropped_distances: int = 0
    warnings: tuple[str, ...] = ()

    def distance_cm(self, v: npt.ArrayLike) -> FloatArray:
        return np.asarray(self.a_cm * np.asarray(v, dtype=np.float64) ** self.b, dtype=np.float64)

    def config_values(self) -> dict[str, float]:
        """The ``[ir]`` keys for this sensor, rounded well below the fit's own uncertainty."""
        return {f"{self.sensor}_fit_a_cm": round(self.a_cm, 4), f"{self.sensor}_fit_b": round(self.b, 5)}

    def as_dict(self) -> dict[str, object]:
        return {
            "a_cm": round(self.a_cm, 4),
            "b": round(self.b, 5),
            "residual_rms_cm": round(self.residual_rms_cm, 3),
            "samples": self.samples,
            "distances": list(self.distances),
            "range_m": [self.distances[0], self.distances[-1]],
            "dropped_samples": self.dropped_samples,
            "dropped_distances": self.dropped_distances,
            "warnings": list(self.warnings),
        }


def read_ir_csv(path: Path, sensor: str | None = None) -> dict[str, IrReadings]:
    """Each sensor's readings from a ``[sensor,]distance_m,volts`` CSV file, by sensor name."""
    return parse_ir_csv(read_text(path), str(path), sensor)


def parse_ir_csv(text: str, path: str, sensor: str | None = None) -> dict[str, IrReadings]:
    """Each sensor's readings from the text of a ``[sensor,]distance_m,volts`` CSV, by sensor name.

    Without a sensor column ``sensor`` says whose the rows are (and is required); with one,
    ``sensor`` keeps only that sensor's rows. Every bad row is reported as ``FILE:LINE: message``
    (up to 20), so a hand-typed file is fixed in one pass.
    """
    if sensor is not None and sensor not in SENSORS:
        raise MailbotError(f"unknown sensor {sensor!r} (known: {', '.join(SENSORS)})")
    problems: list[str] = []
    rows: dict[str, list[tuple[float, float]]] = {}
    last_lines: dict[str, int] = {}
    columns: int | None = None
    last_line = 0
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        last_line = number
        cells = [cell.strip() for cell in next(csv.reader([line]))]
        where = f"{path}:{number}"
        name: str | None
        if columns is None:
            if len(cells) not in (2, 3):
                raise MailbotError(
                    f"{where}: expected 2 columns (distance_m,volts) or 3 (sensor,distance_m,volts), "
                    f"found {len(cells)}"
                )
            columns = len(cells)
            if not any(is_number(cell) for cell in cells) and cells[0].lower() not in _SENSOR_NAMES:
                continue  # header
        if len(cells) != columns:
            layout = "distance_m,volts" if columns == 2 else "sensor,distance_m,volts"
            problems.append(f"{where}: expected {columns} columns ({layout}), found {len(cells)}")
            continue
        if columns == 3:
            name = _SENSOR_NAMES.get(cells[0].lower())
            if name is None:
                problems.append(f"{where}: sensor {cells[0]!r} is not front, rear, 0 or 1")
        elif sensor is None:
            raise MailbotError(
                f"{where}: the rows name no sensor; say whose they are with --sensor front or --sensor rear"
            )
        else:
            name = sensor
        distance, v = parse_number(cells[-2]), parse_number(cells[-1])
        if distance is None:
            problems.append(f"{where}: distance {cells[-2]!r} is not a number")
        elif distance <= 0:
            problems.append(f"{where}: distance must be positive metres, not {cells[-2]}")
        if v is None:
            problems.append(f"{where}: volts {cells[-1]!r} is not a number")
        elif not 0 < v <= MAX_VOLTS:
            problems.append(f"{where}: volts {cells[-1]} is outside 0–{MAX_VOLTS:g} V (0 V is no return)")
        if len(problems) >= MAX_PROBLEMS:
            problems.append(f"{path}: stopped after {MAX_PROBLEMS} problems")
            break
        if problems or name is None or distance is None or v is None:
            continue
        if sensor is None or name == sensor:
            rows.setdefault(name, []).append((distance, v))
            last_lines[name] = number
    if problems:
        raise MailbotError(problems)
    if not rows:
        whose = f" for the {sensor} sensor" if sensor is not None and columns == 3 else ""
        raise MailbotError(
            f"{path}:{max(last_line, 1)}: no readings{whose} (expected rows of distance_m,volts)"
        )
    readings: dict[str, IrReadings] = {}
    for name in SENSORS:
        if name not in rows:
            continue
        distinct = {d for d, _ in rows[name]}
        if len(distinct) < 2:
            raise MailbotError(
                f"{path}:{last_lines[name]}: too few rows: the {name} sensor's {len(rows[name])} "
                "reading(s) are all at one distance; a fit needs at least 2 distances"
            )
        data = np.asarray(rows[name], dtype=np.float64)
        readings[name] = IrReadings(data[:, 0], data[:, 1], last_lines[name])
    return readings


def monotonic_mask(distances_m: npt.ArrayLike, v: npt.ArrayLike) -> npt.NDArray[np.bool_]:
    """Readings on the monotonic branch: beyond the distance whose mean voltage is highest.

    Walking in from far away the voltage rises until the peak and falls again nearer than it, so
    everything nearer than the highest mean is on the fold and would bend the fit. When nearer
    readings exist the fold was measured, and the highest one may lie on either side of the true
    peak (a little short of it still reads nearly the peak voltage), so it goes too; when there
    are none, the nearest distance measured is taken to be on the branch and kept.
    """
    d = np.asarray(distances_m, dtype=np.float64).ravel()
    volts_ = np.asarray(v, dtype=np.float64).ravel()
    levels = np.unique(d)
    means = np.array([volts_[d == level].mean() for level in levels])
    peak = int(np.argmax(means))
    return np.asarray(d > levels[peak]) if peak > 0 else np.ones(d.shape, dtype=np.bool_)


def fit_ir(
    distances_m: npt.ArrayLike,
    v: npt.ArrayLike,
    profile: IrProfile,
    sensor: str = "front",
    source: str = "fit",
) -> IrFit:
    """Least squares of log d on log V over the monotonic branch; ``source`` prefixes errors.

    ``profile`` is the sensor model the robot is configured with: its valid range is what the
    coverage warning compares against.
    """
    d = np.asarray(distances_m, dtype=np.float64).ravel()
    volts_ = np.asarray(v, dtype=np.float64).ravel()
    if d.shape != volts_.shape:
        raise MailbotError(f"{source}: {d.size} distances but {volts_.size} voltages; they must match")
    if not (np.all(np.isfinite(d)) and np.all(np.isfinite(volts_)) and np.all(d > 0) and np.all(volts_ > 0)):
        raise MailbotError(f"{source}: distances and voltages must be positive finite numbers")
    if np.unique(d).size < 2:
        raise MailbotError(f"{source}: a fit needs readings at 2 or more distinct distances")
    keep = monotonic_mask(d, volts_)
    used_d, used_v = d[keep], volts_[keep]
    distinct = np.unique(used_d)
    dropped = int(d.size - used_d.size)
    dropped_distances = int(np.unique(d).size - distinct.size)
    if distinct.size < 2:
        peak_m = float(np.max(d[~keep]))
        raise MailbotError(
            f"{source}: the {sensor} sensor's voltage is highest at {peak_m:g} m, which leaves "
            f"{distinct.size} distance(s) beyond the fold to fit (at least 2 are needed); "
            "measure farther out, or is the file distance_m,volts?"
        )
    b, log_a = np.polyfit(np.log(used_v), np.log(used_d * 100), 1)
    a_cm = math.exp(float(log_a))
    b = float(b)
    if not b < 0:
        raise MailbotError(
            f"{source}: the {sensor} sensor's fitted exponent is {b:.3f}, not negative: "
            "its voltage rises with distance; is the file distance_m,volts?"
        )
    residual = a_cm * used_v**b - used_d * 100
    warnings: list[str] = []
    if distinct.size < MIN_GOOD_DISTANCES:
        warnings.append(
            f"{sensor}: only {distinct.size} distinct distances; measure at {MIN_GOOD_DISTANCES} or more "
            "to pin down the exponent"
        )
    span = float(distinct[-1] - distinct[0])
    valid = profile.max_range_m - profile.min_range_m
    if span < MIN_GOOD_COVERAGE * valid:
        warnings.append(
            f"{sensor}: the readings cover {distinct[0]:g}–{distinct[-1]:g} m, less than half of the "
            f"{profile.name}'s valid {profile.min_range_m:g}–{profile.max_range_m:g} m; "
            "the rest is extrapolated"
        )
    beyond = int(np.sum(used_d > profile.max_range_m))
    if beyond:
        warnings.append(
            f"{sensor}: {beyond} reading(s) lie beyond the {profile.name}'s {profile.max_range_m:g} m, "
            "where the output flattens and bends the fit"
        )
    return IrFit(
        sensor=sensor,
        a_cm=a_cm,
        b=b,
        residual_rms_cm=float(np.sqrt(np.mean(residual**2))),
        samples=int(used_d.size),
        distances=tuple(float(x) for x in distinct),
        dropped_samples=dropped,
        dropped_distances=dropped_distances,
        warnings=tuple(warnings),
    )


def plot_ir_fit(
    fits: Sequence[IrFit], readings: Mapping[str, IrReadings], profile: IrProfile, path: Path
) -> None:
    """Each sensor's readings (those on the fold hollow), its fit, and the profile's own curve.

    Drawn as volts against distance, as the datasheets draw it, so a fold or a flattening far
    end shows at a glance; PNG or SVG by suffix, written atomically.
    """
    from mailbot.plot import check_plot_path
    from mapping.render import save_figure

    fmt = check_plot_path(path)
    save_figure(lambda: _figure(fits, readings, profile), path, fmt, salt="mailbot-calibrate-ir")


_COLOURS = {"front": "#1f5fbf", "rear": "#d62728"}


def _figure(fits: Sequence[IrFit], readings: Mapping[str, IrReadings], profile: IrProfile) -> Figure:
    from matplotlib.figure import Figure

    figure = Figure(figsize=(7.5, 4.8), layout="constrained")
    axes = figure.add_subplot()
    axes.axvspan(profile.min_range_m, profile.max_range_m, color="#f0f0f0", zorder=0, label="valid range")
    far = max(profile.max_range_m, *(fit.distances[-1] for fit in fits)) * 1.1
    grid = np.linspace(0.0, far, 400)
    axes.plot(
        grid,
        [volts(profile, float(x)) for x in grid],
        color="#7f7f7f",
        linestyle="--",
        linewidth=1,
        label=f"{profile.name} model",
    )
    for fit in fits:
        data = readings[fit.sensor]
        colour = _COLOURS.get(fit.sensor, "#2ca02c")
        keep = monotonic_mask(data.distances_m, data.volts)
        axes.scatter(
            data.distances_m[keep],
            data.volts[keep],
            s=14,
            color=colour,
            alpha=0.6,
            label=f"{fit.sensor}: fitted",
        )
        if not np.all(keep):
            axes.scatter(
                data.distances_m[~keep],
                data.volts[~keep],
                s=14,
                facecolors="none",
                edgecolors=colour,
                label=f"{fit.sensor}: dropped (the fold)",
            )
        v_top = float(data.volts[keep].max())
        v_low = float(data.volts[keep].min())
        curve_v = np.geomspace(v_top, max(v_low * 0.8, 1e-3), 200)
        axes.plot(
            fit.distance_cm(curve_v) / 100,
            curve_v,
            color=colour,
            label=f"{fit.sensor}: d = {fit.a_cm:.2f}·V^{fit.b:.3f} cm, RMS {fit.residual_rms_cm:.2f} cm",
        )
    axes.set_xlim(0.0, far)
    axes.set_xlabel("distance (m)")
    axes.set_ylabel("output (V)")
    axes.set_title(f"IR calibration against the {profile.name} profile")
    axes.grid(True, alpha=0.3)
    axes.legend(loc="upper right", fontsize="small")
    return figure
