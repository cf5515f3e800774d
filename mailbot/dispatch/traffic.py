"""Traffic: no two robots sent head-on into a hallway too narrow to pass in, and a rule for robots
that meet anyway (issue 15).

**Narrow hallways.** A robot drives its lane ``lane_offset_m`` from the right wall, so its body
reaches ``lane_offset_m + radius_m`` into the hallway. Two robots going opposite ways pass when
the hallway is at least twice that wide plus ``passing_gap_m`` between them; a narrower one is
*narrow*, and one robot at a time may be sent along it in each direction (robots following each
other can share it; the dispatcher never sends two at each other).

**Reservations.** Before it releases an order's hallways (VDA 5050's base), the dispatcher
reserves the narrow ones along them, each in the direction it will be driven.
:meth:`Reservations.reserve` takes the route's path and gives back how many of its nodes may be
released: all of them, or the nodes up to the junction before the first narrow hallway another
robot holds the other way. The robot stops there (its decision point) and the rest of the order
stays in the horizon until :meth:`Reservations.release` frees the hallway (the other robot has
reached its end) and a later ``reserve`` of the rest succeeds.

**In the dispatcher** (:class:`Traffic`): every order is released as :meth:`Reservations.reserve`
allows, back to the last station on the way (:func:`release_point`), where the robot can stop
and wait; the hallways behind a robot are freed as it reports its progress; and an order update
releases the rest once it can (sent again if the robot does not hold it after a while).

**Meeting anyway** (after a replan, or a robot delayed into a hallway late) is the robots' own
to settle, wifi or not: each stopped by the other waits its own time before it turns back and
goes round, the robot of the lower give-way rank first (``trees.blocked``,
``mailbot.config.give_way_rank``). It backs out to the junction it last passed; the other, its
way clear, drives on.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from itertools import pairwise

from mailbot.config import Config
from mailbot.fleet.orders import order_from_route
from mailbot.fleet.vda5050 import Headers, Report, encode
from mapping.model import TunnelMap
from mapping.planner import route_along
from trees.context import lane_offset_m

log = logging.getLogger("mailbot.dispatch")

#: Room left between two robots passing each other (and for the people between them).
PASSING_GAP_M = 0.2


def narrow_hallways(
    tmap: TunnelMap, *, lane_offset_m: float, radius_m: float, passing_gap_m: float = PASSING_GAP_M
) -> frozenset[frozenset[str]]:
    """The hallways too narrow for two robots to pass in (module docstring), each as the set of
    its two junctions; a hallway of unknown width counts as narrow."""
    needed = 2 * (lane_offset_m + radius_m) + passing_gap_m
    return frozenset(
        frozenset((h.a, h.b)) for h in tmap.hallways.values() if h.width_m is None or h.width_m < needed
    )


def narrow_for(tmap: TunnelMap, config: Config) -> frozenset[frozenset[str]]:
    """:func:`narrow_hallways` for robots built as ``config`` says: the lane the wall follower
    holds (the body's radius plus its setpoint from the wall) and the body."""
    lane = lane_offset_m(config.robot, config.wall_follow)
    return narrow_hallways(tmap, lane_offset_m=lane, radius_m=config.robot.body_radius_m)


def release_point(tmap: TunnelMap, path: Sequence[str], free: int) -> int:
    """How many of ``path``'s nodes to release when ``free`` of them may be: up to the last
    station among them, where the robot can stop and wait (the tree arrives only at stations).
    1 (only where the robot stands) when none of the others is a station."""
    for n in range(free, 1, -1):
        if tmap.junction_strict(path[n - 1]).station:
            return n
    return 1


@dataclass(slots=True)
class Reservations:
    """Who is sent along which narrow hallway, and which way: hallway → {(serial, from, to)}."""

    narrow: frozenset[frozenset[str]]
    _held: dict[frozenset[str], set[tuple[str, str, str]]] = field(default_factory=dict)

    def reserve(self, serial: str, path: Sequence[str]) -> int:
        """Reserve the narrow hallways along ``path`` for ``serial``, up to the first one another
        robot holds the other way; how many of ``path``'s nodes may be released (all of them when
        nothing is in the way, else up to and including the junction before that hallway)."""
        free_until = len(path)
        for i, (a, b) in enumerate(pairwise(path)):
            hallway = frozenset((a, b))
            if hallway in self.narrow and self._against(hallway, serial, a, b):
                free_until = i + 1
                break
        for a, b in pairwise(path[:free_until]):
            hallway = frozenset((a, b))
            if hallway in self.narrow:
                self._held.setdefault(hallway, set()).add((serial, a, b))
        return free_until

    def release(self, serial: str, a: str, b: str) -> None:
        """``serial`` has driven the hallway from ``a`` to ``b`` (or given it up): its hold ends."""
        hallway = frozenset((a, b))
        holders = self._held.get(hallway)
        if holders is not None:
            holders.discard((serial, a, b))
            if not holders:
                del self._held[hallway]

    def release_all(self, serial: str) -> None:
        """Every hold of ``serial`` (its order finished, failed or was cancelled)."""
        for hallway in list(self._held):
            self._held[hallway] = {h for h in self._held[hallway] if h[0] != serial}
            if not self._held[hallway]:
                del self._held[hallway]

    def holders(self, a: str, b: str) -> set[tuple[str, str, str]]:
        """Who holds the hallway between ``a`` and ``b``, as (serial, from, to)."""
        return set(self._held.get(frozenset((a, b)), ()))

    def _against(self, hallway: frozenset[str], serial: str, a: str, b: str) -> bool:
        return any(
            other != serial and (start, end) == (b, a) for other, start, end in self._held.get(hallway, ())
        )


@dataclass(slots=True)
class Drive:
    """An order as traffic follows it: its whole path, how much of it is released, the update
    that released it, and what its nodes ask for (to build the next update alike)."""

    order_id: str
    path: tuple[str, ...]
    released: int
    update_id: int
    waits: tuple[int, ...]
    charge: bool
    #: The latest update sent and when (sent again, as it was, until the robot holds it).
    update: bytes = b""
    update_t: float = 0.0


@dataclass(slots=True)
class Traffic:
    """The dispatcher's orders as the narrow hallways let them be released (module docstring),
    the hallways freed as robots report, and the updates that release the rest."""

    tmap: TunnelMap
    reservations: Reservations
    #: The order each robot drives, by serial.
    drives: dict[str, Drive] = field(default_factory=dict)

    def order(
        self,
        serial: str,
        order_id: str,
        path: Sequence[str],
        *,
        headers: Headers,
        now: float,
        waits: tuple[int, ...] = (),
        charge: bool = False,
    ) -> dict[str, object]:
        """A new order along ``path``, released up to the last station before a narrow hallway
        held the other way; what the robot held for an order before is freed."""
        self.reservations.release_all(serial)
        released = self._reserve(serial, path)
        self.drives[serial] = Drive(order_id, tuple(path), released, 0, waits, charge)
        return order_from_route(
            route_along(self.tmap, list(path)),
            self.tmap,
            order_id=order_id,
            order_update_id=0,
            headers=headers,
            now=now,
            released_nodes=released,
            wait_at_steps=waits,
            charge_at_end=charge,
        )

    def follow(self, serial: str, report: Report) -> None:
        """The hallways behind the robot are freed; a drive that has ended frees all it held. So
        does one whose update the robot refused: sent again as it was, it would be refused again,
        for ever (the dispatcher ends the order)."""
        drive = self.drives.get(serial)
        if drive is None or report.order_id != drive.order_id:
            return
        if report.update_refused(drive.order_id) is not None:
            del self.drives[serial]
            self.reservations.release_all(serial)
            return
        reached = len(drive.path) - 1 - report.nodes_left
        for a, b in pairwise(drive.path[: reached + 1]):
            self.reservations.release(serial, a, b)
        if report.nodes_left == 0:
            del self.drives[serial]
            self.reservations.release_all(serial)

    def updates(
        self,
        reports: Mapping[str, Report],
        headers: Callable[[str], Headers],
        now: float,
        *,
        resend_s: float,
    ) -> list[tuple[str, bytes]]:
        """(serial, order update) for each robot held short whose way is free now, and each
        update not yet held ``resend_s`` after it was sent (again, as it was)."""
        out: list[tuple[str, bytes]] = []
        for serial, drive in sorted(self.drives.items()):
            report = reports.get(serial)
            if report is None or report.order_id != drive.order_id:
                continue
            if report.order_update_id < drive.update_id:  # the last update not held yet
                if now - drive.update_t >= resend_s:
                    drive.update_t = now
                    out.append((serial, drive.update))
                    log.info("order %s update %d sent again to %s", drive.order_id, drive.update_id, serial)
                continue
            if drive.released >= len(drive.path):
                continue
            first = drive.released - 1  # the decision point: the update stitches there
            rest = drive.path[first:]
            more = self._reserve(serial, rest)
            if more <= 1:
                continue
            drive.update_id += 1
            drive.released = first + more
            message = order_from_route(
                route_along(self.tmap, list(rest)),
                self.tmap,
                order_id=drive.order_id,
                order_update_id=drive.update_id,
                headers=headers(serial),
                now=now,
                released_nodes=more,
                wait_at_steps=tuple(w - first for w in drive.waits if w >= first),
                charge_at_end=drive.charge,
                first_sequence_id=2 * first,
            )
            drive.update, drive.update_t = encode(message), now
            out.append((serial, drive.update))
            log.info(
                "order %s of %s: update %d releases to %s",
                drive.order_id,
                serial,
                drive.update_id,
                rest[more - 1],
            )
        return out

    def _reserve(self, serial: str, path: Sequence[str]) -> int:
        """Reserve ``path``'s narrow hallways as far as may be released, and how far that is."""
        free = self.reservations.reserve(serial, path)
        released = release_point(self.tmap, path, free)
        for a, b in pairwise(path[released - 1 : free]):
            self.reservations.release(serial, a, b)  # reserved, but the robot stops before them
        return released
