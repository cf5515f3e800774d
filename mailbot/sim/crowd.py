"""People in the tunnels: discs 0.5 m across walking hallways at 1.0–1.5 m/s, or standing in groups.

Each person walks a hallway from junction centre to junction centre in a lane of their own (an
offset to the right of their way), then turns into another hallway at the junction they reached
(never the one they came by, unless it is a dead end). Nobody jumps: in a step a person moves at
most their walking speed along their way and ``SIDE_SPEED_MPS`` across it, whether stepping aside
or turning at a junction (the position is carried into the new hallway's frame, where the lane
drifts to its new value). And nobody walks into the robot: a move that would bring a person's
disc within ``PERSONAL_GAP_M`` of the robot's, and nearer than it was, is not made.

What a person does when the robot is in their way depends on their kind (:class:`Kind`, with
the parameters of each in ``MANNERS``); ``CALM`` and ``BUSY`` say how many of each there are.
Every random draw comes from the generator the crowd is given, so a crowd is a function of it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol

import numpy as np

from mapping.geometry import TunnelGeometry
from mapping.model import TunnelMap

#: A person as a disc: Fruin's (1971) body ellipse, 0.46 × 0.61 m, rounded up to a 0.5 m disc.
PERSON_RADIUS_M = 0.25
#: People keep their centres this far inside the band a disc fits in, off the walls (assumed).
WALL_MARGIN_M = 0.05
#: How fast a person moves across their way: stepping aside, drifting to a new lane (assumed).
SIDE_SPEED_MPS = 0.6
#: No person moves to where their disc would come nearer the robot's than this (assumed).
PERSONAL_GAP_M = 0.1
#: The edge-to-edge gap a person leaves beside the robot when passing it (assumed).
PASS_CLEARANCE_M = 0.15
#: The robot matters to a person only within this distance, centre to centre (assumed: beyond
#: it nobody changes their walk for it).
AWARE_M = 3.0
#: A person moving slower than this while the robot holds them up is standing, and losing patience.
STILL_MPS = 0.05
#: A standing person notices the robot in their way when it comes this near, edge to edge (assumed).
STAND_NOTICE_M = 1.0
#: Groups: 2–3 people whose centres stand this far apart (within Hall's (1966) close personal
#: distance, 0.45–0.75 m), for a dwell drawn from ``DWELL_S`` (assumed: a chat between classes).
GROUP_SIZE = (2, 3)
GROUP_SPACING_M = 0.6
DWELL_S = (20.0, 90.0)


class Kind(StrEnum):
    POLITE = "polite"  # waits, then steps round the robot where there is room, else turns back
    STUBBORN = "stubborn"  # holds their lane, waits for the robot to clear it, later turns back
    OVERTAKER = "overtaker"  # walks fast; passes where there is room, else follows at a gap
    CROSSER = "crosser"  # comes out of side hallways and goes straight across junctions
    STANDER = "stander"  # stands in a small group for a while, then walks on as a polite walker


@dataclass(frozen=True, slots=True)
class Manner:
    """How one kind of person walks and deals with the robot in their way."""

    speed_mps: tuple[float, float]  # walking speed, drawn per person
    #: Held up this long, they step round the robot where there is room; None: they never do.
    hesitate_s: tuple[float, float] | None
    #: Standing this long in front of the robot, they turn back the way they came.
    patience_s: tuple[float, float]
    #: They stop (or follow) with their centre this far behind the robot's edge, less their radius.
    stop_gap_m: float


#: Walking speeds: adults' mean comfortable gait speeds, 1.27–1.46 m/s across age and sex (Bohannon
#: 1997, Age and Ageing 26:15), widened down to 1.0 m/s (assumed: people carrying things, or
#: strolling); overtakers are the fast end.
WALK_SPEED_MPS = (1.0, 1.4)
OVERTAKER_SPEED_MPS = (1.3, 1.5)
MANNERS: dict[Kind, Manner] = {
    # Hesitation and patience assumed: a moment to see the robot will not move, a few seconds more
    # in a hallway too narrow to pass before giving up; they stop about a step (0.3 m) short.
    Kind.POLITE: Manner(WALK_SPEED_MPS, (0.5, 1.5), (6.0, 12.0), 0.3),
    # Assumed: they never step aside, and wait much longer before giving up.
    Kind.STUBBORN: Manner(WALK_SPEED_MPS, None, (20.0, 30.0), 0.3),
    # Assumed: they swing out at once where there is room, and follow half a metre behind where
    # there is none, giving up as a polite walker does when the robot stands.
    Kind.OVERTAKER: Manner(OVERTAKER_SPEED_MPS, (0.0, 0.0), (6.0, 12.0), 0.5),
    Kind.CROSSER: Manner(WALK_SPEED_MPS, (0.5, 1.5), (6.0, 12.0), 0.3),
    # Standing, they step aside after hearing nothing from the robot for 2–4 s (assumed: it has
    # no voice); walking on, they are polite walkers.
    Kind.STANDER: Manner(WALK_SPEED_MPS, (2.0, 4.0), (6.0, 12.0), 0.3),
}

#: "calm": a quiet tunnel, the fractions of people of each kind (all assumed; nobody has counted).
CALM: dict[Kind, float] = {
    Kind.POLITE: 0.85,  # most people give a robot room once they see it
    Kind.STUBBORN: 0.05,  # a few, on their phones, hold their line
    Kind.OVERTAKER: 0.05,  # a few are late and walk fast
    Kind.CROSSER: 0.05,  # some come out of side hallways, as people do anywhere
    Kind.STANDER: 0.0,  # nobody stops to talk in a quiet tunnel
}
#: "busy": between classes, more of every kind but the polite (all assumed).
BUSY: dict[Kind, float] = {
    Kind.POLITE: 0.45,  # still the most, but a crowd has less patience with a robot
    Kind.STUBBORN: 0.15,  # in a crowd more people keep walking as they were
    Kind.OVERTAKER: 0.12,  # more people in a hurry
    Kind.CROSSER: 0.13,  # more traffic in and out of the side hallways
    Kind.STANDER: 0.15,  # people stop to talk by doors and corners
}
MIXES: dict[str, dict[Kind, float]] = {"calm": CALM, "busy": BUSY}

_MAX_SPEED_MPS = max(m.speed_mps[1] for m in MANNERS.values())


@dataclass(frozen=True, slots=True)
class _Hallway:
    ax: float
    ay: float
    ux: float
    uy: float
    length_m: float
    half_m: float  # the lane's limit: half the width, less a person's radius and the wall margin


@dataclass(slots=True)
class _Person:
    """One person in their hallway's frame: ``progress_m`` from the start junction's centre
    towards the end's, ``lane_m`` to the right of that way (``x``, ``y`` follow from them)."""

    kind: Kind
    manner: Manner
    start: str
    end: str
    hall: _Hallway
    progress_m: float
    lane_m: float
    home_m: float  # the lane they drift to when nothing is in their way
    speed_mps: float
    hesitate_s: float
    patience_s: float
    x: float = 0.0
    y: float = 0.0
    side: int = 0  # passing the robot on its right (+1) or left (−1) in their frame; 0 not
    held_s: float = 0.0  # how long the robot has held them up
    still_s: float = 0.0  # how long they have stood in front of it
    dwell_s: float = 0.0  # standing while positive

    def place(self) -> None:
        h = self.hall
        self.x = h.ax + h.ux * self.progress_m + h.uy * self.lane_m
        self.y = h.ay + h.uy * self.progress_m - h.ux * self.lane_m


