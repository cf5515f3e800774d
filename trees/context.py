"""What the subtrees need to know of the world they drive in, handed to them when built."""

from __future__ import annotations

from dataclasses import dataclass, field

from mapping.geometry import TunnelGeometry, dock_poses
from mapping.model import TunnelMap
from trees.motion import WallFollowGains


@dataclass(frozen=True, slots=True)
class TreeContext:
    map: TunnelMap
    geometry: TunnelGeometry
    gains: WallFollowGains = field(default_factory=WallFollowGains)
    body_radius_m: float = 0.17
    junction_speed_mps: float = 0.25
    approach_m: float = 1.5  # start a junction's manoeuvre this far before its square
    slow_zone_m: float = 3.0  # slow down this far before a junction's square
    #: Each dock's pose (x, y, facing), by junction: filled once from the map, by the rule the
    #: simulator places its docks by (:func:`mapping.geometry.dock_poses`).
    docks: dict[str, tuple[float, float, float]] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "docks", dock_poses(self.map, self.geometry))

    @property
    def lane_offset_m(self) -> float:
        """The robot's centre from the right wall when following it at the setpoint."""
        return self.body_radius_m + self.gains.setpoint_m

    def square_m(self, junction: str) -> float:
        area = self.geometry.junction_areas.get(junction)
        return float(area.area) ** 0.5 if area is not None else 2.0

    def dock(self, junction: str) -> tuple[float, float, float] | None:
        """The pose of the dock at ``junction``, or None when it has none."""
        return self.docks.get(junction)

    def width(self, a: str, b: str) -> float:
        widths = self.geometry.widths
        return widths.get((a, b), widths.get((b, a), 2.0))
