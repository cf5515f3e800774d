"""A Create 2 that speaks the Open Interface over a pseudo-terminal, driven by the simulator.

``OiEmulator`` opens a pty pair and behaves, on the slave side (``device``), like the robot's
serial port: a driver opens it with pyserial at 115200 and sends OI bytes; the emulator executes
each command once all its bytes have arrived, moves a ``SimRobot``, and answers Sensors and Query
List requests and the 15 ms stream from the robot's latest ``BaseSensors``. ``feed(data)`` is the
same input handling without the pty, for tests: it returns the replies.

How bytes become commands, in which modes each command runs, and how sensor values become reply
bytes is ``mailbot.sim.oi_commands``: unknown opcodes are skipped, an incomplete command waits for
the rest of its bytes, and in Off only Start and Reset are listened for.

Time comes from the SimRobot's clock. With a ``MonotonicClock`` the thread started by ``start()``
runs in real time, so a real driver can talk to it; with a ``SimClock`` a test calls ``step()``,
which handles the bytes received and then advances one 15 ms period, deterministically and fast.

Modelled: the mode machine (Off listens only for Start and Reset; Passive ignores motion, LEDs
and Play; Safe trips to Passive on a cliff, wheel drop or dock, as SimRobot does), Drive, Drive
Direct and Drive PWM (PWM taken as a fraction of 500 mm/s), Sensors, Query List, Stream and
Pause/Resume, LEDs, songs and Play (recorded, not sounded; packet 37 reads 1 while a song would
be playing), distance and angle reset on every report, 16-bit encoders, Reset's banner. Not
modelled: Seek Dock's docking behaviour and Clean/Spot/Max (they only switch to Passive), Baud
(recorded; a pty has no rate, and a stream over the 115200 budget is not corrupted), Power's
sleep (it is Off until the next Start), the 5-minute Passive sleep, brushes and vacuum, buttons
and schedules (accepted and ignored). The packets with no simulator source are sent as the
fixed values listed in ``mailbot.sim.oi_commands``.
"""

from __future__ import annotations

import math
import os
import threading
import tty
from collections import deque
from dataclasses import dataclass, fields
from pathlib import Path
from types import TracebackType

import numpy as np

from mailbot.errors import MailbotError
from mailbot.messages import BaseSensors, DriveCommand, OiMode, count_delta
from mailbot.robot import oi
from mailbot.robot.sensor_link import SensorLinkServer
from mailbot.robot.stream import HEADER, checksum
from mailbot.sim.oi_commands import (
    MEMBERS,
    RUNS_IN,
    CommandReader,
    base_packet_values,
    drive_request,
    encode_values,
    fit,
    known_ids,
    reply_members,
)
from mailbot.sim.robot import SimRobot

__all__ = [
    "FRAME_HISTORY",
    "MAX_LAG_S",
    "PERIOD_S",
    "RESET_BANNER",
    "Faults",
    "OiEmulator",
    "base_packet_values",  # defined in oi_commands since the split; imported from here too
]

