"""Reproduce the default beacon-radio fit (docs/ble.md) from what the lineage measured.

    python -m benchmarks.ble_fit [--lineage DIR] [--json]

Sources, read in place and never copied into the project:
- the eight 2023–24 beacons' 1 m / 10 m readings, as that team recorded them (below; docs/ble.md);
- the 2023 report's average of −90 dBm at 14.2 m (seed §3.3), counted as five readings because
  the report averaged five beacons;
- the 2021–22 distance experiment (``2021-22/beacon-testing/``): a scanner log per run and, in
  ``experiment.txt``, the local time each distance was set up. Its receiver read the same beacons
  10–13 dB hotter than the 2023–24 one, so each of its beacons gets its own intercept: it informs
  the exponent n (a property of the corridor), not P1m (a property of our receiver). Each
  (beacon, distance) enters as one mean, weighted like one 2023–24 reading, because pings at one
  spot share that spot's fading and are not independent evidence about the slope.
The per-packet noise is the pooled scatter of the 2021–22 pings within each distance. The decode
rates are then solved so that a nominal beacon averages the 2023 report's consistency factors
(90.4 % clear, 84.8 % with people in the way) over its five distances out to 14.2 m
(``mailbot.sim.radio.field_reception``).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import json
import math
import os
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mailbot.calibration import (
    REFERENCE_RANGE_M,
    REFERENCE_RSSI_DBM,
    pooled_std,
    read_ping_log,
    segment_by_placement,
)
from mailbot.config import BleConfig
from mailbot.errors import MailbotError
from mailbot.sim.radio import FIELD_DISTANCES_M, field_reception, probe

REPO = Path(__file__).resolve().parents[1]

#: 2023–24 readings (dBm) at 1 m and 10 m, by MAC prefix, as that team recorded them (docs/ble.md).
READINGS_2023_24: dict[str, tuple[float, float]] = {
    "e2:77": (-73.0, -90.0),
    "ea:2f": (-69.0, -87.0),
    "fc:e2": (-71.0, -88.0),
    "e4:87": (-67.0, -87.0),
    "ee:16": (-71.0, -86.0),
    "d0:6a": (-91.0, -85.0),
    "df:2b": (-69.0, -93.0),
    "fb:ef": (-61.0, -89.0),
}
#: Its 1 m reading is 6 dB *weaker* than its 10 m one: no propagation does that, so the 1 m value
#: is a misreading (a typo, or the beacon face-down), and one bad point of 16 would move P1m by 3 dB.
EXCLUDED_2023_24 = ("d0:6a",)
#: How many readings the 2023 report's −90 dBm at 14.2 m stands for: its average of five beacons.
REFERENCE_WEIGHT = 5.0
#: Weight of one 2021–22 (beacon, distance) mean against one 2023–24 reading.
WEIGHT_2021_22 = 1.0
#: experiment.txt's times are Ottawa local time in December (EST); the logs' are UTC.
LOCAL_UTC_OFFSET = dt.timedelta(hours=-5)
#: Pings this close before the next set-up time may be from a beacon in transit.
GUARD_S = 6.0
#: The 2021–22 scanner wrote one line per ~3 s scan cycle; a longer gap is a cycle without the beacon.
REPORT_PERIOD_S = 3.0
BEACON_DIR = "2021-22/beacon-testing"
#: The defaults that are chosen rather than fitted (docs/ble.md says why each).
CHOSEN: dict[str, Any] = {  # Any: splatted into BleConfig
    "beacon_spread_sigma_db": 2.69,  # 2023 report: σ of the beacons' average readings
    "people_loss_db": 3.0,  # not measured: a body in the line of sight, in a corridor
    "sensitivity_dbm": -98.0,  # typical 1 Mb/s LE receivers; the lineage saw no floor down to -93
    "advertising_interval_s": 0.1,  # Apple's iBeacon recommendation; configure the beacons to it
    "scan_interval_s": 0.01125,  # BlueZ LE discovery (DISCOV_LE_SCAN_INT = 0x12 slots of 0.625 ms)
    "scan_window_s": 0.01125,  # ... DISCOV_LE_SCAN_WIN = 0x12: window = interval, scanning all the time
}
#: The probe table's distances: the 2023 report's five (mailbot.sim.radio.FIELD_DISTANCES_M).
PROBE_DISTANCES_M = FIELD_DISTANCES_M


@dataclass(frozen=True, slots=True)
class Run:
    """One beacon's series in experiment.txt."""

    title: str  # the experiment heading
    beacon: str  # as written, e.g. "Beacon 1 (c2a8)"
    columns: tuple[str, ...]
    placements: tuple[tuple[float, str, float], ...]  # (distance m, local time hh:mm:ss, recorded rssi)

    @property
    def floor_only(self) -> bool:
        """The hallway runs record only the floor; the height runs alternate floor and ceiling."""
        return len(self.columns) == 3


