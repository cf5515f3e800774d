"""The Create 2's sensor packets as data and pure functions: the packet table (ids, sizes,
signedness, units, groups), their decoders and encoders, and ``base_sensors``, which converts the
streamed values, once, from OI units (mm, mV, mA, mAh) to the SI of ``BaseSensors``.

Facts are from the Create 2 OI specification (Roomba 600, 2016; docs/oi.md); the commands that
ask for these packets are in ``oi``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType

from mailbot.messages import BaseSensors, ChargingState, OiMode

MAX_WHEEL_MMPS = 500


# ------------------------------------------------------------------ sensor packet table


@dataclass(frozen=True, slots=True)
class PacketSpec:
    """One sensor packet: big-endian, ``size`` bytes, two's complement when ``signed``.

    ``low``..``high`` is the documented range where the spec gives one, else what the bits can
    hold; decoding never enforces it (robots with the mode-report quirk send 4 in packet 35).
    """

    id: int
    name: str
    size: int
    signed: bool
    unit: str  # mm, mm/s, deg, degC, mV, mA, mAh, count, signal (raw sensor level), bits, bool, code
    low: int
    high: int

    def in_range(self, value: int) -> bool:
        return self.low <= value <= self.high


@dataclass(frozen=True, slots=True)
class GroupSpec:
    """A group packet id: its reply is the member packets' data, concatenated in id order."""

    id: int
    members: tuple[int, ...]

    @property
    def size(self) -> int:
        return sum(PACKETS[m].size for m in self.members)


def _u(pid: int, name: str, unit: str, high: int = 255, size: int = 1) -> PacketSpec:
    return PacketSpec(pid, name, size, False, unit, 0, high)


def _s16(pid: int, name: str, unit: str, limit: int | None = None) -> PacketSpec:
    low, high = (-32768, 32767) if limit is None else (-limit, limit)
    return PacketSpec(pid, name, 2, True, unit, low, high)


_SIDES4 = ("left", "front_left", "front_right", "right")
_SIDES6 = ("left", "front_left", "center_left", "center_right", "front_right", "right")

PACKETS: Mapping[int, PacketSpec] = MappingProxyType(
    {
        p.id: p
        for p in (
            _u(7, "bumps_wheel_drops", "bits", 15),
            _u(8, "wall", "bool", 1),
            *(_u(9 + i, f"cliff_{side}", "bool", 1) for i, side in enumerate(_SIDES4)),
            _u(13, "virtual_wall", "bool", 1),
            _u(14, "overcurrents", "bits", 29),  # bits 0, 2, 3, 4
            _u(15, "dirt_detect", "count"),
            _u(16, "unused_16", "code"),
            _u(17, "ir_omni", "code"),
            _u(18, "buttons", "bits"),
            _s16(19, "distance", "mm"),
            _s16(20, "angle", "deg"),
            _u(21, "charging_state", "code", 5),
            _u(22, "voltage", "mV", 65535, 2),
            _s16(23, "current", "mA"),
            PacketSpec(24, "temperature", 1, True, "degC", -128, 127),
            _u(25, "battery_charge", "mAh", 65535, 2),
            _u(26, "battery_capacity", "mAh", 65535, 2),
            _u(27, "wall_signal", "signal", 1023, 2),
            *(_u(28 + i, f"cliff_{side}_signal", "signal", 4095, 2) for i, side in enumerate(_SIDES4)),
            _u(32, "unused_32", "code"),
            _u(33, "unused_33", "code", 65535, 2),
            _u(34, "charging_sources", "bits", 3),
            _u(35, "oi_mode", "code", 3),
            _u(36, "song_number", "code"),
            _u(37, "song_playing", "bool", 1),
            _u(38, "stream_packets", "count"),
            _s16(39, "requested_velocity", "mm/s", MAX_WHEEL_MMPS),
            _s16(40, "requested_radius", "mm"),
            _s16(41, "requested_right_velocity", "mm/s", MAX_WHEEL_MMPS),
            _s16(42, "requested_left_velocity", "mm/s", MAX_WHEEL_MMPS),
            _s16(43, "left_encoder", "count"),
            _s16(44, "right_encoder", "count"),
            _u(45, "light_bumper", "bits", 63),
            *(_u(46 + i, f"light_bump_{side}_signal", "signal", 4095, 2) for i, side in enumerate(_SIDES6)),
            _u(52, "ir_left", "code"),
            _u(53, "ir_right", "code"),
            _s16(54, "left_motor_current", "mA"),
            _s16(55, "right_motor_current", "mA"),
            _s16(56, "main_brush_current", "mA"),
            _s16(57, "side_brush_current", "mA"),
            _u(58, "stasis", "bits", 3),
        )
    }
)

