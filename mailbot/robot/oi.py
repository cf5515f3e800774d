"""The Create 2 Open Interface's commands as data and pure functions: no I/O.

The driver, the OI emulator and the tests all speak the protocol through this module and its
sensor half, ``mailbot.robot.packets``, so a wrong byte is wrong everywhere at once and is caught
by a single byte-for-byte test. Facts are from the Create 2 OI specification (Roomba 600, 2016;
docs/oi.md).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from enum import IntEnum
from types import MappingProxyType

from mailbot.messages import OiMode
from mailbot.robot.packets import MAX_WHEEL_MMPS, expand, packet_size


class Opcode(IntEnum):
    RESET = 7
    START = 128
    BAUD = 129
    CONTROL = 130  # same effect as SAFE
    SAFE = 131
    FULL = 132
    POWER = 133
    SPOT = 134
    CLEAN = 135
    MAX = 136
    DRIVE = 137
    MOTORS = 138
    LEDS = 139
    SONG = 140
    PLAY = 141
    SENSORS = 142
    SEEK_DOCK = 143
    PWM_MOTORS = 144
    DRIVE_DIRECT = 145
    DRIVE_PWM = 146
    STREAM = 148
    QUERY_LIST = 149
    PAUSE_RESUME_STREAM = 150
    SCHEDULING_LEDS = 162
    DIGIT_LEDS_RAW = 163
    DIGIT_LEDS_ASCII = 164
    BUTTONS = 165
    SCHEDULE = 167
    SET_DAY_TIME = 168
    STOP = 173


#: Data bytes that follow each opcode; None where the command carries its own count (see
#: ``command_length``). An emulator needs this to wait for an incomplete command, as the OI does.
DATA_BYTES: Mapping[Opcode, int | None] = MappingProxyType(
    {
        **{op: 0 for op in (Opcode.RESET, Opcode.START, Opcode.CONTROL, Opcode.SAFE, Opcode.FULL)},
        **{op: 0 for op in (Opcode.POWER, Opcode.SPOT, Opcode.CLEAN, Opcode.MAX, Opcode.SEEK_DOCK)},
        Opcode.STOP: 0,
        Opcode.BAUD: 1,
        Opcode.DRIVE: 4,
        Opcode.MOTORS: 1,
        Opcode.LEDS: 3,
        Opcode.SONG: None,
        Opcode.PLAY: 1,
        Opcode.SENSORS: 1,
        Opcode.PWM_MOTORS: 3,
        Opcode.DRIVE_DIRECT: 4,
        Opcode.DRIVE_PWM: 4,
        Opcode.STREAM: None,
        Opcode.QUERY_LIST: None,
        Opcode.PAUSE_RESUME_STREAM: 1,
        Opcode.SCHEDULING_LEDS: 2,
        Opcode.DIGIT_LEDS_RAW: 4,
        Opcode.DIGIT_LEDS_ASCII: 4,
        Opcode.BUTTONS: 1,
        Opcode.SCHEDULE: 15,
        Opcode.SET_DAY_TIME: 3,
    }
)

#: The opcode that puts the OI into each mode (Safe and Full need Start first when the OI is Off).
MODE_OPCODES: Mapping[OiMode, Opcode] = MappingProxyType(
    {
        OiMode.OFF: Opcode.STOP,
        OiMode.PASSIVE: Opcode.START,
        OiMode.SAFE: Opcode.SAFE,
        OiMode.FULL: Opcode.FULL,
    }
)

BAUD_RATES = (300, 600, 1200, 2400, 4800, 9600, 14400, 19200, 28800, 38400, 57600, 115200)
DEFAULT_BAUD = 115200
STREAM_PERIOD_S = 0.015
MAX_RADIUS_MM = 2000
MAX_PWM = 255
#: Drive radii with a special meaning.
RADIUS_STRAIGHT = 0x8000  # 0x7FFF is accepted as straight too
RADIUS_SPIN_CW = -1
RADIUS_SPIN_CCW = 1
SONG_SLOTS = 5  # numbers 0–4 by the spec's range (its text says four songs; 0–3 are the ones known to work)
MAX_SONG_NOTES = 16


# ------------------------------------------------------------------ command encoders


def _checked(value: int, what: str, low: int = 0, high: int = 255) -> int:
    if not low <= value <= high:
        raise ValueError(f"{what} {value} is outside {low}..{high}")
    return value


def _speed(value: float, limit: int, what: str) -> bytes:
    """Round and clamp a speed to the OI's range, as a big-endian signed 16-bit value."""
    if not math.isfinite(value):
        raise ValueError(f"{what} {value} is not a finite number")
    return max(-limit, min(limit, round(value))).to_bytes(2, "big", signed=True)


def command_length(prefix: bytes) -> int | None:
    """Total bytes of the command that ``prefix`` starts, or None until enough bytes say."""
    if not prefix:
        return None
    try:
        op = Opcode(prefix[0])
    except ValueError:
        raise ValueError(f"unknown opcode {prefix[0]}") from None
    fixed = DATA_BYTES[op]
    if fixed is not None:
        return 1 + fixed
    if op is Opcode.SONG:
        return 3 + 2 * prefix[2] if len(prefix) >= 3 else None
    return 2 + prefix[1] if len(prefix) >= 2 else None  # STREAM, QUERY_LIST


