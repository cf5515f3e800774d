"""The simulated world: rays, contacts, beacons, docks and their IR, and the walking crowd."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import Point

from mailbot.messages import ChargingState, DriveCommand, OiMode
from mailbot.sim import dock as dock_ir
from mailbot.sim.crowd import Crowd
from mailbot.sim.robot import TruePose
from mailbot.sim.world import Disc, World
from mapping import store
from mapping.geometry import build_geometry
from tests.sim.worlds import hallway_map, robot_in, run


def test_rays_hit_the_walls_and_report_incidence() -> None:
    world = World(hallway_map(width=2.0))
    r, incidence = world.raycast(5.0, 0.0, -math.pi / 2, 3.0)
    assert r == pytest.approx(1.0) and incidence == pytest.approx(0.0, abs=1e-9)
    r, incidence = world.raycast(5.0, 0.0, -math.pi / 2 + math.radians(30), 3.0)
    assert r == pytest.approx(1.0 / math.cos(math.radians(30))) and incidence == pytest.approx(
        math.radians(30)
    )
    assert math.isinf(world.raycast(5.0, 0.0, -math.pi / 2, 0.5)[0])  # beyond reach


def test_obstacles_stop_rays_and_count_as_contact() -> None:
    world = World(hallway_map(width=2.0), obstacles=(Disc(6.0, 0.0, 0.25),))
    assert world.raycast(5.0, 0.0, 0.0, 3.0)[0] == pytest.approx(0.75)
    gap, toward = world.nearest_contact(5.5, 0.0)
    assert gap == pytest.approx(0.25) and toward == pytest.approx(0.0)


def test_carleton_has_its_beacons_and_docks_in_place() -> None:
    tmap = store.load("carleton").require_valid()
    world = World(tmap)
    assert {site.junction for site in world.beacons} == set(tmap.beacons)
    for site in world.beacons:
        assert (site.x, site.y) == tmap.junctions[site.junction].position
        assert site.mac == tmap.beacons[site.beacon]
    assert {d.junction for d in world.docks} == {"UC", "ResComms", "Canal", "Mackenzie/Minto"}
    for d in world.docks:
        # The dock stands on the free space's edge and faces into it.
        assert world.geometry.walls.distance(Point(d.x, d.y)) < 0.05
        ahead = (d.x + 0.5 * math.cos(d.facing_rad), d.y + 0.5 * math.sin(d.facing_rad))
        assert world.contains(*ahead)


def test_dock_ir_lobes_and_force_field() -> None:
    tmap = hallway_map(width=3.0)
    world = World(tmap)
    [d] = world.docks

    def at(distance: float, bearing_deg: float) -> int:
        angle = d.facing_rad + math.radians(bearing_deg)
        return dock_ir.ir_character(d, d.x + distance * math.cos(angle), d.y + distance * math.sin(angle))

    assert at(1.5, 0.0) == 172  # red + green: on the centre line
    assert at(1.5, 30.0) == 164  # green: the dock's left
    assert at(1.5, -30.0) == 168  # red: its right
    assert at(0.4, 0.0) == 173  # red + green + force field
    assert at(0.4, 75.0) == 161  # only the force field out wide
    assert at(3.0, 0.0) == 0  # out of range
    assert 161 <= at(2.0, 10.0) <= 173


def test_charging_on_the_dock_only_in_passive() -> None:
    tmap = hallway_map(width=3.0)
    world = World(tmap)
    [d] = world.docks
    x = d.x + (0.17 + 0.02) * math.cos(d.facing_rad)
    y = d.y + (0.17 + 0.02) * math.sin(d.facing_rad)
    robot, clock = robot_in(tmap, TruePose(x, y, d.facing_rad + math.pi))
    robot.full()
    robot.drive(DriveCommand())
    full = robot.read().base
    assert full.home_base and full.charging_state is ChargingState.NOT_CHARGING
    robot.passive()
    run(robot, clock, 1.0)
    base = robot.read().base
    assert base.charging_state is ChargingState.TRICKLE_CHARGING  # the pack starts full
    robot.safe()  # Safe on a powered dock drops back to Passive
    run(robot, clock, 0.03)
    assert robot.read().base.mode is OiMode.PASSIVE


def test_the_crowd_walks_the_hallways_at_walking_speed() -> None:
    tmap = store.load("carleton").require_valid()
    world = World(tmap)
    crowd = Crowd(tmap, 12, np.random.default_rng(4), world.geometry)
    before = crowd.positions()
    for _ in range(100):
        crowd.step(0.1, (1e6, 1e6))
    after = crowd.positions()
    speeds = np.hypot(*(after[:, :2] - before[:, :2]).T) / 10.0
    # Straight-line displacement over 10 s: at most the walking speed, less where they turned.
    assert np.all(speeds <= 1.4 + 1e-6) and np.median(speeds) > 0.5
    for x, y, r in after:
        assert r == pytest.approx(0.25)
        assert world.contains(x, y)


def test_people_wait_for_the_robot_in_their_way() -> None:
    tmap = hallway_map(length=30.0, width=2.0)
    crowd = Crowd(tmap, 1, np.random.default_rng(0), build_geometry(tmap))
    x, y, _ = crowd.positions()[0]
    walker = crowd._walkers[0]
    ahead = 0.5 if walker.end == "B" else -0.5
    crowd.step(0.5, (x + ahead, y))
    assert crowd.positions()[0][0] == pytest.approx(x)
    crowd.step(0.5, (x - ahead, y))  # the robot behind them does not stop them
    assert crowd.positions()[0][0] != pytest.approx(x)


@pytest.mark.parametrize("robot_side", [+1, -1])
def test_people_step_round_to_the_side_the_robot_is_not_on(robot_side: int) -> None:
    # Head on, both by the same wall: the person must cross to the other wall, not stay put.
    tmap = hallway_map(length=30.0, width=2.0)
    crowd = Crowd(tmap, 1, np.random.default_rng(0), build_geometry(tmap))
    walker = crowd._walkers[0]
    walker.lane_m = robot_side * walker.half_width_m
    x, y, _ = crowd.positions()[0]
    forward = 1.0 if walker.end == "B" else -1.0
    robot = (x + 0.5 * forward, y + 0.02)
    for _ in range(20):  # 2 s: waits 1.5 s, then steps round
        crowd.step(0.1, robot)
    assert walker.lane_m == pytest.approx(-robot_side * walker.half_width_m)
    for _ in range(10):
        crowd.step(0.1, robot)
    px, _, _ = crowd.positions()[0]
    assert (px - x) * forward > 0.5  # and walks on past the robot


def test_crowd_is_a_function_of_the_seed() -> None:
    tmap = store.load("carleton").require_valid()
    geometry = World(tmap).geometry

    def walk(seed: int) -> np.ndarray:
        crowd = Crowd(tmap, 5, np.random.default_rng(seed), geometry)
        for _ in range(50):
            crowd.step(0.2, (0.0, 0.0))
        return crowd.positions()

    assert np.array_equal(walk(1), walk(1))
    assert not np.array_equal(walk(1), walk(2))


def test_fading_is_fixed_in_space_with_the_stated_spread() -> None:
    tmap = hallway_map(length=40.0, width=3.0, beacon_at_end=True)
    world = World(tmap, fading_rng=np.random.default_rng(7))
    calm = World(tmap)
    losses = []
    for x in np.arange(1.0, 39.0, 0.37):
        link = world.links(float(x), 0.0)["B"]
        assert link.extra_loss_db == world.links(float(x), 0.0)["B"].extra_loss_db  # same spot, same fade
        assert link.distance_m == pytest.approx(calm.links(float(x), 0.0)["B"].distance_m)
        losses.append(link.extra_loss_db)
    assert calm.links(5.0, 0.0)["B"].extra_loss_db == 0.0
    assert 2.0 < float(np.std(losses)) < 4.0
    # Neighbouring spots 5 cm apart differ little; spots metres apart are unrelated.
    near = [world.links(10.0, 0.0)["B"].extra_loss_db, world.links(10.06, 0.0)["B"].extra_loss_db]
    assert abs(near[0] - near[1]) < 1.5
