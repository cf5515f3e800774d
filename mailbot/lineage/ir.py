"""The lineage's IR perception nodes: the raw-to-distance fit, its two triangles, its two filters.

Both years read two right-side Sharp sensors on ADS1115 channels 0 and 1 at gain 2 (±2.048 V)
and convert each code with the same fit. They differ in the triangle that turns the two ranges
into a wall distance and angle, and in the filter that decides a reading is "-1", the lost wall.
Channel 0 is this robot's front sensor (-70°) and channel 1 its rear one (-90°), as wired
(docs/ir-adc.md); the lineage's code does not say which of its sensors was which.

Deviations, each because the original would crash where this returns an answer:
- a code of 0 or below (``0 ** -1.26`` raises, a negative base gives a complex number) reads as
  infinitely far;
- ``acos`` of a cosine that rounding has pushed just past ±1 (which raises) takes ±1.
The lineage sensor profile's clamp keeps codes near 15000, so neither happens in the benches.
"""

from __future__ import annotations

import math

#: ``d_cm = RAW_FIT_K · raw ** RAW_FIT_B``, both years (2022–23 then divides by 100).
RAW_FIT_K = 5187878.0
RAW_FIT_B = -1.263763
#: The angle between the two beams in both years' triangles.
BEAM_ANGLE_DEG = 20.0


def raw_to_cm(raw: int) -> float:
    """The lineage's conversion of one ADS1115 code to centimetres."""
    return RAW_FIT_K * float(raw) ** RAW_FIT_B if raw > 0 else math.inf


def _acos_deg(cosine: float) -> float:
    return math.degrees(math.acos(max(-1.0, min(1.0, cosine))))


def triangle_2022(d1: float, d2: float) -> tuple[float, float]:
    """2022–23 ``distance()``: the wall's distance ``d1·sin A`` and the angle A (degrees) at the
    first beam's spot, from ranges ``d1``, ``d2`` (any unit; the distance comes back in it)."""
    cos_beams = math.cos(math.radians(BEAM_ANGLE_DEG))
    c = math.sqrt(d1**2 + d2**2 - 2 * d1 * d2 * cos_beams)
    if c == 0.0 or d1 == 0.0:
        return 0.0, 90.0  # both ranges zero: the original divides by zero here
    angle = _acos_deg((d1**2 + c**2 - d2**2) / (2 * d1 * c))
    return abs(d1 * math.sin(math.radians(angle))), angle


def triangle_2021(d1_cm: float, d2_cm: float) -> tuple[float, float]:
    """2021–22 ``distance()``: its isosceles-triangle distance ``b`` (cm) and ``180 − A`` (degrees).
    Either range under 10.21 cm makes ``b`` 1 cm, as written."""
    r = math.sqrt(d1_cm**2 + d2_cm**2 - 2 * d1_cm * d2_cm * math.cos(math.radians(BEAM_ANGLE_DEG)))
    if r == 0.0 or d2_cm == 0.0:
        return 1.0, 90.0
    b_angle = _acos_deg((r**2 + d2_cm**2 - d1_cm**2) / (2 * r * d2_cm))
    a_angle = 180.0 - b_angle - BEAM_ANGLE_DEG / 2
    sin_a = math.sin(math.radians(a_angle))
    b = math.sin(math.radians(b_angle)) * d2_cm / sin_a if sin_a != 0.0 else math.inf
    if d1_cm < 10.21 or d2_cm < 10.21:
        b = 1.0
    return abs(b), 180.0 - a_angle


class IrNode2022:
    """2022–23 ``calculate()``: a reading is ``(dist_m, angle_deg)``, or None for "-1".

    Its two stacks both take sensor 0's reading and their means are never used, so all they do is
    report the first ten readings lost. After that both ranges must be under 0.15 × 1.5 m.
    """

    WARMUP_READINGS = 10
    LIMIT_M = 0.15 * 1.5

    def __init__(self) -> None:
        self.readings = 0

    def calculate(self, raw0: int, raw1: int) -> tuple[float, float] | None:
        d0, d1 = raw_to_cm(raw0) / 100, raw_to_cm(raw1) / 100
        if self.readings < self.WARMUP_READINGS:
            self.readings += 1
            return None
        if d0 < self.LIMIT_M and d1 < self.LIMIT_M:
            return triangle_2022(d0, d1)
        return None


class IrNode2021:
    """2021–22 ``calculate()``: ``(b_cm, angle_deg)``, or None for "-1".

    Each sensor keeps its last five readings (zeros at first); a reading counts only when it lies
    strictly between half and one and a half times the mean of the five before it, for both
    sensors. So the first four readings are lost (their means count the zeros), and so is a
    reading that jumps, such as the wall's end.
    """

    def __init__(self) -> None:
        self.stacks: tuple[list[float], list[float]] = ([0.0] * 5, [0.0] * 5)

    def calculate(self, raw0: int, raw1: int) -> tuple[float, float] | None:
        values = (raw_to_cm(raw0), raw_to_cm(raw1))
        means = [sum(stack) / 5 for stack in self.stacks]
        for stack, value in zip(self.stacks, values, strict=True):
            stack.insert(0, value)
            stack.pop(5)
        if all(0.5 * mean < value < 1.5 * mean for value, mean in zip(values, means, strict=True)):
            return triangle_2021(*values)
        return None
