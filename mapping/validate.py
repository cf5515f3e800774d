"""Check a map for the mistakes that strand a robot, each located by file and line.

Errors make a map unusable (the planner would give wrong turns); warnings are worth a look but
leave routes correct. A neighbour with no row is a warning in a lineage-format file, where it marks
the edge of the mapped area, and an error in this project's extended format, which has no such
convention.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import networkx as nx

from mapping.errors import Problem, Severity
from mapping.model import SIDES, Junction, Side, TunnelMap

#: A neighbour's position may deviate this far from the direction of the side leading to it
#: before the two contradict each other: past 45° it is closer to another side's direction.
SIDE_DIRECTION_TOLERANCE_DEG = 45.0


@dataclass(frozen=True, slots=True)
class MapFiles:
    """Display names of a map's files, for the messages, and what kind of map it is."""

    junctions: str
    beacons: str | None = None
    hallways: str | None = None
    lineage: bool = True


class _Report:
    def __init__(self) -> None:
        self.problems: list[Problem] = []

    def error(self, file: str, line: int | None, code: str, message: str, *subject: str) -> None:
        self.problems.append(Problem(Severity.ERROR, file, line, code, message, subject))

    def warning(self, file: str, line: int | None, code: str, message: str, *subject: str) -> None:
        self.problems.append(Problem(Severity.WARNING, file, line, code, message, subject))


def validate(
    tmap: TunnelMap, files: MapFiles, beacon_lines: Mapping[str, int] | None = None
) -> list[Problem]:
    """Every problem of the map beyond those its files' parsers already reported.

    ``beacon_lines`` (beacon id → line in the beacon list) locates the problems of listed beacons.
    """
    report = _Report()
    for junction in tmap.junctions.values():
        _check_sides(tmap, junction, files, report)
        _check_dock(junction, files, report)
    _check_hallways(tmap, files, report)
    _check_beacons(tmap, files, beacon_lines or {}, report)
    _check_reachable(tmap, files, report)
    return report.problems


def _check_dock(junction: Junction, files: MapFiles, report: _Report) -> None:
    if junction.dock and all(exit_.neighbour is not None for exit_ in junction.exits):
        report.warning(
            files.junctions,
            junction.line,
            "dock-side",
            f"junction {junction.id!r} is a dock, but every side leads somewhere: "
            "a dock stands against a side that leads nowhere",
            junction.id,
        )


def _check_beacons(tmap: TunnelMap, files: MapFiles, lines: Mapping[str, int], report: _Report) -> None:
    """A listed beacon that no side names marks no junction: the robot hears it and learns nothing."""
    if files.beacons is None:
        return
    named = {exit_.beacon for junction in tmap.junctions.values() for exit_ in junction.exits}
    for beacon in tmap.beacons:
        if beacon not in named:
            report.warning(
                files.beacons,
                lines.get(beacon),
                "unused-beacon",
                f"beacon {beacon!r} is named by no side of {files.junctions}, so it marks no junction",
                beacon,
            )


def _check_sides(tmap: TunnelMap, junction: Junction, files: MapFiles, report: _Report) -> None:
    file, line, jid = files.junctions, junction.line, junction.id
    seen: dict[str, str] = {}
    for side, other_id in junction.neighbours():
        if other_id == jid:
            report.error(file, line, "self-link", f"junction {jid!r} side {side} leads to itself", jid, side)
            continue
        if other_id in seen:
            report.error(
                file,
                line,
                "double-link",
                f"junction {jid!r} sides {seen[other_id]} and {side} both lead to {other_id!r}",
                jid,
                other_id,
            )
            continue
        seen[other_id] = side
        other = tmap.junctions.get(other_id)
        if other is None:
            message = f"junction {jid!r} side {side} leads to {other_id!r}, which has no row"
            if files.lineage:
                report.warning(
                    file, line, "undefined", message + " (the edge of the mapped area)", jid, other_id
                )
            else:
                report.error(file, line, "undefined", message, jid, other_id)
            continue
        if other.side_towards(jid) is None:
            report.error(
                file,
                line,
                "asymmetric",
                f"junction {jid!r} side {side} leads to {other_id!r}, but no side of {other_id!r} "
                f"(line {other.line}) leads back",
                jid,
                other_id,
            )
            continue
        _check_direction(junction, side, other, files, report)
    if files.beacons is not None:
        for side, exit_ in zip(SIDES, junction.exits, strict=True):
            if exit_.beacon is not None and exit_.beacon not in tmap.beacons:
                report.warning(
                    file,
                    line,
                    "unknown-beacon",
                    f"junction {jid!r} side {side} names beacon {exit_.beacon!r}, "
                    f"which {files.beacons} lacks",
                    jid,
                    side,
                )


def _check_direction(
    junction: Junction, side: Side, other: Junction, files: MapFiles, report: _Report
) -> None:
    if junction.position is None or other.position is None:
        return
    dx = other.position[0] - junction.position[0]
    dy = other.position[1] - junction.position[1]
    if dx == 0 and dy == 0:
        report.error(
            files.junctions,
            junction.line,
            "same-position",
            f"junctions {junction.id!r} and {other.id!r} are at the same position",
            *sorted((junction.id, other.id)),
        )
        return
    ux, uy = junction.side_direction(side)
    angle = math.degrees(math.atan2(ux * dy - uy * dx, ux * dx + uy * dy))
    if abs(angle) > SIDE_DIRECTION_TOLERANCE_DEG:
        report.error(
            files.junctions,
            junction.line,
            "direction",
            f"junction {junction.id!r} side {side} leads to {other.id!r}, but {other.id!r} lies "
            f"{abs(angle):.0f}° {'left' if angle > 0 else 'right'} of that side's direction",
            junction.id,
            other.id,
        )


def _check_hallways(tmap: TunnelMap, files: MapFiles, report: _Report) -> None:
    file = files.hallways or files.junctions
    for hallway in tmap.hallways.values():
        a = tmap.junctions.get(hallway.a)
        b = tmap.junctions.get(hallway.b)
        pair = f"{hallway.a}–{hallway.b}"
        subject = tuple(sorted((hallway.a, hallway.b)))
        missing = [ref for ref, j in ((hallway.a, a), (hallway.b, b)) if j is None]
        if missing:
            report.error(
                file,
                hallway.line,
                "hallway-junction",
                f"hallway {pair}: no junction {missing[0]!r}",
                *subject,
            )
            continue
        assert a is not None and b is not None
        if a.side_towards(b.id) is None and b.side_towards(a.id) is None:
            report.error(
                file, hallway.line, "hallway-link", f"hallway {pair}: no side links the two", *subject
            )
            continue
        if hallway.length_m is not None and a.position is not None and b.position is not None:
            straight = math.dist(a.position, b.position)
            if hallway.length_m < straight * 0.99:
                report.warning(
                    file,
                    hallway.line,
                    "short-hallway",
                    f"hallway {pair} is {hallway.length_m:g} m long, shorter than the {straight:.1f} m "
                    "between its junctions' positions",
                    *subject,
                )


def _check_reachable(tmap: TunnelMap, files: MapFiles, report: _Report) -> None:
    graph = tmap.graph
    if graph.number_of_nodes() < 2:
        return
    components = sorted(nx.connected_components(graph), key=len, reverse=True)
    main = components[0]
    anchor = next(j for j in tmap.junctions if j in main)
    for component in components[1:]:
        for jid in (j for j in tmap.junctions if j in component):
            report.warning(
                files.junctions,
                tmap.junctions[jid].line,
                "unreachable",
                f"junction {jid!r} is unreachable from {anchor!r}",
                jid,
            )