@dataclass(frozen=True, slots=True)
class Segment:
    """The pings of one 2021–22 run, labelled by distance."""

    mac: str
    log: str
    distances: np.ndarray
    rssi: np.ndarray
    report_fill: float  # fraction of 3 s scan cycles that reported the beacon


@dataclass(frozen=True, slots=True)
class JointFit:
    rssi_at_1m_dbm: float
    rssi_at_1m_stderr_db: float
    path_loss_exponent: float
    path_loss_exponent_stderr: float
    residual_std_db: float
    intercepts: dict[str, float]


def lineage_dir() -> Path:
    return Path(os.environ.get("MAILBOT_LINEAGE_DIR", REPO.parent / "shared" / "data" / "lineage"))


def parse_experiment(path: Path) -> list[Run]:
    """The runs in experiment.txt: a heading, a ``Beacon …`` line, a column line, then rows."""
    row = re.compile(r"^\s*([\d.]+)\s*m\s*,\s*(\d{1,2}:\d{2}:\d{2})\s*,\s*(-?\d+)")
    runs: list[Run] = []
    title = beacon = ""
    columns: tuple[str, ...] = ()
    rows: list[tuple[float, str, float]] = []

    def flush() -> None:
        if beacon and rows:
            runs.append(Run(title, beacon, columns, tuple(rows)))

    for line in path.read_text(encoding="utf-8").splitlines():
        text = line.strip()
        if not text:
            continue
        match = row.match(text)
        if match:
            rows.append((float(match[1]), match[2], float(match[3])))
        elif text.lower().startswith("beacon"):
            flush()
            beacon, rows = text, []
        elif text.lower().startswith("distance"):
            columns = tuple(c.strip() for c in text.split(","))
        elif not text.startswith("-") and not text.endswith(":"):
            flush()
            title, beacon, rows = text, "", []
    flush()
    return runs


def load_segments(root: Path) -> tuple[list[Segment], list[str]]:
    """The floor-only 2021–22 runs matched to their logs and cut by set-up time; and notes."""
    directory = root / BEACON_DIR
    experiment = directory / "experiment.txt"
    if not experiment.is_file():
        return [], [f"{experiment} not present: fit without the 2021–22 experiment"]
    logs = [(p, *read_ping_log(p)) for p in sorted(directory.glob("distance-experiment-raw-*.csv"))]
    segments: list[Segment] = []
    notes: list[str] = []
    for run in parse_experiment(experiment):
        if not run.floor_only:
            notes.append(
                f"excluded {run.title!r} / {run.beacon}: floor and ceiling alternate (height differences)"
            )
            continue
        for log, times, macs, rssi in logs:
            day = dt.datetime.fromtimestamp(times[0], dt.UTC).date()
            starts = [
                dt.datetime.combine(day, dt.time.fromisoformat(clock), dt.UTC) - LOCAL_UTC_OFFSET
                for _, clock, _ in run.placements
            ]
            placements = [(s.timestamp(), d) for s, (d, _, _) in zip(starts, run.placements, strict=True)]
            if not times[0] <= placements[0][0] <= times[-1]:
                continue
            suffix = re.search(r"\(([0-9a-f]{4})\)", run.beacon.lower())
            mac = macs[0]
            if suffix and mac.replace(":", "")[-4:] != suffix[1]:
                raise MailbotError(f"{log}: holds {mac}, but {experiment} says {run.beacon}")
            distances, values = segment_by_placement(times, rssi, placements, guard_s=GUARD_S)
            span = times[-1] - times[0]
            fill = len(times) / (span / REPORT_PERIOD_S + 1)
            segments.append(Segment(mac, log.name, distances, values, fill))
            break
        else:
            notes.append(f"no log covers {run.title!r} / {run.beacon}")
    return segments, notes


