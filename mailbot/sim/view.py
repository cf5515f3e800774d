"""What one robot sees of the shared world: rays, contacts and radio links from where it stands.

A :class:`World` holds what every robot shares: walls, beacons, docks, obstacles, people and the
robots themselves. A :class:`WorldView` holds what one robot's questions cache (the wall segments
near it, its beacons' lines of sight and links) and sees every robot but its owner as a disc.
Each simulated robot has its own view, so robots far apart do not spoil each other's caches.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from shapely.geometry import LineString

from mailbot.sim.radio import Link
from mapping.segments import NearWalls

if TYPE_CHECKING:
    from mailbot.sim.world import World

#: Walls farther than this from the robot are not searched: the IR reach (1.5 m) plus the
#: sensors' offset from the centre (0.2 m), and a little to spare.
LOCAL_RADIUS_M = 1.8
#: The local wall set is rebuilt when the robot has moved this far from where it was built.
LOCAL_REFRESH_M = 0.5
#: Extra loss when a wall stands between the robot and a beacon (round a corner).
WALL_LOSS_DB = 12.0
#: Beacon sight lines are rechecked after the robot moves this far.
SIGHT_REFRESH_M = 0.5
#: Beacon distances are recomputed after the robot moves this far (0.2 dB at 1 m, less beyond).
LINK_REFRESH_M = 0.05
#: BLE's wavelength, c / 2.44 GHz: it sets the first Fresnel zone round each line of sight.
BLE_WAVELENGTH_M = 0.123
#: A person blocks a beacon when their body reaches into this share of the first Fresnel zone's
#: radius round the line of sight (the radio engineer's 60 % clearance rule): 0.36 m beyond their
#: 0.25 m radius halfway along a 12 m link, nothing at either end (docs/ble.md) ...
FRESNEL_CLEARANCE = 0.6
#: ... but never more than it is halfway along a 14.2 m link, the field's longest: a longer link's
#: zone is wider, and a body off its line fills less of it and costs less than the people loss
#: the field measured (a single figure; the model has no partial loss).
FRESNEL_CLEARANCE_MAX_M = 0.4
#: People move by themselves, so the lines of sight are checked against them at least this
#: often (simulated seconds) even while the robot stands still: they walk at most 0.14 m in it.
PEOPLE_REFRESH_S = 0.1


class WorldView:
    """The world as seen by robot ``owner`` (its index among the world's robots; -1: nobody's, a
    view that sees every robot)."""

    def __init__(self, world: World, owner: int = -1) -> None:
        self.world = world
        self.owner = owner
        self._walls = NearWalls(world.geometry, LOCAL_RADIUS_M, LOCAL_REFRESH_M)
        self._sight: dict[str, float] = {}
        self._sight_at = (math.inf, math.inf)
        self._links: dict[str, Link] = {}
        self._links_at: tuple[float, float, frozenset[str]] = (math.inf, math.inf, frozenset())
        self._in_sight: tuple[tuple[str, ...], np.ndarray] = ((), np.zeros((0, 2)))
        self._blocked: frozenset[str] = frozenset()
        self._people_due = -math.inf

    def discs_near(self, x: float, y: float, reach: float) -> list[tuple[float, float, float]]:
        """Every round thing but the owner (obstacles, people and the other robots) whose edge is
        within ``reach`` of (x, y), as (x, y, radius)."""
        world = self.world
        found = [
            (d.x, d.y, d.radius) for d in world.obstacles if math.hypot(d.x - x, d.y - y) - d.radius <= reach
        ]
        found += [(px, py, r) for px, py, r in world.moving_floats if math.hypot(px - x, py - y) - r <= reach]
        if len(world.robots) > 1 or self.owner < 0:
            found += [(rx, ry, r) for rx, ry, r in self.robots() if math.hypot(rx - x, ry - y) - r <= reach]
        return found

    def robots(self) -> list[tuple[float, float, float]]:
        """The other robots as discs (x, y, radius)."""
        return [
            (r.truth.x, r.truth.y, r.body_radius_m)
            for i, r in enumerate(self.world.robots)
            if i != self.owner
        ]

    def robot_gap(self, x: float, y: float) -> float:
        """Distance from (x, y) to the nearest other robot's edge (inf when there is none)."""
        if len(self.world.robots) < (2 if self.owner >= 0 else 1):
            return math.inf
        return min((math.hypot(rx - x, ry - y) - r for rx, ry, r in self.robots()), default=math.inf)

    def people_gap(self, x: float, y: float) -> float:
        """Distance from (x, y) to the nearest person's edge (inf without people)."""
        people = self.world.moving_floats  # their positions, set after their last step
        return min((math.hypot(px - x, py - y) - r for px, py, r in people), default=math.inf)

    def raycast(self, x: float, y: float, angle: float, max_range: float) -> tuple[float, float]:
        """Range to the first wall or obstacle along a ray from (x, y) (inf beyond ``max_range``)
        and the incidence angle there (0 = square on)."""
        return self.raycast_from(x, y, [(x, y, angle, max_range)])[0]

    def raycast_from(
        self, cx: float, cy: float, rays: list[tuple[float, float, float, float]]
    ) -> list[tuple[float, float]]:
        """(range, incidence) for each ray (x, y, angle, reach), all starting near the robot at cx, cy."""
        segments = self._walls.near(cx, cy)
        # A disc no ray reaches cannot be hit: only those within the farthest reach are tried.
        far = max((math.hypot(ox - cx, oy - cy) + reach for ox, oy, _, reach in rays), default=0.0)
        discs = self.discs_near(cx, cy, far)
        out = []
        for ox, oy, angle, reach in rays:
            ux, uy = math.cos(angle), math.sin(angle)
            best, cos_inc = math.inf, 1.0
            for x1, y1, ex, ey, length2 in segments:
                denom = ux * ey - uy * ex
                if denom == 0.0:
                    continue
                px, py = x1 - ox, y1 - oy
                t = (px * ey - py * ex) / denom
                if t <= 0.0 or t >= best or t > reach:
                    continue
                u = (px * uy - py * ux) / denom
                if 0.0 <= u <= 1.0:
                    best, cos_inc = t, abs(denom) / math.sqrt(length2)
            incidence = math.acos(min(cos_inc, 1.0))
            for dx, dy, r in discs:
                qx, qy = dx - ox, dy - oy
                along = ux * qx + uy * qy
                inside = r * r - (qx * qx + qy * qy - along * along)
                if along > 0 and inside >= 0:
                    t = along - math.sqrt(inside)
                    if 0 < t < best and t <= reach:
                        best, incidence = t, 0.0
            out.append((best, incidence))
        return out

    def nearest_contact(self, x: float, y: float) -> tuple[float, float]:
        """Distance from a point to the nearest wall, obstacle, person or other robot's surface,
        and the map angle from the point towards it."""
        best, qx, qy = self._walls.nearest(x, y)
        angle = math.atan2(qy, qx)
        for dx, dy, r in self.discs_near(x, y, best):
            gap = math.hypot(dx - x, dy - y) - r
            if gap < best:
                best, angle = gap, math.atan2(dy - y, dx - x)
        return best, angle

    def links(self, x: float, y: float, now: float | None = None) -> dict[str, Link]:
        """Radio links from the robot to every beacon, with a wall loss where a corner hides it.

        A link has ``people`` set while a person (a moving disc) stands in its line of sight: the
        disc's centre lies between robot and beacon, nearer the line than its radius plus
        FRESNEL_CLEARANCE of the first Fresnel zone's radius there (at most
        FRESNEL_CLEARANCE_MAX_M). Only lines of sight count: round a corner the signal does not
        take the straight line. Other robots stand below the line (assumed: a Create is 9 cm
        tall) and cost nothing. ``now`` (simulated seconds) lets the people be checked only every
        PEOPLE_REFRESH_S; without it they are checked on every call.
        """
        world = self.world
        sx, sy = self._sight_at
        if (x - sx) ** 2 + (y - sy) ** 2 > SIGHT_REFRESH_M**2:
            free = world.geometry.free_space
            self._sight = {
                site.beacon: 0.0 if free.covers(LineString([(x, y), (site.x, site.y)])) else WALL_LOSS_DB
                for site in world.beacons
            }
            self._sight_at = (x, y)
            seen = [site for site in world.beacons if self._sight[site.beacon] == 0.0]
            self._in_sight = (
                tuple(site.beacon for site in seen),
                np.array([(site.x, site.y) for site in seen], dtype=float).reshape(-1, 2),
            )
            self._links_at = (math.inf, math.inf, frozenset())
            self._people_due = -math.inf
        if now is None or not self._people_due - PEOPLE_REFRESH_S <= now < self._people_due:
            self._people_due = math.inf if now is None else now + PEOPLE_REFRESH_S
            ids, sites = self._in_sight
            discs = world.moving_discs
            self._blocked = frozenset()
            if len(discs) and ids:
                # Beacons down the rows, people along the columns, from the robot.
                bx, by = sites[:, 0:1] - x, sites[:, 1:2] - y
                length = np.hypot(bx, by) + 1e-9
                ux, uy = bx / length, by / length
                px, py = discs[:, 0] - x, discs[:, 1] - y
                d1 = ux * px + uy * py  # metres along the line from the robot
                off = np.abs(ux * py - uy * px)  # metres off it
                d1d2 = d1 * (length - d1)  # positive only between robot and beacon
                # The first Fresnel zone's radius there is sqrt(λ·d1·d2/d).
                fresnel = np.sqrt(np.maximum(BLE_WAVELENGTH_M / length * d1d2, 0.0))
                reach = discs[:, 2] + np.minimum(FRESNEL_CLEARANCE * fresnel, FRESNEL_CLEARANCE_MAX_M)
                rows = np.flatnonzero(np.any((d1d2 > 0.0) & (off < reach), axis=1))
                self._blocked = frozenset(ids[i] for i in rows.tolist())
        blocked = self._blocked
        lx, ly, was_blocked = self._links_at
        if (x - lx) ** 2 + (y - ly) ** 2 > LINK_REFRESH_M**2 or blocked != was_blocked:
            self._links = {
                site.beacon: Link(
                    math.hypot(site.x - x, site.y - y),
                    self._sight[site.beacon] + world.fading_db(site.beacon, x, y),
                    site.beacon in blocked,
                )
                for site in world.beacons
            }
            self._links_at = (x, y, blocked)
        return self._links
