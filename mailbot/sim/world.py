"""The simulated tunnels: walls from the map's geometry, beacons, docks, obstacles, people and
the robots in them, stepped together.

Map frame: metres, angles counter-clockwise from +x (the map's own junction bearings, clockwise
from +y, are converted here, once). Walls are kept as numpy segment arrays so rays and contacts
cost a few microseconds: the robot asks every 15 ms, so a shapely call per question would make
the simulator slower than the robot it imitates. Each robot asks through its own
:class:`~mailbot.sim.view.WorldView`, which searches only the segments near it.

Time: :meth:`World.advance_to` steps every robot's physics, then the people, in fixed 15 ms steps
(the Create's stream period), and counts robots touching. A robot's ``read()`` calls it, so
whichever robot reads first at a new time moves the whole world there; a lone robot steps as it
always has (its physics, then the people).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np
import shapely

from mailbot.sim.radio import Link
from mailbot.sim.view import WorldView
from mapping.geometry import Placement, TunnelGeometry, build_geometry, dock_poses
from mapping.model import TunnelMap

if TYPE_CHECKING:
    from mailbot.sim.crowd import People

#: The physics step: the Create's stream period.
STEP_S = 0.015
#: Touching: a body this close to another counts as in contact (motion stops at contact, so
#: a touch is as far as the robot itself can press; a person walking on can overlap it further).
TOUCH_M = 0.002
#: Spatial fading: the spread of a beacon's level from spot to spot beyond the per-packet noise
#: (the 2023–24 fit's residual, 3.4 dB, holds it and the beacons' spread), over about 1 m.
FADING_SIGMA_DB = 3.0
FADING_LENGTH_M = 1.0


class _FadingField:
    """A beacon's multipath pattern: a fixed, smooth random field of loss over the floor.

    A sum of plane waves with random directions and phases, wavelength about FADING_LENGTH_M:
    the level at one spot stays put while the robot stands there, as it does in a corridor (the
    2021–22 walk read 6 dB stronger at 10 m than at 8.5 m), unlike per-packet noise.
    """

    def __init__(self, rng: np.random.Generator, sigma_db: float, waves: int = 8) -> None:
        angles = rng.uniform(0, 2 * math.pi, waves)
        k = 2 * math.pi / (FADING_LENGTH_M * rng.uniform(0.7, 1.4, waves))
        self._waves = [
            (float(kk * math.cos(a)), float(kk * math.sin(a)), float(phase))
            for kk, a, phase in zip(k, angles, rng.uniform(0, 2 * math.pi, waves), strict=True)
        ]
        self._scale = sigma_db * math.sqrt(2 / waves)

    def __call__(self, x: float, y: float) -> float:
        return self._scale * sum(math.cos(kx * x + ky * y + phase) for kx, ky, phase in self._waves)


@dataclass(frozen=True, slots=True)
class Disc:
    """A round obstacle: a bin, a cart, a person."""

    x: float
    y: float
    radius: float


@dataclass(frozen=True, slots=True)
class Dock:
    """A Home Base against a junction's wall; ``facing_rad`` is where its front (and IR) points."""

    junction: str
    x: float
    y: float
    facing_rad: float


@dataclass(frozen=True, slots=True)
class BeaconSite:
    beacon: str
    mac: str
    junction: str
    x: float
    y: float


class Body(Protocol):
    """A robot as the world steps it: ``step(dt)`` moves it on by its own physics."""

    body_radius_m: float

    @property
    def truth(self) -> Placement: ...

    def step(self, dt: float) -> None: ...


