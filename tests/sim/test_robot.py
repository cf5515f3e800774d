"""The simulated Create 2: kinematics, encoders, contact, modes and battery."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pytest

from mailbot.config import RobotGeometry
from mailbot.messages import EXCUSE_ME, DriveCommand, OiMode, count_delta
from mailbot.perception.odometry import Odometry
from mailbot.sim.robot import SensorNoise, SimRobot, TruePose
from tests.sim.worlds import hallway_map, robot_in, run

MM_PER_COUNT = math.pi * 72 / 508.8


def test_straight_run_counts_match_distance() -> None:
    robot, clock = robot_in(hallway_map(width=4.0), TruePose(2.0, 0.0, 0.0), noise=SensorNoise.NONE)
    first = robot.read().base
    robot.drive(DriveCommand(0.3, 0.0))
    run(robot, clock, 10.0)
    frame = robot.read().base
    driven = robot.truth.x - 2.0
    # 1 m/s² ramps to 0.3 m/s in 0.3 s: 3.0 m less 0.045 m.
    assert driven == pytest.approx(2.955, abs=0.01)
    assert robot.truth.y == pytest.approx(0.0, abs=1e-9)
    for new, old in ((frame.left_encoder, first.left_encoder), (frame.right_encoder, first.right_encoder)):
        assert count_delta(new, old) * MM_PER_COUNT / 1000 == pytest.approx(driven, abs=0.001)


def test_spin_in_place_is_about_1661_counts_per_wheel() -> None:
    robot, clock = robot_in(hallway_map(width=4.0), TruePose(2.0, 0.0, 0.0), noise=SensorNoise.NONE)
    start = robot.read().base
    robot.drive(DriveCommand(0.0, 1.0))
    turned, previous = 0.0, 0.0
    while turned < 2 * math.pi:
        clock.advance(0.015)
        robot.read()
        step = (robot.truth.heading - previous + math.pi) % (2 * math.pi) - math.pi
        turned, previous = turned + step, robot.truth.heading
    robot.drive(DriveCommand())
    end = robot.read().base
    right = count_delta(end.right_encoder, start.right_encoder)
    left = count_delta(end.left_encoder, start.left_encoder)
    assert right == pytest.approx(1661, abs=12)  # within one 15 ms step of the full turn
    assert left == pytest.approx(-1661, abs=12)
    assert robot.truth.x == pytest.approx(2.0) and robot.truth.y == pytest.approx(0.0)


def test_encoders_wrap_and_odometry_does_not_notice() -> None:
    robot, clock = robot_in(
        hallway_map(length=40.0, width=4.0), TruePose(1.0, 0.0, 0.0), noise=SensorNoise.NONE
    )
    odometry = Odometry(RobotGeometry())
    frame = robot.read().base
    odometry.update(frame.left_encoder, frame.right_encoder)
    robot.drive(DriveCommand(0.5, 0.0))
    wrapped = False
    for _ in range(round(36.0 / 0.015)):  # 18 m: past the 32767-count (14.6 m) wrap
        clock.advance(0.015)
        base = robot.read().base
        wrapped |= base.left_encoder < 0
        odometry.update(base.left_encoder, base.right_encoder)
    assert wrapped
    assert odometry.pose.x_m == pytest.approx(robot.truth.x - 1.0, abs=0.002)


def test_head_on_wall_presses_both_bumpers_and_stops_the_robot() -> None:
    robot, clock = robot_in(hallway_map(width=2.0), TruePose(10.0, 0.0, -math.pi / 2), noise=SensorNoise.NONE)
    robot.drive(DriveCommand(0.2, 0.0))
    run(robot, clock, 8.0)
    base = robot.read().base
    assert base.bump_left and base.bump_right
    # The wall is at y = -1; the body (radius 0.17) stops against it, not through it.
    assert robot.truth.y == pytest.approx(-1.0 + 0.17, abs=0.01)
    assert robot.collisions == 1
    assert robot.min_clearance_m >= -0.005


@pytest.mark.parametrize(("heading_deg", "left", "right"), [(-60.0, False, True), (-120.0, True, False)])
def test_bumper_side_follows_the_contact_angle(heading_deg: float, left: bool, right: bool) -> None:
    """The wall at y = -1 lies at -90°: 30° clockwise of a -60° heading (the robot's right side),
    30° counter-clockwise of a -120° heading (its left)."""
    robot, clock = robot_in(hallway_map(width=2.0), TruePose(10.0, 0.0, math.radians(heading_deg)))
    robot.drive(DriveCommand(0.2, 0.0))
    run(robot, clock, 8.0)
    base = robot.read().base
    assert (base.bump_left, base.bump_right) == (left, right)


def test_passive_mode_ignores_drive_commands() -> None:
    robot, clock = robot_in(hallway_map(width=4.0), TruePose(2.0, 0.0, 0.0))
    robot.passive()
    robot.drive(DriveCommand(0.3, 0.0))
    run(robot, clock, 2.0)
    assert robot.truth.x == pytest.approx(2.0)


def test_safe_mode_trips_on_a_cliff_and_full_mode_does_not() -> None:
    robot, clock = robot_in(hallway_map(width=4.0), TruePose(2.0, 0.0, 0.0))
    robot.drive(DriveCommand(0.3, 0.0))
    run(robot, clock, 1.0)
    robot.set_hazard(cliff=True)
    run(robot, clock, 0.03)
    assert robot.read().base.mode is OiMode.PASSIVE
    x = robot.truth.x
    run(robot, clock, 1.0)
    assert robot.truth.x == pytest.approx(x, abs=0.005)  # the motors stopped at once
    robot.full()
    run(robot, clock, 1.0)
    assert robot.read().base.mode is OiMode.FULL
    assert robot.truth.x > x + 0.2


@pytest.mark.slow
def test_battery_drains_at_idle_current() -> None:
    robot, clock = robot_in(hallway_map(width=4.0), TruePose(2.0, 0.0, 0.0))
    run(robot, clock, 600.0, step=0.15)
    base = robot.read().base
    assert base.battery_capacity_ah == pytest.approx(2.068)
    assert base.battery_charge_ah == pytest.approx(2.068 - 0.15 / 6, abs=1e-4)
    assert base.battery_current_a == pytest.approx(-0.15)


def test_runs_are_a_function_of_the_seed() -> None:
    def trace(seed: int) -> list[tuple[float | None, ...]]:
        robot, clock = robot_in(hallway_map(width=1.0), TruePose(2.0, -0.2, 0.0), seed=seed)
        robot.drive(DriveCommand(0.3, 0.05))
        out = []
        for _ in range(200):
            clock.advance(0.015)
            frame = robot.read()
            out.append(tuple(s.distance_m for s in frame.ir))
        return out

    assert trace(3) == trace(3)
    assert trace(3) != trace(4)


class _PersonWalkingAt:
    """One person walking along y = 0 towards -x at 1.2 m/s (the crowd's interface)."""

    def __init__(self, x: float) -> None:
        self.x = x

    def step(self, dt: float, robots_xy: Sequence[tuple[float, float]]) -> None:
        self.x -= 1.2 * dt

    def positions(self) -> np.ndarray:
        return np.array([[self.x, 0.0, 0.25]])


def test_a_person_walking_up_to_a_standing_robot_is_seen_and_touches_it() -> None:
    """People move by themselves: the robot's clearance (which decides when the light bumper is
    cast and contact checked) must follow them, not only the robot's own motion."""
    robot, clock = robot_in(hallway_map(width=3.0), TruePose(5.0, 0.0, 0.0), noise=SensorNoise.NONE)
    person = _PersonWalkingAt(9.0)
    robot.world.populate(person)
    seen_at = None
    while clock.now() < 4.0 and not robot.read().base.bumped:
        gap = person.x - 5.0 - 0.25 - 0.17
        if seen_at is None and robot.read().base.light_bumper[2] > 10:
            seen_at = gap
        clock.advance(0.015)
    assert seen_at is not None and 0.2 < seen_at <= 0.3  # inside the light bumper's 0.3 m reach
    assert robot.read().base.bump_left and robot.read().base.bump_right  # head on: both bumpers
    assert robot.person_contacts == 1  # a person, counted apart from walls and obstacles
    assert robot.collisions == 0


class _PersonStandingAt:
    """One person standing still at (x, y)."""

    def __init__(self, x: float, y: float) -> None:
        self.x, self.y = x, y

    def step(self, dt: float, robots_xy: Sequence[tuple[float, float]]) -> None:
        pass

    def positions(self) -> np.ndarray:
        return np.array([[self.x, self.y, 0.25]])


def _standing(robot: SimRobot, x: float, y: float) -> None:
    robot.world.populate(_PersonStandingAt(x, y))


def test_driving_into_a_standing_person_is_a_person_contact_not_a_collision() -> None:
    robot, clock = robot_in(hallway_map(width=3.0), TruePose(5.0, 0.0, 0.0), noise=SensorNoise.NONE)
    _standing(robot, 7.0, 0.0)
    robot.full()
    robot.drive(DriveCommand(0.3, 0.0))
    run(robot, clock, 10.0)
    assert robot.truth.x == pytest.approx(7.0 - 0.25 - 0.17, abs=0.01)  # stopped at the touch
    assert robot.person_contacts == 1  # pressed against them for seconds: one contact
    assert robot.collisions == 0
    assert robot.min_person_clearance_m <= 0.002


def test_passing_a_person_counts_the_closest_it_came_and_no_contact() -> None:
    robot, clock = robot_in(hallway_map(width=3.0), TruePose(5.0, 0.0, 0.0), noise=SensorNoise.NONE)
    _standing(robot, 7.0, 0.6)  # beside the path: 0.6 - 0.25 - 0.17 = 0.18 m at the closest
    robot.full()
    robot.drive(DriveCommand(0.3, 0.0))
    run(robot, clock, 12.0)
    assert robot.truth.x > 8.0
    assert robot.person_contacts == 0 and robot.collisions == 0
    assert robot.min_person_clearance_m == pytest.approx(0.18, abs=0.005)


def test_songs_play_in_safe_and_full_and_not_in_passive() -> None:
    robot, clock = robot_in(hallway_map(width=3.0), TruePose(5.0, 0.0, 0.0))
    robot.start()
    robot.sing(EXCUSE_ME)  # passive: the OI does not play
    robot.full()
    clock.advance(1.0)
    robot.sing(EXCUSE_ME)
    assert robot.songs == [(clock.now(), EXCUSE_ME)]
