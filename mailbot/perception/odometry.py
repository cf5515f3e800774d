"""Dead reckoning from the Create 2's wheel encoders.

The counts are 16-bit and wrap; a step is the shortest signed difference, which is right as long
as a wheel turns less than half the counter (about 14.6 m) between two reads: at 0.5 m/s and a
15 ms stream that is never in doubt.
"""

from __future__ import annotations

import math

from mailbot.config import RobotGeometry
from mailbot.messages import Pose, count_delta


class Odometry:
    def __init__(self, geometry: RobotGeometry) -> None:
        self._geometry = geometry
        self._last: tuple[int, int] | None = None
        self._x = self._y = self._heading = self._travelled = 0.0

    def update(self, left: int, right: int) -> tuple[float, float]:
        """Advance by the counts read; returns (distance driven, heading change) since last time."""
        if self._last is None:
            self._last = (left, right)
            return 0.0, 0.0
        scale = self._geometry.metres_per_count
        dl = count_delta(left, self._last[0]) * scale
        dr = count_delta(right, self._last[1]) * scale
        self._last = (left, right)
        ds = (dl + dr) / 2
        dtheta = (dr - dl) / self._geometry.wheel_base_m
        mid = self._heading + dtheta / 2
        self._x += ds * math.cos(mid)
        self._y += ds * math.sin(mid)
        self._heading = (self._heading + dtheta + math.pi) % (2 * math.pi) - math.pi
        self._travelled += abs(ds)
        return ds, dtheta

    @property
    def pose(self) -> Pose:
        return Pose(self._x, self._y, self._heading, self._travelled)
