"""Fuzzing the OI emulator's input handling, in process through ``OiEmulator.feed`` (no pty).

Three properties, each on one emulator reused across examples and brought back to a known state
first (``restart``):

(a) any byte stream, cut into reads anywhere, is survived: nothing raises, at most one incomplete
    command is held, and after a resync the emulator answers a well-formed Query List;
(b) a stream of legal commands (opcodes from the table below, each with its exact count of data
    bytes; the values anything, drawn mostly near the spec's ranges), cut anywhere, gets exactly
    the reply bytes, read by read, and the mode, stream list and frame length, pending bytes and
    executed/ignored counts that an independent reference predicts (``Reference``, built from
    tables copied from the spec notes in create2-oi.md, not from ``mailbot.robot.oi``);
(c) what the emulator sends, decoded by the driver's own decoders (``packets.decode_packets`` for
    Query List, ``StreamParser`` + ``packets.base_sensors`` for the stream, as ``Create2`` does),
    is the values the emulator holds.

Resync: the OI has none. An incomplete command waits for its remaining data bytes, whatever they
are, and the longest wait is a Song whose count byte is 255: 512 more bytes. So ``RESYNC`` is 512
bytes of 0xFF. Whatever command is pending, 0xFF completes it harmlessly (as data it is an unknown
packet id, an undefined song slot or baud code, a −1 mm/s drive), and at a command boundary, or in
Off, it is an unknown opcode and is skipped; after it the parser is at a boundary with nothing
held, and a Start then puts the OI in Passive from any mode.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Iterator, Sequence

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mailbot.clock import SimClock
from mailbot.messages import BaseSensors, ChargingState, OiMode, count_delta
from mailbot.robot import oi, packets
from mailbot.robot.stream import StreamParser
from mailbot.sim.emulator import RESET_BANNER, OiEmulator
from mailbot.sim.oi_commands import MAX_PENDING
from mailbot.sim.robot import SensorNoise
from mailbot.sim.station import robot_at_station
from mapping import store
from tests.fuzz.conftest import FUZZ

# ------------------------------------------------------------------ the spec, as tables (create2-oi.md)

#: Data bytes after each opcode; None where the command counts its own (Song: 2N+2; Stream and
#: Query List: N+1).
SPEC_DATA_BYTES: dict[int, int | None] = {
    7: 0, 128: 0, 129: 1, 130: 0, 131: 0, 132: 0, 133: 0, 134: 0, 135: 0, 136: 0, 137: 4, 138: 1,
    139: 3, 140: None, 141: 1, 142: 1, 143: 0, 144: 3, 145: 4, 146: 4, 148: None, 149: None,
    150: 1, 162: 2, 163: 4, 164: 4, 165: 1, 167: 15, 168: 3, 173: 0,
}  # fmt: skip
#: Opcodes the OI runs only in Safe and Full (actuators, LEDs, Play); Start and Reset run in any
#: mode, everything else in Passive, Safe and Full. Off listens only for Start and Reset.
SAFE_FULL_ONLY = frozenset({137, 138, 139, 141, 144, 145, 146, 162, 163, 164})
#: The mode each mode-changing opcode leaves the OI in (Power: asleep, modelled as Off).
MODE_AFTER = {
    128: OiMode.PASSIVE, 130: OiMode.SAFE, 131: OiMode.SAFE, 132: OiMode.FULL, 133: OiMode.OFF,
    134: OiMode.PASSIVE, 135: OiMode.PASSIVE, 136: OiMode.PASSIVE, 143: OiMode.PASSIVE,
    173: OiMode.OFF, 7: OiMode.OFF,
}  # fmt: skip
_TWO_BYTE = {19, 20, 22, 23, 25, 26, 27, 28, 29, 30, 31, 33, *range(39, 45), *range(46, 52), *range(54, 58)}
SIZES = {pid: 2 if pid in _TWO_BYTE else 1 for pid in range(7, 59)}
GROUP_RANGES = {
    0: (7, 26), 1: (7, 16), 2: (17, 20), 3: (21, 26), 4: (27, 34), 5: (35, 42), 6: (7, 42),
    100: (7, 58), 101: (43, 58), 106: (46, 51), 107: (54, 58),
}  # fmt: skip
GROUP_BYTES = {0: 26, 1: 10, 2: 6, 3: 10, 4: 14, 5: 12, 6: 52, 100: 80, 101: 28, 106: 12, 107: 9}
SINGLE_IDS = tuple(range(7, 59))
ALL_IDS = (*GROUP_RANGES, *SINGLE_IDS)


def spec_size(pid: int) -> int:
    """Reply bytes of a packet id; 0 for an id the spec does not define."""
    if pid in GROUP_RANGES:
        first, last = GROUP_RANGES[pid]
        return sum(SIZES[m] for m in range(first, last + 1))
    return SIZES.get(pid, 0)


def test_the_tables_agree_with_the_spec_figures_and_the_code() -> None:
    """The reference tables above are the spec's; the code's are checked against them here."""
    assert {g: spec_size(g) for g in GROUP_RANGES} == GROUP_BYTES
    assert {int(op): n for op, n in oi.DATA_BYTES.items()} == SPEC_DATA_BYTES
    assert {pid: packets.packet_size(pid) for pid in ALL_IDS} == {pid: spec_size(pid) for pid in ALL_IDS}


# ------------------------------------------------------------------ the reference


@dataclasses.dataclass
class Reference:
    """What the spec (and docs/emulator.md where the spec is silent) says an OI does with bytes."""

    mode: OiMode = OiMode.PASSIVE
    stream: tuple[int, ...] = ()
    paused: bool = False
    songs: set[int] = dataclasses.field(default_factory=set)
    executed: int = 0
    ignored: int = 0
    held: bytes = b""

    def run(self, data: bytes) -> list[int]:
        """The reply bytes sent by each command that ``data`` completes (bytes held from before
        first), in order; an incomplete command's bytes are held for the next call."""
        buf = self.held + data
        out: list[int] = []
        i = 0
        while i < len(buf):
            op = buf[i]
            if op not in SPEC_DATA_BYTES or (self.mode is OiMode.OFF and op not in (7, 128)):
                i += 1  # unknown opcode, or Off not listening: skipped
                continue
            length = self._length(buf, i)
            if length is None or i + length > len(buf):
                break
            command = buf[i : i + length]
            i += length
            out.append(self._execute(command))
        self.held = buf[i:]
        return out

    @staticmethod
    def _length(buf: bytes, i: int) -> int | None:
        fixed = SPEC_DATA_BYTES[buf[i]]
        if fixed is not None:
            return 1 + fixed
        if buf[i] == 140:
            return 3 + 2 * buf[i + 2] if i + 2 < len(buf) else None
        return 2 + buf[i + 1] if i + 1 < len(buf) else None

    def _execute(self, command: bytes) -> int:
        op, data = command[0], command[1:]
        if (op in SAFE_FULL_ONLY and self.mode not in (OiMode.SAFE, OiMode.FULL)) or (
            (op == 140 and not (data[0] < 5 and 1 <= data[1] <= 16))
            or (op == 141 and data[0] not in self.songs)
            or (op == 129 and data[0] > 11)
        ):
            self.ignored += 1
            return 0
        self.executed += 1
        if op in MODE_AFTER:
            self.mode = MODE_AFTER[op]
        if op in (7, 133, 173):
            self.stream, self.paused = (), False
        if op == 7:
            self.songs.clear()
            return len(RESET_BANNER)
        if op == 140:
            self.songs.add(data[0])
        if op == 148:
            self.stream, self.paused = tuple(pid for pid in data[1:] if spec_size(pid)), False
        if op == 150:
            self.paused = data[0] == 0
        if op in (142, 149):
            return sum(spec_size(pid) for pid in (data if op == 142 else data[1:]))
        return 0