def joint_fit(observations: Sequence[tuple[float, float, float, str]], reference_group: str) -> JointFit:
    """Weighted least squares with one intercept per group and one common exponent.

    ``observations`` are (distance m, rssi dBm, weight, group); the returned P1m is that of
    ``reference_group`` (our receiver), the others are nuisance intercepts.
    """
    groups = sorted({o[3] for o in observations}, key=lambda g: (g != reference_group, g))
    d = np.array([o[0] for o in observations])
    r = np.array([o[1] for o in observations])
    w = np.array([o[2] for o in observations])
    design = np.zeros((len(observations), len(groups) + 1))
    for i, obs in enumerate(observations):
        design[i, groups.index(obs[3])] = 1.0
    design[:, -1] = -10.0 * np.log10(d)
    root = np.sqrt(w)
    solution, *_ = np.linalg.lstsq(design * root[:, None], r * root, rcond=None)
    residuals = r - design @ solution
    dof = float(w.sum()) - design.shape[1]
    variance = float(np.sum(w * residuals**2)) / dof
    covariance = variance * np.linalg.inv(design.T @ (design * w[:, None]))
    return JointFit(
        rssi_at_1m_dbm=float(solution[0]),
        rssi_at_1m_stderr_db=math.sqrt(covariance[0, 0]),
        path_loss_exponent=float(solution[-1]),
        path_loss_exponent_stderr=math.sqrt(covariance[-1, -1]),
        residual_std_db=math.sqrt(variance),
        intercepts={g: float(solution[i]) for i, g in enumerate(groups)},
    )


def observations_2023_24(exclude: Sequence[str] = EXCLUDED_2023_24) -> list[tuple[float, float, float, str]]:
    rows: list[tuple[float, float, float, str]] = []
    for prefix, (one, ten) in READINGS_2023_24.items():
        if prefix not in exclude:
            rows += [(1.0, one, 1.0, "2023-24"), (10.0, ten, 1.0, "2023-24")]
    return rows


def observations_2021_22(segments: Sequence[Segment]) -> list[tuple[float, float, float, str]]:
    rows: list[tuple[float, float, float, str]] = []
    for segment in segments:
        for distance in np.unique(segment.distances):
            mean = float(segment.rssi[segment.distances == distance].mean())
            rows.append((float(distance), mean, WEIGHT_2021_22, f"2021-22 {segment.mac}"))
    return rows


def analyse(root: Path) -> dict[str, object]:
    """Every number docs/ble.md quotes, as one JSON-ready object."""
    reference = [(REFERENCE_RANGE_M, REFERENCE_RSSI_DBM, REFERENCE_WEIGHT, "2023-24")]
    segments, notes = load_segments(root)
    fits = {
        "2023-24 all eight": joint_fit(observations_2023_24(exclude=()), "2023-24"),
        "2023-24 without d0:6a": joint_fit(observations_2023_24(), "2023-24"),
        "+ 2023 report at 14.2 m": joint_fit(observations_2023_24() + reference, "2023-24"),
    }
    chosen_name = "+ 2023 report at 14.2 m"
    within: float | None = None
    if segments:
        rows = observations_2023_24() + reference + observations_2021_22(segments)
        fits["+ 2021-22 experiment (chosen)"] = joint_fit(rows, "2023-24")
        chosen_name = "+ 2021-22 experiment (chosen)"
        # Group by (run, distance): a distance offset per run keeps runs apart.
        labels = np.concatenate([s.distances + 1000.0 * i for i, s in enumerate(segments)])
        values = np.concatenate([s.rssi for s in segments])
        within = pooled_std(labels, values)
    chosen = fits[chosen_name]
    n = chosen.path_loss_exponent
    per_beacon = {
        prefix: round(((one + (ten + 10 * n)) / 2), 1)
        for prefix, (one, ten) in READINGS_2023_24.items()
        if prefix not in EXCLUDED_2023_24
    }
    levels = BleConfig(
        **CHOSEN,
        rssi_at_1m_dbm=round(chosen.rssi_at_1m_dbm, 1),
        path_loss_exponent=round(n, 2),
        packet_sigma_db=round(within, 1) if within is not None else BleConfig().packet_sigma_db,
    )
    clear, people_rate = field_reception(levels)
    config = dataclasses.replace(
        levels, reception=round(clear, 3), reception_with_people=round(people_rate, 3)
    )
    table = []
    received: dict[str, list[float]] = {"clear": [], "people": []}
    for distance in PROBE_DISTANCES_M:
        row: dict[str, object] = {
            "distance_m": distance,
            "model_mean_dbm": round(_model(config, distance), 1),
        }
        for people in (False, True):
            result = probe(distance, people=people, samples=4000, seed=0, config=config)
            key = "people" if people else "clear"
            row[f"{key}_mean_dbm"] = result["rssi_mean"]
            row[f"{key}_std_db"] = result["rssi_std"]
            fraction = int(result["received"] or 0) / int(result["pings"] or 1)
            row[f"{key}_received"] = round(fraction, 3)
            received[key].append(fraction)
        table.append(row)
    field = {key: round(sum(values) / len(values), 4) for key, values in received.items()}
    return {
        "fits": {
            name: {
                "rssi_at_1m_dbm": round(f.rssi_at_1m_dbm, 2),
                "rssi_at_1m_stderr_db": round(f.rssi_at_1m_stderr_db, 2),
                "path_loss_exponent": round(f.path_loss_exponent, 3),
                "path_loss_exponent_stderr": round(f.path_loss_exponent_stderr, 3),
                "residual_std_db": round(f.residual_std_db, 2),
                "rssi_at_14_2_m_dbm": round(
                    f.rssi_at_1m_dbm - 10 * f.path_loss_exponent * math.log10(REFERENCE_RANGE_M), 2
                ),
                "intercepts": {g: round(v, 2) for g, v in f.intercepts.items()},
            }
            for name, f in fits.items()
        },
        "chosen": chosen_name,
        "raw_2021_22": [
            {
                "mac": s.mac,
                "log": s.log,
                "pings": int(s.rssi.size),
                "report_fill": round(s.report_fill, 3),
                "by_distance": {
                    f"{d:g}": {
                        "n": int(np.sum(s.distances == d)),
                        "mean": round(float(s.rssi[s.distances == d].mean()), 1),
                        "std": round(float(s.rssi[s.distances == d].std(ddof=1)), 1),
                    }
                    for d in np.unique(s.distances)
                },
            }
            for s in segments
        ],
        "packet_sigma_db": None if within is None else round(within, 2),
        "per_beacon_rssi_at_1m_dbm": per_beacon,
        "defaults": {k: v for k, v in dataclasses.asdict(config).items() if k != "rssi_at_1m_by_beacon"},
        "probe": table,
        "probe_field_average_received": field,
        "notes": notes,
    }