GROUPS: Mapping[int, GroupSpec] = MappingProxyType(
    {
        g: GroupSpec(g, tuple(range(first, last + 1)))
        for g, (first, last) in {
            0: (7, 26),
            1: (7, 16),
            2: (17, 20),
            3: (21, 26),
            4: (27, 34),
            5: (35, 42),
            6: (7, 42),
            100: (7, 58),
            101: (43, 58),
            106: (46, 51),
            107: (54, 58),
        }.items()
    }
)

#: What ``base_sensors`` reads: a stream of these is 57 bytes a frame, well inside the 172 bytes
#: that 115200 baud carries in 15 ms.
BASE_SENSOR_IDS = (7, 9, 10, 11, 12, 17, 21, 22, 23, 25, 26, 34, 35, 43, 44, 46, 47, 48, 49, 50, 51)


def packet_size(packet_id: int) -> int:
    """Data bytes of a packet or group id."""
    if packet_id in PACKETS:
        return PACKETS[packet_id].size
    if packet_id in GROUPS:
        return GROUPS[packet_id].size
    raise ValueError(f"unknown sensor packet id {packet_id}")


def expand(ids: Iterable[int]) -> tuple[int, ...]:
    """The single packets that ``ids`` (groups included) return, in reply order.

    A packet asked for twice would make a decoded dict ambiguous, so that is an error.
    """
    members: list[int] = []
    for pid in ids:
        if pid in GROUPS:
            members.extend(GROUPS[pid].members)
        elif pid in PACKETS:
            members.append(pid)
        else:
            raise ValueError(f"unknown sensor packet id {pid}")
    seen: set[int] = set()
    for pid in members:
        if pid in seen:
            raise ValueError(f"sensor packet {pid} is asked for twice")
        seen.add(pid)
    return tuple(members)


# ------------------------------------------------------------------ decoders and value encoders


def _single(packet_id: int) -> PacketSpec:
    if packet_id in GROUPS:
        raise ValueError(f"packet {packet_id} is a group; decode it with decode_packets")
    if packet_id not in PACKETS:
        raise ValueError(f"unknown sensor packet id {packet_id}")
    return PACKETS[packet_id]


def decode_packet(packet_id: int, data: bytes) -> int:
    spec = _single(packet_id)
    if len(data) != spec.size:
        raise ValueError(f"packet {packet_id} ({spec.name}) has {spec.size} data bytes, got {len(data)}")
    return int.from_bytes(data, "big", signed=spec.signed)


def decode_packets(ids: Sequence[int], data: bytes) -> dict[int, int]:
    """Values of a Sensors (142) or Query List (149) reply: the packets' data back to back."""
    members = expand(ids)
    expected = sum(PACKETS[m].size for m in members)
    if len(data) != expected:
        raise ValueError(f"packets {list(ids)} have {expected} data bytes, got {len(data)}")
    values: dict[int, int] = {}
    offset = 0
    for pid in members:
        spec = PACKETS[pid]
        values[pid] = int.from_bytes(data[offset : offset + spec.size], "big", signed=spec.signed)
        offset += spec.size
    return values


