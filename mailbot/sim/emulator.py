"""A Create 2 that speaks the Open Interface over a pseudo-terminal, driven by the simulator.

``OiEmulator`` opens a pty pair and behaves, on the slave side (``device``), like the robot's
serial port: a driver opens it with pyserial at 115200 and sends OI bytes; the emulator executes
each command once all its bytes have arrived, moves a ``SimRobot``, and answers Sensors and Query
List requests and the 15 ms stream from the robot's latest ``BaseSensors``.

Time comes from the SimRobot's clock. With a ``MonotonicClock`` the thread started by ``start()``
runs in real time, so a real driver can talk to it; with a ``SimClock`` a test calls ``step()``,
which handles the bytes received and then advances one 15 ms period, deterministically and fast.

Modelled: the mode machine (Off listens only for Start and Reset; Passive ignores motion; Safe
trips to Passive on a cliff, wheel drop or dock, as SimRobot does), Drive, Drive Direct and Drive
PWM (PWM taken as a fraction of 500 mm/s), Sensors, Query List, Stream and Pause/Resume, LEDs,
songs and Play (recorded, not sounded), distance and angle reset on every report, 16-bit
encoders. Not modelled: Seek Dock's docking behaviour and Clean/Spot/Max (they only switch to
Passive), Baud (recorded; a pty has no rate, and a stream over the 115200 budget is not
corrupted), the 5-minute Passive sleep, brushes and vacuum, buttons and schedules (accepted and
ignored), Reset's banner.

Packets with no simulator source are sent as fixed values: wall 8, virtual wall 13, overcurrents
14, dirt 15, unused 16/32/33, buttons 18, wall signal 27 and stasis 58 as 0; temperature 24 as
25 °C; cliff signals 28–31 as 2600 (0 when the cliff sensor fires); the light bumper bits 45 are
the signals 46–51 at or above ``LIGHT_BUMP_THRESHOLD``; the left and right IR characters 52/53
repeat the omni one (17); motor and brush currents 54–57 as 0; song playing 37 as 0.
"""

from __future__ import annotations

import math
import os
import threading
import tty
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from types import TracebackType

import numpy as np

from mailbot.messages import BaseSensors, DriveCommand, OiMode, count_delta
from mailbot.robot import oi, packets
from mailbot.robot.sensor_link import SensorLinkServer
from mailbot.robot.stream import build_frame
from mailbot.sim.robot import SimRobot

PERIOD_S = oi.STREAM_PERIOD_S
LIGHT_BUMP_THRESHOLD = 100
CLIFF_SIGNAL_CLEAR = 2600
TEMPERATURE_C = 25
#: Clean frames kept for tests (``sent_frames``).
FRAME_HISTORY = 4096
#: Falling further than this behind real time restarts the schedule rather than bursting frames.
MAX_LAG_S = 0.1
_MOTION = (oi.Opcode.DRIVE, oi.Opcode.DRIVE_DIRECT, oi.Opcode.DRIVE_PWM)


@dataclass(frozen=True, slots=True)
class Faults:
    """Line faults on the stream output: the chance that each byte is changed, lost, or followed
    by an extra random byte. Sensors and Query List replies are sent clean."""

    corrupt: float = 0.0
    drop: float = 0.0
    insert: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, float | int) and 0.0 <= value <= 1.0):
                raise ValueError(f"fault {f.name}={value} is not a probability between 0 and 1")

    @property
    def any(self) -> bool:
        return bool(self.corrupt or self.drop or self.insert)

    @classmethod
    def parse(cls, text: str) -> Faults:
        """``corrupt=0.01,drop=0.001,insert=0``; an empty string is no faults."""
        names = {f.name for f in fields(cls)}
        values: dict[str, float] = {}
        for item in filter(None, (part.strip() for part in text.split(","))):
            name, sep, number = item.partition("=")
            name = name.strip()
            if not sep or name not in names:
                raise ValueError(f"fault {item!r} is not one of {', '.join(sorted(names))}=PROBABILITY")
            try:
                values[name] = float(number)
            except ValueError:
                raise ValueError(f"fault {name}: {number!r} is not a number") from None
        return cls(**values)

    def apply(self, data: bytes, rng: np.random.Generator) -> bytes:
        """``data`` as the line delivers it."""
        if not self.any:
            return data
        out = bytearray()
        draws = rng.random((len(data), 3))
        for byte, (corrupt, drop, insert) in zip(data, draws, strict=True):
            if drop < self.drop:
                continue
            out.append(byte ^ int(rng.integers(1, 256)) if corrupt < self.corrupt else byte)
            if insert < self.insert:
                out.append(int(rng.integers(0, 256)))
        return bytes(out)


