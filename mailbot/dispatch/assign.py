"""Which robot takes a request: the rule the dispatcher assigns by (issue 15).

A robot can take a request when it is online, without a fault that stops it (a FATAL error: a
wheel dropped, the bumper stuck, a cliff), free (no live assignment), and where it is and its
charge are known. Its charge must cover the whole trip with the robot's own margin: from where it
stands to the request's origin, then on to the destination, by the rule the robot itself holds
its charge to (``trees.battery.needed_ah``: 0.4 m/s, 0.55 A, and a quarter of the battery to
spare). Of the robots that can, the one with the shortest route to the origin is chosen: at one
assumed speed the soonest to arrive. Ties go to the lower serial number, so a choice is a function
of its inputs. With none, the request waits in the queue, and every robot's reason is kept.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from mapping.errors import MapError
from mapping.model import TunnelMap
from mapping.planner import plan
from trees.battery import needed_ah, path_m


@dataclass(frozen=True, slots=True)
class Candidate:
    """A robot as the dispatcher last heard of it: ``at`` is the junction it stands at or last
    passed (VDA 5050 ``lastNodeId``), ``battery_fraction`` its charge (0–1)."""

    serial: str
    online: bool
    busy: bool
    at: str | None
    battery_fraction: float | None
    #: What keeps it from driving until a person sees to it (its FATAL errors), or ().
    faults: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class Choice:
    """The robot chosen, its route to the origin and the whole trip's length, and the charge the
    trip needs (a fraction of the battery, margin included)."""

    serial: str
    to_origin_m: float
    trip_m: float
    needed_fraction: float


@dataclass(frozen=True, slots=True)
class Passed:
    """A robot that cannot take the request, and why (kept for the audit log)."""

    serial: str
    reason: str


def trip_m(tmap: TunnelMap, at: str, origin: str, destination: str) -> tuple[float, float]:
    """(from ``at`` to ``origin``, the whole trip on to ``destination``), in metres by the map's
    hallways; MapError where there is no route."""
    to_origin = 0.0 if at == origin else path_m(tmap, plan(tmap, at, origin).path)
    return to_origin, to_origin + path_m(tmap, plan(tmap, origin, destination).path)


def choose_robot(
    tmap: TunnelMap,
    origin: str,
    destination: str,
    candidates: Iterable[Candidate],
    *,
    capacity_ah: float,
) -> tuple[Choice | None, list[Passed]]:
    """The robot to send from ``origin`` to ``destination`` (module docstring), or None; and each
    robot passed over, with its reason, in serial order. ``capacity_ah`` is a full battery's."""
    able: list[Choice] = []
    passed: list[Passed] = []
    for robot in sorted(candidates, key=lambda c: c.serial):
        reason = _unable(robot)
        if reason is None:
            assert robot.at is not None and robot.battery_fraction is not None
            try:
                to_origin, trip = trip_m(tmap, robot.at, origin, destination)
            except MapError as exc:
                passed.append(Passed(robot.serial, f"no route from {robot.at}: {exc}"))
                continue
            needed = needed_ah(trip, capacity_ah) / capacity_ah
            if robot.battery_fraction < needed:
                reason = (
                    f"charge {100 * robot.battery_fraction:.0f} % is short of the "
                    f"{100 * needed:.0f} % a {trip:.0f} m trip needs"
                )
            else:
                able.append(Choice(robot.serial, to_origin, trip, needed))
                continue
        passed.append(Passed(robot.serial, reason))
    if not able:
        return None, passed
    best = min(able, key=lambda c: (c.to_origin_m, c.serial))
    return best, passed


def _unable(robot: Candidate) -> str | None:
    if not robot.online:
        return "offline"
    if robot.faults:
        return f"fault: {', '.join(robot.faults)}"
    if robot.busy:
        return "busy with another request"
    if robot.at is None:
        return "where it is is not known"
    if robot.battery_fraction is None:
        return "its charge is not known"
    return None
