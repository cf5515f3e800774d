"""The walls near a point, fast: the geometry's wall lines as segments, searched locally.

The simulator asks for rays and contacts every 15 ms, and the clearance rule asks whether a
light-bumper return lies on a wall the map knows: a shapely call per question would cost more
than the tick. Only the segments near the last point asked about are searched, and that set is
rebuilt once the point has moved ``refresh_m`` from where it was built.
"""

from __future__ import annotations

import math

import numpy as np

from mapping.geometry import TunnelGeometry

#: A segment as (x1, y1, dx, dy, |d|²): plain floats, since a handful is all there is near a
#: point, and for so few numpy's per-call cost is larger than the arithmetic.
Segment = tuple[float, float, float, float, float]


class NearWalls:
    """The wall segments within ``radius_m`` of a point (and ``refresh_m`` to spare)."""

    def __init__(self, geometry: TunnelGeometry, radius_m: float, refresh_m: float = 0.5) -> None:
        parts = []
        for line in geometry.walls.geoms:
            coords = np.asarray(line.coords)
            parts.append(np.hstack([coords[:-1], coords[1:]]))
        self._segments = np.vstack(parts) if parts else np.zeros((0, 4))
        self._reach_m = radius_m + refresh_m
        self._refresh_m = refresh_m
        self._at = (math.inf, math.inf)
        self._near: list[Segment] = []

    def near(self, x: float, y: float) -> list[Segment]:
        """The segments near (x, y), cached while the point stays near where they were found."""
        lx, ly = self._at
        if (x - lx) ** 2 + (y - ly) ** 2 > self._refresh_m**2:
            s = self._segments
            # Distance from (x, y) to each segment's bounding box.
            dx = np.maximum(np.maximum(np.minimum(s[:, 0], s[:, 2]) - x, x - np.maximum(s[:, 0], s[:, 2])), 0)
            dy = np.maximum(np.maximum(np.minimum(s[:, 1], s[:, 3]) - y, y - np.maximum(s[:, 1], s[:, 3])), 0)
            near = s[dx * dx + dy * dy <= self._reach_m**2]
            self._near = [
                (
                    float(x1),
                    float(y1),
                    float(x2 - x1),
                    float(y2 - y1),
                    max(float((x2 - x1) ** 2 + (y2 - y1) ** 2), 1e-12),
                )
                for x1, y1, x2, y2 in near
            ]
            self._at = (x, y)
        return self._near

    def nearest(
        self, x: float, y: float, around: tuple[float, float] | None = None
    ) -> tuple[float, float, float]:
        """The nearest wall point to (x, y): its distance and the offset (dx, dy) to it (inf when
        no wall is near). ``around`` is where to search from (default: the point itself), for
        points a little way off the robot that asks."""
        ax, ay = around if around is not None else (x, y)
        best2, qx_best, qy_best = math.inf, 0.0, 0.0
        for x1, y1, ex, ey, length2 in self.near(ax, ay):
            k = min(1.0, max(0.0, ((x - x1) * ex + (y - y1) * ey) / length2))
            qx, qy = x1 + k * ex - x, y1 + k * ey - y
            d2 = qx * qx + qy * qy
            if d2 < best2:
                best2, qx_best, qy_best = d2, qx, qy
        return math.sqrt(best2), qx_best, qy_best
