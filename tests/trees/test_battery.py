"""The battery, tick by tick: the charge held against the route, the divert to the nearest dock, the
charge there and the way on; and a whole simulated delivery that stops to charge.

``Battery = Selector[CheckBattery, Charging = Sequence[IsChargeStop?, Charge]]``, in the root
between the collision recovery and the delivery. The map is ``tests.trees.docks``'s: docks at E
(6 m east of J) and N (10 m north), S a plain station; every hallway 2 m wide.
"""

from __future__ import annotations

import math

import pytest
from py_trees.common import Status

from mailbot.messages import DriveCommand, OiMode
from mailbot.sim.robot import RobotParams
from mailbot.sim.world import World
from mailbot.simulation import simulate
from mapping.geometry import Placement
from mapping.planner import Action, Leg, plan
from mapping.store import load
from tests.trees.conftest import assert_statuses
from tests.trees.docks import CAPACITY_AH, Rig, dock_context, hallway_pose, on_dock
from trees import battery as b
from trees import keys
from trees.context import TreeContext
from trees.manoeuvres import Manoeuvre
from trees.root import create_root
from trees.undock import UNDOCK_SPEED_MPS

ZERO = DriveCommand(0.0, 0.0)
MARGIN_AH = b.MARGIN * CAPACITY_AH  # 0.517 Ah


@pytest.fixture
def ctx() -> TreeContext:
    return dock_context()


def need(remaining_m: float) -> float:
    return remaining_m / 0.4 * (0.15 + 0.4) / 3600 + 0.25 * CAPACITY_AH


def rig_w_to_s(ctx: TreeContext, charge_ah: float, along: float = 3.0) -> Rig:
    """The root on a W → S delivery, on W → J's lane ``along`` from W (so 10 − along + 10 m to go)."""
    rig = Rig(ctx, create_root(ctx), *hallway_pose(ctx, "W", "J", along))
    rig.charge_ah, rig.capacity_ah = charge_ah, CAPACITY_AH
    keys.reset(plan(ctx.map, "W", "S"), 0.35)
    return rig


DRIVING_ON = {
    "Battery": Status.FAILURE,
    "CheckBattery": Status.FAILURE,
    "Charging": Status.FAILURE,
    "Delivery": Status.RUNNING,
    "WallFollow": Status.RUNNING,
}


def test_the_rule_in_numbers() -> None:
    """17 m to go: 17 / 0.4 m/s × 0.55 A = 23.4 As = 0.0065 Ah, plus a quarter of 2.068 Ah."""
    assert b.needed_ah(17.0, CAPACITY_AH) == pytest.approx(0.0065 + 0.517, abs=1e-4)
    assert b.needed_ah(17.0, CAPACITY_AH) == pytest.approx(need(17.0))


def test_remaining_is_the_rest_of_this_hallway_and_the_hallways_after(ctx: TreeContext) -> None:
    rig = rig_w_to_s(ctx, 1.0)
    rig.tick()
    route, pose = keys.get(rig.bb, keys.ROUTE), keys.get(rig.bb, keys.POSE)
    assert b.remaining_m(ctx.map, route, 0, pose) == pytest.approx(7.0 + 10.0)
    assert b.remaining_m(ctx.map, route, 1, pose) == pytest.approx(math.dist((pose.x, pose.y), (0, -10)))


def test_enough_charge_no_divert(ctx: TreeContext) -> None:
    rig = rig_w_to_s(ctx, need(17.0) + 0.01)
    route = keys.get(rig.bb, keys.ROUTE)
    for _ in range(3):
        cmd = rig.tick()
        assert rig.tree.status is Status.RUNNING
        assert_statuses(rig.tree, **DRIVING_ON)
        assert cmd.linear_mps > 0
    assert keys.get(rig.bb, keys.ROUTE) is route
    assert keys.get(rig.bb, keys.BATTERY_STOP) is None
    assert keys.get(rig.bb, keys.CHARGE_CHECKED) == pytest.approx(100.0)  # checked at dispatch


