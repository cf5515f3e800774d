"""The lineage's IR perception as written: its fit, its triangles and its filters."""

from __future__ import annotations

import math

import pytest

from mailbot.lineage.ir import IrNode2021, IrNode2022, raw_to_cm, triangle_2021, triangle_2022
from tests.lineage.conftest import raw_for


@pytest.mark.parametrize(("raw", "cm"), [(25000, 14.4), (20000, 19.0), (15000, 27.4), (10000, 45.7)])
def test_the_fit_gives_the_research_notes_examples(raw: int, cm: float) -> None:
    assert raw_to_cm(raw) == pytest.approx(cm, abs=0.05)


def test_a_code_of_zero_or_below_is_infinitely_far_instead_of_a_crash() -> None:
    assert raw_to_cm(0) == math.inf and raw_to_cm(-12) == math.inf


def test_the_2022_triangle_gives_the_wall_distance_parallel_and_turned() -> None:
    d = 0.15
    # Parallel: the front beam (sensor 1, 20° ahead of the rear one) meets the wall at 70°.
    dist, angle = triangle_2022(d / math.cos(math.radians(20)), d)
    assert dist == pytest.approx(d) and angle == pytest.approx(70.0)
    # Turned 10° towards the wall: the beams lean 10° either side of the wall's normal.
    slant = d / math.cos(math.radians(10))
    dist, angle = triangle_2022(slant, slant)
    assert dist == pytest.approx(d) and angle == pytest.approx(80.0)


def test_the_2021_triangle_as_written() -> None:
    b, angle = triangle_2021(20.0, 20.0)  # equal ranges: B = 80°, A = 90°, b = 20·sin 80°
    assert b == pytest.approx(20.0 * math.sin(math.radians(80))) and angle == pytest.approx(90.0)
    b, _ = triangle_2021(10.0, 20.0)  # either range under 10.21 cm: b is 1, as written
    assert b == 1.0


def test_the_2022_node_reports_its_first_ten_readings_lost_then_the_limit_holds() -> None:
    node = IrNode2022()
    near = (raw_for(0.16), raw_for(0.15))
    assert [node.calculate(*near) for _ in range(10)] == [None] * 10
    dist, _ = node.calculate(*near) or (None, None)
    assert dist == pytest.approx(0.15, abs=0.003)
    assert node.calculate(raw_for(0.23), raw_for(0.15)) is None  # one beam past 0.225 m: lost
    assert node.calculate(raw_for(0.16), raw_for(0.15)) is not None


def test_the_2021_node_loses_its_first_four_readings_and_drops_a_jump() -> None:
    node = IrNode2021()
    steady = (raw_for(0.16), raw_for(0.15))
    # Against the mean of five that start as zeros: 0, v/5, 2v/5, 3v/5 are all under v/1.5.
    assert [node.calculate(*steady) for _ in range(4)] == [None] * 4
    assert node.calculate(*steady) is not None
    assert node.calculate(raw_for(0.40), raw_for(0.15)) is None  # over 1.5 × the last five's mean
    assert node.calculate(*steady) is not None
