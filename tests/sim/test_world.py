"""The simulated world: rays, contacts, beacons, docks and their IR, and the walking crowd."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable

import numpy as np
import pytest
import shapely
from shapely.geometry import Point

from mailbot.messages import ChargingState, DriveCommand, OiMode
from mailbot.sim import crowd as crowd_model
from mailbot.sim import dock as dock_ir
from mailbot.sim.crowd import Crowd, Kind
from mailbot.sim.robot import TruePose
from mailbot.sim.world import Disc, World
from mapping import store
from mapping.geometry import build_geometry
from mapping.model import Exit, Hallway, Junction, Side, TunnelMap, hallway_key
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


# ---------------------------------------------------------------------- the crowd

ROBOT_RADIUS_M = 0.17
CONTACT_M = ROBOT_RADIUS_M + crowd_model.PERSON_RADIUS_M  # centre to centre, touching
#: The brief's bound on a person's step: walking speed (at most 1.5 m/s) plus sideways speed.
STEP_BOUND_MPS = 1.5 + 0.6
FAR = (1e6, 1e6)  # a robot nobody meets


def cross_map(arm: float = 15.0, width: float = 2.0) -> TunnelMap:
    """C at (0, 0), with four arms ``arm`` long to junctions N, E, S and W (dead ends)."""
    centre = Junction("C", position=(0.0, 0.0))
    junctions: dict[str, Junction] = {}
    hallways: dict[frozenset[str], Hallway] = {}
    for side, (dx, dy) in ((Side.N, (0, 1)), (Side.E, (1, 0)), (Side.S, (0, -1)), (Side.W, (-1, 0))):
        centre = centre.with_exit(side, Exit(None, side.value))
        junctions[side.value] = Junction(side.value, position=(dx * arm, dy * arm)).with_exit(
            side.opposite, Exit(None, "C")
        )
        hallways[hallway_key("C", side.value)] = Hallway("C", side.value, arm, width)
    junctions["C"] = centre
    return TunnelMap(junctions=junctions, hallways=hallways)


def narrowing_map() -> TunnelMap:
    """A (0, 0) ─4 m wide─ C (15, 0) ─1 m wide─ B (30, 0): a wide hallway going on as a narrow one."""
    a = Junction("A", position=(0.0, 0.0)).with_exit(Side.E, Exit(None, "C"))
    c = (
        Junction("C", position=(15.0, 0.0))
        .with_exit(Side.W, Exit(None, "A"))
        .with_exit(Side.E, Exit(None, "B"))
    )
    b = Junction("B", position=(30.0, 0.0)).with_exit(Side.W, Exit(None, "C"))
    return TunnelMap(
        junctions={"A": a, "C": c, "B": b},
        hallways={
            hallway_key("A", "C"): Hallway("A", "C", 15.0, 4.0),
            hallway_key("C", "B"): Hallway("C", "B", 15.0, 1.0),
        },
    )


def crowd_in(tmap: TunnelMap, count: int = 0, seed: int = 0, mix: str = "calm") -> Crowd:
    return Crowd(tmap, count, np.random.default_rng(seed), build_geometry(tmap), mix=mix)


Robot = tuple[float, float] | Callable[[float], tuple[float, float]]


def walk(crowd: Crowd, seconds: float, robot: Robot, dt: float = 0.015) -> tuple[np.ndarray, np.ndarray]:
    """Every person's x, y after each step, (steps + 1, n, 2), and the robot's, (steps + 1, 2),
    as ``SimRobot`` steps them: the robot moves, then the crowd around where it is."""
    where = robot if callable(robot) else (lambda _t: robot)
    frames, robots = [crowd.positions()[:, :2]], [where(0.0)]
    for i in range(1, round(seconds / dt) + 1):
        at = where(i * dt)
        crowd.step(dt, [at])
        frames.append(crowd.positions()[:, :2])
        robots.append(at)
    return np.array(frames), np.array(robots)


def distances(frames: np.ndarray, robots: np.ndarray) -> np.ndarray:
    """(steps + 1, n): each person's centre to the robot's."""
    return np.hypot(frames[..., 0] - robots[:, None, 0], frames[..., 1] - robots[:, None, 1])


def assert_never_walked_into(frames: np.ndarray, robots: np.ndarray) -> None:
    """No step brought a person's disc within the personal gap of the robot's and nearer than it
    was (the robot's position after its move); so nobody who started clear ever comes within it."""
    before = np.hypot(frames[:-1, :, 0] - robots[1:, None, 0], frames[:-1, :, 1] - robots[1:, None, 1])
    after = distances(frames, robots)[1:]
    safe = CONTACT_M + crowd_model.PERSONAL_GAP_M
    assert np.all(after >= np.minimum(before, safe) - 1e-9)
    clear = distances(frames, robots)[0] >= safe
    assert np.all(after[:, clear] >= safe - 1e-9)


def test_the_crowd_walks_the_hallways_at_walking_speed() -> None:
    tmap = store.load("carleton").require_valid()
    world = World(tmap)
    crowd = Crowd(tmap, 12, np.random.default_rng(4), world.geometry)
    before = crowd.positions()
    for _ in range(100):
        crowd.step(0.1, [FAR])
    after = crowd.positions()
    speeds = np.hypot(*(after[:, :2] - before[:, :2]).T) / 10.0
    # Straight-line displacement over 10 s: at most the walking speed, less where they turned.
    assert np.all(speeds <= 1.5 + 1e-6) and np.median(speeds) > 0.5
    for x, y, r in after:
        assert r == pytest.approx(0.25)
        assert world.contains(x, y)


@pytest.mark.parametrize("mix", ["calm", "busy"])
def test_crowd_is_a_function_of_the_seed(mix: str) -> None:
    tmap = store.load("carleton").require_valid()
    geometry = World(tmap).geometry

    def positions(seed: int) -> np.ndarray:
        crowd = Crowd(tmap, 20, np.random.default_rng(seed), geometry, mix=mix)
        for _ in range(300):
            crowd.step(0.1, [(23.0, 262.0)])  # beside UC, where people meet it
        return crowd.positions()

    assert np.array_equal(positions(1), positions(1))
    assert not np.array_equal(positions(1), positions(2))


@pytest.mark.parametrize("mix", ["calm", "busy"])
@pytest.mark.parametrize("count", [0, 1, 2, 3, 7, 40])
def test_the_crowd_has_as_many_people_as_asked(mix: str, count: int) -> None:
    tmap = store.load("carleton").require_valid()
    crowd = Crowd(tmap, count, np.random.default_rng(count), World(tmap).geometry, mix=mix)
    assert crowd.positions().shape == (count, 3)
    crowd.step(0.015, [FAR])
    assert crowd.positions().shape == (count, 3)


def test_calm_is_mostly_polite_and_busy_has_every_kind() -> None:
    tmap = store.load("carleton").require_valid()
    geometry = World(tmap).geometry
    calm = Counter(p.kind for p in Crowd(tmap, 200, np.random.default_rng(0), geometry)._people)
    busy = Counter(p.kind for p in Crowd(tmap, 200, np.random.default_rng(0), geometry, mix="busy")._people)
    assert calm[Kind.POLITE] > 150 and calm[Kind.STANDER] == 0
    assert set(busy) == set(Kind)
    assert all(busy[k] > calm[k] for k in Kind if k is not Kind.POLITE)


def test_an_unknown_mix_is_refused() -> None:
    tmap = hallway_map()
    with pytest.raises(ValueError, match="mix"):
        Crowd(tmap, 3, np.random.default_rng(0), build_geometry(tmap), mix="rowdy")


def _driving_through_the_cross(t: float) -> tuple[float, float]:
    return (-14.0 + 0.4 * t, -1.0 + 0.32)  # W arm to E arm in its lane, 0.32 m off the right wall


@pytest.mark.parametrize(
    ("tmap", "robot"),
    [
        (cross_map(), (-5.0, -1.0 + 0.32)),  # standing in the W arm's lane
        (cross_map(), _driving_through_the_cross),
        (store.load("carleton").require_valid(), (23.0, 262.0)),  # standing beside UC
    ],
    ids=["standing", "driving", "carleton"],
)
@pytest.mark.parametrize("mix", ["calm", "busy"])
def test_nobody_jumps(tmap: TunnelMap, robot: Robot, mix: str) -> None:
    crowd = crowd_in(tmap, 30, seed=3, mix=mix)
    ways = [(p.start, p.end) for p in crowd._people]
    dt = 0.015
    frames, robots = walk(crowd, 60.0, robot, dt)
    steps = np.hypot(*np.diff(frames, axis=0).transpose(2, 0, 1))
    assert steps.max() <= STEP_BOUND_MPS * dt + 1e-9
    # The run crossed junctions and met the robot: the moves the bound is about happened.
    assert sum(way != (p.start, p.end) for way, p in zip(ways, crowd._people, strict=True)) >= 5
    if tmap.junctions.get("C"):
        assert distances(frames, robots).min() < CONTACT_M + 0.5


@pytest.mark.parametrize(
    ("tmap", "robot"),
    [
        (hallway_map(20.0, 1.0), (10.0, -0.5 + 0.32)),  # in its lane in a hallway too narrow to pass
        (hallway_map(20.0, 2.0), (10.0, -1.0 + 0.32)),
        (hallway_map(20.0, 3.0), (10.0, 0.0)),  # in the middle of a wide one
        (cross_map(), (0.0, 0.0)),  # in the middle of a junction
    ],
    ids=["1m", "2m", "3m-middle", "junction"],
)
@pytest.mark.parametrize("mix", ["calm", "busy"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_nobody_walks_into_a_standing_robot(
    tmap: TunnelMap, robot: tuple[float, float], mix: str, seed: int
) -> None:
    crowd = crowd_in(tmap, 12, seed, mix)
    frames, robots = walk(crowd, 40.0, robot)
    assert_never_walked_into(frames, robots)
    assert distances(frames, robots).min() < CONTACT_M + 0.5  # and people did come up to it


@pytest.mark.parametrize("kind", [Kind.POLITE, Kind.STUBBORN, Kind.OVERTAKER, Kind.CROSSER, Kind.STANDER])
def test_no_kind_walks_into_a_standing_robot(kind: Kind) -> None:
    """Each kind alone, coming at the robot from both ends of 1 m and 3 m hallways, in every lane."""
    for width in (1.0, 3.0):
        tmap = hallway_map(20.0, width)
        robot = (10.0, -width / 2 + 0.32)
        crowd = crowd_in(tmap)
        half = width / 2 - 0.3
        for lane in np.linspace(-half, half, 5):
            crowd._add(kind, "A", "B", 6.0 + lane, float(lane))
            crowd._add(kind, "B", "A", 6.0 - lane, float(lane))
        for p in crowd._people:
            p.dwell_s = 5.0 if kind is Kind.STANDER else 0.0  # standers stand, then walk into it
        frames, robots = walk(crowd, 40.0, robot)
        assert_never_walked_into(frames, robots)


def test_overtakers_pass_a_slow_robot_where_the_hallway_has_room() -> None:
    crowd = crowd_in(hallway_map(60.0, 3.0))
    crowd._add(Kind.OVERTAKER, "A", "B", 4.0, 1.18)  # in the robot's lane, behind it

    def robot(t: float) -> tuple[float, float]:
        return (10.0 + 0.2 * t, -1.5 + 0.32)

    frames, robots = walk(crowd, 15.0, robot)
    gap = distances(frames, robots)[:, 0] - CONTACT_M
    assert_never_walked_into(frames, robots)
    assert frames[-1, 0, 0] > robots[-1, 0] + 2.0  # by it, and on
    alongside = np.abs(frames[:, 0, 0] - robots[:, 0]) < 0.2
    assert alongside.any() and gap[alongside].min() >= crowd_model.PASS_CLEARANCE_M - 0.02


def test_overtakers_follow_a_slow_robot_where_the_hallway_has_no_room() -> None:
    crowd = crowd_in(hallway_map(60.0, 1.0))
    crowd._add(Kind.OVERTAKER, "A", "B", 4.0, 0.18)

    def robot(t: float) -> tuple[float, float]:
        return (10.0 + 0.2 * t, -0.5 + 0.32)

    frames, robots = walk(crowd, 40.0, robot)
    gap = distances(frames, robots)[:, 0] - CONTACT_M
    assert_never_walked_into(frames, robots)
    assert np.all(frames[:, 0, 0] < robots[:, 0])  # never by it
    # Caught up within seconds, then followed it at about half a metre, to the end.
    caught = round(10.0 / 0.015)
    assert np.all((gap[caught:] > 0.4) & (gap[caught:] < 0.7))


@pytest.mark.parametrize(("kind", "start", "end"), [(Kind.POLITE, "A", "B"), (Kind.STUBBORN, "B", "A")])
def test_in_a_narrow_hallway_people_facing_a_standing_robot_turn_back(
    kind: Kind, start: str, end: str
) -> None:
    """Nobody can pass a robot in a 1 m hallway; they wait, without flipping lanes, then give up."""
    tmap = hallway_map(60.0, 1.0)
    robot = (30.0, -0.5 + 0.32)
    crowd = crowd_in(tmap)
    crowd._add(kind, start, end, 24.0, 0.1)
    patience = crowd_model.MANNERS[kind].patience_s
    frames, robots = walk(crowd, patience[1] + 20.0, robot)
    assert_never_walked_into(frames, robots)
    distance = distances(frames, robots)[:, 0]
    moved = np.hypot(*np.diff(frames[:, 0], axis=0).T)
    waiting = (moved == 0.0) & (distance[1:] < 1.5)
    waited_s = waiting.sum() * 0.015
    assert patience[0] - 0.1 <= waited_s <= patience[1] + 0.1
    assert np.ptp(frames[1:][waiting][:, 0, 1]) == 0.0  # stood in one place: no flipping lanes
    assert distance[-1] > 10.0  # and walked away the way they came


@pytest.mark.parametrize("robot_side", [+1, -1])
def test_polite_walkers_step_round_a_standing_robot_where_there_is_room(robot_side: int) -> None:
    # Head on, both by the same wall: the person must cross to the other side, not wait.
    robot = (15.0, robot_side * (1.0 - 0.32))
    crowd = crowd_in(hallway_map(30.0, 2.0))
    crowd._add(Kind.POLITE, "A", "B", 9.0, -robot[1])  # lanes are to the right: y = −lane here
    frames, robots = walk(crowd, 12.0, robot)
    assert_never_walked_into(frames, robots)
    assert frames[-1, 0, 0] > 17.0
    gap = distances(frames, robots)[:, 0] - CONTACT_M
    alongside = np.abs(frames[:, 0, 0] - robot[0]) < 0.2
    assert gap[alongside].min() >= crowd_model.PASS_CLEARANCE_M - 0.02


def test_stubborn_people_hold_their_lane_until_the_robot_leaves_it() -> None:
    crowd = crowd_in(hallway_map(30.0, 2.0))
    crowd._add(Kind.STUBBORN, "A", "B", 9.0, -0.68)

    def robot(t: float) -> tuple[float, float]:  # stands by the left wall, then crosses over
        return (15.0, max(0.68 - 0.3 * max(t - 15.0, 0.0), -0.68))

    frames, robots = walk(crowd, 30.0, robot)
    assert_never_walked_into(frames, robots)
    at_15 = round(15.0 / 0.015)
    assert np.all(frames[:at_15, 0, 1] == 0.68)  # in their lane all along
    assert 14.0 < frames[at_15, 0, 0] < 15.0  # waiting short of the robot
    assert frames[-1, 0, 0] > 20.0  # on their way once it had left their lane


def test_standing_groups_stand_for_their_dwell_then_walk() -> None:
    crowd = crowd_in(hallway_map(60.0, 3.0), 30, seed=0, mix="busy")
    standers = [i for i, p in enumerate(crowd._people) if p.kind is Kind.STANDER]
    groups: dict[float, list[int]] = {}
    for i in standers:
        groups.setdefault(crowd._people[i].dwell_s, []).append(i)
    assert len(groups) >= 2
    xy = crowd.positions()[:, :2]
    for dwell, members in groups.items():
        assert 20.0 <= dwell <= 90.0 and 2 <= len(members) <= 3
        apart = [math.dist(xy[i], xy[j]) for i in members for j in members if i < j]
        assert min(apart) == pytest.approx(0.6, abs=1e-6)
    dt = 0.1
    frames, _ = walk(crowd, max(groups) + 3.0, FAR, dt)
    for dwell, members in groups.items():
        until = int((dwell - dt) / dt)
        assert np.all(frames[:until, members] == frames[0, members])  # stood, exactly
        assert np.all(np.hypot(*(frames[until + 20, members] - frames[0, members]).T) > 1.0)  # walked on


@pytest.mark.parametrize("width", [3.0, 1.0])
def test_a_stander_in_the_robots_way_steps_aside_only_where_there_is_room(width: float) -> None:
    crowd = crowd_in(hallway_map(30.0, width))
    person = crowd._add(Kind.STANDER, "A", "B", 10.0, 0.0)
    person.dwell_s = 60.0

    def robot(t: float) -> tuple[float, float]:  # drives up to 0.3 m short of them and stops
        return (min(5.0 + 0.3 * t, 10.0 - CONTACT_M - 0.3), 0.0)

    frames, robots = walk(crowd, 30.0, robot)
    assert_never_walked_into(frames, robots)
    assert np.all(frames[:, 0, 0] == 10.0)  # aside, not away
    if width == 3.0:
        assert abs(frames[-1, 0, 1]) >= CONTACT_M + crowd_model.PASS_CLEARANCE_M
    else:
        assert np.all(frames[:, 0] == frames[0, 0])  # no room: they keep standing


def test_crossers_go_straight_across_junctions() -> None:
    crowd = crowd_in(cross_map())
    arms = {"N": (0, 1), "E": (1, 0), "S": (0, -1), "W": (-1, 0)}
    for arm in arms:
        for lane in (-0.5, 0.0, 0.5):
            crowd._add(Kind.CROSSER, arm, "C", 10.0, lane)  # 5 m from the junction's centre
    frames, _ = walk(crowd, 10.0, FAR, 0.05)
    starts = [arm for arm in arms for _ in range(3)]
    for (x, y), arm in zip(frames[-1], starts, strict=True):
        ox, oy = arms[Side(arm).opposite.value]
        assert x * ox + y * oy > 3.0 and abs(x * oy - y * ox) < 1.0  # out along the opposite arm
    busy = crowd_in(store.load("carleton").require_valid(), 100, mix="busy")
    crossers = [p for p in busy._people if p.kind is Kind.CROSSER]
    assert crossers and all((p.start, p.end) in busy._straight for p in crossers)  # walking into one


@pytest.mark.parametrize("mix", ["calm", "busy"])
def test_people_stay_inside_their_hallways(mix: str) -> None:
    for tmap, robot, count, dt in (
        (store.load("carleton").require_valid(), (23.0, 262.0), 60, 0.05),
        (cross_map(width=3.0), (0.5, -0.5), 20, 0.015),  # stepping round a robot in a junction
        (cross_map(width=1.0), _driving_through_the_cross, 20, 0.015),
        (narrowing_map(), FAR, 20, 0.015),  # from lanes of the wide one into the narrow one
    ):
        crowd = crowd_in(tmap, count, seed=5, mix=mix)
        frames, _ = walk(crowd, 60.0, robot, dt)
        # A disc inside the free space: its centre inside the space shrunk by the radius.
        inner = build_geometry(tmap).free_space.buffer(-crowd_model.PERSON_RADIUS_M)
        assert shapely.contains_xy(inner, frames[..., 0].ravel(), frames[..., 1].ravel()).all()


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
