"""Fitting the beacons' log-distance path-loss model to measured RSSI.

RSSI(d) = P1m − 10·n·log10(d) is a straight line in log10 d, so an ordinary (optionally weighted)
least-squares line gives the 1 m power P1m and the exponent n, and the pooled spread of readings
taken at one distance estimates the per-packet noise the simulator draws. These functions are
what ``mailbot calibrate rssi`` runs; docs/ble.md records the fit behind the shipped defaults.

Two input forms: a ``distance_m,rssi`` CSV, one reading per row, and a scanner log of
``timestamp,address,rssi`` rows plus the times a beacon was put down at each distance (the
lineage's 2021–22 experiment), which :func:`segment_by_placement` turns into the first form.
"""

from __future__ import annotations

import csv
import datetime as dt
import io
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import overload

import numpy as np
import numpy.typing as npt

from mailbot.errors import MailbotError
from mapping.cells import NUMBER_PATTERN
from mapping.commit import write_atomically

#: The 2023 report's range: the beacons averaged above −90 dBm within 14.2 m (seed §3.3).
REFERENCE_RANGE_M = 14.2
REFERENCE_RSSI_DBM = -90.0
#: A fit whose exponent is below this says the RSSI hardly falls with distance: not a path loss
#: (free space is 2; the lineage's tunnels measure about 1.8).
MIN_PATH_LOSS_EXPONENT = 0.5
#: A reading farther than this from its beacon is a typo: beacons go unheard beyond tens of metres.
MAX_DISTANCE_M = 1000.0
#: HCI reports RSSI from −127 dBm; anything at or above 0 dBm is a sign-dropped value such as
#: the lineage's ``abs(rssi)`` thresholds.
MIN_RSSI_DBM = -127.0

_PLOT_FORMATS = {".png": "png", ".svg": "svg"}
MAX_PROBLEMS = 20

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class PathLossFit:
    """A fitted RSSI(d) = P1m − 10·n·log10(d) with its uncertainties.

    ``residual_std_db`` is the scatter about the line (all causes: per-packet noise, fading at
    each spot, beacon differences); ``within_std_db`` is the pooled scatter of readings at the
    same distance, the per-packet noise alone when the rows are single packets at fixed spots.
    ``distances`` are the distinct distances measured, ascending.
    """

    rssi_at_1m_dbm: float
    path_loss_exponent: float
    residual_std_db: float
    samples: int
    distances: tuple[float, ...]
    rssi_at_1m_stderr_db: float = 0.0
    path_loss_exponent_stderr: float = 0.0
    within_std_db: float | None = None

    @overload
    def predict(self, distance_m: float) -> float: ...
    @overload
    def predict(self, distance_m: npt.ArrayLike) -> FloatArray: ...
    def predict(self, distance_m: float | npt.ArrayLike) -> float | FloatArray:
        """Mean RSSI (dBm) at ``distance_m`` metres."""
        if isinstance(distance_m, int | float):
            return self.rssi_at_1m_dbm - 10.0 * self.path_loss_exponent * math.log10(distance_m)
        d = np.asarray(distance_m, dtype=np.float64)
        return self.rssi_at_1m_dbm - 10.0 * self.path_loss_exponent * np.log10(d)

    def distance_at(self, rssi_dbm: float) -> float:
        """The distance (m) at which the mean RSSI falls to ``rssi_dbm``: the range for a threshold."""
        if self.path_loss_exponent <= 0:
            return math.inf
        try:
            return float(10.0 ** ((self.rssi_at_1m_dbm - rssi_dbm) / (10.0 * self.path_loss_exponent)))
        except OverflowError:  # an exponent near zero: the level hardly falls at all
            return math.inf

    def config_values(self) -> dict[str, float]:
        """The ``[ble]`` keys this fit determines, rounded to what the data supports."""
        values = {
            "rssi_at_1m_dbm": round(self.rssi_at_1m_dbm, 1),
            "path_loss_exponent": round(self.path_loss_exponent, 2),
        }
        if self.within_std_db is not None:
            values["packet_sigma_db"] = round(self.within_std_db, 1)
        return values

    def as_dict(self) -> dict[str, object]:
        """A JSON-ready summary."""
        return {
            "rssi_at_1m_dbm": round(self.rssi_at_1m_dbm, 2),
            "rssi_at_1m_stderr_db": round(self.rssi_at_1m_stderr_db, 2),
            "path_loss_exponent": round(self.path_loss_exponent, 3),
            "path_loss_exponent_stderr": round(self.path_loss_exponent_stderr, 3),
            "residual_std_db": round(self.residual_std_db, 2),
            "within_std_db": None if self.within_std_db is None else round(self.within_std_db, 2),
            "samples": self.samples,
            "distances": list(self.distances),
            "range_at_minus_90_dbm_m": _finite(self.distance_at(REFERENCE_RSSI_DBM), 2),
        }


