"""The Create 2 Home Base as the robot's omni IR receiver and charging contacts see it.

The dock sends three IR signals: a red lobe to its right and a green lobe to its left,
overlapping on the centre line, and a short force field all round its front. The character the
robot receives says which it sees (``mailbot.messages.dock_character``, the Create 2 OI spec's
161–173); none seen, it reads 0.
"""

from __future__ import annotations

import math

from mailbot.messages import dock_character
from mailbot.sim.world import Dock

BEAM_RANGE_M = 2.4
#: Each buoy lobe spans from this far across the centre line out to LOBE_HALF_WIDTH_RAD.
LOBE_OVERLAP_RAD = math.radians(6.0)
LOBE_HALF_WIDTH_RAD = math.radians(60.0)
FORCE_FIELD_RANGE_M = 0.6
#: The contacts meet when the robot's front is this close to the dock, square on within CONTACT_ANGLE.
CONTACT_GAP_M = 0.04
CONTACT_LATERAL_M = 0.05
CONTACT_ANGLE_RAD = math.radians(20.0)


def _relative(dock: Dock, x: float, y: float) -> tuple[float, float]:
    """Distance from the dock and bearing off its centre line (positive to the dock's left)."""
    dx, dy = x - dock.x, y - dock.y
    bearing = math.atan2(dy, dx) - dock.facing_rad
    return math.hypot(dx, dy), (bearing + math.pi) % (2 * math.pi) - math.pi


def ir_character(dock: Dock, x: float, y: float) -> int:
    """The omni receiver's reading (packet 17) at (x, y)."""
    distance, bearing = _relative(dock, x, y)
    if abs(bearing) >= math.pi / 2:
        return 0  # behind the dock's face
    in_beam = distance <= BEAM_RANGE_M
    return dock_character(
        red=in_beam and -LOBE_HALF_WIDTH_RAD <= bearing <= LOBE_OVERLAP_RAD,
        green=in_beam and -LOBE_OVERLAP_RAD <= bearing <= LOBE_HALF_WIDTH_RAD,
        force_field=distance <= FORCE_FIELD_RANGE_M,
    )


def on_contacts(dock: Dock, x: float, y: float, heading_rad: float, body_radius_m: float) -> bool:
    """True when the robot sits on the dock's charging contacts (packet 34 bit 1)."""
    distance, bearing = _relative(dock, x, y)
    lateral = distance * math.sin(bearing)
    ahead = distance * math.cos(bearing)
    facing = (heading_rad - (dock.facing_rad + math.pi) + math.pi) % (2 * math.pi) - math.pi
    return (
        abs(lateral) <= CONTACT_LATERAL_M
        and body_radius_m <= ahead <= body_radius_m + CONTACT_GAP_M
        and abs(facing) <= CONTACT_ANGLE_RAD
    )
