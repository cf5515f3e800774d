"""What the subtrees need to know of the world they drive in, handed to them when built."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mailbot.config import ClearanceConfig, RobotGeometry, WallFollowConfig
from mapping.geometry import Placement, TunnelGeometry, dock_poses, start_placement
from mapping.model import TunnelMap
from mapping.segments import NearWalls

#: The walls near the robot are searched out to this: the light bumper's reach beyond the body.
WALL_SEARCH_M = 0.6


def lane_offset_m(robot: RobotGeometry, gains: WallFollowConfig) -> float:
    """The robot's centre from the right wall when following it at the setpoint: the lane."""
    return robot.body_radius_m + gains.setpoint_m


@dataclass(frozen=True, slots=True)
class TreeContext:
    map: TunnelMap
    geometry: TunnelGeometry
    gains: WallFollowConfig = field(default_factory=WallFollowConfig)
    robot: RobotGeometry = field(default_factory=RobotGeometry)
    clearance: ClearanceConfig = field(default_factory=ClearanceConfig)
    #: Manoeuvres (junctions, arrivals, the undock's and the docking's paths) drive their segments
    #: at this speed at most. 0.25 until 2026-12-18; 0.35 lifted the door-to-door mean of 20 pairs
    #: from 0.415 to 0.428 m/s with 200 junction trials unchanged (docs/autonomy.md, "Measured").
    junction_speed_mps: float = 0.35
    approach_m: float = 1.5  # start a junction's manoeuvre this far before its square
    slow_zone_m: float = 3.0  # slow down this far before a junction's square
    #: This robot's place in the order of giving way (``mailbot.config.give_way_rank``).
    give_way_rank: int = 0
    #: Other robots share the tunnels (``[service] fleet``), so a dock may hold one: the manoeuvres
    #: through a dock junction keep clear of it (``trees.manoeuvres``). A robot alone keeps its
    #: lane, as the single-robot benches measured.
    fleet: bool = False
    #: Each dock's pose (x, y, facing), by junction: filled once from the map, by the rule the
    #: simulator places its docks by (:func:`mapping.geometry.dock_poses`).
    docks: dict[str, tuple[float, float, float]] = field(init=False, repr=False, compare=False)
    #: The map's walls near the robot, for telling a wall the light bumper sees from a person.
    walls: NearWalls = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "docks", dock_poses(self.map, self.geometry))
        object.__setattr__(self, "walls", NearWalls(self.geometry, WALL_SEARCH_M))

    @property
    def body_radius_m(self) -> float:
        return self.robot.body_radius_m

    @property
    def lane_offset_m(self) -> float:
        return lane_offset_m(self.robot, self.gains)

    @property
    def go_round_after_s(self) -> float:
        """How long stopped before turning back to go round: one robot of two that meet head on
        waits less than the other (``ClearanceConfig.give_way_s``)."""
        return self.clearance.replan_after_s + self.give_way_rank * self.clearance.give_way_s

    def lane_point(self, a: str, b: str, along_m: float) -> tuple[float, float]:
        """The point of hallway a → b's lane ``along_m`` from a's centre (negative: behind it)."""
        pa, pb = self.map.junctions[a].position, self.map.junctions[b].position
        assert pa is not None and pb is not None
        u = np.array(pb, dtype=float) - np.array(pa, dtype=float)
        u /= np.linalg.norm(u)
        right = np.array([u[1], -u[0]])
        point = np.array(pa) + u * along_m + right * (self.geometry.width(a, b) / 2 - self.lane_offset_m)
        return float(point[0]), float(point[1])

    def start_placement(self, path: tuple[str, ...]) -> Placement:
        """Where a robot starting a route along ``path`` at a station stands: on the dock's
        contacts when the station has one, else in the lane of the route's first hallway."""
        return start_placement(self.map, self.geometry, path, self.lane_offset_m)

    def dock(self, junction: str) -> tuple[float, float, float] | None:
        """The pose of the dock at ``junction``, or None when it has none."""
        return self.docks.get(junction)
