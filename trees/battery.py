"""Battery: hold the charge against what the rest of the route needs, and stop at a dock to charge.

The rule. At dispatch and then every ``CHECK_PERIOD_S`` of the clock (``keys.NOW``), the charge
the rest of the route needs is estimated as::

    need_ah = remaining_m / ASSUMED_SPEED_MPS × (IDLE_A + DRIVE_A) / 3600 + MARGIN × capacity_ah

``remaining_m`` being what is left of the current hallway (by the map pose) and the hallways after
it, at an assumed 0.4 m/s drawing 0.15 A idle plus 0.4 A driving, with a margin of 25 % of the
battery's capacity (``frame.base.battery_capacity_ah``). When ``frame.base.battery_charge_ah``
is below ``need_ah`` the robot diverts to the nearest dock: nearest by route from the junction
ahead (the rest of this hallway, then the route from that junction, which may begin with a
u-turn there). The final destination is kept in ``keys.DESTINATION``, the dock in
``keys.BATTERY_STOP``, and the route is replaced by one to the dock whose path begins with the
junction behind the robot (so its leg 0, :meth:`mapping.planner.Route.leg`, goes on from the
same hallway). The delivery then drives it and docks (``trees.docking``); on the contacts this
subtree charges in Passive (``keys.MODE``) until ``CHARGED_FRACTION`` (90 %), routes from the
dock to the final destination, and the delivery undocks (``trees.undock``) in Full and goes
on. On the contacts already (a mission that starts on a dock) the robot charges where it is.

No divert when the nearest dock is the destination itself: the robot docks, and so charges,
there. A check waits while a junction manoeuvre, a docking or an undocking is under way (the
route must not change under a manoeuvre), and none is made once diverted or once the mission is
over. A frame without a capacity (0) carries no battery data and is not checked.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from itertools import pairwise

import py_trees
from py_trees.common import Status

from mailbot.messages import DriveCommand, MapPose, OiMode
from mapping.errors import MapError
from mapping.model import TunnelMap
from mapping.planner import Route, entry_side, plan, replan
from trees import keys
from trees.common import report_junction
from trees.context import TreeContext

CHECK_PERIOD_S = 10.0
ASSUMED_SPEED_MPS = 0.4
IDLE_A = 0.15
DRIVE_A = 0.4
MARGIN = 0.25
CHARGED_FRACTION = 0.9
#: What a charge stop changes of the mission: the route (to the dock and on), its progress, and
#: the destination and charge check kept while the stop has the route.
_MISSION_KEYS = (
    keys.ROUTE,
    keys.LEG,
    keys.MANOEUVRE,
    keys.BATTERY_STOP,
    keys.DESTINATION,
    keys.CHARGE_CHECKED,
)
#: On the contacts, the dock is the nearest one within this distance of the pose.
ON_DOCK_M = 1.0


def hallway_m(tmap: TunnelMap, a: str, b: str) -> float:
    """A hallway's length from the map, else from its junctions' positions."""
    hallway = tmap.hallway(a, b)
    if hallway is not None and hallway.length_m is not None:
        return float(hallway.length_m)
    pa, pb = tmap.junctions[a].position, tmap.junctions[b].position
    return math.dist(pa, pb) if pa is not None and pb is not None else 0.0


def path_m(tmap: TunnelMap, path: Sequence[str]) -> float:
    return sum(hallway_m(tmap, a, b) for a, b in pairwise(path))


def to_junction_ahead(tmap: TunnelMap, pose: MapPose, behind: str, ahead: str) -> float:
    """What is left of the hallway to the junction ahead, by the map pose."""
    if pose.hallway == (behind, ahead):
        return max(pose.length_m - pose.along_m, 0.0)
    position = tmap.junctions[ahead].position
    return math.dist((pose.x, pose.y), position) if position is not None else 0.0


def remaining_m(tmap: TunnelMap, route: Route, leg: int, pose: MapPose) -> float:
    """The rest of the route from the pose: to the junction ahead, then the hallways after it."""
    step = route.leg(leg)
    if step is None:
        return 0.0
    behind, ahead = step.previous, step.junction
    index = route.path.index(ahead, leg)
    return to_junction_ahead(tmap, pose, behind, ahead) + path_m(tmap, route.path[index:])


def needed_ah(remaining: float, capacity_ah: float) -> float:
    """The module's rule: the charge the rest of the route needs, with the margin."""
    return remaining / ASSUMED_SPEED_MPS * (IDLE_A + DRIVE_A) / 3600.0 + MARGIN * capacity_ah


