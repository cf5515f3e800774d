"""Which robot goes to charge, and at which dock: the dispatcher's charging rule (issue 15).

A robot is sent to charge when it has been *idle* (online, heard from, no request's order, nothing
left to drive, not driving, no charge trip under way), below ``charge_below`` of a full battery and
not charging on a dock, for ``IDLE_BEFORE_S``: a request that comes meanwhile takes it as it is,
and a robot that has just started on its dock has time to say it charges. It goes to the nearest
*free* dock by the map's hallways, with an order whose last node carries ``startCharging``
(docs/fleet.md): the robot docks there. It stays on the dock, charging, until a request needs
it; ``choose_robot`` takes it once its charge covers the trip (it undocks as its next run starts).

A dock is taken while a robot stands at its junction, charging or idle in front of it (in the way
of a docking), and while a charge trip is on its way to it. A dock whose docking failed for a
robot is not offered to that robot again for ``FAILED_HOLD_S``. Without a free dock the robot
waits where it is and is offered one as soon as a dock frees. Ties between docks go to the one
first in the map's order, so the choice is a function of its inputs.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from mailbot.fleet.messages import START_CHARGING, ActionStatus
from mailbot.fleet.vda5050 import Report
from mapping.errors import MapError
from mapping.model import TunnelMap
from mapping.planner import Route, plan
from trees.battery import path_m

log = logging.getLogger("mailbot.dispatch")

#: An idle robot below this share of a full battery goes to a dock.
CHARGE_BELOW = 0.6
#: How long a robot must have wanted charge, idle, before it is sent (seconds).
IDLE_BEFORE_S = 30.0
#: A dock a robot failed to dock at is not offered to it again for this long (seconds).
FAILED_HOLD_S = 600.0


@dataclass(frozen=True, slots=True)
class ChargeTrip:
    """A robot sent to a dock: the order that takes it there, and when it was sent."""

    serial: str
    dock: str
    order_id: str
    sent_t: float

    @property
    def action_id(self) -> str:
        """The startCharging's actionId prefix (``order_from_route`` names it by the order)."""
        return f"{self.order_id}/{START_CHARGING}@"


def docks(tmap: TunnelMap) -> tuple[str, ...]:
    """The map's junctions with a dock, in the map's order."""
    return tuple(j for j, junction in tmap.junctions.items() if junction.dock)


def wants_charge(report: Report, *, busy: bool, charge_below: float, docks_: Iterable[str]) -> bool:
    """Idle, below ``charge_below``, not charging on a dock, and able to drive (no FATAL error)."""
    if busy or report.nodes_left > 0 or report.driving or not report.last_node_id or report.fatal:
        return False
    if report.charging and report.last_node_id in set(docks_):
        return False
    return report.battery_fraction < charge_below


def taken_docks(
    docks_: Iterable[str], reports: Mapping[str, Report], trips: Iterable[ChargeTrip]
) -> frozenset[str]:
    """Of ``docks_``, those a robot charges at or stands in front of (at the junction, with
    nothing left to drive: in the way of a docking), or a charge trip is on its way to."""
    at_docks = set(docks_)
    held = {
        r.last_node_id
        for r in reports.values()
        if r.last_node_id in at_docks and (r.charging or (r.nodes_left == 0 and not r.driving))
    }
    return frozenset(held | {t.dock for t in trips})


def nearest_free_dock(tmap: TunnelMap, at: str, free: Iterable[str]) -> Route | None:
    """The route from ``at`` to the nearest of ``free`` by the map's hallways (None: none can be
    reached). A dock at ``at`` itself is left out: an order's first node is where the robot
    stands, so it cannot be driven to (and a robot there off the dock gets the next nearest)."""
    best: tuple[float, int, Route] | None = None
    order = {j: i for i, j in enumerate(tmap.junctions)}
    for dock in free:
        if dock == at:
            continue
        try:
            route = plan(tmap, at, dock)
        except MapError:
            continue
        key = (path_m(tmap, route.path), order[dock], route)
        if best is None or key[:2] < best[:2]:
            best = key
    return best[2] if best is not None else None