def _fit(packet_id: int, value: int) -> int:
    """Clamp to what the packet's bytes hold (a current or a charge can exceed them)."""
    spec = packets.PACKETS[packet_id]
    bits = 8 * spec.size
    low, high = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if spec.signed else (0, (1 << bits) - 1)
    return max(low, min(high, value))


class OiEmulator:
    """The OI of a Create 2 on a pty, in front of ``robot`` (whose clock sets the pace)."""

    def __init__(
        self,
        robot: SimRobot,
        *,
        faults: Faults | None = None,
        rng: np.random.Generator | None = None,
        link: Path | None = None,
        sensor_link: SensorLinkServer | None = None,
    ) -> None:
        """``link``, when given, is a symlink kept pointing at the current pty (it changes on
        ``replug``), like a udev name for the robot's USB cable. ``sensor_link``, when given, is
        sent each tick's IR voltages and beacon sightings (``mailbot.robot.sensor_link``)."""
        self.sensor_link = sensor_link
        self.robot = robot
        self.clock = robot.clock
        self.faults = faults or Faults()
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self.link = link
        self._lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()
        self.error: BaseException | None = None
        self._master = -1
        self._slave = -1
        self.device = ""
        self._open_pty()
        self._input = bytearray()
        self.stream_ids: tuple[int, ...] = ()
        self.streaming = False
        self.stream_paused = False
        self.silenced = False
        self.unplugged = False
        # What tests look at: the clean stream frames, and every command executed or ignored.
        self.sent_frames: deque[bytes] = deque(maxlen=FRAME_HISTORY)
        self.commands: list[bytes] = []
        self.ignored: list[bytes] = []
        self.dropped_bytes = 0  # unknown opcodes, and output the pty had no room for
        self.leds: tuple[int, int, int] | None = None
        self.songs: dict[int, tuple[tuple[int, int], ...]] = {}
        self.played: list[int] = []
        self.baud_code: int | None = None
        self.seek_dock_requests = 0
        self._requested = (0, 0, 0, 0)  # velocity, radius, right, left (mm/s, mm) of the last drive
        self._next_t = self.clock.now() + PERIOD_S
        self.latest: BaseSensors = robot.read().base
        self._odometry_mark = (self.latest.left_encoder, self.latest.right_encoder)

    # ------------------------------------------------------------------ the pty

    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self.device = os.ttyname(slave)
        if self.link is not None:
            tmp = self.link.with_name(self.link.name + ".tmp")
            tmp.unlink(missing_ok=True)
            tmp.symlink_to(self.device)
            tmp.replace(self.link)

    def _close_pty(self) -> None:
        for fd in (self._master, self._slave):
            if fd >= 0:
                os.close(fd)
        self._master = self._slave = -1

    def unplug(self) -> None:
        """Pull the cable: the pty closes, a client's reads and writes fail. Commands and the
        stream are lost until ``replug``; the robot keeps moving on its last command."""
        with self._lock:
            if not self.unplugged:
                self._close_pty()
                self.unplugged = True
                self._input.clear()

    def replug(self) -> str:
        """A fresh pty (``device`` may name a different path; ``link`` follows it). The OI keeps
        its mode and stream, as a robot does when only the cable was pulled. Returns the path."""
        with self._lock:
            if self.unplugged:
                self._open_pty()
                self.unplugged = False
            return self.device

    def silence(self) -> None:
        """Send nothing (stream or replies) until ``resume``; commands are still executed."""
        with self._lock:
            self.silenced = True

    def resume(self) -> None:
        with self._lock:
            self.silenced = False

    def _write(self, data: bytes) -> None:
        if self.silenced or self.unplugged or not data:
            return
        try:
            written = os.write(self._master, data)
        except BlockingIOError:
            written = 0  # nobody is reading and the pty's buffer is full: the bytes are lost
        except OSError:
            written = 0
        self.dropped_bytes += len(data) - written

    def _read(self) -> None:
        if self.unplugged:
            return
        while True:
            try:
                chunk = os.read(self._master, 4096)
            except (BlockingIOError, OSError):
                return  # EAGAIN: nothing waiting (EIO cannot happen while we hold the slave open)
            if not chunk:
                return
            self._input += chunk

    # ------------------------------------------------------------------ the loop

    def step(self) -> None:
        """Execute the commands received, wait for the next 15 ms tick (at once on a SimClock),
        advance the robot to it and send a stream frame."""
        with self._lock:
            self._read()
            self._execute_input()
        self.clock.sleep_until(self._next_t)
        with self._lock:
            self._read()  # bytes that arrived while waiting count for this tick
            self._execute_input()
            sensed = self.robot.read()
            self.latest = sensed.base
            if self.sensor_link is not None:
                self.sensor_link.publish(sensed.t, self.robot.ir_volts, sensed.beacons)
            now = self.clock.now()
            self._next_t += PERIOD_S
            if self._next_t < now - MAX_LAG_S:
                self._next_t = now + PERIOD_S
            if self.streaming and not self.stream_paused and self.stream_ids:
                frame = build_frame(self.stream_ids, self.packet_values(self.stream_ids))
                self.sent_frames.append(frame)
                self._write(self.faults.apply(frame, self._rng))

    def start(self) -> None:
        """Run ``step()`` in a thread until ``stop()``: meant for a real-time clock."""
        if self._thread is not None:
            raise RuntimeError("the emulator is already running")
        self._stopping.clear()
        self._thread = threading.Thread(target=self._run, name="oi-emulator", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            while not self._stopping.is_set():
                self.step()
        except BaseException as exc:  # kept for the owner to see; the loop ends
            self.error = exc

    def stop(self) -> None:
        thread, self._thread = self._thread, None
        if thread is not None:
            self._stopping.set()
            thread.join()

    def close(self) -> None:
        self.stop()
        with self._lock:
            self._close_pty()
            self.unplugged = True
        if self.sensor_link is not None:
            self.sensor_link.close()
        if self.link is not None and self.link.is_symlink():
            self.link.unlink()

    def __enter__(self) -> OiEmulator:
        self.start()
        return self

    def __exit__(
        self, kind: type[BaseException] | None, value: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    # ------------------------------------------------------------------ commands

    def _execute_input(self) -> None:
        buf = self._input
        while buf:
            try:
                length = oi.command_length(bytes(buf[:3]))
            except ValueError:
                del buf[:1]  # an unknown opcode: the robot ignores the byte
                self.dropped_bytes += 1
                continue
            if length is None or len(buf) < length:
                return  # wait for the rest of the command
            command = bytes(buf[:length])
            del buf[:length]
            if self._execute(command):
                self.commands.append(command)
            else:
                self.ignored.append(command)

    def _execute(self, command: bytes) -> bool:
        """Carry out one whole command; False when the OI ignores it in its mode."""
        op, data, robot = oi.Opcode(command[0]), command[1:], self.robot
        mode = robot.mode
        if op in (oi.Opcode.RESET, oi.Opcode.STOP, oi.Opcode.POWER):
            robot.mode = OiMode.OFF
            self._stop_motion()
            self.streaming = False
            return True
        if op is oi.Opcode.START:
            robot.start()
            self._stop_motion()
            return True
        if mode is OiMode.OFF:
            return False  # Off listens only for Start and Reset
        if op in (oi.Opcode.SAFE, oi.Opcode.CONTROL):
            robot.safe()
            self._stop_motion()
        elif op is oi.Opcode.FULL:
            robot.full()
            self._stop_motion()
        elif op in (oi.Opcode.SEEK_DOCK, oi.Opcode.CLEAN, oi.Opcode.SPOT, oi.Opcode.MAX):
            robot.passive()  # no built-in behaviour is modelled
            self._stop_motion()
            self.seek_dock_requests += op is oi.Opcode.SEEK_DOCK
        elif op in _MOTION:
            if mode not in (OiMode.SAFE, OiMode.FULL):
                return False
            self._drive(op, data)
        elif op is oi.Opcode.SENSORS or op is oi.Opcode.QUERY_LIST:
            ids = tuple(data) if op is oi.Opcode.SENSORS else tuple(data[1:])
            try:
                packets.expand(ids)
            except ValueError:
                return False
            self._write(packets.encode_packets(ids, self.packet_values(ids)))
        elif op is oi.Opcode.STREAM:
            ids = tuple(data[1:])
            try:
                packets.expand(ids)
            except ValueError:
                return False
            self.stream_ids, self.streaming, self.stream_paused = ids, bool(ids), False
        elif op is oi.Opcode.PAUSE_RESUME_STREAM:
            self.stream_paused = data[0] == 0
        elif op is oi.Opcode.LEDS:
            self.leds = (data[0], data[1], data[2])
        elif op is oi.Opcode.SONG:
            notes = data[2:]
            self.songs[data[0]] = tuple((notes[i], notes[i + 1]) for i in range(0, len(notes), 2))
        elif op is oi.Opcode.PLAY:
            if data[0] not in self.songs:
                return False
            self.played.append(data[0])
        elif op is oi.Opcode.BAUD:
            self.baud_code = data[0]
        # Motors, PWM motors, digit and scheduling LEDs, buttons, schedules: accepted, no effect.
        return True

    def _stop_motion(self) -> None:
        self.robot.drive(DriveCommand())
        self._requested = (0, 0, 0, 0)

    def _drive(self, op: oi.Opcode, data: bytes) -> None:
        first = int.from_bytes(data[0:2], "big", signed=True)
        second = int.from_bytes(data[2:4], "big", signed=True)
        limit = packets.MAX_WHEEL_MMPS
        if op is oi.Opcode.DRIVE:
            velocity = max(-limit, min(limit, first))
            radius = int.from_bytes(data[2:4], "big")
            if radius in (oi.RADIUS_STRAIGHT, 0x7FFF):
                right = left = float(velocity)
            elif second == oi.RADIUS_SPIN_CW:
                right, left = -float(velocity), float(velocity)
            elif second == oi.RADIUS_SPIN_CCW:
                right, left = float(velocity), -float(velocity)
            else:
                r = max(-oi.MAX_RADIUS_MM, min(oi.MAX_RADIUS_MM, second))
                half = self.robot.geometry.wheel_base_m * 1000 / 2
                right, left = velocity * (r + half) / r, velocity * (r - half) / r
                peak = max(abs(right), abs(left))
                if peak > limit:  # the firmware keeps the turn and slows both wheels
                    right, left = right * limit / peak, left * limit / peak
            self._requested = (velocity, second, round(right), round(left))
        else:
            if op is oi.Opcode.DRIVE_PWM:
                scale = limit / oi.MAX_PWM
                first, second = round(first * scale), round(second * scale)
            right = float(max(-limit, min(limit, first)))
            left = float(max(-limit, min(limit, second)))
            self._requested = (round((right + left) / 2), 0, round(right), round(left))
        self.robot.drive(
            DriveCommand.from_wheels(left / 1000, right / 1000, self.robot.geometry.wheel_base_m)
        )

    # ------------------------------------------------------------------ sensor packets

    def packet_values(self, ids: tuple[int, ...]) -> dict[int, int]:
        """Every packet that ``ids`` return, from the latest BaseSensors but the mode, which is
        the robot's now (distance and angle, if asked for, count from their previous report)."""
        members = packets.expand(ids)
        values = dict(base_packet_values(self.latest))
        values.update(
            {
                35: int(self.robot.mode),  # a mode command takes effect at once
                36: self.played[-1] if self.played else 0,
                38: len(self.stream_ids),
                39: self._requested[0],
                40: self._requested[1],
                41: self._requested[2],
                42: self._requested[3],
            }
        )
        if 19 in members or 20 in members:
            left, right = self.latest.left_encoder, self.latest.right_encoder
            d_left = count_delta(left, self._odometry_mark[0])
            d_right = count_delta(right, self._odometry_mark[1])
            self._odometry_mark = (left, right)
            geometry = self.robot.geometry
            mm = geometry.metres_per_count * 1000
            values[19] = round((d_left + d_right) / 2 * mm)
            values[20] = round(
                math.degrees((d_right - d_left) * geometry.metres_per_count / geometry.wheel_base_m)
            )
        return {pid: _fit(pid, values[pid]) for pid in members}


def base_packet_values(base: BaseSensors) -> Mapping[int, int]:
    """Packet values (OI units) for a BaseSensors: the inverse of ``packets.base_sensors``, plus the
    fixed values of packets the simulator has no source for. Distance and angle (19, 20) are 0
    here; the emulator fills them in from the encoders."""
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
        43: base.left_encoder,
        44: base.right_encoder,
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
