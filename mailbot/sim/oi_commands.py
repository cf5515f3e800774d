"""The byte side of the emulated Open Interface: how the OI cuts what it receives into commands,
in which modes each command runs, which packets a list of packet ids returns, and the values and
bytes of those packets for a ``BaseSensors``.

``CommandReader`` holds the bytes received and hands out one whole command at a time, as the
Create 2 does (Spec p.8): an opcode and all its data bytes, however many reads they take to
arrive. The spec defines no resynchronisation: an incomplete command waits for its remaining data
bytes, whatever they turn out to be. The longest wait is a Song whose note count byte is 255
(``MAX_PENDING`` bytes after its opcode). An unknown opcode is skipped, byte by byte, as the
robot ignores it. In Off the OI listens only for Start and Reset, so there every other byte
is skipped without being parsed: the data bytes of a command sent in Off never hide a Start.

``drive_request`` reads the wheel speeds out of Drive, Drive Direct and Drive PWM. The opcode
lengths are ``oi.DATA_BYTES``; ``RUNS_IN`` is the spec's "available in modes" for each
opcode (docs/emulator.md).

Packets with no simulator source are sent as fixed values: wall 8, virtual wall 13, overcurrents
14, dirt 15, unused 16/32/33, buttons 18, wall signal 27 and stasis 58 as 0; temperature 24 as
25 °C; cliff signals 28–31 as 2600 (0 when the cliff sensor fires); the light bumper bits 45 are
the signals 46–51 at or above ``LIGHT_BUMP_THRESHOLD``; the left and right IR characters 52/53
repeat the omni one (17); motor and brush currents 54–57 as 0.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

from mailbot.messages import BaseSensors, OiMode, count_delta
from mailbot.robot import oi, packets

LIGHT_BUMP_THRESHOLD = 100
CLIFF_SIGNAL_CLEAR = 2600
TEMPERATURE_C = 25

_ANY = frozenset(OiMode)
_ON = frozenset({OiMode.PASSIVE, OiMode.SAFE, OiMode.FULL})
_CONTROL = frozenset({OiMode.SAFE, OiMode.FULL})

#: The modes in which each opcode is carried out; in another mode the whole command is read and
#: ignored. Off never gets that far for anything but Start and Reset (``OFF_OPCODES``).
RUNS_IN: Mapping[oi.Opcode, frozenset[OiMode]] = MappingProxyType(
    {
        oi.Opcode.START: _ANY,
        oi.Opcode.RESET: _ANY,
        **{
            op: _ON
            for op in (
                oi.Opcode.BAUD,
                oi.Opcode.CONTROL,
                oi.Opcode.SAFE,
                oi.Opcode.FULL,
                oi.Opcode.POWER,
                oi.Opcode.SPOT,
                oi.Opcode.CLEAN,
                oi.Opcode.MAX,
                oi.Opcode.SEEK_DOCK,
                oi.Opcode.SONG,
                oi.Opcode.SENSORS,
                oi.Opcode.QUERY_LIST,
                oi.Opcode.STREAM,
                oi.Opcode.PAUSE_RESUME_STREAM,
                oi.Opcode.BUTTONS,
                oi.Opcode.SCHEDULE,
                oi.Opcode.SET_DAY_TIME,
                oi.Opcode.STOP,
            )
        },
        **{
            op: _CONTROL
            for op in (
                oi.Opcode.DRIVE,
                oi.Opcode.DRIVE_DIRECT,
                oi.Opcode.DRIVE_PWM,
                oi.Opcode.MOTORS,
                oi.Opcode.PWM_MOTORS,
                oi.Opcode.LEDS,
                oi.Opcode.PLAY,
                oi.Opcode.SCHEDULING_LEDS,
                oi.Opcode.DIGIT_LEDS_RAW,
                oi.Opcode.DIGIT_LEDS_ASCII,
            )
        },
    }
)

#: The only bytes an OI in Off acts on.
OFF_OPCODES = frozenset({int(oi.Opcode.START), int(oi.Opcode.RESET)})
_OPCODES = frozenset(int(op) for op in oi.Opcode)

#: The most bytes an incomplete command can still be waiting for: a Song whose opcode alone has
#: arrived, then its number, a note count of 255 and 2 × 255 note bytes.
MAX_PENDING = 2 + 2 * 255


class CommandReader:
    """The OI's input: bytes in (``add``), whole commands out (``next``).

    ``skipped`` counts the bytes thrown away: unknown opcodes, and in Off every byte but Start and
    Reset. ``pending`` is the bytes held: at most one incomplete command's.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.skipped = 0

    @property
    def pending(self) -> int:
        return len(self._buf)

    def add(self, data: bytes) -> None:
        self._buf += data

    def clear(self) -> None:
        """Forget the bytes held (the line went away); they are not counted as skipped."""
        self._buf.clear()

    def next(self, mode: OiMode) -> bytes | None:
        """The next whole command for an OI in ``mode``, or None until more bytes arrive."""
        buf = self._buf
        listened = OFF_OPCODES if mode is OiMode.OFF else _OPCODES
        skip = 0
        for byte in buf:  # unknown opcodes (or, in Off, all but Start and Reset): skipped
            if byte in listened:
                break
            skip += 1
        if skip:
            del buf[:skip]
            self.skipped += skip
        length = oi.command_length(bytes(buf[:3]))
        if length is None or len(buf) < length:
            return None  # wait for the rest of the command
        command = bytes(buf[:length])
        del buf[:length]
        return command


#: The single packets each defined packet id returns: itself, or a group's members in id order.
MEMBERS: Mapping[int, tuple[int, ...]] = MappingProxyType(
    {pid: (pid,) for pid in packets.PACKETS} | {g: spec.members for g, spec in packets.GROUPS.items()}
)