class World:
    """The tunnels and everything in them. Robots join with :meth:`add_robot` and get a view of
    their own; people with :meth:`populate`."""

    def __init__(
        self,
        tmap: TunnelMap,
        geometry: TunnelGeometry | None = None,
        obstacles: Sequence[Disc] = (),
        *,
        fading_rng: np.random.Generator | None = None,
        fading_sigma_db: float = FADING_SIGMA_DB,
    ) -> None:
        """``fading_rng`` draws each beacon's fixed fading pattern; without it there is none."""
        self.map = tmap
        self.geometry = geometry or build_geometry(tmap)
        self.obstacles = tuple(obstacles)
        self.beacons = self._beacon_sites()
        self._fading = (
            {site.beacon: _FadingField(fading_rng, fading_sigma_db) for site in self.beacons}
            if fading_rng is not None and fading_sigma_db > 0
            else {}
        )
        self.docks = self._docks()
        self._moving: np.ndarray = np.zeros((0, 3))
        self._moving_floats: list[list[float]] | None = None
        self.people: People | None = None
        self.robots: list[Body] = []
        self._t: float | None = None
        #: Robots touching each other: each start of a touch between two of them counts once.
        self.robot_contacts = 0
        self.min_robot_clearance_m = math.inf
        self._touching: set[tuple[int, int]] = set()
        self._view = WorldView(self)  # for questions asked from a point, seeing every robot

    # ------------------------------------------------------------------ furniture

    def _beacon_sites(self) -> tuple[BeaconSite, ...]:
        sites = []
        for junction in self.map.junctions.values():
            beacon = self.map.junction_beacon(junction.id)
            if beacon is None or beacon not in self.map.beacons or junction.position is None:
                continue
            sites.append(BeaconSite(beacon, self.map.beacons[beacon], junction.id, *junction.position))
        return tuple(sites)

    def _docks(self) -> tuple[Dock, ...]:
        """A dock against a free side of each dock junction's square (:func:`dock_poses`)."""
        return tuple(
            Dock(j, x, y, facing) for j, (x, y, facing) in dock_poses(self.map, self.geometry).items()
        )

    def fading_db(self, beacon: str, x: float, y: float) -> float:
        """The beacon's fixed fading loss at (x, y) (0 without fading)."""
        return self._fading[beacon](x, y) if self._fading else 0.0

    # ------------------------------------------------------------------ what moves

    def populate(self, people: People) -> None:
        """Put ``people`` in the tunnels; they step after the robots, around all of them."""
        self.people = people
        self.set_moving_discs(people.positions())

    def set_moving_discs(self, discs: np.ndarray) -> None:
        """Discs that move (pedestrians) as an (n, 3) array of x, y, radius, for this step."""
        self._moving = discs
        self._moving_floats = None

    @property
    def moving_discs(self) -> np.ndarray:
        return self._moving

    @property
    def moving_floats(self) -> list[list[float]]:
        """:attr:`moving_discs` as plain floats, made once a step: for a few people a loop over
        floats beats numpy's per-call cost, and every robot's view asks several times a frame."""
        if self._moving_floats is None:
            self._moving_floats = self._moving.tolist()
        return self._moving_floats

    def add_robot(self, robot: Body, now: float) -> WorldView:
        """Put ``robot`` in the world at time ``now``: the view it sees the world through."""
        if self._t is None:
            self._t = now
        self.robots.append(robot)
        return WorldView(self, len(self.robots) - 1)

    def advance_to(self, now: float) -> None:
        """Step everything on to ``now`` in STEP_S steps: each robot's physics in the order they
        joined, then the people around them."""
        if self._t is None:
            self._t = now
        while self._t + STEP_S <= now + 1e-9:
            for robot in self.robots:
                robot.step(STEP_S)
            if self.people is not None:
                self.people.step(STEP_S, [(r.truth.x, r.truth.y) for r in self.robots])
                self.set_moving_discs(self.people.positions())
            if len(self.robots) > 1:
                self._count_robot_contacts()
            self._t += STEP_S

    def _count_robot_contacts(self) -> None:
        robots = self.robots
        for i in range(len(robots)):
            a = robots[i]
            for j in range(i + 1, len(robots)):
                b = robots[j]
                gap = (
                    math.hypot(a.truth.x - b.truth.x, a.truth.y - b.truth.y)
                    - a.body_radius_m
                    - b.body_radius_m
                )
                self.min_robot_clearance_m = min(self.min_robot_clearance_m, gap)
                if gap <= TOUCH_M:
                    if (i, j) not in self._touching:
                        self.robot_contacts += 1
                        self._touching.add((i, j))
                else:
                    self._touching.discard((i, j))

    # ------------------------------------------------------------------ questions from a point

    def raycast(self, x: float, y: float, angle: float, max_range: float) -> tuple[float, float]:
        """Range to the first wall or obstacle along a ray from (x, y) (inf beyond ``max_range``)
        and the incidence angle there (0 = square on)."""
        return self._view.raycast(x, y, angle, max_range)

    def nearest_contact(self, x: float, y: float) -> tuple[float, float]:
        """Distance from a point to the nearest surface, and the map angle towards it."""
        return self._view.nearest_contact(x, y)

    def links(self, x: float, y: float, now: float | None = None) -> dict[str, Link]:
        """Radio links from (x, y) to every beacon (:meth:`WorldView.links`)."""
        return self._view.links(x, y, now)

    def contains(self, x: float, y: float) -> bool:
        return bool(shapely.intersects_xy(self.geometry.free_space, x, y))
