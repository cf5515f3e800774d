"""A map with two docks, and a scripted robot that sees them as the simulator's dock model does.

::

                N (0, 10)  dock: against the far wall of N's square (a dead end)
                |
    W (-10, 0) -J (0, 0)- E (6, 0)  dock: against the north wall of E's square
                |
                S (0, -10)  a station without a dock

Every hallway is 2 m wide, every square 2 m. The dock at E stands at (6, 1) facing south
(−π/2): a robot facing it heads north (π/2), and the dock's left (its green lobe) is east.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import py_trees

from mailbot.messages import DriveCommand, OiMode
from mailbot.sim import dock as sim_dock
from mailbot.sim.world import Dock, World
from mapping.geometry import build_geometry
from mapping.model import Junction, Side, TunnelMap
from tests.trees.conftest import DT, command, map_pose, perception, script, sensor_frame
from trees import keys
from trees.context import TreeContext

CAPACITY_AH = 2.068


def dock_map() -> TunnelMap:
    tmap = TunnelMap()
    tmap.add_junction(Junction("J", position=(0.0, 0.0)))
    for jid, position, side, length, dock in (
        ("W", (-10.0, 0.0), Side.W, 10.0, False),
        ("N", (0.0, 10.0), Side.N, 10.0, True),
        ("S", (0.0, -10.0), Side.S, 10.0, False),
        ("E", (6.0, 0.0), Side.E, 6.0, True),
    ):
        tmap.add_junction(Junction(jid, position=position, station=True, dock=dock))
        tmap.link("J", side, jid, length_m=length, width_m=2.0)
    return tmap


def dock_context() -> TreeContext:
    tmap = dock_map()
    return TreeContext(tmap, build_geometry(tmap))


def sim_docks(ctx: TreeContext) -> dict[str, Dock]:
    """The simulator's docks on the same map (placed by the same rule)."""
    return {d.junction: d for d in World(ctx.map, ctx.geometry).docks}


def hallway_pose(ctx: TreeContext, a: str, b: str, along: float) -> tuple[float, float, float]:
    """On hallway a → b's lane, ``along`` from a's centre, heading down it."""
    return ctx.geometry.hallway_pose(a, b, along, ctx.lane_offset_m)


def on_dock(ctx: TreeContext, junction: str) -> tuple[float, float, float]:
    """On the contacts of the dock at ``junction``: 0.19 m in front of it, facing it."""
    dock = ctx.dock(junction)
    assert dock is not None
    x, y, facing = dock
    return (
        x + 0.19 * math.cos(facing),
        y + 0.19 * math.sin(facing),
        math.atan2(-math.sin(facing), -math.cos(facing)),
    )


@dataclass
class Rig:
    """A tree ticked as the runner ticks it, on a robot moved by each command for 15 ms.

    ``x, y, heading`` are the truth; the tree's pose is the truth plus ``pose_error`` (a map pose
    that is off, as the localiser's is by the time it reaches a dock). The dock IR and the
    contacts come from ``mailbot.sim.dock`` at the truth; in Passive the robot does not move
    (it ignores drive commands). ``charge_ah`` is what the battery reads (0 capacity: none).
    """

    ctx: TreeContext
    tree: py_trees.behaviour.Behaviour
    x: float
    y: float
    heading: float
    now: float = 100.0
    pose_error: tuple[float, float] = (0.0, 0.0)
    charge_ah: float = 0.0
    capacity_ah: float = 0.0
    bb: Any = field(default=None)
    docks: dict[str, Dock] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.bb is None:
            self.bb = keys.client("dock-rig", write=keys.ALL)
        self.docks = sim_docks(self.ctx)

    def ir(self) -> int:
        return max((sim_dock.ir_character(d, self.x, self.y) for d in self.docks.values()), default=0)

    def on_contacts(self) -> bool:
        return any(
            sim_dock.on_contacts(d, self.x, self.y, self.heading, self.ctx.body_radius_m)
            for d in self.docks.values()
        )

    def pose_hallway(self) -> tuple[str, str] | None:
        leg = keys.leg_ahead(self.bb)
        return (leg.previous, leg.junction) if leg is not None else None

    def tick(
        self,
        *,
        dock_ir: int | None = None,
        home_base: bool | None = None,
        light_m: tuple[float | None, ...] = (None,) * 6,
        **frame: Any,
    ) -> DriveCommand:
        base: dict[str, Any] = {
            "dock_ir": self.ir() if dock_ir is None else dock_ir,
            "home_base": self.on_contacts() if home_base is None else home_base,
            "battery_charge_ah": self.charge_ah,
            "battery_capacity_ah": self.capacity_ah,
            **frame,
        }
        pose = map_pose(
            self.ctx.map,
            self.x + self.pose_error[0],
            self.y + self.pose_error[1],
            self.heading,
            self.pose_hallway(),
        )
        script(
            self.bb,
            frame=sensor_frame(self.now, **base),
            state=replace(perception(t=self.now), light_m=light_m),
            pose=pose,
            now=self.now,
            estop=False,
        )
        keys.put(self.bb, keys.COMMAND, DriveCommand())  # the runner's stop, before each tick
        self.tree.tick_once()
        cmd = command(self.bb)
        if keys.get(self.bb, keys.MODE, OiMode.FULL) is not OiMode.PASSIVE:
            turned = self.heading + cmd.angular_radps * DT
            mid = (self.heading + turned) / 2
            self.x += cmd.linear_mps * DT * math.cos(mid)
            self.y += cmd.linear_mps * DT * math.sin(mid)
            self.heading = (turned + math.pi) % (2 * math.pi) - math.pi
        self.now += DT
        return cmd
