"""The map pose: odometry held to the hallway by the wall estimate and beacon peaks."""

from __future__ import annotations

import math

import pytest

from mailbot.config import Config
from mailbot.messages import WallEstimate
from mailbot.perception.localiser import Localiser
from mapping.geometry import build_geometry
from tests.sim.worlds import hallway_map

RADIUS = Config().robot.body_radius_m


def localiser_at(x: float, y: float, heading: float) -> Localiser:
    tmap = hallway_map(length=20.0, width=2.0)  # walls at y = ±1, running east
    localiser = Localiser(build_geometry(tmap), Config())
    localiser.reset(x, y, heading)
    localiser.set_hallway("A", "B")
    return localiser


def wall(
    distance: float, angle: float, distance_std: float = 0.002, angle_std: float = 0.008
) -> WallEstimate:
    return WallEstimate(0.0, distance, angle, distance_std, angle_std, True)


def test_a_confident_wall_pulls_heading_and_offset_towards_it() -> None:
    # Truly at y = -0.68 heading east; the pose says y = -0.60 and 5° left of the hallway.
    localiser = localiser_at(5.0, -0.60, math.radians(5))
    for _ in range(200):
        localiser.correct_wall(wall(1.0 - 0.68 - RADIUS, 0.0))
    pose = localiser.pose
    assert pose.heading == pytest.approx(0.0, abs=math.radians(0.1))
    assert pose.y == pytest.approx(-0.68, abs=0.002)


@pytest.mark.parametrize("stds", [(0.002, math.radians(20)), (0.05, 0.008)])
def test_an_uncertain_wall_corrects_nothing(stds: tuple[float, float]) -> None:
    # Started from clipped beams the estimate knows the distance but not the angle (or, after a
    # long blind stretch, neither): believing it turned the lineage robot into the wall.
    localiser = localiser_at(5.0, -0.60, math.radians(5))
    for _ in range(200):
        localiser.correct_wall(wall(0.05, math.radians(-6), *stds))
    pose = localiser.pose
    assert (pose.x, pose.y, pose.heading) == (5.0, -0.60, math.radians(5))


def test_a_beacon_peak_moves_the_pose_along_the_hallway() -> None:
    localiser = localiser_at(18.6, -0.68, 0.0)
    for i in range(40):  # drive 1 m east in 40 steps, one per 0.1 s
        localiser.predict(0.1 * (i + 1), 0.025, 0.0)
    # B's beacon peaked at t = 2.0 s, when odometry had the robot at x = 19.1: it was at B (20 m)
    # then, so it is 0.9 m further on now than odometry says; the gain takes part of that.
    localiser.correct_beacon(2.0, "B")
    assert localiser.pose.x == pytest.approx(19.6 + localiser.gains.beacon * 0.9, abs=1e-6)


def test_a_beacon_peak_too_far_from_the_pose_is_not_believed() -> None:
    localiser = localiser_at(10.0, -0.68, 0.0)
    localiser.predict(0.1, 0.0, 0.0)
    localiser.correct_beacon(0.1, "B")  # 10 m from where the pose puts B
    assert localiser.pose.x == 10.0
