"""Where on the map the robot is: odometry, held to the hallway by the wall and the junctions.

Dead reckoning drifts (wheel slip makes odometry over-count by a percent or two), so two
corrections keep the pose on the map:

* the right wall, while it is visible and the robot runs along a known hallway, fixes the
  heading (hallway direction less the wall angle) and the distance from that wall;
* a beacon's closest approach fixes the distance along the hallway (the beacon is at the
  junction centre), loosely: it is good to a few tenths of a metre.

Each correction moves the pose part of the way (fixed gains: a complementary filter, which is
all these one-dimensional corrections need). Tried and dropped: snapping to where the map says
the right wall ends; the estimator loses a wall where it bends as well as where it stops, so
the matches were off by more than the drift they were to remove.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from mailbot.config import Config, IrMount
from mailbot.messages import MapPose, WallEstimate
from mapping.geometry import TunnelGeometry


@dataclass(frozen=True, slots=True)
class LocaliserGains:
    heading: float = 0.05
    lateral: float = 0.05
    beacon: float = 0.5
    max_heading_error_rad: float = math.radians(25)
    #: A wall estimate less certain than this corrects nothing (one started from clipped
    #: readings knows its distance, not its angle; a settled one is good to about 0.5°).
    max_angle_std_rad: float = math.radians(2.0)
    max_distance_std_m: float = 0.01


#: A beacon peak further than this from where the pose puts the junction is not believed.
MAX_BEACON_SHIFT_M = 1.0


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class Localiser:
    def __init__(self, geometry: TunnelGeometry, config: Config, gains: LocaliserGains | None = None) -> None:
        self.geometry = geometry
        self._radius = config.robot.body_radius_m
        self._front: IrMount = config.ir.front
        self.gains = gains or LocaliserGains()
        self._x = self._y = self._heading = 0.0
        self._hallway: tuple[str, str] | None = None
        self._trail: deque[tuple[float, float, float]] = deque()
        self._frames: dict[tuple[str, str], tuple[np.ndarray, np.ndarray, np.ndarray, float, float]] = {}

    def reset(self, x: float, y: float, heading: float) -> None:
        self._x, self._y, self._heading = x, y, heading
        self._trail.clear()

    def set_hallway(self, a: str, b: str) -> None:
        self._hallway = (a, b)

    def _frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
        """Start point, direction, right normal, length and width of the current hallway."""
        assert self._hallway is not None
        frame = self._frames.get(self._hallway)
        if frame is None:  # the map does not change under a localiser: once per hallway
            a, b = self._hallway
            pa, pb = self.geometry.hallway_ends(a, b)
            start, end = np.array(pa), np.array(pb)
            length = float(np.linalg.norm(end - start))
            u = (end - start) / length
            frame = (start, u, np.array([u[1], -u[0]]), length, self.geometry.width(a, b))
            for array in frame[:3]:
                array.flags.writeable = False  # shared by every call
            self._frames[self._hallway] = frame
        return frame

    def predict(self, t: float, ds: float, dtheta: float) -> None:
        mid = self._heading + dtheta / 2
        self._x += ds * math.cos(mid)
        self._y += ds * math.sin(mid)
        self._heading = _wrap(self._heading + dtheta)
        self._trail.append((t, self._x, self._y))
        while self._trail and self._trail[0][0] < t - 60.0:
            self._trail.popleft()

    def correct_wall(self, wall: WallEstimate) -> None:
        """Heading and distance from the right wall, while running along the hallway's interior
        (the caller does not ask inside junctions, where the wall seen is not the hallway's)."""
        if self._hallway is None:
            return
        start, u, n, _, width = self._frame()
        direction = math.atan2(u[1], u[0])
        if not wall.visible or abs(_wrap(self._heading - direction)) > self.gains.max_heading_error_rad:
            return
        g = self.gains
        if wall.angle_std_rad > g.max_angle_std_rad or wall.distance_std_m > g.max_distance_std_m:
            return
        self._heading = _wrap(self._heading + g.heading * _wrap(direction - wall.angle_rad - self._heading))
        # Distance from the centre to the right wall line, as the map has it and as measured.
        offset = float(np.dot(np.array([self._x, self._y]) - start, n))
        mapped = width / 2 - offset
        measured = wall.distance_m + self._radius
        self._x += g.lateral * (mapped - measured) * n[0]
        self._y += g.lateral * (mapped - measured) * n[1]

    def _along_at(self, t: float, start: np.ndarray, u: np.ndarray) -> float | None:
        for ti, x, y in reversed(self._trail):
            if ti <= t:
                return float(np.dot(np.array([x, y]) - start, u))
        return None

    def _shift_along(self, delta: float, gain: float, u: np.ndarray) -> None:
        self._x += gain * delta * u[0]
        self._y += gain * delta * u[1]
        self._trail = deque((t, x + gain * delta * u[0], y + gain * delta * u[1]) for t, x, y in self._trail)

    def relocate(self, came_from: str, junction: str, peak_t: float) -> None:
        """The robot was at ``junction``, having come from ``came_from``, at ``peak_t``: put the
        pose there, plus what odometry has driven since (its path, turned onto the hallway)."""
        self._hallway = (came_from, junction)
        start, u, n, length, width = self._frame()
        driven = 0.0
        previous = None
        for t, x, y in self._trail:
            if t >= peak_t and previous is not None:
                driven += math.hypot(x - previous[0], y - previous[1])
            previous = (x, y)
        lane = start + u * (length + driven) + n * (width / 2 - self._radius - 0.15)
        self.reset(float(lane[0]), float(lane[1]), math.atan2(u[1], u[0]))

    def correct_beacon(self, peak_t: float, junction: str) -> None:
        """The robot passed ``junction``'s beacon at ``peak_t``: it was at the junction then."""
        if self._hallway is None or junction not in self._hallway:
            return
        start, u, _, length, _ = self._frame()
        was = self._along_at(peak_t, start, u)
        if was is None:
            return
        target = length if junction == self._hallway[1] else 0.0
        if abs(target - was) < MAX_BEACON_SHIFT_M:
            self._shift_along(target - was, self.gains.beacon, u)

    @property
    def pose(self) -> MapPose:
        if self._hallway is None:
            return MapPose(self._x, self._y, self._heading)
        start, u, _, length, _ = self._frame()
        along = (self._x - float(start[0])) * float(u[0]) + (self._y - float(start[1])) * float(u[1])
        return MapPose(self._x, self._y, self._heading, self._hallway, along, length)