def _finite(value: float, digits: int) -> float | None:
    """``value`` rounded, or None (JSON's null) where it is not a number JSON can hold."""
    return round(value, digits) if math.isfinite(value) else None


def read_rssi_csv(path: Path) -> tuple[FloatArray, FloatArray]:
    """Distances (m) and RSSI readings (dBm) from a ``distance_m,rssi`` CSV file."""
    return parse_rssi_csv(read_text(path), str(path))


def parse_rssi_csv(text: str, path: str) -> tuple[FloatArray, FloatArray]:
    """Distances (m) and RSSI readings (dBm) from the text of a ``distance_m,rssi`` CSV.

    A header row is allowed as the first non-blank line; blank lines are skipped. Every bad row
    is reported as ``FILE:LINE: message`` (up to 20 of them), so a hand-typed file can be fixed
    in one pass.
    """
    problems: list[str] = []
    distances: list[float] = []
    readings: list[float] = []
    first = True
    last_line = 0
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        last_line = number
        cells = [cell.strip() for cell in next(csv.reader([line]))]
        if first:
            first = False
            if len(cells) == 2 and not any(is_number(cell) for cell in cells):
                continue  # header
        where = f"{path}:{number}"
        if len(cells) != 2:
            problems.append(f"{where}: expected 2 columns (distance_m,rssi), found {len(cells)}")
            continue
        distance = parse_number(cells[0])
        rssi = parse_number(cells[1])
        if distance is None:
            problems.append(f"{where}: distance {cells[0]!r} is not a number")
        elif not 0 < distance <= MAX_DISTANCE_M:
            limit = f"{MAX_DISTANCE_M:g} m"
            problems.append(f"{where}: distance must be positive metres, at most {limit}, not {cells[0]}")
        if rssi is None:
            problems.append(f"{where}: rssi {cells[1]!r} is not a number")
        elif rssi >= 0:
            hint = f" (did you mean -{cells[1]}?)" if rssi > 0 else ""
            problems.append(f"{where}: rssi {cells[1]} is not negative; RSSI is in dBm{hint}")
        elif rssi < MIN_RSSI_DBM:
            problems.append(
                f"{where}: rssi {cells[1]} is below {MIN_RSSI_DBM:.0f} dBm, which no receiver reports"
            )
        if distance is not None and distance > 0 and rssi is not None and MIN_RSSI_DBM <= rssi < 0:
            distances.append(distance)
            readings.append(rssi)
        if len(problems) >= MAX_PROBLEMS:
            problems.append(f"{path}: stopped after {MAX_PROBLEMS} problems")
            break
    if problems:
        raise MailbotError(problems)
    if not distances:
        raise MailbotError(f"{path}:{max(last_line, 1)}: no readings (expected rows of distance_m,rssi)")
    distinct = sorted(set(distances))
    if len(distinct) < 2:
        raise MailbotError(
            f"{path}:{last_line}: every reading is at {distinct[0]:g} m; "
            "a path-loss fit needs at least 2 distinct distances"
        )
    return np.asarray(distances, dtype=np.float64), np.asarray(readings, dtype=np.float64)


def fit_path_loss(
    distances: npt.ArrayLike, rssi: npt.ArrayLike, weights: npt.ArrayLike | None = None
) -> PathLossFit:
    """Least-squares P1m and n for RSSI = P1m − 10·n·log10(d).

    ``weights`` count as repeated readings (a weight of 5 is five readings of that value), which
    is how an average over several beacons enters beside single readings.
    """
    d = np.asarray(distances, dtype=np.float64).ravel()
    r = np.asarray(rssi, dtype=np.float64).ravel()
    w = np.ones_like(d) if weights is None else np.asarray(weights, dtype=np.float64).ravel()
    if not d.shape == r.shape == w.shape:
        raise MailbotError(
            f"fit: {d.size} distances, {r.size} RSSI readings and {w.size} weights; they must match"
        )
    if not (np.all(np.isfinite(d)) and np.all(np.isfinite(r)) and np.all(np.isfinite(w))):
        raise MailbotError("fit: distances, readings and weights must be finite numbers")
    if np.any(d <= 0):
        raise MailbotError("fit: distances must be positive")
    if np.any(w <= 0):
        raise MailbotError("fit: weights must be positive")
    distinct = np.unique(d)
    if distinct.size < 2:
        raise MailbotError("fit: a path-loss fit needs readings at 2 or more distinct distances")
    design = np.column_stack([np.ones_like(d), -10.0 * np.log10(d)])
    root = np.sqrt(w)
    solution, *_ = np.linalg.lstsq(design * root[:, None], r * root, rcond=None)
    p1m, n = float(solution[0]), float(solution[1])
    residuals = r - design @ solution
    dof = float(w.sum()) - 2.0
    variance = float(np.sum(w * residuals**2)) / dof if dof > 0 else 0.0
    covariance = variance * np.linalg.inv(design.T @ (design * w[:, None]))
    return PathLossFit(
        rssi_at_1m_dbm=p1m,
        path_loss_exponent=n,
        residual_std_db=math.sqrt(variance),
        samples=int(d.size),
        distances=tuple(float(x) for x in distinct),
        rssi_at_1m_stderr_db=math.sqrt(max(float(covariance[0, 0]), 0.0)),
        path_loss_exponent_stderr=math.sqrt(max(float(covariance[1, 1]), 0.0)),
        within_std_db=pooled_std(d, r),
    )


