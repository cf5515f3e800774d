"""Tunnel geometry: the free space and its walls, built from positions and widths."""

from __future__ import annotations

import math

import pytest

from mapping.geometry import DEFAULT_WIDTH_M, build_geometry
from mapping.model import Exit, Hallway, Junction, Side, TunnelMap, hallway_key


def l_shaped(width_ab: float | None = 2.0, bearing_c: float = 0.0) -> TunnelMap:
    """A (0,0) ─E─ B (20,0) ─N─ C (20,30); B–C has no width given unless set."""
    a = Junction("A", position=(0.0, 0.0)).with_exit(Side.E, Exit(None, "B"))
    b = (
        Junction("B", position=(20.0, 0.0))
        .with_exit(Side.W, Exit(None, "A"))
        .with_exit(Side.N, Exit(None, "C"))
    )
    c = Junction("C", position=(20.0, 30.0), bearing_deg=bearing_c).with_exit(Side.S, Exit(None, "B"))
    hallways = {hallway_key("A", "B"): Hallway("A", "B", 20.0, width_ab)}
    return TunnelMap(junctions={"A": a, "B": b, "C": c}, hallways=hallways)


def test_free_space_is_one_polygon_covering_the_centrelines() -> None:
    geometry = build_geometry(l_shaped())
    assert geometry.free_space.geom_type == "Polygon"
    for x, y in ((0, 0), (10, 0), (20, 0), (20, 15), (20, 30)):
        assert geometry.contains(x, y)


def test_hallway_width_sets_the_clearance() -> None:
    geometry = build_geometry(l_shaped(width_ab=3.0))
    assert geometry.clearance(10, 0) == pytest.approx(1.5)
    assert not geometry.contains(10, 1.6)
    # B–C has no width in the map: the default applies.
    assert geometry.clearance(20, 15) == pytest.approx(DEFAULT_WIDTH_M / 2)


def test_dead_ends_are_closed_by_the_junction_area() -> None:
    geometry = build_geometry(l_shaped(width_ab=2.0))
    # A is a dead end: its square reaches 1 m west of its centre, and no further.
    assert geometry.contains(-0.9, 0)
    assert not geometry.contains(-1.1, 0)
    assert geometry.clearance(-0.5, 0) == pytest.approx(0.5)


def test_junction_area_turns_with_the_bearing() -> None:
    square = build_geometry(l_shaped(bearing_c=0.0)).junction_areas["C"]
    turned = build_geometry(l_shaped(bearing_c=45.0)).junction_areas["C"]
    assert square.area == pytest.approx(turned.area)
    # A square turned by 45° reaches its corner, half a diagonal, straight up.
    assert turned.bounds[3] == pytest.approx(30.0 + math.sqrt(2) * DEFAULT_WIDTH_M / 2)
    assert square.bounds[3] == pytest.approx(30.0 + DEFAULT_WIDTH_M / 2)


def test_walls_bound_the_free_space() -> None:
    geometry = build_geometry(l_shaped())
    assert geometry.walls.length == pytest.approx(geometry.free_space.length)


def test_junctions_without_positions_are_left_out() -> None:
    tmap = l_shaped()
    tmap.update_junction(Junction("C", exits=tmap.junctions["C"].exits))
    geometry = build_geometry(tmap)
    assert set(geometry.junction_areas) == {"A", "B"}
    assert list(geometry.centrelines) == [("A", "B")]


@pytest.mark.parametrize(
    ("width_ab", "expected_b"), [(3.5, 3.5), (1.0, DEFAULT_WIDTH_M), (None, DEFAULT_WIDTH_M)]
)
def test_each_junction_square_is_as_wide_as_its_widest_hallway(
    width_ab: float | None, expected_b: float
) -> None:
    """B meets A–B (``width_ab``) and B–C (the default width); A and C meet one hallway each."""
    geometry = build_geometry(l_shaped(width_ab=width_ab))
    assert geometry.square_m("B") == pytest.approx(expected_b)
    assert geometry.square_m("A") == pytest.approx(width_ab or DEFAULT_WIDTH_M)
    assert geometry.square_m("C") == pytest.approx(DEFAULT_WIDTH_M)
