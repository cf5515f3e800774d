"""``mailbot bench lineage``'s report: per controller, its speeds with their spread, the runs in
which it lost the wall or was disrupted, its lost walls per metre, ITAE, the starts it followed
the wall from and its junctions; and ours over each (``mailbot.bench.lineage`` runs them)."""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from typing import Any

from mailbot.bench.lineage import (
    BAND,
    BAND_GAPS_M,
    CAN,
    CONTROLLER_NAMES,
    CONTROLLERS,
    JUNCTIONS,
    SCENARIOS,
    STRAIGHT,
)


def lineage_report(runs: Sequence[dict[str, Any]], n_runs: int, seed: int) -> dict[str, Any]:
    by: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for run in runs:
        by.setdefault((run["controller"], run["scenario"]), []).append(run)
    controllers: dict[str, Any] = {}
    for c in CONTROLLERS:
        entry: dict[str, Any] = {"name": CONTROLLER_NAMES[c]}
        metres = events = 0.0
        for scenario in STRAIGHT:
            rows = by.get((c, scenario), [])
            speeds = [r["speed_mps"] for r in rows]
            metres += sum(r["metres"] for r in rows)
            events += sum(r["lost_events"] for r in rows)
            entry[scenario] = {
                "runs": len(rows),
                "speed_mean": _round(statistics.fmean(speeds)) if speeds else None,
                "speed_sd": _round(statistics.stdev(speeds)) if len(speeds) > 1 else None,
                "finished": sum(r["finished"] for r in rows),
                "wall_lost_runs": sum(r["lost_events"] > 0 for r in rows),
                # The field's word (seed §3.1.1): the wall following did not run normally throughout.
                "disrupted_runs": sum(
                    r["lost_events"] > 0 or r["collisions"] > 0 or not r["finished"] for r in rows
                ),
                "collisions": sum(r["collisions"] for r in rows),
            }
            if scenario == "hallway" and rows:
                entry[scenario]["itae_mean"] = _round(statistics.fmean(r["itae"] for r in rows), 5)
        entry["lost_per_m"] = _round(events / metres, 4) if metres else None
        entry[BAND] = {}
        for gap in BAND_GAPS_M:  # "followed": covered the section and never touched the wall
            at = [r for r in by.get((c, BAND), []) if r["gap_m"] == gap]
            followed = sum(r["finished"] and r["collisions"] == 0 for r in at)
            entry[BAND][f"{100 * gap:g}"] = {"runs": len(at), "followed": followed}
        entry["junctions"] = {
            s: {"trials": len(by.get((c, s), [])), "success": sum(r["success"] for r in by.get((c, s), []))}
            for s in JUNCTIONS
            if s in CAN[c]
        }
        controllers[c] = entry
    ratios = {}
    for c in CONTROLLERS[1:]:
        ratios[c] = {
            s: _ratio(controllers["ours"][s]["speed_mean"], controllers[c][s]["speed_mean"]) for s in STRAIGHT
        }
    return {
        "bench": "lineage",
        "runs": n_runs,
        "seed": seed,
        "controllers": controllers,
        "speed_ratio": ratios,
    }


def _round(x: float, digits: int = 4) -> float:
    return round(x, digits)


def _ratio(ours: float | None, theirs: float | None) -> float | None:
    return round(ours / theirs, 2) if ours is not None and theirs else None


def lineage_problem(run: dict[str, Any]) -> str | None:
    """What keeps a run read back from a results file from being counted, or None."""
    if run.get("controller") not in CONTROLLERS or run.get("scenario") not in SCENARIOS:
        return "a run of an unknown controller or scenario"
    if not isinstance(run.get("lost_events"), int) or not isinstance(run.get("collisions"), int):
        return "a run without its lost-wall and collision counts"
    if run["scenario"] == BAND and not isinstance(run.get("gap_m"), float):
        return "a band run without its start's 'gap_m'"
    key = "success" if run["scenario"] in JUNCTIONS else "speed_mps"
    if key not in run:
        return f"a {run['scenario']} run without its {key!r}"
    return None
