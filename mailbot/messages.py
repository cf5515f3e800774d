"""The messages that flow through the one loop (docs/architecture.md), as small frozen dataclasses.

SI units throughout (m, s, rad, m/s, A, Ah, V), except where a value has no SI unit: encoder
counts and the Create's own codes (dock IR, charging state, light-bumper signal strength) are
passed as the robot reports them, and RSSI stays in dBm. Converting OI millimetres and ADC counts
is the robot layer's job, done once there.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum, StrEnum


class OiMode(IntEnum):
    """Create 2 Open Interface modes, numbered as packet 35 reports them."""

    OFF = 0
    PASSIVE = 1
    SAFE = 2
    FULL = 3


class ChargingState(IntEnum):
    """Packet 21."""

    NOT_CHARGING = 0
    RECONDITIONING = 1
    FULL_CHARGING = 2
    TRICKLE_CHARGING = 3
    WAITING = 4
    FAULT = 5

    @property
    def charging(self) -> bool:
        """Is current flowing into the pack (full or trickle charge)?"""
        return self in (ChargingState.FULL_CHARGING, ChargingState.TRICKLE_CHARGING)


#: A Roomba 600 Home Base's IR characters (packet 17): this prefix, with a bit for each beam seen.
DOCK_PREFIX, DOCK_PREFIX_MASK = 0xA0, 0xF0
DOCK_RED, DOCK_GREEN, DOCK_FORCE_FIELD = 0x08, 0x04, 0x01


def dock_character(red: bool, green: bool, force_field: bool) -> int:
    """The character the omni receiver reads for the beams it sees (0 for none)."""
    bits = (DOCK_RED if red else 0) | (DOCK_GREEN if green else 0) | (DOCK_FORCE_FIELD if force_field else 0)
    return DOCK_PREFIX | bits if bits else 0


def dock_beams(code: int) -> tuple[bool, bool, bool]:
    """(red, green, force field) in a character; all False for anything but a dock's."""
    if (code & DOCK_PREFIX_MASK) != DOCK_PREFIX:
        return False, False, False
    return bool(code & DOCK_RED), bool(code & DOCK_GREEN), bool(code & DOCK_FORCE_FIELD)


#: The Create's wheel encoders are 16-bit counters that wrap.
ENCODER_WRAP = 1 << 16