# ------------------------------------------------------------------ the emulator under test

RESYNC = bytes([0xFF]) * MAX_PENDING
assert MAX_PENDING == 2 + 2 * 255  # Song: number, count 255, 510 note bytes after the opcode


@pytest.fixture(scope="module")
def emulator() -> Iterator[OiEmulator]:
    tmap = store.load("carleton").require_valid()
    robot = robot_at_station(tmap, None, seed=1, clock=SimClock(), noise=SensorNoise.NONE)
    emu = OiEmulator(robot)
    yield emu
    emu.close()


def restart(emu: OiEmulator) -> None:
    """Whatever the previous example left: finish any pending command, Reset, then Start."""
    emu.feed((RESYNC if emu.pending_input else b"") + oi.reset())
    assert (emu.robot.mode, emu.pending_input, emu.stream_ids) == (OiMode.OFF, 0, ())
    emu.feed(oi.start())
    assert emu.robot.mode is OiMode.PASSIVE


class Draw:
    """Numbers read off one Hypothesis-drawn byte string, zeros once it runs out.

    Each test's whole input is one ``st.binary`` draw decoded by this, rather than lists of small
    draws: Hypothesis spends ~40 µs on each list element and ~0.3 ms on each further draw, which
    at 2000 examples would be most of the run. Shrinking still works, on the bytes.
    """

    def __init__(self, raw: bytes) -> None:
        self.raw, self.at = raw, 0

    @property
    def left(self) -> int:
        return len(self.raw) - self.at

    def byte(self) -> int:
        self.at += 1
        return self.raw[self.at - 1] if self.at <= len(self.raw) else 0

    def below(self, n: int) -> int:
        """0 ≤ value < n, n ≤ 65536."""
        return (self.byte() << 8 | self.byte()) % n if n > 256 else self.byte() % n

    def take(self, n: int) -> bytes:
        return bytes(self.byte() for _ in range(n))

    def choice(self, options: Sequence[int]) -> int:
        return options[self.below(len(options))]