def known_ids(ids: Iterable[int]) -> tuple[int, ...]:
    """``ids`` without those the spec does not define (they return nothing); repeats are kept."""
    return tuple(pid for pid in ids if pid in MEMBERS)


def reply_members(ids: Iterable[int]) -> tuple[int, ...]:
    """The single packets a Sensors, Query List or Stream of ``ids`` returns, in reply order:
    groups expanded, unknown ids left out, a packet asked for twice returned twice."""
    return tuple(member for pid in ids for member in MEMBERS.get(pid, ()))


@dataclass(frozen=True, slots=True)
class DriveRequest:
    """What a drive command asks for: packets 39–42 (mm/s, mm) and the wheel speeds (m/s)."""

    velocity: int
    radius: int
    right: int
    left: int
    right_mps: float
    left_mps: float


def drive_request(command: bytes, wheel_base_mm: float) -> DriveRequest:
    """Drive (137), Drive Direct (145) or Drive PWM (146), whole, as wheel speeds clamped to ±500
    mm/s. Drive's radius has the straight (0x8000, 0x7FFF) and spin (±1) specials; 0, in the
    spec's range but naming no direction to turn, is taken as straight; a turn the outer wheel
    cannot follow keeps its radius and slows both wheels. Drive PWM is a fraction of 500 mm/s.
    Packet 40 (radius) echoes Drive's raw radius and is 0 for the others."""
    op, data = command[0], command[1:]
    first = int.from_bytes(data[0:2], "big", signed=True)
    second = int.from_bytes(data[2:4], "big", signed=True)
    limit = packets.MAX_WHEEL_MMPS
    if op == oi.Opcode.DRIVE:
        velocity = max(-limit, min(limit, first))
        if second in (-0x8000, 0x7FFF, 0):
            right = left = float(velocity)
        elif second == oi.RADIUS_SPIN_CW:
            right, left = -float(velocity), float(velocity)
        elif second == oi.RADIUS_SPIN_CCW:
            right, left = float(velocity), -float(velocity)
        else:
            r = max(-oi.MAX_RADIUS_MM, min(oi.MAX_RADIUS_MM, second))
            half = wheel_base_mm / 2
            right, left = velocity * (r + half) / r, velocity * (r - half) / r
            peak = max(abs(right), abs(left))
            if peak > limit:  # the firmware keeps the turn and slows both wheels
                right, left = right * limit / peak, left * limit / peak
        radius = second
    else:
        if op == oi.Opcode.DRIVE_PWM:
            scale = limit / oi.MAX_PWM
            first, second = round(first * scale), round(second * scale)
        right = float(max(-limit, min(limit, first)))
        left = float(max(-limit, min(limit, second)))
        velocity, radius = round((right + left) / 2), 0
    return DriveRequest(velocity, radius, round(right), round(left), right / 1000, left / 1000)


# ------------------------------------------------------------------ packet values and bytes


def _holds(spec: packets.PacketSpec) -> tuple[int, int]:
    bits = 8 * spec.size
    return (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if spec.signed else (0, (1 << bits) - 1)


_HOLDS = {pid: _holds(spec) for pid, spec in packets.PACKETS.items()}


def fit(packet_id: int, value: int) -> int:
    """Clamp to what the packet's bytes hold (a current or a charge can exceed them)."""
    low, high = _HOLDS[packet_id]
    return low if value < low else high if value > high else value


def encode_values(members: tuple[int, ...], values: Mapping[int, int]) -> bytes:
    """The data bytes of ``members`` (values already ``fit``), back to back."""
    specs = packets.PACKETS
    return b"".join(values[m].to_bytes(specs[m].size, "big", signed=specs[m].signed) for m in members)


def base_packet_values(base: BaseSensors) -> Mapping[int, int]:
    """Packet values (OI units) for a BaseSensors: the inverse of ``packets.base_sensors``, plus the
    fixed values of packets the simulator has no source for. Distance and angle (19, 20) are 0
    here; the emulator fills them in from the encoders, and 36–42 from its own state."""
    bumps = base.bump_right | base.bump_left << 1 | base.wheel_drop_right << 2 | base.wheel_drop_left << 3
    cliff = int(base.cliff)
    values: dict[int, int] = {
        7: bumps,
        8: 0,
        9: cliff,
        10: cliff,
        11: cliff,
        12: cliff,
        13: 0,
        14: 0,
        15: 0,
        16: 0,
        17: base.dock_ir,
        18: 0,
        19: 0,
        20: 0,
        21: int(base.charging_state),
        22: round(base.battery_voltage_v * 1000),
        23: round(base.battery_current_a * 1000),
        24: TEMPERATURE_C,
        25: round(base.battery_charge_ah * 1000),
        26: round(base.battery_capacity_ah * 1000),
        27: 0,
        **{pid: 0 if base.cliff else CLIFF_SIGNAL_CLEAR for pid in (28, 29, 30, 31)},
        32: 0,
        33: 0,
        34: 2 if base.home_base else 0,
        35: int(base.mode),
        36: 0,
        37: 0,
        38: 0,
        39: 0,
        40: 0,
        41: 0,
        42: 0,
        43: count_delta(base.left_encoder),  # a counter: it wraps where other values clamp
        44: count_delta(base.right_encoder),
        45: sum(1 << i for i, s in enumerate(base.light_bumper) if s >= LIGHT_BUMP_THRESHOLD),
        **{46 + i: signal for i, signal in enumerate(base.light_bumper)},
        52: base.dock_ir,
        53: base.dock_ir,
        54: 0,
        55: 0,
        56: 0,
        57: 0,
        58: 0,
    }
    return values
