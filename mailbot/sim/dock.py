"""The Create 2 Home Base as the robot's omni IR receiver and charging contacts see it.

The dock sends three IR signals (create2-oi.md §6): a red lobe to its right and a green lobe to
its left, overlapping on the centre line, and a short force field all round its front. The
character received is 0xA0 with bit 0x08 for red, 0x04 for green and 0x01 for the force field
(161–173); no bit set means the robot sees nothing and reads 0.
"""

from __future__ import annotations

import math

from mailbot.sim.world import Dock

BEAM_RANGE_M = 2.4
#: Each buoy lobe spans from this far across the centre line out to LOBE_HALF_WIDTH_RAD.
LOBE_OVERLAP_RAD = math.radians(6.0)
LOBE_HALF_WIDTH_RAD = math.radians(60.0)
FORCE_FIELD_RANGE_M = 0.6
RED, GREEN, FORCE_FIELD = 0x08, 0x04, 0x01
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
    code = 0
    if distance <= BEAM_RANGE_M:
        if -LOBE_HALF_WIDTH_RAD <= bearing <= LOBE_OVERLAP_RAD:
            code |= RED
        if -LOBE_OVERLAP_RAD <= bearing <= LOBE_HALF_WIDTH_RAD:
            code |= GREEN
    if distance <= FORCE_FIELD_RANGE_M:
        code |= FORCE_FIELD
    return 0xA0 | code if code else 0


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