def reads(data: bytes, cuts: bytes) -> list[bytes]:
    """``data`` cut into reads: each byte of ``cuts`` a cut point, scaled to ``data``'s length."""
    points = sorted({0, len(data), *(c * len(data) // 256 for c in cuts)})
    return [data[a:b] for a, b in itertools.pairwise(points)]


OPCODES = sorted(SPEC_DATA_BYTES)


def with_opcodes(raw: bytes, inserts: bytes) -> bytes:
    """``raw`` with an opcode inserted for each pair of ``inserts`` bytes (position, which), so that
    commands, not only skipped bytes, get parsed."""
    out, draw = bytearray(raw), Draw(inserts)
    while draw.left >= 2:
        position = draw.byte() * (len(out) + 1) // 256
        out[position:position] = bytes([draw.choice(OPCODES)])
    return bytes(out)


def split(raw: bytes) -> tuple[bytes, bytes]:
    """One draw as (cut points, the rest): its first byte says how many cut points (0–11) follow."""
    draw = Draw(raw)
    cuts = draw.take(min(draw.below(12), draw.left))
    return cuts, raw[draw.at :]


@FUZZ
@given(raw=st.binary(max_size=400))
def test_any_byte_stream_is_survived_and_a_query_answered_after_a_resync(
    emulator: OiEmulator, raw: bytes
) -> None:
    cuts, rest = split(raw)
    inserts = rest[: 2 * (rest[0] % 25)] if rest else b""  # up to 24 (position, opcode) pairs
    data = with_opcodes(rest[len(inserts) + 1 :], inserts)
    restart(emulator)
    for chunk in reads(data, cuts):
        emulator.feed(chunk)
        assert emulator.pending_input <= MAX_PENDING
    frame = emulator.stream_frame()
    if frame is not None:
        assert frame[0] == 19 and sum(frame) & 0xFF == 0
    emulator.feed(RESYNC)
    assert emulator.pending_input == 0
    ids = [35, 7, 43]
    reply = emulator.feed(oi.start() + oi.query_list(ids))
    assert packets.decode_packets(ids, reply)[35] == OiMode.PASSIVE
    assert emulator.robot.mode is OiMode.PASSIVE


def packet_id(draw: Draw) -> int:
    """Mostly a defined id (groups included), sometimes any byte (most of them undefined)."""
    b = draw.byte()
    return ALL_IDS[b % len(ALL_IDS)] if b < 192 else draw.byte()


def legal(draw: Draw) -> bytes:
    """One command read off ``draw``: an opcode from the table with its count of data bytes (Song
    2N+2, Stream and Query List N+1). The values are anything, drawn mostly near the spec's
    ranges so that both sides of each are hit: song slot 0–7 (0–4 defined) with 0–19 notes (1–16),
    baud code 0–15 (0–11), play slot 0–7, up to 15 packet ids, repeats and overlapping groups
    allowed."""
    op = draw.choice(OPCODES)
    count = SPEC_DATA_BYTES[op]
    if op == 140:
        number, notes = draw.below(8), draw.below(20)
        return bytes([op, number, notes]) + draw.take(2 * notes)
    if count is None:  # Stream, Query List
        n = draw.below(16)
        return bytes([op, n, *(packet_id(draw) for _ in range(n))])
    ranged = {129: lambda: draw.below(16), 141: lambda: draw.below(8), 142: lambda: packet_id(draw)}
    if op in ranged:
        return bytes([op, ranged[op]()])
    return bytes([op]) + draw.take(count)


def legal_stream(raw: bytes) -> bytes:
    draw, commands = Draw(raw), bytearray()
    while draw.left > 0:
        commands += legal(draw)
    return bytes(commands)


@FUZZ
@given(raw=st.binary(max_size=220))
def test_legal_commands_get_exactly_the_replies_the_spec_gives(emulator: OiEmulator, raw: bytes) -> None:
    cuts, rest = split(raw)
    restart(emulator)
    reference = Reference()
    executed, ignored = len(emulator.commands), len(emulator.ignored)
    for chunk in reads(legal_stream(rest), cuts):
        expected = sum(reference.run(chunk))
        assert len(emulator.feed(chunk)) == expected
    assert emulator.robot.mode is reference.mode
    assert emulator.stream_ids == reference.stream
    assert emulator.pending_input == len(reference.held)
    frame = emulator.stream_frame()
    if reference.stream and not reference.paused:
        assert frame is not None
        assert len(frame) == 3 + sum(1 + spec_size(pid) for pid in reference.stream)
        assert frame[:2] == bytes([19, (len(frame) - 3) & 0xFF]) and sum(frame) & 0xFF == 0
    else:
        assert frame is None
    assert len(emulator.commands) - executed == reference.executed
    assert len(emulator.ignored) - ignored == reference.ignored


# ------------------------------------------------------------------ (c): the driver's decoders


def packet_list(draw: Draw) -> list[int]:
    """1–8 ids, leaving out any whose packets an earlier one already returns (the driver's
    decoders refuse a packet asked for twice)."""
    kept: list[int] = []
    seen: set[int] = set()
    for _ in range(1 + draw.below(8)):
        pid = draw.choice(ALL_IDS)
        members = set(packets.expand([pid]))
        if not members & seen:
            kept.append(pid)
            seen |= members
    return kept


def base_sensors(draw: Draw) -> BaseSensors:
    """Any BaseSensors the packets can carry (encoders as signed or raw unsigned counts)."""
    flags = draw.byte()
    return BaseSensors(
        left_encoder=draw.below(65536) - 32768 * (flags & 1),
        right_encoder=draw.below(65536) - 32768 * (flags >> 1 & 1),
        bump_left=bool(flags & 4),
        bump_right=bool(flags & 8),
        wheel_drop_left=bool(flags & 16),
        wheel_drop_right=bool(flags & 32),
        cliff=bool(flags & 64),
        home_base=bool(flags & 128),
        light_bumper=(
            draw.below(4096),
            draw.below(4096),
            draw.below(4096),
            draw.below(4096),
            draw.below(4096),
            draw.below(4096),
        ),
        dock_ir=draw.byte(),
        charging_state=ChargingState(draw.below(6)),
        battery_charge_ah=draw.below(65536) / 1000,
        battery_capacity_ah=draw.below(65536) / 1000,
        battery_voltage_v=draw.below(65536) / 1000,
        battery_current_a=(draw.below(65536) - 32768) / 1000,
    )


def state_commands(draw: Draw) -> bytes:
    """A mode and a drive (and maybe a song played), so that 35–42 vary too."""
    speeds = [draw.below(1201) - 600 for _ in range(2)]
    drive = (
        oi.drive_direct(*speeds),
        oi.drive(speeds[0], draw.below(4001) - 2000),
        oi.drive_pwm(speeds[0] * 255 // 600, speeds[1] * 255 // 600),
    )[draw.below(3)]
    song = oi.song(slot := draw.below(5), [(60, 1 + draw.below(64))]) + oi.play(slot)
    return (oi.safe(), oi.full(), oi.start())[draw.below(3)] + drive + song * draw.below(2)


#: What Create2 sends and parses (one parser, reset for each example: it is the costly part).
BASE_STREAM = oi.stream(packets.BASE_SENSOR_IDS)
BASE_PARSER = StreamParser(packets.BASE_SENSOR_IDS)


@FUZZ
@given(raw=st.binary(max_size=80))  # zeros past its end (Draw)
def test_what_the_emulator_sends_decodes_to_what_it_holds(emulator: OiEmulator, raw: bytes) -> None:
    draw = Draw(raw)
    base, setup, ids = base_sensors(draw), state_commands(draw), packet_list(draw)
    restart(emulator)
    assert emulator.feed(setup) == b""
    emulator.latest = base
    members = packets.expand(ids)

    held = emulator.held_values()
    reply = emulator.feed(oi.query_list(ids))
    assert packets.decode_packets(ids, reply) == {m: held[m] for m in members}

    # The driver's stream: StreamParser on the frame, flush() when the line goes quiet, then
    # base_sensors, which is what Create2 hands on.
    emulator.feed(BASE_STREAM)
    frame = emulator.stream_frame()
    assert frame is not None
    parser = BASE_PARSER
    parser.reset()
    decoded = parser.feed(frame) + parser.flush()
    assert len(decoded) == 1 and parser.corrupt == 0
    expected = dataclasses.replace(
        base,
        left_encoder=count_delta(base.left_encoder),
        right_encoder=count_delta(base.right_encoder),
        mode=emulator.robot.mode,
    )
    assert packets.base_sensors(decoded[0]) == expected

    # Any other packet list, streamed: the values are the held ones, distance and angle included.
    emulator.feed(bytes([oi.Opcode.STREAM, len(ids), *ids]))
    held = emulator.held_values()
    frame = emulator.stream_frame()
    assert frame is not None
    parser = StreamParser(ids)
    assert parser.feed(frame) + parser.flush() == [{m: held[m] for m in members}]
    assert held[38] == len(ids) and held[35] == emulator.robot.mode
