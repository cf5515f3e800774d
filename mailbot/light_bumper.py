"""The Create 2's light bumper: six forward IR proximity channels, and what a signal says.

Channels L, FL, CL, CR, FR, R look out from the bumper at 70°, 40° and 12° either side of
straight ahead (``CHANNEL_ANGLES_RAD``, counter-clockwise positive). Each reports a relative
signal, 0–4095, that rises steeply as a surface nears: about 10 with nothing in reach, past 100
inside 0.11 m. The signal's shape is this project's model (the OI spec gives no curve, and the
readings depend on the surface), used both ways: the simulator makes signals from ranges with
:func:`signal`, perception turns signals into ranges once with :func:`gap_m`. On a real robot
the reach and the curve are to be measured per unit (the notes in docs/autonomy.md).
"""

from __future__ import annotations

import math

CHANNELS = ("L", "FL", "CL", "CR", "FR", "R")
CHANNEL_ANGLES_RAD = tuple(math.radians(a) for a in (70.0, 40.0, 12.0, -12.0, -40.0, -70.0))
#: How far beyond the bumper a surface still raises the signal above idle.
REACH_M = 0.3
IDLE = 10
MAX_SIGNAL = 4095
#: The curve: ``IDLE + MAX·(SCALE / (gap + SCALE))^1.5``.
_SCALE_M = 0.01
_POWER = 1.5
#: A signal at or below this is idle: the gap is past the reach (one count above the signal at it).
_IDLE_ABOVE = IDLE + int(MAX_SIGNAL * (_SCALE_M / (REACH_M + _SCALE_M)) ** _POWER)


def signal(gap_m: float | None) -> int:
    """The signal for a surface ``gap_m`` beyond the bumper (None or beyond reach: idle)."""
    if gap_m is None or not math.isfinite(gap_m) or gap_m > REACH_M:
        return IDLE
    return min(MAX_SIGNAL, int(MAX_SIGNAL * (_SCALE_M / (max(gap_m, 0.0) + _SCALE_M)) ** _POWER) + IDLE)


def gap_m(reading: int) -> float | None:
    """How far beyond the bumper the surface a channel sees is; None when it sees nothing."""
    if reading <= _IDLE_ABOVE:
        return None
    strength = min(reading - IDLE, MAX_SIGNAL) / MAX_SIGNAL
    return max(0.0, min(REACH_M, _SCALE_M / float(strength ** (1 / _POWER)) - _SCALE_M))
