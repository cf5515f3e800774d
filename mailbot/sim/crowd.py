"""People walking the tunnels: discs about 0.5 m across at 1.0–1.4 m/s.

Each walks a hallway from end to end along a lane of its own, then picks another hallway at the
junction it reached (never the one it came by, unless it is a dead end). People do not dodge:
they stop while the robot stands in their way and, after a moment, step round it to the far side
of the hallway, as people in a tunnel do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mapping.geometry import TunnelGeometry
from mapping.model import TunnelMap

PERSON_RADIUS_M = 0.25
SPEED_RANGE_MPS = (1.0, 1.4)
#: A person waits while the robot is within this distance ahead of them, and steps round it
#: to the far side of the hallway after waiting this long.
WAIT_DISTANCE_M = 0.8
SIDESTEP_AFTER_S = 1.5


@dataclass(slots=True)
class _Walker:
    start: str
    end: str
    progress_m: float
    length_m: float
    lane_m: float
    speed_mps: float
    waited_s: float = 0.0
    half_width_m: float = 0.0


class Crowd:
    def __init__(self, tmap: TunnelMap, count: int, rng: np.random.Generator, geometry: TunnelGeometry):
        self._map = tmap
        self._rng = rng
        self._edges = [
            (a, b) for a, b in tmap.graph.edges if tmap.junctions[a].position and tmap.junctions[b].position
        ]
        self._geometry = geometry
        self._walkers = [self._spawn() for _ in range(count if self._edges else 0)]

    def _spawn(self) -> _Walker:
        a, b = self._edges[int(self._rng.integers(len(self._edges)))]
        if self._rng.random() < 0.5:
            a, b = b, a
        length = self._length(a, b)
        return self._walker(a, b, float(self._rng.uniform(0, length)))

    def _length(self, a: str, b: str) -> float:
        pa, pb = self._map.junctions[a].position, self._map.junctions[b].position
        assert pa is not None and pb is not None
        return math.dist(pa, pb)

    def _walker(self, a: str, b: str, progress: float) -> _Walker:
        width = self._geometry.width(a, b)
        half = max(width / 2 - PERSON_RADIUS_M - 0.05, 0.0)
        return _Walker(
            a,
            b,
            progress,
            self._length(a, b),
            float(self._rng.uniform(-half, half)),
            float(self._rng.uniform(*SPEED_RANGE_MPS)),
            half_width_m=half,
        )

    def positions(self) -> np.ndarray:
        """(n, 3): x, y, radius of every person now."""
        out = np.empty((len(self._walkers), 3))
        for i, w in enumerate(self._walkers):
            (ax, ay), (bx, by) = self._ends(w)
            ux, uy = (bx - ax) / w.length_m, (by - ay) / w.length_m
            out[i] = (
                ax + ux * w.progress_m + uy * w.lane_m,
                ay + uy * w.progress_m - ux * w.lane_m,
                PERSON_RADIUS_M,
            )
        return out

    def _ends(self, w: _Walker) -> tuple[tuple[float, float], tuple[float, float]]:
        pa, pb = self._map.junctions[w.start].position, self._map.junctions[w.end].position
        assert pa is not None and pb is not None
        return pa, pb

    def step(self, dt: float, robot_xy: tuple[float, float]) -> None:
        rx, ry = robot_xy
        for i, (w, (x, y, _)) in enumerate(zip(self._walkers, self.positions(), strict=True)):
            (ax, ay), (bx, by) = self._ends(w)
            ux, uy = (bx - ax) / w.length_m, (by - ay) / w.length_m
            ahead = (rx - x) * ux + (ry - y) * uy
            across = (rx - x) * uy - (ry - y) * ux  # the robot's offset to the person's right
            if 0 < ahead < WAIT_DISTANCE_M and abs(across) < 0.6:
                w.waited_s += dt
                if w.waited_s > SIDESTEP_AFTER_S:
                    # Step round the robot: to the side of the hallway it is not on. (Which side
                    # of the person it is on says nothing when they meet head on, and sent people
                    # already by the robot's wall to that wall again, where both waited for ever.)
                    robot_lane = w.lane_m + across
                    w.lane_m = -w.half_width_m if robot_lane > 0 else w.half_width_m
                    w.waited_s = 0.0
                continue
            w.waited_s = 0.0
            w.progress_m += w.speed_mps * dt
            if w.progress_m >= w.length_m:
                self._walkers[i] = self._next(w)

    def _next(self, w: _Walker) -> _Walker:
        options = [
            n for n in self._map.graph.neighbors(w.end) if n != w.start and self._map.junctions[n].position
        ]
        nxt = options[int(self._rng.integers(len(options)))] if options else w.start
        return self._walker(w.end, nxt, 0.0)
