"""Several robots in one world (mailbot/sim/world.py, view.py): each sees the others, they can
touch, the world steps them together whoever reads, and people give way to each of them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mailbot import light_bumper
from mailbot.clock import SimClock
from mailbot.messages import DriveCommand
from mailbot.sim.robot import SensorNoise, SimRobot, TruePose
from mailbot.sim.world import World
from tests.sim.test_world import CONTACT_M, assert_never_walked_into, crowd_in
from tests.sim.worlds import hallway_map

RADIUS_M = 0.17


def robots_in(
    world: World, *starts: TruePose, noise: SensorNoise = SensorNoise.NONE
) -> tuple[list[SimRobot], SimClock]:
    clock = SimClock()
    robots = [
        SimRobot(world, clock, np.random.default_rng(i), start=start, noise=noise)
        for i, start in enumerate(starts)
    ]
    for robot in robots:
        robot.start()
        robot.full()
    return robots, clock


def test_a_robot_sees_another_ahead_on_its_light_bumper() -> None:
    world = World(hallway_map(width=3.0))
    (a, b), _ = robots_in(world, TruePose(5.0, 0.0, 0.0), TruePose(5.0 + 2 * RADIUS_M + 0.1, 0.0, math.pi))
    centre = a.read().base.light_bumper[2:4]
    assert min(centre) > light_bumper.signal(0.2) > light_bumper.IDLE  # its front, 0.1 m away
    assert min(b.read().base.light_bumper[2:4]) > light_bumper.signal(0.2)  # and it sees the first
    alone, _ = robots_in(World(hallway_map(width=3.0)), TruePose(5.0, 0.0, 0.0))
    assert alone[0].read().base.light_bumper == (light_bumper.IDLE,) * 6  # nothing there without it


def test_a_robot_beside_another_is_seen_by_its_side_ir() -> None:
    """The IR sensors look right: a robot there is nearer than the wall beyond it."""
    world = World(hallway_map(width=3.0))
    (a, _), clock = robots_in(world, TruePose(5.0, 0.6, 0.0), TruePose(5.0, 0.6 - 0.6, 0.0))
    alone, alone_clock = robots_in(World(hallway_map(width=3.0)), TruePose(5.0, 0.6, 0.0))
    seen = {"shared": [], "alone": []}
    for _ in range(20):
        clock.advance(0.015)
        alone_clock.advance(0.015)
        seen["shared"] += [s.distance_m for s in a.read().ir if s.sensor == 1]
        seen["alone"] += [s.distance_m for s in alone[0].read().ir if s.sensor == 1]
    assert seen["shared"] and seen["alone"]
    # The rear sensor looks straight right from 0.165 m off the centre: the other robot's edge is
    # 0.6 - 0.17 - 0.165 m away; alone, only the wall at 1.5 + 0.6 - 0.165 m, out of its range.
    assert seen["shared"][-1] == pytest.approx(0.6 - RADIUS_M - 0.165, abs=0.01)
    assert seen["alone"][-1] is None


def test_robots_driving_head_on_stop_at_the_touch_and_count_one_contact() -> None:
    world = World(hallway_map(width=3.0))
    (a, b), clock = robots_in(world, TruePose(5.0, 0.0, 0.0), TruePose(7.0, 0.0, math.pi))
    a.drive(DriveCommand(0.3, 0.0))
    b.drive(DriveCommand(0.3, 0.0))
    for _ in range(round(8.0 / 0.015)):
        clock.advance(0.015)
        a.read()
        b.read()
    gap = math.hypot(a.truth.x - b.truth.x, a.truth.y - b.truth.y) - 2 * RADIUS_M
    assert -1e-9 <= gap <= 0.005  # pressed together, not through each other
    assert a.truth.x < b.truth.x
    assert world.robot_contacts == 1  # held together for seconds: one contact
    assert world.min_robot_clearance_m == pytest.approx(gap, abs=0.005)
    for robot in (a, b):
        assert robot.read().base.bump_left and robot.read().base.bump_right  # head on: both bumpers
        assert robot.collisions == 0  # a robot is not a wall: counted apart
        assert robot.person_contacts == 0


def test_the_world_steps_every_robot_whoever_reads() -> None:
    """One robot's read moves the whole world to the time; the others' reads at that time move
    nothing, so the order robots read in changes nothing."""

    def positions(order: tuple[int, int]) -> list[tuple[float, float, float]]:
        world = World(hallway_map(width=3.0))
        robots, clock = robots_in(world, TruePose(3.0, 0.5, 0.0), TruePose(12.0, -0.5, math.pi))
        robots[0].drive(DriveCommand(0.2, 0.1))
        robots[1].drive(DriveCommand(0.3, -0.2))
        clock.advance(2.0)
        first = robots[order[0]].read()
        moved = [robots[i].truth for i in (0, 1)]
        robots[order[1]].read()
        assert [robots[i].truth for i in (0, 1)] == moved  # the second read stepped nothing
        assert first.t == 2.0
        return [(p.x, p.y, p.heading) for p in moved]

    ab, ba = positions((0, 1)), positions((1, 0))
    assert ab == ba
    assert ab[0][0] > 3.3 and ab[1][0] < 11.5  # both drove, though only one read


def test_people_give_way_to_each_of_several_robots() -> None:
    """A person deals with the robot nearest them: with two robots standing in one hallway's lane,
    nobody walks into either (a crowd that minded only the first would walk into the second)."""
    tmap = hallway_map(20.0, 2.0)
    robots = [(5.0, -1.0 + 0.32), (15.0, -1.0 + 0.32)]
    for seed in (0, 1, 2):
        crowd = crowd_in(tmap, 12, seed, "busy")
        frames = [crowd.positions()[:, :2]]
        for _ in range(round(40.0 / 0.015)):
            crowd.step(0.015, robots)
            frames.append(crowd.positions()[:, :2])
        walked = np.array(frames)
        for xy in robots:
            at = np.tile(np.array(xy), (len(walked), 1))
            assert_never_walked_into(walked, at)
            near = np.hypot(walked[..., 0] - xy[0], walked[..., 1] - xy[1]).min()
            assert near < CONTACT_M + 0.5  # and people did come up to it


def test_a_view_from_a_point_sees_every_robot() -> None:
    world = World(hallway_map(width=3.0))
    robots_in(world, TruePose(8.0, 0.0, 0.0))
    r, _ = world.raycast(5.0, 0.0, 0.0, 5.0)
    assert r == pytest.approx(3.0 - RADIUS_M)