PERIOD_S = oi.STREAM_PERIOD_S
#: Clean frames kept for tests (``sent_frames``).
FRAME_HISTORY = 4096
#: Falling further than this behind real time restarts the schedule rather than bursting frames.
MAX_LAG_S = 0.1
_MOTION = (oi.Opcode.DRIVE, oi.Opcode.DRIVE_DIRECT, oi.Opcode.DRIVE_PWM)
_MODE_CHANGES = (oi.Opcode.SEEK_DOCK, oi.Opcode.CLEAN, oi.Opcode.SPOT, oi.Opcode.MAX)
#: What Reset prints, as the robot does while it boots: an abridged banner in the real one's shape
#: (the spec's example firmware version; a driver should look only for the ``r3_robot`` line).
RESET_BANNER = (
    b"bl-start\r\nSTR730\r\nRoomba by iRobot!\r\nr3_robot/tags/release-3.3.0\r\nbattery-current-zero 256\r\n"
)
#: A song note's duration unit (Song 140: durations in 1/64 s).
NOTE_TICK_S = 1 / 64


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
        self._reader = CommandReader()
        self._capture: bytearray | None = None  # feed()'s replies, instead of the pty
        self.stream_ids: tuple[int, ...] = ()
        self.streaming = False
        self.stream_paused = False
        self.silenced = False
        self.unplugged = False
        # What tests look at: the clean stream frames, and every command executed or ignored.
        self.sent_frames: deque[bytes] = deque(maxlen=FRAME_HISTORY)
        self.commands: list[bytes] = []
        self.ignored: list[bytes] = []
        self._lost_output = 0  # bytes the pty had no room for
        self.leds: tuple[int, int, int] | None = None
        self.songs: dict[int, tuple[tuple[int, int], ...]] = {}
        self.played: list[int] = []
        self.baud_code: int | None = None  # None: the default, 115200
        self.seek_dock_requests = 0
        self.resets = 0
        self._requested = (0, 0, 0, 0)  # velocity, radius, right, left (mm/s, mm) of the last drive
        self._song_number = 0  # the last song played (packet 36)
        self._song_end_t = -math.inf  # when it stops playing (packet 37)
        self._next_t = self.clock.now() + PERIOD_S
        self.latest: BaseSensors = robot.read().base
        self._base_values: tuple[BaseSensors | None, dict[int, int]] = (None, {})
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
            try:
                tmp.unlink(missing_ok=True)
                tmp.symlink_to(self.device)
                tmp.replace(self.link)
            except OSError as exc:
                self._close_pty()
                raise MailbotError(
                    f"{self.link}: cannot make the device link: {exc.strerror or exc}"
                ) from None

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
                self._reader.clear()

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

    @property
    def dropped_bytes(self) -> int:
        """Input bytes skipped (unknown opcodes, and in Off all but Start and Reset), and output
        the pty had no room for because nobody was reading."""
        return self._reader.skipped + self._lost_output

    @property
    def pending_input(self) -> int:
        """Bytes received that do not yet make a whole command (at most ``oi_commands.MAX_PENDING``)."""
        return self._reader.pending

    def _write(self, data: bytes) -> None:
        if self.silenced or not data:
            return
        if self._capture is not None:
            self._capture += data
            return
        if self.unplugged:
            return
        try:
            written = os.write(self._master, data)
        except BlockingIOError:
            written = 0  # nobody is reading and the pty's buffer is full: the bytes are lost
        except OSError:
            written = 0
        self._lost_output += len(data) - written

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
            self._reader.add(chunk)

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
            frame = self.stream_frame()
            if frame is not None:
                self.sent_frames.append(frame)
                self._write(self.faults.apply(frame, self._rng))

    def feed(self, data: bytes) -> bytes:
        """Take ``data`` as received on the serial line and run every command it completes, in
        process: no pty, no clock. Returns what those commands sent back (Sensors and Query List
        replies, Reset's banner), which then does not go to the pty; stream frames are ``step()``'s
        (or ``stream_frame()``'s). Bytes of an incomplete command wait for the next call."""
        with self._lock:
            self._capture = bytearray()
            try:
                self._reader.add(data)
                self._execute_input()
                return bytes(self._capture)
            finally:
                self._capture = None

    def stream_frame(self) -> bytes | None:
        """The stream frame due now, ``[19][N][id][data…]…[checksum]``, None when no stream runs.
        It reports distance and angle, so they count again from zero. N is one byte: a packet list
        whose data passes 255 bytes (only possible by repeating ids) wraps it, and no driver can
        parse such a frame; the spec's limit is lower still, 172 bytes a frame at 115200 baud."""
        with self._lock:
            if not (self.streaming and not self.stream_paused and self.stream_ids):
                return None
            values = self.packet_values(self.stream_ids)
            body = b"".join(bytes([pid]) + encode_values(MEMBERS[pid], values) for pid in self.stream_ids)
            frame = bytes([HEADER, len(body) & 0xFF]) + body
            return frame + bytes([checksum(frame)])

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
        while (command := self._reader.next(self.robot.mode)) is not None:
            if self._execute(command):
                self.commands.append(command)
            else:
                self.ignored.append(command)

    def _execute(self, command: bytes) -> bool:
        """Carry out one whole command; False when the OI ignores it (in its mode, or a value the
        spec does not define)."""
        op, data, robot = oi.Opcode(command[0]), command[1:], self.robot
        if robot.mode not in RUNS_IN[op]:
            return False
        if op is oi.Opcode.RESET:
            self._reset()
        elif op in (oi.Opcode.STOP, oi.Opcode.POWER):
            robot.mode = OiMode.OFF  # Power: asleep, which here is Off until the next Start
            self._stop_motion()
            self._end_stream()
        elif op is oi.Opcode.START:
            robot.start()
            self._stop_motion()
        elif op in (oi.Opcode.SAFE, oi.Opcode.CONTROL):
            robot.safe()
            self._stop_motion()
        elif op is oi.Opcode.FULL:
            robot.full()
            self._stop_motion()
        elif op in _MODE_CHANGES:
            robot.passive()  # no built-in behaviour is modelled
            self._stop_motion()
            self.seek_dock_requests += op is oi.Opcode.SEEK_DOCK
        elif op in _MOTION:
            self._drive(command)
        elif op is oi.Opcode.SENSORS or op is oi.Opcode.QUERY_LIST:
            ids = data if op is oi.Opcode.SENSORS else data[1:]
            self._write(self._reply(ids))
        elif op is oi.Opcode.STREAM:
            self.stream_ids = known_ids(data[1:])
            self.streaming, self.stream_paused = bool(self.stream_ids), False
        elif op is oi.Opcode.PAUSE_RESUME_STREAM:
            self.stream_paused = data[0] == 0
        elif op is oi.Opcode.LEDS:
            self.leds = (data[0], data[1], data[2])
        elif op is oi.Opcode.SONG:
            return self._store_song(data)
        elif op is oi.Opcode.PLAY:
            return self._play(data[0])
        elif op is oi.Opcode.BAUD:
            if data[0] >= len(oi.BAUD_RATES):
                return False
            self.baud_code = data[0]
        # Motors, PWM motors, digit and scheduling LEDs, buttons, schedules: accepted, no effect.
        return True

    def _reset(self) -> None:
        """As if the battery were pulled and put back: Off, the stream, songs, LEDs and baud rate
        forgotten, and the boot banner printed."""
        self.robot.mode = OiMode.OFF
        self._stop_motion()
        self._end_stream()
        self.songs.clear()
        self.leds = None
        self.baud_code = None
        self._song_number, self._song_end_t = 0, -math.inf
        self.resets += 1
        self._write(RESET_BANNER)

    def _end_stream(self) -> None:
        self.stream_ids, self.streaming, self.stream_paused = (), False, False

    def _store_song(self, data: bytes) -> bool:
        number, count, notes = data[0], data[1], data[2:]
        if number >= oi.SONG_SLOTS or not 1 <= count <= oi.MAX_SONG_NOTES:
            return False  # read whole (2N data bytes) but outside the spec's ranges
        self.songs[number] = tuple((notes[i], notes[i + 1]) for i in range(0, len(notes), 2))
        return True

    def _play(self, number: int) -> bool:
        song = self.songs.get(number)
        if song is None:
            return False
        self.played.append(number)
        self._song_number = number
        self._song_end_t = self.clock.now() + sum(duration for _, duration in song) * NOTE_TICK_S
        return True

    def _stop_motion(self) -> None:
        self.robot.drive(DriveCommand())
        self._requested = (0, 0, 0, 0)

    def _drive(self, command: bytes) -> None:
        wheel_base_m = self.robot.geometry.wheel_base_m
        request = drive_request(command, wheel_base_m * 1000)
        self._requested = (request.velocity, request.radius, request.right, request.left)
        self.robot.drive(DriveCommand.from_wheels(request.left_mps, request.right_mps, wheel_base_m))

    # ------------------------------------------------------------------ sensor packets

    def _reply(self, ids: bytes) -> bytes:
        """A Sensors or Query List reply: each id's data in request order, a repeated id repeated,
        an id the spec does not define left out (it returns nothing)."""
        return encode_values(reply_members(ids), self.packet_values(tuple(ids)))

    def held_values(self) -> dict[int, int]:
        """Every single packet (7–58) as a report now would send it, without reporting: from the
        latest BaseSensors but the mode, which is the robot's now, and the OI's own state (song,
        stream, requested drive); distance and angle count from their previous report."""
        return {**self._sensor_values(), **self._own_values()}

    def packet_values(self, ids: tuple[int, ...]) -> dict[int, int]:
        """The value of every packet that ``ids`` return (groups expanded, unknown ids left out), as
        ``held_values``; reporting distance or angle (19, 20) starts them again from zero."""
        members = reply_members(ids)
        sensed, own = self._sensor_values(), self._own_values()
        if 19 in members or 20 in members:
            self._odometry_mark = (self.latest.left_encoder, self.latest.right_encoder)
        return {m: own[m] if m in own else sensed[m] for m in members}

    def _sensor_values(self) -> dict[int, int]:
        if self._base_values[0] is not self.latest:  # the conversion, once per reading
            fitted = {pid: fit(pid, v) for pid, v in base_packet_values(self.latest).items()}
            self._base_values = (self.latest, fitted)
        return self._base_values[1]

    def _own_values(self) -> dict[int, int]:
        """Distance and angle since their last report, the mode now, and what the OI itself keeps."""
        left, right = self.latest.left_encoder, self.latest.right_encoder
        d_left, d_right = (
            count_delta(left, self._odometry_mark[0]),
            count_delta(right, self._odometry_mark[1]),
        )
        geometry = self.robot.geometry
        own = {
            19: round((d_left + d_right) / 2 * geometry.metres_per_count * 1000),
            20: round(math.degrees((d_right - d_left) * geometry.metres_per_count / geometry.wheel_base_m)),
            35: int(self.robot.mode),  # a mode command takes effect at once
            36: self._song_number,
            37: int(self.clock.now() < self._song_end_t),
            38: len(self.stream_ids),
            39: self._requested[0],
            40: self._requested[1],
            41: self._requested[2],
            42: self._requested[3],
        }
        return {pid: fit(pid, value) for pid, value in own.items()}
