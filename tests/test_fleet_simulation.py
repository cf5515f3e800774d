"""mailbot/fleet_simulation.py: robots with their own stacks in one world, ticked in lockstep."""

from __future__ import annotations

import math
from functools import cache

import pytest

from mailbot.config import Config
from mailbot.fleet_simulation import FleetSimulation
from mailbot.messages import OiMode
from mailbot.simulation import simulate
from mailbot.stack import tree_context
from mapping import store
from mapping.geometry import Placement, build_geometry, dock_start
from mapping.model import Junction, Side, TunnelMap
from mapping.planner import Route, plan
from trees.keys import OutcomeReason


@cache
def carleton() -> TunnelMap:
    return store.load("carleton").require_valid()


def fleet_for(
    *pairs: tuple[str, str], seed: int = 3, pedestrians: int = 0
) -> tuple[FleetSimulation, list[Route]]:
    tmap = carleton()
    routes = [plan(tmap, a, b) for a, b in pairs]
    ctx = tree_context(tmap, Config(), build_geometry(tmap))
    fleet = FleetSimulation(
        tmap, [ctx.start_placement(r.path) for r in routes], seed=seed, pedestrians=pedestrians
    )
    return fleet, routes


@pytest.mark.slow
def test_a_fleet_of_one_drives_exactly_as_simulate_does() -> None:
    alone = simulate(carleton(), "Steacie", "Richcraft", seed=3)
    fleet, routes = fleet_for(("Steacie", "Richcraft"))
    fleet.start(0, routes[0])
    assert fleet.run_until_idle(600.0)
    member = fleet.members[0]
    assert [o.reason for o in member.outcomes] == [OutcomeReason.DELIVERED]
    assert round(fleet.clock.now(), 2) == alone.sim_time_s
    assert tuple(member.runner.junctions) == alone.junctions
    assert member.robot.collisions == alone.collisions == 0


@pytest.mark.slow
def test_two_robots_meeting_in_a_hallway_pass_each_other_and_both_deliver() -> None:
    """Steacie → Richcraft and back at once: the two meet head on in the hallway between, each
    in its own lane on its right, and pass without touching."""
    fleet, routes = fleet_for(("Steacie", "Richcraft"), ("Richcraft", "Steacie"))
    for i, route in enumerate(routes):
        fleet.start(i, route)
    assert fleet.run_until_idle(600.0)
    for member in fleet.members:
        assert [o.reason for o in member.outcomes] == [OutcomeReason.DELIVERED]
        assert member.robot.collisions == 0
    assert fleet.world.robot_contacts == 0
    assert 0.5 < fleet.world.min_robot_clearance_m < 2.0  # they did pass each other, lanes apart


@pytest.mark.slow
def test_a_robot_delivering_to_a_station_whose_dock_another_robot_holds_stops_short_of_it() -> None:
    """Robot 1 on Canal's dock, robot 2 Nicol → Canal. Told to dock there, robot 2 failed, 'could
    not dock', after three attempts against robot 1 (the fleet's case before startCharging). Told
    not to, as a delivery order's stop is, it arrives at the station and touches nobody. (It comes
    within 0.07 m: robot 1 stands in the square, in its way, and it stops for it and says excuse
    me before it counts as arrived.)"""
    tmap = carleton()
    ctx = tree_context(tmap, Config(), build_geometry(tmap))
    on_dock = dock_start(tmap, ctx.geometry, "Canal")
    route = plan(tmap, "Nicol", "Canal")
    assert on_dock is not None
    fleet = FleetSimulation(tmap, [on_dock, ctx.start_placement(route.path)], seed=3)
    fleet.start(1, route, dock_at_end=False)
    assert fleet.run_until_idle(300.0)
    assert [o.reason for o in fleet.members[1].outcomes] == [OutcomeReason.DELIVERED]
    assert fleet.world.robot_contacts == 0
    assert fleet.members[1].robot.collisions == 0
    assert fleet.world.min_robot_clearance_m > 0.0
    assert fleet.members[0].robot.truth == on_dock  # not pushed off its dock


def _ticked(fleet: FleetSimulation, ticks: int) -> list[Placement]:
    for _ in range(ticks):
        fleet.tick()
    return [m.robot.truth for m in fleet.members]


