"""What the subtrees need to know of the world they drive in, handed to them when built."""

from __future__ import annotations

from dataclasses import dataclass, field

from mapping.geometry import TunnelGeometry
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

    @property
    def lane_offset_m(self) -> float:
        """The robot's centre from the right wall when following it at the setpoint."""
        return self.body_radius_m + self.gains.setpoint_m

    def square_m(self, junction: str) -> float:
        area = self.geometry.junction_areas.get(junction)
        return float(area.area) ** 0.5 if area is not None else 2.0

    def width(self, a: str, b: str) -> float:
        widths = self.geometry.widths
        return widths.get((a, b), widths.get((b, a), 2.0))