def pooled_std(groups: npt.ArrayLike, values: npt.ArrayLike) -> float | None:
    """Pooled standard deviation of ``values`` within equal ``groups``; None without repeats.

    Readings at one spot share that spot's fading, so their spread is the per-packet noise,
    while the spread about the fitted line also holds the fading from spot to spot.
    """
    g = np.asarray(groups).ravel()
    v = np.asarray(values, dtype=np.float64).ravel()
    squares = 0.0
    dof = 0
    for key in np.unique(g):
        member = v[g == key]
        if member.size > 1:
            squares += float(np.sum((member - member.mean()) ** 2))
            dof += member.size - 1
    return math.sqrt(squares / dof) if dof > 0 else None


def read_ping_log(path: Path) -> tuple[FloatArray, list[str], FloatArray]:
    """Times (POSIX s), addresses (lower case) and RSSI (dBm) from a ``timestamp,address,rssi`` log."""
    return parse_ping_log(read_text(path), str(path))


def parse_ping_log(text: str, path: str) -> tuple[FloatArray, list[str], FloatArray]:
    """Times, addresses and RSSI from the text of a ping log.

    Timestamps are ISO 8601; one without a zone is taken as UTC, which is how the lineage's
    scanner wrote them. Bad rows raise ``FILE:LINE: message``.
    """
    problems: list[str] = []
    times: list[float] = []
    macs: list[str] = []
    readings: list[float] = []
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        cells = [cell.strip() for cell in next(csv.reader([line]))]
        if number == 1 and cells and cells[0].lower() == "timestamp":
            continue
        where = f"{path}:{number}"
        if len(cells) != 3:
            problems.append(f"{where}: expected 3 columns (timestamp,address,rssi), found {len(cells)}")
            continue
        try:
            stamp = dt.datetime.fromisoformat(cells[0])
        except ValueError:
            problems.append(f"{where}: timestamp {cells[0]!r} is not ISO 8601")
            continue
        if stamp.tzinfo is None:
            stamp = stamp.replace(tzinfo=dt.UTC)
        rssi = parse_number(cells[2])
        if rssi is None or not MIN_RSSI_DBM <= rssi < 0:
            problems.append(f"{where}: rssi {cells[2]!r} is not a negative dBm value")
            continue
        times.append(stamp.timestamp())
        macs.append(cells[1].lower())
        readings.append(rssi)
        if len(problems) >= MAX_PROBLEMS:
            break
    if problems:
        raise MailbotError(problems)
    return np.asarray(times, dtype=np.float64), macs, np.asarray(readings, dtype=np.float64)


def segment_by_placement(
    times: npt.ArrayLike,
    rssi: npt.ArrayLike,
    placements: Sequence[tuple[float, float]],
    guard_s: float = 6.0,
) -> tuple[FloatArray, FloatArray]:
    """Readings labelled with the distance the beacon stood at when they were taken.

    ``placements`` are (time, distance) pairs in time order: the beacon was put down at that
    distance at that time and stayed until the next placement. Readings before the first
    placement are dropped, and so are those within ``guard_s`` before the next placement,
    when the beacon may already be in someone's hand. The last placement runs to the end.
    """
    t = np.asarray(times, dtype=np.float64)
    r = np.asarray(rssi, dtype=np.float64)
    if t.shape != r.shape:
        raise ValueError("segment_by_placement: times and rssi differ in length")
    starts = [p[0] for p in placements]
    if any(b <= a for a, b in itertools.pairwise(starts)):
        raise MailbotError("placements must be in increasing time order")
    out_d: list[FloatArray] = []
    out_r: list[FloatArray] = []
    for index, (start, distance) in enumerate(placements):
        end = starts[index + 1] - guard_s if index + 1 < len(placements) else math.inf
        mask = (t >= start) & (t < end)
        out_d.append(np.full(int(mask.sum()), float(distance)))
        out_r.append(r[mask])
    if not out_d:
        return np.empty(0), np.empty(0)
    return np.concatenate(out_d), np.concatenate(out_r)


