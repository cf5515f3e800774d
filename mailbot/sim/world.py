"""The simulated tunnels: walls from the map's geometry, beacons, docks and obstacles.

Map frame: metres, angles counter-clockwise from +x (the map's own junction bearings, clockwise
from +y, are converted here, once). Walls are kept as numpy segment arrays so rays and contacts
cost a few microseconds: the robot asks every 15 ms, so a shapely call per question would make
the simulator slower than the robot it imitates. Only the segments near the robot are searched
(``mapping.segments.NearWalls``); that set is refreshed as it moves.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import LineString

from mailbot.sim.radio import Link
from mapping.geometry import TunnelGeometry, build_geometry, dock_poses
from mapping.model import TunnelMap
from mapping.segments import NearWalls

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


class World:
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
        self._walls = NearWalls(self.geometry, LOCAL_RADIUS_M, LOCAL_REFRESH_M)
        self.beacons = self._beacon_sites()
        self._fading = (
            {site.beacon: _FadingField(fading_rng, fading_sigma_db) for site in self.beacons}
            if fading_rng is not None and fading_sigma_db > 0
            else {}
        )
        self.docks = self._docks()
        self._sight: dict[str, float] = {}
        self._sight_at = (math.inf, math.inf)
        self._links: dict[str, Link] = {}
        self._links_at: tuple[float, float, frozenset[str]] = (math.inf, math.inf, frozenset())
        self._in_sight: tuple[tuple[str, ...], np.ndarray] = ((), np.zeros((0, 2)))
        self._blocked: frozenset[str] = frozenset()
        self._people_due = -math.inf
        self._moving: np.ndarray = np.zeros((0, 3))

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

    def set_moving_discs(self, discs: np.ndarray) -> None:
        """Discs that move (pedestrians) as an (n, 3) array of x, y, radius, for this step."""
        self._moving = discs

    @property
    def moving_discs(self) -> np.ndarray:
        return self._moving

    # ------------------------------------------------------------------ queries

    def _discs(self) -> list[tuple[float, float, float]]:
        fixed = [(d.x, d.y, d.radius) for d in self.obstacles]
        return (
            fixed + [(float(a), float(b), float(c)) for a, b, c in self._moving]
            if len(self._moving)
            else fixed
        )

    def raycast(self, x: float, y: float, angle: float, max_range: float) -> tuple[float, float]:
        """Range to the first wall or obstacle along a ray from (x, y) (inf beyond ``max_range``)
        and the incidence angle there (0 = square on)."""
        return self.raycast_from(x, y, [(x, y, angle, max_range)])[0]

    def raycast_from(
        self, cx: float, cy: float, rays: list[tuple[float, float, float, float]]
    ) -> list[tuple[float, float]]:
        """(range, incidence) for each ray (x, y, angle, reach), all starting near the robot at cx, cy."""
        segments = self._walls.near(cx, cy)
        discs = self._discs()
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
        """Distance from a point to the nearest wall or obstacle surface, and the map angle
        from the point towards it."""
        best, qx, qy = self._walls.nearest(x, y)
        angle = math.atan2(qy, qx)
        for dx, dy, r in self._discs():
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
        take the straight line. ``now`` (simulated seconds) lets the people be checked only every
        PEOPLE_REFRESH_S; without it they are checked on every call.
        """
        sx, sy = self._sight_at
        if (x - sx) ** 2 + (y - sy) ** 2 > SIGHT_REFRESH_M**2:
            self._sight = {
                site.beacon: 0.0
                if self.geometry.free_space.covers(LineString([(x, y), (site.x, site.y)]))
                else WALL_LOSS_DB
                for site in self.beacons
            }
            self._sight_at = (x, y)
            seen = [site for site in self.beacons if self._sight[site.beacon] == 0.0]
            self._in_sight = (
                tuple(site.beacon for site in seen),
                np.array([(site.x, site.y) for site in seen], dtype=float).reshape(-1, 2),
            )
            self._links_at = (math.inf, math.inf, frozenset())
            self._people_due = -math.inf
        if now is None or not self._people_due - PEOPLE_REFRESH_S <= now < self._people_due:
            self._people_due = math.inf if now is None else now + PEOPLE_REFRESH_S
            ids, sites = self._in_sight
            discs = self._moving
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
                    self._sight[site.beacon] + (self._fading[site.beacon](x, y) if self._fading else 0.0),
                    site.beacon in blocked,
                )
                for site in self.beacons
            }
            self._links_at = (x, y, blocked)
        return self._links

    def contains(self, x: float, y: float) -> bool:
        return bool(shapely.intersects_xy(self.geometry.free_space, x, y))