def route_to_nearest_dock(ctx: TreeContext, route: Route, leg: int, pose: MapPose) -> Route | None:
    """The route to the nearest dock from the pose, beginning with the junction behind the robot
    (leg 0 is the junction ahead); None when no dock can be reached."""
    step = route.leg(leg)
    if step is None:
        return None
    behind, ahead = step.previous, step.junction
    tmap = ctx.map
    entered = entry_side(tmap, ahead, behind)
    start = to_junction_ahead(tmap, pose, behind, ahead)
    best: tuple[float, Route] | None = None
    for dock in ctx.docks:
        try:
            onward = replan(tmap, ahead, entered, dock)
        except MapError:
            continue
        cost = start + path_m(tmap, onward.path)
        if best is None or cost < best[0]:
            depart = tmap.junctions[behind].side_towards(ahead)
            length = hallway_m(tmap, behind, ahead) + path_m(tmap, onward.path)
            best = (cost, Route(behind, dock, (behind, *onward.path), onward.steps, length, depart))
    return best[1] if best is not None else None


class CheckBattery(py_trees.behaviour.Behaviour):
    """The module's rule, when a check is due; diverts to the nearest dock when the charge is short.

    Always FAILURE: it only rewrites the mission, and the delivery drives whatever route it leaves.
    """

    def __init__(self, ctx: TreeContext, name: str = "CheckBattery") -> None:
        super().__init__(name)
        self.ctx = ctx
        watched = (keys.MANOEUVRE, keys.DOCKING, keys.UNDOCK, keys.OUTCOME, keys.BATTERY_STOP)
        self.bb = keys.attach(
            self,
            read=(keys.FRAME, keys.POSE, keys.NOW, *watched),
            write=(*_MISSION_KEYS, keys.DOCK_AT_END),
        )

    def update(self) -> Status:
        frame = keys.get(self.bb, keys.FRAME, None)
        pose = keys.get(self.bb, keys.POSE, None)
        route = keys.get(self.bb, keys.ROUTE)
        if (
            frame is None
            or pose is None
            or route is None
            or frame.base.battery_capacity_ah <= 0
            or keys.get(self.bb, keys.OUTCOME) is not None
            or keys.get(self.bb, keys.BATTERY_STOP) is not None
        ):
            return Status.FAILURE
        now = keys.get(self.bb, keys.NOW, 0.0)
        checked = keys.get(self.bb, keys.CHARGE_CHECKED)
        if checked is not None and now - checked < CHECK_PERIOD_S:
            return Status.FAILURE
        if any(keys.get(self.bb, key) is not None for key in (keys.MANOEUVRE, keys.DOCKING, keys.UNDOCK)):
            self.feedback_message = "check waits for the manoeuvre"
            return Status.FAILURE
        keys.put(self.bb, keys.CHARGE_CHECKED, now)
        leg = keys.get(self.bb, keys.LEG)
        base = frame.base
        need = needed_ah(remaining_m(self.ctx.map, route, leg, pose), base.battery_capacity_ah)
        self.feedback_message = f"charge {base.battery_charge_ah:.3f} Ah, need {need:.3f} Ah"
        if base.battery_charge_ah >= need:
            return Status.FAILURE
        if base.home_base:
            here = self._dock_under(pose)
            if here is not None:
                keys.put(self.bb, keys.BATTERY_STOP, here)
                keys.put(self.bb, keys.DESTINATION, route.destination)
                self.feedback_message += f": charging here, at {here}"
            return Status.FAILURE
        detour = route_to_nearest_dock(self.ctx, route, leg, pose)
        if detour is None:
            return Status.FAILURE
        if detour.destination == route.destination:  # the nearest: it docks there, to charge
            keys.put(self.bb, keys.DOCK_AT_END, True)
            return Status.FAILURE
        keys.put(self.bb, keys.DESTINATION, route.destination)
        keys.put(self.bb, keys.BATTERY_STOP, detour.destination)
        keys.put(self.bb, keys.ROUTE, detour)
        keys.put(self.bb, keys.LEG, 0)
        keys.put(self.bb, keys.MANOEUVRE, None)
        self.feedback_message += f": to the dock at {detour.destination} first"
        return Status.FAILURE

    def _dock_under(self, pose: MapPose) -> str | None:
        near = [
            (math.hypot(x - pose.x, y - pose.y), junction) for junction, (x, y, _) in self.ctx.docks.items()
        ]
        distance, junction = min(near, default=(math.inf, ""))
        return junction if distance <= ON_DOCK_M else None