def encode_packet(packet_id: int, value: int) -> bytes:
    """A packet's data bytes, as the robot (or an emulator) sends them."""
    spec = _single(packet_id)
    try:
        return value.to_bytes(spec.size, "big", signed=spec.signed)
    except OverflowError:
        kind = "signed" if spec.signed else "unsigned"
        raise ValueError(
            f"packet {packet_id} ({spec.name}) value {value} does not fit {spec.size} {kind} byte(s)"
        ) from None


def encode_packets(ids: Sequence[int], values: Mapping[int, int]) -> bytes:
    missing = [m for m in expand(ids) if m not in values]
    if missing:
        raise ValueError(f"no values for packets {missing}")
    return b"".join(encode_packet(m, values[m]) for m in expand(ids))


# ------------------------------------------------------------------ bit fields and codes


@dataclass(frozen=True, slots=True)
class BumpsAndWheelDrops:
    """Packet 7."""

    bump_right: bool
    bump_left: bool
    wheel_drop_right: bool
    wheel_drop_left: bool

    @classmethod
    def from_byte(cls, value: int) -> BumpsAndWheelDrops:
        return cls(bool(value & 1), bool(value & 2), bool(value & 4), bool(value & 8))


def light_bumper_bits(value: int) -> tuple[bool, bool, bool, bool, bool, bool]:
    """Packet 45 as (left, front left, centre left, centre right, front right, right)."""
    b = [bool(value >> i & 1) for i in range(6)]
    return (b[0], b[1], b[2], b[3], b[4], b[5])


CHARGING_STATE_NAMES: Mapping[ChargingState, str] = MappingProxyType(
    {
        ChargingState.NOT_CHARGING: "not charging",
        ChargingState.RECONDITIONING: "reconditioning charging",
        ChargingState.FULL_CHARGING: "full charging",
        ChargingState.TRICKLE_CHARGING: "trickle charging",
        ChargingState.WAITING: "waiting",
        ChargingState.FAULT: "charging fault",
    }
)


def charging_state(value: int) -> ChargingState:
    """Packet 21."""
    try:
        return ChargingState(value)
    except ValueError:
        raise ValueError(f"charging state {value} is not one of 0–5") from None


def on_home_base(charging_sources: int) -> bool:
    """Packet 34 bit 1: on a powered dock's contacts (bit 0 is the internal charger)."""
    return bool(charging_sources & 2)


def oi_mode(value: int, *, report_offset: int = 0) -> OiMode:
    """Packet 35; ``report_offset`` 1 undoes the robots that report every mode one too high."""
    try:
        return OiMode(value - report_offset)
    except ValueError:
        raise ValueError(f"OI mode {value} (report offset {report_offset}) is not one of 0–3") from None


def base_sensors(values: Mapping[int, int], *, mode_report_offset: int = 0) -> BaseSensors:
    """The base sensors from decoded packets (``BASE_SENSOR_IDS`` at least), in SI units.

    A missing packet is an error rather than a default: "no bump" must never be assumed.
    """
    missing = [p for p in BASE_SENSOR_IDS if p not in values]
    if missing:
        raise ValueError(f"base sensors need packets {missing}")
    bumps = BumpsAndWheelDrops.from_byte(values[7])
    light = [values[46 + i] for i in range(6)]
    return BaseSensors(
        left_encoder=values[43],
        right_encoder=values[44],
        bump_left=bumps.bump_left,
        bump_right=bumps.bump_right,
        wheel_drop_left=bumps.wheel_drop_left,
        wheel_drop_right=bumps.wheel_drop_right,
        cliff=any(values[p] for p in (9, 10, 11, 12)),
        light_bumper=(light[0], light[1], light[2], light[3], light[4], light[5]),
        dock_ir=values[17],
        charging_state=charging_state(values[21]),
        home_base=on_home_base(values[34]),
        battery_charge_ah=values[25] / 1000,
        battery_capacity_ah=values[26] / 1000,
        battery_voltage_v=values[22] / 1000,
        battery_current_a=values[23] / 1000,
        mode=oi_mode(values[35], report_offset=mode_report_offset),
    )