def test_low_charge_diverts_to_the_nearest_dock(ctx: TreeContext) -> None:
    """E is 7 + 6 m away by J, N 7 + 10 m: the route becomes W → J → E, straight on at J (leg 0
    still the junction ahead, the hallway still W → J), and the delivery drives it on."""
    rig = rig_w_to_s(ctx, need(17.0) - 0.01)
    cmd = rig.tick()
    assert rig.tree.status is Status.RUNNING
    assert_statuses(rig.tree, **DRIVING_ON)
    assert cmd.linear_mps > 0
    route = keys.get(rig.bb, keys.ROUTE)
    assert keys.get(rig.bb, keys.BATTERY_STOP) == "E"
    assert keys.get(rig.bb, keys.DESTINATION) == "S"  # the mail's destination, kept
    assert (route.origin, route.destination, route.path) == ("W", "E", ("W", "J", "E"))
    assert [(s.junction, s.action) for s in route.steps] == [("J", Action.STRAIGHT), ("E", Action.ARRIVE)]
    assert keys.get(rig.bb, keys.LEG) == 0 and keys.get(rig.bb, keys.MANOEUVRE) is None
    assert route.leg(0) == Leg("W", "J", "E", Action.STRAIGHT)
    # No further check once diverted, whatever the charge says.
    rig.now += b.CHECK_PERIOD_S
    rig.charge_ah = 0.0
    rig.tick()
    assert keys.get(rig.bb, keys.ROUTE) is route


def test_nearest_dock_behind_means_a_u_turn_at_the_junction_ahead(ctx: TreeContext) -> None:
    """On J → S (the last leg) with S ahead and no dock there: u-turn at S, then right at J to E."""
    rig = rig_w_to_s(ctx, 0.1)
    x, y, heading = hallway_pose(ctx, "J", "S", 4.0)
    rig.x, rig.y, rig.heading = x, y, heading
    keys.put(rig.bb, keys.LEG, 1)
    rig.tick()
    route = keys.get(rig.bb, keys.ROUTE)
    assert route.path == ("J", "S", "J", "E")
    assert [(s.junction, s.action) for s in route.steps] == [
        ("S", Action.U_TURN),
        ("J", Action.RIGHT),
        ("E", Action.ARRIVE),
    ]
    assert route.leg(0) == Leg("J", "S", "J", Action.U_TURN)
    assert route.leg(1) == Leg("S", "J", "E", Action.RIGHT)
    assert keys.get(rig.bb, keys.BATTERY_STOP) == "E"


def test_no_divert_when_the_destination_is_the_nearest_dock(ctx: TreeContext) -> None:
    rig = Rig(
        ctx, create_root(ctx), *hallway_pose(ctx, "W", "J", 3.0), charge_ah=0.1, capacity_ah=CAPACITY_AH
    )
    route = plan(ctx.map, "W", "E")
    keys.reset(route, 0.35)
    rig.tick()
    assert keys.get(rig.bb, keys.ROUTE) is route  # it docks, and so charges, there
    assert keys.get(rig.bb, keys.BATTERY_STOP) is None


def test_checks_every_ten_seconds(ctx: TreeContext) -> None:
    rig = rig_w_to_s(ctx, 1.0)
    rig.tick()  # dispatch: checked, enough
    assert keys.get(rig.bb, keys.CHARGE_CHECKED) == pytest.approx(100.0)
    rig.charge_ah = 0.3  # drained (say): not seen until the next check is due
    while rig.now < 100.0 + b.CHECK_PERIOD_S - 1e-6:
        rig.tick()
        assert keys.get(rig.bb, keys.BATTERY_STOP) is None
        assert_statuses(rig.tree, **DRIVING_ON)
    rig.tick()
    assert keys.get(rig.bb, keys.CHARGE_CHECKED) == pytest.approx(100.0 + b.CHECK_PERIOD_S, abs=0.02)
    assert keys.get(rig.bb, keys.BATTERY_STOP) == "E"


def test_a_check_waits_for_the_manoeuvre_under_way(ctx: TreeContext) -> None:
    rig = rig_w_to_s(ctx, 0.1)
    manoeuvre = Manoeuvre("J", Action.RIGHT, ((-0.68, -0.68), (-0.68, -1.6)), -math.pi / 2)
    keys.put(rig.bb, keys.MANOEUVRE, manoeuvre)
    route = keys.get(rig.bb, keys.ROUTE)
    rig.tick()
    assert keys.get(rig.bb, keys.ROUTE) is route and keys.get(rig.bb, keys.CHARGE_CHECKED) is None
    assert_statuses(rig.tree, CheckBattery=Status.FAILURE, Delivery=Status.RUNNING)
    keys.put(rig.bb, keys.MANOEUVRE, None)
    rig.tick()
    assert keys.get(rig.bb, keys.BATTERY_STOP) == "E"


def test_no_battery_data_no_check(ctx: TreeContext) -> None:
    rig = rig_w_to_s(ctx, 0.0)
    rig.capacity_ah = 0.0
    rig.tick()
    assert keys.get(rig.bb, keys.CHARGE_CHECKED) is None and keys.get(rig.bb, keys.BATTERY_STOP) is None