class IsChargeStop(py_trees.behaviour.Behaviour):
    """On the contacts, with a charge stop due and the docking over (the docking's own last tick,
    ``Docked``, reports the stop and puts the robot in Passive)."""

    def __init__(self, name: str = "IsChargeStop?") -> None:
        super().__init__(name)
        self.bb = keys.attach(self, read=(keys.FRAME, keys.BATTERY_STOP, keys.DOCKING))

    def update(self) -> Status:
        frame = keys.get(self.bb, keys.FRAME, None)
        stop = keys.get(self.bb, keys.BATTERY_STOP)
        docking = keys.get(self.bb, keys.DOCKING)
        on_dock = frame is not None and frame.base.home_base
        return Status.SUCCESS if stop is not None and on_dock and docking is None else Status.FAILURE


class Charge(py_trees.behaviour.Behaviour):
    """Passive and still until the charge reaches ``CHARGED_FRACTION``; then the route on to the
    final destination from this dock (the delivery undocks)."""

    def __init__(self, ctx: TreeContext, name: str = "Charge") -> None:
        super().__init__(name)
        self.ctx = ctx
        self.bb = keys.attach(
            self,
            read=(keys.FRAME, keys.NOW),
            write=(keys.JUNCTIONS, keys.MODE, keys.COMMAND, *_MISSION_KEYS, keys.OUTCOME),
        )

    def update(self) -> Status:
        frame = keys.get(self.bb, keys.FRAME, None)
        stop = keys.get(self.bb, keys.BATTERY_STOP)
        if frame is None or stop is None:
            return Status.FAILURE
        keys.put(self.bb, keys.COMMAND, DriveCommand())
        fraction = frame.base.battery_fraction
        if fraction < CHARGED_FRACTION:
            keys.put(self.bb, keys.MODE, OiMode.PASSIVE)
            self.feedback_message = f"charging at {stop}: {fraction:.0%}"
            return Status.RUNNING
        route = keys.get(self.bb, keys.ROUTE)
        destination = keys.get(self.bb, keys.DESTINATION) or (route.destination if route else None)
        keys.put(self.bb, keys.BATTERY_STOP, None)
        keys.put(self.bb, keys.DESTINATION, None)
        keys.put(self.bb, keys.CHARGE_CHECKED, keys.get(self.bb, keys.NOW, 0.0))
        report_junction(self.bb, stop, "charge")
        if destination is None or destination == stop:
            keys.put(self.bb, keys.OUTCOME, keys.Outcome(True, keys.OutcomeReason.DOCKED))
            return Status.SUCCESS
        try:
            onward = plan(self.ctx.map, stop, destination)
        except MapError as exc:
            no_route = keys.Outcome(False, keys.OutcomeReason.NO_ROUTE, f"{stop}: {exc}")
            keys.put(self.bb, keys.OUTCOME, no_route)
            return Status.FAILURE
        keys.put(self.bb, keys.ROUTE, onward)
        keys.put(self.bb, keys.LEG, 0)
        keys.put(self.bb, keys.MANOEUVRE, None)
        self.feedback_message = f"charged to {fraction:.0%} at {stop}: on to {destination}"
        return Status.SUCCESS


def create_battery(ctx: TreeContext) -> py_trees.composites.Selector:
    """``Battery = Selector[CheckBattery, Charging[IsChargeStop?, Charge]]``: FAILURE (the
    delivery goes on) unless the robot is on a charge stop's contacts."""
    root = py_trees.composites.Selector("Battery", memory=False)
    charging = py_trees.composites.Sequence("Charging", memory=False)
    charging.add_children([IsChargeStop(), Charge(ctx)])
    root.add_children([CheckBattery(ctx), charging])
    return root
