"""Route tracking: hold each beacon pass against the plan, and replan from a surprise.

Junctions are taken by the map pose, so a beacon that goes unheard (a dead battery, a person in
the way) changes nothing: the next beacon heard decides. A beacon of a junction that is not on the
route at all means the robot is not where the plan thinks (a wrong turn, a
person who carried it): it replans from that junction, entered from the junction it last left,
and asks the runner to put the map pose there. Only a junction the robot can have reached
counts: since it left the junction behind it has driven at least ``SURPRISE_DRIVEN`` of the
hallway to the one heard. Driving through a crossing, the robot also passes the beacon at the end
of each side branch at its closest (ten metres off, heard as if half as far), and that is no
surprise.
"""

from __future__ import annotations

from dataclasses import dataclass

import py_trees
from py_trees.common import Status

from mailbot.messages import BeaconEventKind
from mapping.errors import MapError
from mapping.planner import Route, entry_side, replan
from trees import keys
from trees.context import TreeContext

#: An unexpected junction's pass moves the robot only when the map pose has driven at least this
#: share of the hallway from the junction behind it to that one (odometry is good to a few per
#: cent; a beacon's pass is reported a second or two late).
SURPRISE_DRIVEN = 0.5


@dataclass(frozen=True, slots=True)
class Relocation:
    """Put the pose on hallway ``came_from`` → ``junction``, at the junction when ``peak_t``."""

    came_from: str
    junction: str
    peak_t: float


class TrackRoute(py_trees.behaviour.Behaviour):
    """Never blocks: it only watches the beacon events and mends the route."""

    def __init__(self, ctx: TreeContext, name: str = "TrackRoute") -> None:
        super().__init__(name)
        self.ctx = ctx
        self.bb = keys.attach(
            self,
            read=(keys.PERCEPTION, keys.POSE),
            write=(keys.ROUTE, keys.LEG, keys.MANOEUVRE, keys.RELOCATE),
        )
        self._junction_of = ctx.map.beacon_junctions()

    def update(self) -> Status:
        state = keys.get(self.bb, keys.PERCEPTION, None)
        route = keys.get(self.bb, keys.ROUTE)
        if state is None or route is None:
            return Status.SUCCESS
        for event in state.events:
            if event.kind is not BeaconEventKind.CLOSEST or event.beacon not in self._junction_of:
                continue
            seen = self._junction_of[event.beacon]
            leg = route.leg(keys.get(self.bb, keys.LEG))
            if leg is None or seen in route.path:
                # The plan's own junctions, passed or ahead, are no surprise: a late or spurious
                # pass of one behind must not move the robot back there.
                continue
            if not self._reachable(leg.previous, seen):
                self.feedback_message = f"passed {seen}'s beacon from afar: not there yet"
                continue
            route = self._replan(
                route, leg.previous, seen, event.peak_t if event.peak_t is not None else event.t
            )
        return Status.SUCCESS

    def _reachable(self, behind: str, seen: str) -> bool:
        """Can the robot have driven from ``behind`` to ``seen``? Judged by the map pose's way
        along its hallway from ``behind``; when the pose is on no hallway from there, it can."""
        pose = keys.get(self.bb, keys.POSE, None)
        if pose is None or pose.hallway is None or pose.hallway[0] != behind:
            return True
        length = self.ctx.geometry.path_length_m((behind, seen))
        return length is None or pose.along_m >= SURPRISE_DRIVEN * length

    def _replan(self, route: Route, behind: str, seen: str, peak_t: float) -> Route:
        """The route from ``seen`` (entered from ``behind``), written with the relocation; or
        ``route`` as it was when there is none."""
        tmap = self.ctx.map
        if tmap.junctions[seen].side_towards(behind) is None:
            self.feedback_message = f"heard {seen}, not next to {behind}: waiting for another beacon"
            return route
        try:
            ahead = replan(tmap, seen, entry_side(tmap, seen, behind), route.destination)
        except MapError as exc:
            self.feedback_message = str(exc)
            return route
        mended = Route(behind, route.destination, (behind, *ahead.path), ahead.steps, ahead.length_m, None)
        keys.put(self.bb, keys.ROUTE, mended)
        keys.put(self.bb, keys.LEG, 0)
        keys.put(self.bb, keys.MANOEUVRE, None)
        keys.put(self.bb, keys.RELOCATE, Relocation(behind, seen, peak_t))
        self.feedback_message = f"unexpected beacon at {seen}: replanned via {' '.join(ahead.path)}"
        return mended