def plot_fit(fit: PathLossFit, distances: npt.ArrayLike, rssi: npt.ArrayLike, path: Path) -> None:
    """Readings, per-distance means, the fitted curve and the 2023 report's −90 dBm / 14.2 m mark.

    The suffix picks PNG or SVG; the file is written atomically, so a failed plot leaves any
    earlier one in place.
    """
    fmt = _PLOT_FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise MailbotError(f"{path}: cannot plot to a {path.suffix or 'suffix-less'} file; use .png or .svg")
    if not path.parent.is_dir():
        raise MailbotError(f"{path}: cannot write: directory {path.parent} does not exist")
    import matplotlib
    from matplotlib.figure import Figure
    from matplotlib.ticker import FuncFormatter

    d = np.asarray(distances, dtype=np.float64).ravel()
    r = np.asarray(rssi, dtype=np.float64).ravel()
    with matplotlib.rc_context({"svg.hashsalt": "mailbot-calibrate", "svg.fonttype": "none"}):
        figure = Figure(figsize=(7.5, 4.8), dpi=120, layout="constrained")
        axes = figure.add_subplot()
        axes.scatter(d, r, s=12, alpha=0.35, color="#1f5fbf", label=f"readings ({d.size})")
        levels = np.unique(d)
        means = [float(r[d == x].mean()) for x in levels]
        spreads = [float(r[d == x].std()) for x in levels]
        axes.errorbar(
            levels, means, yerr=spreads, fmt="o", color="#0b2e66", capsize=3, label="mean ± std per distance"
        )
        top = max(float(d.max()), REFERENCE_RANGE_M) * 1.3
        grid = np.geomspace(min(float(d.min()), 1.0) / 1.3, top, 200)
        axes.plot(
            grid,
            fit.predict(grid),
            color="#d62728",
            label=f"fit: {fit.rssi_at_1m_dbm:.1f} − 10·{fit.path_loss_exponent:.2f}·log10(d)",
        )
        axes.axhline(REFERENCE_RSSI_DBM, color="#7f7f7f", linestyle="--", linewidth=1)
        axes.axvline(REFERENCE_RANGE_M, color="#7f7f7f", linestyle="--", linewidth=1)
        axes.plot(
            [REFERENCE_RANGE_M],
            [REFERENCE_RSSI_DBM],
            marker="*",
            markersize=12,
            color="#2ca02c",
            linestyle="none",
            label="2023 report: −90 dBm at 14.2 m",
        )
        axes.set_xscale("log")
        axes.xaxis.set_major_formatter(FuncFormatter(lambda x, _pos: f"{x:g}"))
        axes.set_xlabel("distance (m)")
        axes.set_ylabel("RSSI (dBm)")
        axes.set_title(
            f"Path-loss fit: residual σ = {fit.residual_std_db:.1f} dB, "
            f"range to −90 dBm = {fit.distance_at(REFERENCE_RSSI_DBM):.1f} m"
        )
        axes.grid(True, which="both", alpha=0.3)
        axes.legend(loc="lower left", fontsize="small")
        buffer = io.BytesIO()
        metadata: dict[str, str | None] = {"Date": None} if fmt == "svg" else {}
        figure.savefig(buffer, format=fmt, metadata=metadata)
    write_atomically({path: buffer.getvalue()})


def read_text(path: Path) -> str:
    """A hand-made CSV's text (a UTF-8 BOM allowed); unreadable or not UTF-8 is one line."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise MailbotError(f"{path}: cannot read: {exc.strerror}") from None
    return decode_text(data, str(path))


def decode_text(data: bytes, path: str) -> str:
    """``data`` as UTF-8 text (a BOM allowed), or one line naming the file and the line."""
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        raise MailbotError(f"{path}:{line}: not UTF-8 text") from None


def parse_number(cell: str) -> float | None:
    """The cell as a finite number, or None."""
    if not NUMBER_PATTERN.fullmatch(cell):  # as the map files take them: not 1_000, not ١٢
        return None
    value = float(cell)
    return value if math.isfinite(value) else None


def is_number(cell: str) -> bool:
    """Whether the cell reads as a number at all (inf and nan too): a header has none."""
    try:
        float(cell)
    except ValueError:
        return False
    return True