def test_charges_on_the_stop_in_passive_then_routes_on_and_undocks(ctx: TreeContext) -> None:
    """Docked at E on the way to S: Passive and still until 90 %, then E → S and the undock."""
    rig = Rig(ctx, create_root(ctx), *on_dock(ctx, "E"), charge_ah=0.4, capacity_ah=CAPACITY_AH)
    keys.reset(plan(ctx.map, "W", "E"), 0.35)
    for key, value in ((keys.BATTERY_STOP, "E"), (keys.DESTINATION, "S"), (keys.MODE, OiMode.PASSIVE)):
        keys.put(rig.bb, key, value)
    keys.put(rig.bb, keys.CHARGE_CHECKED, rig.now)
    x, y = rig.x, rig.y
    charging = {
        "Battery": Status.RUNNING,
        "Charging": Status.RUNNING,
        "IsChargeStop?": Status.SUCCESS,
        "Charge": Status.RUNNING,
        "Delivery": Status.INVALID,
    }
    for charge in (0.4, 1.0, 1.8, b.CHARGED_FRACTION * CAPACITY_AH - 0.001):
        rig.charge_ah = charge
        cmd = rig.tick()
        assert_statuses(rig.tree, **charging)
        assert cmd == ZERO
        assert keys.get(rig.bb, keys.MODE) is OiMode.PASSIVE  # the Create charges only in Passive
        assert (rig.x, rig.y) == (x, y)
    rig.charge_ah = b.CHARGED_FRACTION * CAPACITY_AH
    cmd = rig.tick()
    assert rig.tree.status is Status.SUCCESS
    assert_statuses(rig.tree, Charge=Status.SUCCESS, Delivery=Status.INVALID)
    assert cmd == ZERO
    route = keys.get(rig.bb, keys.ROUTE)
    assert route == plan(ctx.map, "E", "S")
    assert keys.get(rig.bb, keys.LEG) == 0 and keys.get(rig.bb, keys.MANOEUVRE) is None
    assert keys.get(rig.bb, keys.BATTERY_STOP) is None and keys.get(rig.bb, keys.DESTINATION) is None
    assert keys.get(rig.bb, keys.JUNCTIONS) == [{"junction": "E", "action": "charge", "ok": True}]
    # The delivery undocks: Full, reversing.
    cmd = rig.tick()
    assert_statuses(rig.tree, Battery=Status.FAILURE, Undock=Status.RUNNING, BackOffDock=Status.RUNNING)
    assert keys.get(rig.bb, keys.MODE) is OiMode.FULL
    assert cmd == DriveCommand(-UNDOCK_SPEED_MPS, 0.0)


def test_low_at_dispatch_on_a_dock_charges_there_first(ctx: TreeContext) -> None:
    rig = Rig(ctx, create_root(ctx), *on_dock(ctx, "E"), charge_ah=0.3, capacity_ah=CAPACITY_AH)
    route = plan(ctx.map, "E", "S")
    keys.reset(route, 0.35)
    cmd = rig.tick()
    assert_statuses(rig.tree, CheckBattery=Status.FAILURE, Charge=Status.RUNNING, Delivery=Status.INVALID)
    assert cmd == ZERO and keys.get(rig.bb, keys.MODE) is OiMode.PASSIVE
    assert keys.get(rig.bb, keys.BATTERY_STOP) == "E" and keys.get(rig.bb, keys.DESTINATION) == "S"
    assert keys.get(rig.bb, keys.ROUTE) is route
    assert keys.get(rig.bb, keys.UNDOCK) is None


# ------------------------------------------------------------------------------ whole simulation


@pytest.mark.slow
def test_simulated_delivery_stops_to_charge_first() -> None:
    """Nicol → Frontenac by Mackenzie/Minto (a dock), starting 20 m short of it on 20 % charge: at
    dispatch the charge is short of the 25 % margin, so the robot docks at Mackenzie/Minto, charges
    to 90 % (a 60 A charger, to keep the test short), undocks and delivers."""
    tmap = load("carleton").map
    world = World(tmap)
    ctx = TreeContext(tmap, world.geometry)
    x, y, heading = world.geometry.hallway_pose("Nicol", "Mackenzie/Minto", 90.0, ctx.lane_offset_m)
    summary = simulate(
        tmap,
        "Nicol",
        "Frontenac",
        seed=0,
        start=Placement(x, y, heading),
        charge_fraction=0.2,
        params=RobotParams(charge_current_a=60.0),
    )
    assert summary.outcome == "delivered", summary
    assert summary.reason == "delivered"
    assert summary.collisions == 0
    assert list(summary.junctions) == [
        {"junction": "Mackenzie/Minto", "action": "charge", "ok": True},
        {"junction": "Frontenac", "action": "arrive", "ok": True},
    ]
    assert summary.battery_fraction >= 0.85  # 90 % less the 60 m to Frontenac
    assert summary.docked is False