def trip_outcome(trip: ChargeTrip, report: Report) -> ActionStatus | None:
    """FINISHED once the robot is on the dock, FAILED if its docking failed; None while under way."""
    if report.order_id != trip.order_id:
        return None
    for action_id, status in report.actions.items():
        if action_id.startswith(trip.action_id) and status in (ActionStatus.FINISHED, ActionStatus.FAILED):
            return status
    return None


@dataclass(slots=True)
class Charging:
    """The dispatcher's charge trips (module docstring): which robots to send where, and each
    trip followed to the dock. :meth:`due` says which robots to send now; the dispatcher sends
    their orders and says so with :meth:`sent`."""

    tmap: TunnelMap
    charge_below: float = CHARGE_BELOW
    #: Robots on their way to a dock, by serial.
    trips: dict[str, ChargeTrip] = field(default_factory=dict)
    #: A trip not reported after this long is planned again (the dispatcher's resend time).
    lost_after_s: float = 30.0
    _docks: tuple[str, ...] = ()
    _dock_failed: dict[tuple[str, str], float] = field(default_factory=dict)  # (robot, dock) → when
    _low_since: dict[str, float] = field(default_factory=dict)  # robot → idle and low since when

    def __post_init__(self) -> None:
        self._docks = docks(self.tmap)

    def due(
        self, reports: Mapping[str, Report], *, online: Iterable[str], busy: Iterable[str], now: float
    ) -> list[tuple[str, Route]]:
        """The robots to send to charge now, each with its route to the nearest free dock, in
        serial order."""
        online, busy = set(online), set(busy)
        chosen: list[tuple[str, Route]] = []
        for serial, report in sorted(reports.items()):
            lost = self.trips.get(serial)
            if (
                lost is not None
                and report.order_id != lost.order_id
                and now - lost.sent_t >= self.lost_after_s
            ):
                del self.trips[serial]  # never reported: planned again below if still wanted
            if serial not in online or serial in self.trips:
                continue
            if not wants_charge(
                report, busy=serial in busy, charge_below=self.charge_below, docks_=self._docks
            ):
                self._low_since.pop(serial, None)
                continue
            if now - self._low_since.setdefault(serial, now) < IDLE_BEFORE_S:
                continue
            taken = taken_docks(self._docks, reports, self.trips.values()) | {
                r.destination for _, r in chosen
            }
            free = [
                d
                for d in self._docks
                if d not in taken and now - self._dock_failed.get((serial, d), -1e18) >= FAILED_HOLD_S
            ]
            route = nearest_free_dock(self.tmap, report.last_node_id, free)
            if route is not None:
                chosen.append((serial, route))
        return chosen

    def sent(self, serial: str, route: Route, order_id: str, now: float) -> None:
        """``serial`` was sent along ``route`` to charge, by order ``order_id``."""
        self.trips[serial] = ChargeTrip(serial, route.destination, order_id, now)
        self._low_since.pop(serial, None)

    def follow(self, serial: str, report: Report, now: float) -> bool:
        """A robot's report: its trip ends on the dock, or fails (the dock is then held from it);
        whether it failed just now."""
        trip = self.trips.get(serial)
        if trip is None:
            return False
        order = trip.order_id
        refused = report.order_refused(order) is not None or report.run_failed(order) is not None
        outcome = trip_outcome(trip, report)
        if outcome is ActionStatus.FINISHED:
            del self.trips[serial]
            log.info("robot %s charging at %s", serial, trip.dock)
        elif outcome is ActionStatus.FAILED or refused:
            del self.trips[serial]
            self._dock_failed[(serial, trip.dock)] = now
            log.warning("robot %s could not charge at %s", serial, trip.dock)
            return True
        return False