def count_delta(new: int, old: int = 0) -> int:
    """Signed change of a wrapping 16-bit counter, in [-32768, 32767] (``old`` 0: the count as a
    signed 16-bit value)."""
    return (new - old + ENCODER_WRAP // 2) % ENCODER_WRAP - ENCODER_WRAP // 2


@dataclass(frozen=True, slots=True)
class BaseSensors:
    """What the Create 2 streams every 15 ms."""

    left_encoder: int  # raw 16-bit count, wraps
    right_encoder: int
    bump_left: bool = False
    bump_right: bool = False
    wheel_drop_left: bool = False
    wheel_drop_right: bool = False
    cliff: bool = False  # any of the four cliff sensors
    light_bumper: tuple[int, int, int, int, int, int] = (0, 0, 0, 0, 0, 0)  # L, FL, CL, CR, FR, R; 0–4095
    dock_ir: int = 0  # omni IR character (packet 17); a dock's beams: dock_beams()
    charging_state: ChargingState = ChargingState.NOT_CHARGING
    home_base: bool = False  # on a powered dock's contacts (packet 34 bit 1)
    battery_charge_ah: float = 0.0
    battery_capacity_ah: float = 0.0
    battery_voltage_v: float = 0.0
    battery_current_a: float = 0.0  # negative when discharging
    mode: OiMode = OiMode.OFF

    @property
    def bumped(self) -> bool:
        return self.bump_left or self.bump_right

    @property
    def battery_fraction(self) -> float:
        return self.battery_charge_ah / self.battery_capacity_ah if self.battery_capacity_ah > 0 else 0.0


@dataclass(frozen=True, slots=True)
class IrSample:
    """One converted reading of a right-side IR range sensor; ``distance_m`` None when out of range."""

    t: float
    sensor: int  # 0 = front, 1 = rear (see the IR mount config)
    distance_m: float | None


@dataclass(frozen=True, slots=True)
class BeaconSighting:
    """One advertisement heard from a beacon."""

    t: float
    mac: str  # lower case
    rssi_dbm: float


@dataclass(frozen=True, slots=True)
class SensorFrame:
    """Everything the robot read since the previous frame."""

    t: float
    base: BaseSensors
    ir: tuple[IrSample, ...] = ()
    beacons: tuple[BeaconSighting, ...] = ()


@dataclass(frozen=True, slots=True)
class DriveCommand:
    """Forward speed and turn rate of the body (counter-clockwise positive)."""

    linear_mps: float = 0.0
    angular_radps: float = 0.0

    def wheel_speeds(self, wheel_base_m: float) -> tuple[float, float]:
        """(left, right) wheel speeds in m/s for a differential drive."""
        half = self.angular_radps * wheel_base_m / 2
        return (self.linear_mps - half, self.linear_mps + half)

    @classmethod
    def from_wheels(cls, left_mps: float, right_mps: float, wheel_base_m: float) -> DriveCommand:
        return cls((left_mps + right_mps) / 2, (right_mps - left_mps) / wheel_base_m)


#: A song for the Create's speaker: (MIDI note, duration in 1/64 s) pairs, at most 16.
Song = tuple[tuple[int, int], ...]
#: "Excuse me": a falling then rising three-note call, about half a second.
EXCUSE_ME: Song = ((76, 8), (72, 8), (79, 16))


STOP = DriveCommand()


# ------------------------------------------------------------------ perception outputs


@dataclass(frozen=True, slots=True)
class Pose:
    """Odometry pose in the frame the robot started in, and the path length driven."""

    x_m: float = 0.0
    y_m: float = 0.0
    heading_rad: float = 0.0
    travelled_m: float = 0.0


@dataclass(frozen=True, slots=True)
class WallEstimate:
    """The right wall relative to the robot: perpendicular distance from the robot's right edge
    (its body circle) and the wall's angle (positive when the robot heads towards the wall), with
    1σ uncertainties.

    ``visible`` carries the found/lost decision with hysteresis; when it is False the numbers are
    the last prediction and should not be steered on.
    """

    t: float
    distance_m: float
    angle_rad: float
    distance_std_m: float
    angle_std_rad: float
    visible: bool


class BeaconEventKind(StrEnum):
    HEARD = "heard"  # a track's phase before its trend is known; never an event
    APPROACHING = "approaching"
    CLOSEST = "closest"
    LEAVING = "leaving"
    LOST = "lost"


@dataclass(frozen=True, slots=True)
class BeaconEvent:
    """A step in a pass by a beacon. A CLOSEST event is raised once the pass is certain, a little
    after it happened; ``peak_t`` is when the robot was estimated to be nearest the beacon."""

    t: float
    beacon: str  # the map's beacon id
    kind: BeaconEventKind
    rssi_dbm: float
    peak_t: float | None = None


@dataclass(frozen=True, slots=True)
class BeaconTrack:
    """The filtered signal of one beacon: level, trend and where in a pass the robot is."""

    beacon: str
    rssi_dbm: float
    rate_dbps: float
    rssi_std_db: float
    phase: BeaconEventKind
    last_heard: float


@dataclass(frozen=True, slots=True)
class MapPose:
    """The robot's pose on the map (the localiser's): map frame, and where along which hallway."""

    x: float
    y: float
    heading: float
    hallway: tuple[str, str] | None = None  # from, to
    along_m: float = 0.0  # distance along the hallway from its start junction's centre
    length_m: float = 0.0  # the hallway's length centre to centre


@dataclass(frozen=True, slots=True)
class PerceptionState:
    t: float
    pose: Pose
    wall: WallEstimate
    beacons: tuple[BeaconTrack, ...] = ()
    events: tuple[BeaconEvent, ...] = field(default=())
    #: The latest range of each IR sensor (front, rear), metres; None out of range or not yet read.
    ir_m: tuple[float | None, float | None] = (None, None)
    #: What each light-bumper channel (L, FL, CL, CR, FR, R) sees: the gap from the bumper to
    #: the surface, metres (``mailbot.light_bumper.gap_m``); None when it sees nothing.
    light_m: tuple[float | None, ...] = (None,) * 6
