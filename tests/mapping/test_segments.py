"""mapping/segments.py: the nearest wall from the local segments is shapely's nearest wall, and
the local set follows the point it is asked about."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import Point

from mapping import store
from mapping.geometry import TunnelGeometry, build_geometry
from mapping.segments import NearWalls


@pytest.fixture(scope="module")
def geometry() -> TunnelGeometry:
    return build_geometry(store.load("carleton").require_valid())


def test_nearest_wall_is_shapelys_within_the_radius(geometry: TunnelGeometry) -> None:
    walls = NearWalls(geometry, radius_m=1.0)
    free = geometry.free_space
    minx, miny, maxx, maxy = free.bounds
    rng = np.random.default_rng(0)
    checked = 0
    while checked < 300:
        x, y = float(rng.uniform(minx, maxx)), float(rng.uniform(miny, maxy))
        if not free.contains(Point(x, y)):
            continue
        expected = float(geometry.walls.distance(Point(x, y)))
        distance, dx, dy = walls.nearest(x, y)
        if expected <= 1.0:
            assert distance == pytest.approx(expected, abs=1e-9)
            assert float(geometry.walls.distance(Point(x + dx, y + dy))) < 1e-9  # (dx, dy) reaches it
        else:
            assert distance >= 1.0 or distance == pytest.approx(expected, abs=1e-9)
        checked += 1


def test_the_local_set_moves_with_the_point(geometry: TunnelGeometry) -> None:
    walls = NearWalls(geometry, radius_m=0.5, refresh_m=0.5)
    corners = [c for line in geometry.walls.geoms for c in line.coords]
    far_a = min(corners)  # the westmost wall corner, and the eastmost
    far_b = max(corners)
    a = walls.near(*far_a)
    b = walls.near(*far_b)
    assert a and b and a != b
    assert walls.near(far_b[0] + 0.1, far_b[1]) is b  # moved less than refresh_m: the same set
    # Asked about a point round another, the search is round that one.
    distance, _, _ = walls.nearest(far_a[0], far_a[1], around=far_b)
    assert distance == math.inf or distance > 0.5