def narrow_loop() -> TunnelMap:
    """Stations A (0, 0) and C (10, 10) on a loop of 1 m hallways, too narrow to pass in: A–B–C
    (20 m) the short way, A–D–C (22 m) the long one."""
    tmap = TunnelMap()
    for jid, position in (("A", (0.0, 0.0)), ("B", (10.0, 0.0)), ("C", (10.0, 10.0)), ("D", (0.0, 12.0))):
        tmap.add_junction(Junction(jid, position=position, station=jid in "AC"))
    tmap.link("A", Side.E, "B", length_m=10.0, width_m=1.0)
    tmap.link("B", Side.N, "C", length_m=10.0, width_m=1.0)
    tmap.link("C", Side.W, "D", length_m=math.hypot(10.0, 2.0), width_m=1.0)
    tmap.link("D", Side.S, "A", length_m=12.0, width_m=1.0)
    return tmap


@pytest.mark.slow
def test_two_robots_head_on_in_a_narrow_hallway_one_gives_way_and_both_deliver() -> None:
    """A → C and C → A at once, both the short way: they meet inside B's square, each stopped by
    the other. mb-1 (give-way rank 0) turns back and goes round by D; mb-2 (rank 1), its way clear
    before its longer wait is over, drives on. Before the ranks (and while a robot inside a
    junction could not go round) the two stood face to face until their time ran out."""
    tmap = narrow_loop()
    routes = [plan(tmap, "A", "C"), plan(tmap, "C", "A")]
    assert [r.path for r in routes] == [("A", "B", "C"), ("C", "B", "A")]
    ctx = tree_context(tmap, Config(), build_geometry(tmap))
    fleet = FleetSimulation(tmap, [ctx.start_placement(r.path) for r in routes], seed=0)
    for i, route in enumerate(routes):
        fleet.start(i, route)
    went_round = None
    while fleet.clock.now() < 240.0 and any(m.busy for m in fleet.members):
        fleet.tick()
        mb1, mb2 = fleet.members
        if went_round is None and mb1.runner.route is not None and mb1.runner.route.path != routes[0].path:
            went_round = (mb1.runner.route.path, mb2.runner.route)
    assert not any(m.busy for m in fleet.members)
    for member in fleet.members:
        assert [o.reason for o in member.outcomes] == [OutcomeReason.DELIVERED]
        assert member.robot.collisions == 0
    assert fleet.world.robot_contacts == 0
    assert went_round is not None
    around, mb2_route = went_round
    assert around == ("B", "A", "D", "C")  # mb-1 back out of B, round by D
    assert mb2_route == routes[1]  # mb-2 kept its way through B


def test_a_fleet_is_a_function_of_its_seed() -> None:
    def after(seed: int) -> list[Placement]:
        fleet, routes = fleet_for(("Steacie", "Richcraft"), ("UC", "Canal"), seed=seed, pedestrians=8)
        for i, route in enumerate(routes):
            fleet.start(i, route)
        return _ticked(fleet, 400)

    assert after(1) == after(1)
    assert after(1) != after(2)


def test_a_robot_without_a_run_stands_still_in_passive_while_another_drives() -> None:
    fleet, routes = fleet_for(("Steacie", "Richcraft"), ("UC", "Canal"))
    fleet.start(1, routes[1])
    parked = fleet.members[0].robot.truth
    _ticked(fleet, 400)
    idle, driving = fleet.members
    assert idle.robot.truth == parked
    assert idle.robot.mode is OiMode.PASSIVE
    assert not idle.busy and driving.busy
    assert driving.robot.truth != fleet.members[1].stack.ctx.start_placement(routes[1].path)


def test_each_robot_keeps_its_own_blackboard() -> None:
    fleet, routes = fleet_for(("Steacie", "Richcraft"), ("UC", "Canal"))
    for i, route in enumerate(routes):
        fleet.start(i, route)
    _ticked(fleet, 200)
    assert [m.runner.route for m in fleet.members] == routes
    assert [m.runner.namespace for m in fleet.members] == ["/mb-1", "/mb-2"]