class People(Protocol):
    """What the simulated robot needs of the people around it."""

    def step(self, dt: float, robots_xy: Sequence[tuple[float, float]]) -> None: ...
    def positions(self) -> np.ndarray: ...


class Standing:
    """People who stand where they are put, whatever the robot does: a scenario's person in the
    way (``mailbot.simulation.simulate(people=...)``), who never steps aside."""

    def __init__(self, spots: list[tuple[float, float]]) -> None:
        self._positions = np.array([(x, y, PERSON_RADIUS_M) for x, y in spots], dtype=float).reshape(-1, 3)

    def step(self, dt: float, robots_xy: Sequence[tuple[float, float]]) -> None:
        pass

    def positions(self) -> np.ndarray:
        return self._positions


class Crowd:
    """``count`` people (members of a group count one each) in the mix ``mix`` ("calm", "busy").

    ``step(dt, robots_xy)`` moves everyone on by ``dt`` around robots of ``robot_radius_m`` at
    ``robots_xy``; ``positions()`` is every person's x, y, radius after the last step. Each
    person deals with the robot nearest them (assumed: one at a time, as people do).
    """

    def __init__(
        self,
        tmap: TunnelMap,
        count: int,
        rng: np.random.Generator,
        geometry: TunnelGeometry,
        *,
        mix: str = "calm",
        robot_radius_m: float = 0.17,
    ) -> None:
        if mix not in MIXES:
            raise ValueError(f"unknown crowd mix {mix!r}: use {' or '.join(MIXES)}")
        self._rng = rng
        self._contact = robot_radius_m + PERSON_RADIUS_M
        self._safe2 = (self._contact + PERSONAL_GAP_M) ** 2
        self._pass = self._contact + PASS_CLEARANCE_M  # centre to centre across, passing
        self._halls: dict[tuple[str, str], _Hallway] = {}
        self._exits: dict[str, list[str]] = {}
        for a, b in tmap.graph.edges:
            pa, pb = tmap.junctions[a].position, tmap.junctions[b].position
            if pa is None or pb is None or pa == pb:
                continue
            length = math.dist(pa, pb)
            half = max(geometry.width(a, b) / 2 - PERSON_RADIUS_M - WALL_MARGIN_M, 0.0)
            ux, uy = (pb[0] - pa[0]) / length, (pb[1] - pa[1]) / length
            self._halls[(a, b)] = _Hallway(pa[0], pa[1], ux, uy, length, half)
            self._halls[(b, a)] = _Hallway(pb[0], pb[1], -ux, -uy, length, half)
            self._exits.setdefault(a, []).append(b)
            self._exits.setdefault(b, []).append(a)
        self._ways = sorted(self._halls)
        #: Walking from a into j, the hallway straight across j (where j has an opposite side).
        self._straight: dict[tuple[str, str], str] = {}
        for a, j in self._ways:
            junction = tmap.junctions[j]
            side = junction.side_towards(a)
            across = junction.exit(side.opposite).neighbour if side is not None else None
            if across is not None and (j, across) in self._halls:
                self._straight[(a, j)] = across
        #: Off their hallway's band (the lane outside it, or behind the start's centre, as after
        #: turning at a junction), a person keeps within this distance of the nearer junction's
        #: centre: inside its square, whichever way it is turned.
        self._room = {
            j: max(geometry.square_m(j) / 2 - PERSON_RADIUS_M - WALL_MARGIN_M, 0.0) for j in self._exits
        }
        self._people: list[_Person] = []
        fractions = MIXES[mix]
        kinds = [k for k in Kind if fractions[k] > 0]
        cumulative = np.cumsum([fractions[k] for k in kinds])
        while self._ways and len(self._people) < count:
            kind = kinds[min(int(np.searchsorted(cumulative, rng.random() * cumulative[-1])), len(kinds) - 1)]
            if kind is Kind.STANDER:
                self._spawn_group(
                    min(int(rng.integers(GROUP_SIZE[0], GROUP_SIZE[1] + 1)), count - len(self._people))
                )
            else:
                self._spawn(kind)
        self._xyr: np.ndarray | None = None

    # ------------------------------------------------------------------ spawning

    def _add(self, kind: Kind, start: str, end: str, progress_m: float, lane_m: float) -> _Person:
        """A person of ``kind`` at ``progress_m``, ``lane_m`` in the hallway from start to end."""
        manner = MANNERS[kind]
        hesitate = manner.hesitate_s or (0.0, 0.0)
        person = _Person(
            kind,
            manner,
            start,
            end,
            self._halls[(start, end)],
            progress_m,
            lane_m,
            lane_m,
            float(self._rng.uniform(*manner.speed_mps)),
            float(self._rng.uniform(*hesitate)),
            float(self._rng.uniform(*manner.patience_s)),
        )
        person.place()
        self._people.append(person)
        self._xyr = None
        return person

    def _spawn(self, kind: Kind) -> None:
        rng = self._rng
        # Crossers start on a way into a junction they can go straight across, where there is one.
        ways = sorted(self._straight) if kind is Kind.CROSSER and self._straight else self._ways
        a, b = ways[int(rng.integers(len(ways)))]
        hall = self._halls[(a, b)]
        self._add(
            kind, a, b, float(rng.uniform(0, hall.length_m)), float(rng.uniform(-hall.half_m, hall.half_m))
        )

    def _spawn_group(self, size: int) -> None:
        """``size`` people standing together somewhere along a hallway, for one dwell."""
        rng = self._rng
        a, b = self._ways[int(rng.integers(len(self._ways)))]
        hall = self._halls[(a, b)]
        spacing = GROUP_SPACING_M
        if 2 * hall.half_m >= spacing:  # side by side (a triangle of three), across the hallway
            centre = float(rng.uniform(-hall.half_m + spacing / 2, hall.half_m - spacing / 2))
            spots = [
                (0.0, centre - spacing / 2),
                (0.0, centre + spacing / 2),
                (spacing * math.sqrt(3) / 2, centre),
            ]
        else:  # one behind another: the hallway is too narrow to stand abreast
            centre = float(rng.uniform(-hall.half_m, hall.half_m))
            spots = [(k * spacing, centre) for k in range(3)]
        depth = max(s for s, _ in spots[:size])
        at = float(rng.uniform(0, max(hall.length_m - depth, 0.0)))
        dwell = float(rng.uniform(*DWELL_S))
        speed = float(rng.uniform(*WALK_SPEED_MPS))  # they walk on together
        for along, lane in spots[:size]:
            person = self._add(Kind.STANDER, a, b, min(at + along, hall.length_m), lane)
            person.dwell_s, person.speed_mps = dwell, speed

    # ------------------------------------------------------------------ the interface

    def positions(self) -> np.ndarray:
        """(n, 3): x, y, radius of every person now."""
        if self._xyr is None:
            self._xyr = (
                np.array([(p.x, p.y, PERSON_RADIUS_M) for p in self._people])
                if self._people
                else np.zeros((0, 3))
            )
        return self._xyr

    def step(self, dt: float, robots_xy: Sequence[tuple[float, float]]) -> None:
        """Everyone on by ``dt`` seconds, with the robots' centres at ``robots_xy``."""
        reach = AWARE_M + (_MAX_SPEED_MPS + SIDE_SPEED_MPS) * dt + self._contact
        reach2 = reach * reach
        drift = SIDE_SPEED_MPS * dt
        lone = robots_xy[0] if len(robots_xy) == 1 else None
        for p in self._people:
            if lone is not None:
                rx, ry = lone
                dx, dy = rx - p.x, ry - p.y
                d2 = dx * dx + dy * dy
            else:
                d2, rx, ry = min(
                    (((x - p.x) ** 2 + (y - p.y) ** 2, x, y) for x, y in robots_xy),
                    default=(math.inf, 0.0, 0.0),
                )
            if d2 <= reach2:
                self._meet(p, dt, rx, ry)
                continue
            # Far from the robot (the common case, kept cheap): stand, or walk on.
            if p.dwell_s > 0.0:
                p.dwell_s -= dt
                if p.dwell_s <= 0.0:
                    self._walk_on(p)
                continue
            if p.side or p.held_s or p.still_s:
                p.side, p.held_s, p.still_s = 0, 0.0, 0.0
            lane = p.lane_m
            if lane != p.home_m:
                lane += max(-drift, min(drift, p.home_m - lane))
            progress = p.progress_m + p.speed_mps * dt
            if (lane > p.hall.half_m or lane < -p.hall.half_m or progress < 0.0) and self._outside(
                p, progress, lane
            ) > self._outside(p, p.progress_m, p.lane_m):
                progress, lane = self._within(p, progress, lane)
            self._move(p, progress, lane)
        self._xyr = None

    # ------------------------------------------------------------------ behaviour

    def _meet(self, p: _Person, dt: float, rx: float, ry: float) -> None:
        """One step of a person near the robot."""
        h = p.hall
        dx, dy = rx - p.x, ry - p.y
        d2 = dx * dx + dy * dy
        ahead = dx * h.ux + dy * h.uy
        across = dx * h.uy - dy * h.ux  # the robot's offset to the person's right
        robot_lane = p.lane_m + across
        forward = 0.0
        if p.dwell_s > 0.0:
            # Standing: in the robot's way (it is near, in their lane), they step aside after a
            # while where there is room, and otherwise keep standing.
            p.dwell_s -= dt
            in_way = abs(across) < self._pass and d2 < (self._contact + STAND_NOTICE_M) ** 2
            if not in_way:
                p.held_s, p.side = 0.0, 0  # aside (or never in the way): they stand where they are
            elif not p.side:
                p.held_s += dt
                if p.held_s >= p.hesitate_s:
                    p.side = self._side(p, robot_lane)
            target = self._passing_lane(p, robot_lane) if p.side else p.lane_m
            if p.dwell_s <= 0.0:
                self._walk_on(p)
        else:
            forward = p.speed_mps * dt
            blocked = ahead > 0.0 and abs(across) < self._pass
            if blocked:
                # Up to their stopping gap behind the robot, and no nearer: walking up, or
                # following it where it moves on.
                limit = ahead - self._contact - p.manner.stop_gap_m
                if limit < forward:
                    forward = max(limit, 0.0)
                    p.held_s += dt
                if not p.side and p.manner.hesitate_s is not None and p.held_s >= p.hesitate_s:
                    p.side = self._side(p, robot_lane)
                if forward < STILL_MPS * dt:
                    p.still_s += dt
                    if p.still_s >= p.patience_s:
                        self._turn_back(p)
                        return
                else:
                    p.still_s = 0.0
            else:
                p.held_s = p.still_s = 0.0
                if p.side and ahead < -self._contact:
                    p.side = 0  # past the robot
            target = self._passing_lane(p, robot_lane) if p.side else p.home_m
        drift = SIDE_SPEED_MPS * dt
        lane = p.lane_m + max(-drift, min(drift, target - p.lane_m))
        progress = p.progress_m + forward
        # Never to where the disc would come within the personal gap of the robot's, nearer than
        # it was, nor out of the walls: the whole move, else only the side step, else only the
        # step forward, else none.
        outside = self._outside(p, p.progress_m, p.lane_m)
        for s, q in ((progress, lane), (p.progress_m, lane), (progress, p.lane_m)):
            x = h.ax + h.ux * s + h.uy * q
            y = h.ay + h.uy * s - h.ux * q
            gap2 = (rx - x) ** 2 + (ry - y) ** 2
            if (gap2 >= self._safe2 or gap2 >= d2) and self._outside(p, s, q) <= outside:
                self._move(p, s, q)
                return

    def _side(self, p: _Person, robot_lane: float) -> int:
        """The side to pass the robot on: one whose passing lane is inside the walls, the nearer
        of two; 0 when neither is (the robot's disc, theirs and the clearance do not fit)."""
        half = p.hall.half_m
        best, best_move = 0, math.inf
        for side in (1, -1):
            lane = robot_lane + side * (self._pass + 0.01)
            if -half <= lane <= half and abs(lane - p.lane_m) < best_move:
                best, best_move = side, abs(lane - p.lane_m)
        return best

    def _passing_lane(self, p: _Person, robot_lane: float) -> float:
        half = p.hall.half_m
        return max(-half, min(half, robot_lane + p.side * (self._pass + 0.01)))

    def _outside(self, p: _Person, progress: float, lane: float) -> float:
        """How far a person at ``progress``, ``lane`` would stand outside where they may: the
        hallway's band, or the room about the nearer junction's centre (0 inside either)."""
        h = p.hall
        if -h.half_m <= lane <= h.half_m and 0.0 <= progress <= h.length_m:
            return 0.0
        if progress < h.length_m / 2:
            room, along = self._room[p.start], progress
        else:
            room, along = self._room[p.end], progress - h.length_m
        return max(math.hypot(along, lane) - room, 0.0)

    def _within(self, p: _Person, progress: float, lane: float) -> tuple[float, float]:
        """The move to ``progress``, ``lane``, or as much of it as keeps them where they may be."""
        outside = self._outside(p, p.progress_m, p.lane_m)
        for s, q in ((progress, p.lane_m), (p.progress_m, lane)):
            if self._outside(p, s, q) <= outside:
                return s, q
        return p.progress_m, p.lane_m

    def _move(self, p: _Person, progress: float, lane: float) -> None:
        p.progress_m, p.lane_m = progress, lane
        p.place()
        if progress >= p.hall.length_m:
            self._next_hallway(p)

    def _walk_on(self, p: _Person) -> None:
        """A stander's dwell is over: from here they walk as a polite walker, from where they are."""
        p.kind, p.manner, p.dwell_s = Kind.POLITE, MANNERS[Kind.POLITE], 0.0
        p.home_m, p.side, p.held_s, p.still_s = p.lane_m, 0, 0.0, 0.0

    def _turn_back(self, p: _Person) -> None:
        """Walk away the way they came: the same spot, in the reversed hallway's frame."""
        p.start, p.end = p.end, p.start
        p.hall = self._halls[(p.start, p.end)]
        p.progress_m = p.hall.length_m - p.progress_m
        p.lane_m, p.home_m = -p.lane_m, -p.home_m
        p.side, p.held_s, p.still_s = 0, 0.0, 0.0

    def _next_hallway(self, p: _Person) -> None:
        """At the end junction: into another hallway, from where they are (progress may start
        negative, inside the junction's square; the lane drifts to a new one of their choice)."""
        here = p.end
        nxt = self._straight.get((p.start, here)) if p.kind is Kind.CROSSER else None
        if nxt is None:
            options = [n for n in self._exits[here] if n != p.start]
            nxt = options[int(self._rng.integers(len(options)))] if options else p.start
        hall = self._halls[(here, nxt)]
        ox, oy = p.x - hall.ax, p.y - hall.ay
        p.start, p.end, p.hall = here, nxt, hall
        p.progress_m = ox * hall.ux + oy * hall.uy
        p.lane_m = ox * hall.uy - oy * hall.ux
        p.home_m = float(self._rng.uniform(-hall.half_m, hall.half_m))
        p.side, p.held_s, p.still_s = 0, 0.0, 0.0