def _model(config: BleConfig, distance: float) -> float:
    return config.rssi_at_1m_dbm - 10 * config.path_loss_exponent * math.log10(distance)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.ble_fit", description=__doc__.splitlines()[0])
    parser.add_argument("--lineage", type=Path, default=None, help="the lineage data directory")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    try:
        result = analyse(args.lineage or lineage_dir())
    except MailbotError as exc:
        for line in exc.lines:
            print(f"ble_fit: {line}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    _print(result)
    return 0


def _print(result: dict[str, object]) -> None:
    fits = result["fits"]
    assert isinstance(fits, dict)
    print("Path-loss fits (P1m for the 2023-24 receiver; weighted least squares in log10 d)")
    print(f"  {'sources':32} {'P1m dBm':>14} {'n':>13} {'resid dB':>9} {'@14.2 m':>8}")
    for name, f in fits.items():
        print(
            f"  {name:32} {f['rssi_at_1m_dbm']:7.2f} ± {f['rssi_at_1m_stderr_db']:4.2f} "
            f"{f['path_loss_exponent']:6.3f} ± {f['path_loss_exponent_stderr']:4.3f} "
            f"{f['residual_std_db']:9.2f} {f['rssi_at_14_2_m_dbm']:8.2f}"
        )
    raw = result["raw_2021_22"]
    assert isinstance(raw, list)
    for segment in raw:
        print(
            f"2021-22 {segment['mac']} ({segment['log']}): {segment['pings']} pings, "
            f"{segment['report_fill']:.1%} of 3 s scan cycles reported it"
        )
        for d, s in segment["by_distance"].items():
            print(f"  {d:>5} m  n={s['n']:3}  mean {s['mean']:6.1f}  std {s['std']:4.1f}")
    sigma = result["packet_sigma_db"]
    print(
        f"packet sigma (pooled within distance, 2021-22 pings): {'n/a' if sigma is None else f'{sigma} dB'}"
    )
    print(f"per-beacon P1m with the chosen n (2023-24): {result['per_beacon_rssi_at_1m_dbm']}")
    print("defaults:")
    defaults = result["defaults"]
    assert isinstance(defaults, dict)
    for key, value in defaults.items():
        print(f"  {key} = {value}")
    print("probe, 4000 advertisements, seed 0 (clear | people):")
    table = result["probe"]
    assert isinstance(table, list)
    for row in table:
        print(
            f"  {row['distance_m']:5.1f} m  model {row['model_mean_dbm']:6.1f}  "
            f"clear {row['clear_mean_dbm']:6.1f} ± {row['clear_std_db']:.1f} ({row['clear_received']:.3f})  "
            f"people {row['people_mean_dbm']:6.1f} ± {row['people_std_db']:.1f} "
            f"({row['people_received']:.3f})"
        )
    field = result["probe_field_average_received"]
    assert isinstance(field, dict)
    print(f"  received over the five distances: clear {field['clear']:.3f}, people {field['people']:.3f}")
    notes = result["notes"]
    assert isinstance(notes, list)
    for note in notes:
        print(f"note: {note}")


if __name__ == "__main__":
    raise SystemExit(main())