def start() -> bytes:
    return bytes([Opcode.START])


def passive() -> bytes:
    """Start doubles as "go passive" from Safe or Full."""
    return bytes([Opcode.START])


def safe() -> bytes:
    return bytes([Opcode.SAFE])


def full() -> bytes:
    return bytes([Opcode.FULL])


def stop() -> bytes:
    return bytes([Opcode.STOP])


def reset() -> bytes:
    return bytes([Opcode.RESET])


def power_down() -> bytes:
    return bytes([Opcode.POWER])


def seek_dock() -> bytes:
    return bytes([Opcode.SEEK_DOCK])


def set_mode(mode: OiMode) -> bytes:
    return bytes([MODE_OPCODES[mode]])


def baud(rate: int) -> bytes:
    if rate not in BAUD_RATES:
        raise ValueError(f"baud rate {rate} is not one of {', '.join(map(str, BAUD_RATES))}")
    return bytes([Opcode.BAUD, BAUD_RATES.index(rate)])


def drive_direct(right_mmps: float, left_mmps: float) -> bytes:
    """Wheel speeds in mm/s, clamped to ±500. The OI takes the RIGHT wheel first."""
    return (
        bytes([Opcode.DRIVE_DIRECT])
        + _speed(right_mmps, MAX_WHEEL_MMPS, "right wheel speed")
        + _speed(left_mmps, MAX_WHEEL_MMPS, "left wheel speed")
    )


def drive_pwm(right: float, left: float) -> bytes:
    """Raw wheel duty cycles, clamped to ±255, right wheel first."""
    return bytes([Opcode.DRIVE_PWM]) + _speed(right, MAX_PWM, "right PWM") + _speed(left, MAX_PWM, "left PWM")


def drive(velocity_mmps: float, radius_mm: int) -> bytes:
    """Average speed (clamped to ±500 mm/s) on a turn of ``radius_mm`` (+ = left), or one of the
    special radii: ``RADIUS_STRAIGHT`` (or 0x7FFF), ``RADIUS_SPIN_CW``, ``RADIUS_SPIN_CCW``."""
    if radius_mm not in (RADIUS_STRAIGHT, 0x7FFF):
        _checked(radius_mm, "drive radius (mm)", -MAX_RADIUS_MM, MAX_RADIUS_MM)
    return (
        bytes([Opcode.DRIVE])
        + _speed(velocity_mmps, MAX_WHEEL_MMPS, "drive velocity")
        + (radius_mm & 0xFFFF).to_bytes(2, "big")
    )


def leds(
    *,
    debris: bool = False,
    spot: bool = False,
    dock: bool = False,
    check_robot: bool = False,
    power_colour: int = 0,
    power_intensity: int = 0,
) -> bytes:
    """Power LED colour runs 0 = green to 255 = red; intensity 0 = off to 255."""
    bits = debris | spot << 1 | dock << 2 | check_robot << 3
    return bytes(
        [
            Opcode.LEDS,
            bits,
            _checked(power_colour, "power LED colour"),
            _checked(power_intensity, "power LED intensity"),
        ]
    )


def song(number: int, notes: Sequence[tuple[int, int]]) -> bytes:
    """Store a song: (MIDI note, duration in 1/64 s) pairs; notes outside 31–127 are rests."""
    _checked(number, "song number", 0, SONG_SLOTS - 1)
    _checked(len(notes), "song length (notes)", 1, MAX_SONG_NOTES)
    body = [b for note, duration in notes for b in (_checked(note, "note"), _checked(duration, "duration"))]
    return bytes([Opcode.SONG, number, len(notes), *body])


def play(number: int) -> bytes:
    return bytes([Opcode.PLAY, _checked(number, "song number", 0, SONG_SLOTS - 1)])


def sensors(packet_id: int) -> bytes:
    packet_size(packet_id)
    return bytes([Opcode.SENSORS, packet_id])


def _id_list(opcode: Opcode, ids: Sequence[int]) -> bytes:
    _checked(len(ids), "number of packet ids", 1, 255)
    expand(ids)
    return bytes([opcode, len(ids), *ids])


def query_list(ids: Sequence[int]) -> bytes:
    return _id_list(Opcode.QUERY_LIST, ids)


def stream_frame_bytes(ids: Sequence[int]) -> int:
    """Length of one stream frame: header, count, an id byte per id, the data, the checksum."""
    return 3 + len(ids) + sum(packet_size(p) for p in ids)


def stream_budget(baud_rate: int = DEFAULT_BAUD) -> int:
    """Bytes the link carries in one 15 ms period (10 bits a byte); a longer frame corrupts the stream."""
    return int(STREAM_PERIOD_S * baud_rate / 10)


def stream(ids: Sequence[int], *, baud_rate: int = DEFAULT_BAUD) -> bytes:
    command = _id_list(Opcode.STREAM, ids)
    length, budget = stream_frame_bytes(ids), stream_budget(baud_rate)
    if length > budget:
        raise ValueError(
            f"a stream frame of {length} bytes exceeds the {budget} bytes {baud_rate} baud carries"
        )
    return command


def pause_stream(paused: bool = True) -> bytes:
    """Stop (or restart) the stream without forgetting its packet list."""
    return bytes([Opcode.PAUSE_RESUME_STREAM, 0 if paused else 1])


def resume_stream() -> bytes:
    return pause_stream(False)
