"""The Create 2 serial driver: the ``Robot`` that the one loop drives on the real robot.

``Create2`` opens the OI's serial port, starts the robot in the requested mode, streams
``packets.BASE_SENSOR_IDS`` and turns the stream into ``SensorFrame``s; ``drive`` sends Drive Direct.
It keeps the link alive by itself, on the caller's thread and with no thread of its own, so the
caller's loop must keep calling ``read()`` (or ``service()``) — the runner does every 15 ms:

- stream watchdog: no valid frame for ``stream_timeout_s`` re-sends Start, the mode and Stream;
- motion watchdog: a non-zero drive not renewed within ``motion_timeout_s`` is replaced by a stop
  (the OI itself has no command timeout);
- blind stop: while no valid frame has come for ``stream_timeout_s``, ``drive`` sends a stop in
  place of a moving command, so a robot whose stream has stopped does not drive on stale sensors;
- reconnection: a ``SerialException`` or ``OSError`` closes the port and reopens its path (a
  symlink is resolved afresh each time) with a growing backoff, then starts the robot again.

While the link is down ``read()`` returns the last BaseSensors (with the current time) for up to
``disconnected_timeout_s``, then raises ``MailbotError``; whether the wheels are moving is unknown
meanwhile (the robot keeps its last command), and the restart on reconnection stops them.
``close()`` stops the wheels, pauses the stream and leaves the robot in Passive so it charges.
Signal handling is the caller's: a SIGTERM handler should end the loop, which then calls ``close()``.
Odometry is perception's: the driver passes the encoder counts on as they come. See docs/create2.md.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import serial

from mailbot.clock import Clock
from mailbot.config import Config
from mailbot.errors import MailbotError
from mailbot.messages import STOP, BaseSensors, DriveCommand, OiMode, SensorFrame
from mailbot.robot import oi, packets
from mailbot.robot.consistency import ConsistencyGate
from mailbot.robot.stream import StreamParser

#: Errors that mean the serial link is gone (SerialTimeoutException is a SerialException).
LINK_ERRORS = (serial.SerialException, OSError)
#: The song slot ``beep()`` stores its note in (the OI has slots 0–3).
BEEP_SLOT = 3
#: Reads a single ``read()`` call makes at most, so a babbling line cannot hold the caller.
MAX_READS_PER_CALL = 64


class SerialLink(Protocol):
    """What the driver needs of a pyserial ``Serial`` (a fake one stands in for it in tests)."""

    @property
    def in_waiting(self) -> int: ...

    def read(self, size: int = 1) -> bytes: ...

    def write(self, data: bytes, /) -> int | None: ...

    def flush(self) -> None: ...

    def close(self) -> None: ...


@dataclass(frozen=True, slots=True)
class DriverTiming:
    """The driver's timeouts, in seconds."""

    #: A pyserial read waits this long for a byte; a read that gets none marks the line quiet.
    read_timeout_s: float = 0.005
    write_timeout_s: float = 0.1
    #: ``read()`` waits this long for the first frame after ``connect()``.
    first_frame_timeout_s: float = 1.0
    stream_timeout_s: float = 0.2
    motion_timeout_s: float = 0.2
    #: ``read()`` raises once the port has been gone this long.
    disconnected_timeout_s: float = 2.0
    #: Reopening is tried after the first delay, which doubles up to the second.
    reconnect_backoff_s: tuple[float, float] = (0.02, 0.5)


def open_serial(path: str, timing: DriverTiming) -> SerialLink:
    """The port at ``path`` (a symlink resolved now, as udev may have repointed it), 115200 8N1."""
    port: SerialLink = serial.Serial(
        os.path.realpath(path),
        oi.DEFAULT_BAUD,
        timeout=timing.read_timeout_s,
        write_timeout=timing.write_timeout_s,
    )
    return port


def _is_moving(command: DriveCommand) -> bool:
    return command.linear_mps != 0.0 or command.angular_radps != 0.0


class Create2:
    """A Create 2 on a serial port, as a ``Robot`` (``read``, ``drive``, ``set_mode``).

    ``port`` is a device path, or an open serial-like object (tests); the driver cannot reopen an
    object, so with one a lost link ends in ``MailbotError`` after ``disconnected_timeout_s``.
    ``opener`` replaces pyserial for a path. Counters: ``frames``, ``corrupt``, ``unconfirmed`` and
    ``skipped_bytes`` from the stream parser; ``bad_values`` (frames whose values ``packets.base_sensors``
    refused, e.g. an unknown charging state: the previous frame is kept); ``reconnects``;
    ``stream_restarts``; ``motion_stops`` (stops sent by the motion watchdog); ``blind_stops``
    (moving commands refused because the stream was stale); ``gate.held`` and ``gate.confirmed``
    (checksum-valid frames the robot could not have sent, and changes confirmed by the next frame:
    ``mailbot.robot.consistency``).
    """

    def __init__(
        self,
        port: str | SerialLink,
        *,
        clock: Clock,
        config: Config | None = None,
        mode: OiMode = OiMode.FULL,
        timing: DriverTiming | None = None,
        opener: Callable[[str, DriverTiming], SerialLink] = open_serial,
        mode_report_offset: int = 0,
    ) -> None:
        self._reopenable = isinstance(port, str)
        self.path: str = (
            port if isinstance(port, str) else str(getattr(port, "port", None) or "serial object")
        )
        self._given: SerialLink | None = None if isinstance(port, str) else port
        self.clock = clock
        self.config = config or Config()
        self.mode = mode
        self.timing = timing or DriverTiming()
        self._opener = opener
        self._mode_report_offset = mode_report_offset
        self.parser = StreamParser(packets.BASE_SENSOR_IDS)
        self.gate = ConsistencyGate()
        self._port: SerialLink | None = None
        self._closed = False
        self._started = False  # connect() has been called
        self._latest: BaseSensors | None = None
        self._last_frame_t = 0.0  # when the last valid frame (or a (re)start) was
        self._fresh_t = 0.0  # when the last valid frame was
        self._blind = False  # drive() is holding the wheels because the stream is stale
        self.blind_stops = 0  # moving commands replaced by a stop because the stream was stale
        self._disconnected_t: float | None = None
        self._next_attempt_t = 0.0
        self._backoff_s = self.timing.reconnect_backoff_s[0]
        self._command: DriveCommand = STOP
        self._command_t = 0.0
        self._wheels_commanded = False  # the last command sent was non-zero
        self.bad_values = 0
        self.reconnects = 0
        self.stream_restarts = 0
        self.motion_stops = 0

    # ------------------------------------------------------------------ counters and state

    @property
    def frames(self) -> int:
        return self.parser.frames

    @property
    def corrupt(self) -> int:
        return self.parser.corrupt

    @property
    def unconfirmed(self) -> int:
        return self.parser.unconfirmed

    @property
    def skipped_bytes(self) -> int:
        return self.parser.skipped_bytes

    @property
    def connected(self) -> bool:
        return self._port is not None

    @property
    def latest(self) -> BaseSensors | None:
        """The newest BaseSensors decoded, None before the first frame."""
        return self._latest

    # ------------------------------------------------------------------ connecting

    def connect(self) -> None:
        """Open the port and start the robot: Start, the mode, Stream of the base sensors."""
        if self._closed:
            raise MailbotError(f"{self.path}: the Create 2 driver was closed")
        if self._port is not None:
            return
        self._started = True
        if self._given is not None:
            self._port, self._given = self._given, None
        else:
            try:
                self._port = self._opener(self.path, self.timing)
            except LINK_ERRORS as exc:
                raise MailbotError(
                    f"{self.path}: cannot open the Create 2's serial port: {_reason(exc)}"
                ) from None
        self._start_robot()
        if self._port is None:
            raise MailbotError(f"{self.path}: the Create 2's serial port failed as it was started")

    def _start_robot(self) -> None:
        """Start, the mode and Stream; the stream watchdog counts from now."""
        self.parser.reset()
        self._last_frame_t = self.clock.now()
        self._send(self._mode_bytes(self.mode, from_off=True) + self._stream_bytes())

    def _mode_bytes(self, mode: OiMode, *, from_off: bool) -> bytes:
        if mode is OiMode.OFF:
            return oi.stop()
        if mode is OiMode.PASSIVE:
            return oi.passive()
        return (oi.start() if from_off else b"") + oi.set_mode(mode)

    def _stream_bytes(self) -> bytes:
        return oi.stream(packets.BASE_SENSOR_IDS) if self.mode is not OiMode.OFF else b""

    def close(self) -> None:
        """Stop the wheels, pause the stream, go Passive (so the battery charges) and close the port.

        Idempotent and never raises on a dead link, so a SIGTERM path may call it at any time
        (from the loop's thread: the driver is not thread-safe).
        """
        if self._closed:
            return
        self._closed = True
        port, self._port = self._port, None
        self._given = None
        if port is None:
            return
        try:
            port.write(oi.drive_direct(0, 0) + oi.pause_stream() + oi.passive())
            port.flush()
        except LINK_ERRORS:
            pass
        finally:
            _close_quietly(port)
        self._wheels_commanded = False

    def __enter__(self) -> Create2:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ the Robot protocol

    def read(self) -> SensorFrame:
        """The newest base sensors, stamped with the clock's time; runs the watchdogs.

        Before the first frame it waits up to ``first_frame_timeout_s``. While the link is down it
        returns the last BaseSensors, and raises once the link has been gone for
        ``disconnected_timeout_s``.
        """
        self.service()
        if self._latest is None:
            self._wait_for_first_frame()
        down = self._disconnected_t
        if down is not None and self.clock.now() - down > self.timing.disconnected_timeout_s:
            raise MailbotError(
                f"{self.path}: lost the Create 2 for {self.clock.now() - down:.1f} s and could not reopen it"
            )
        assert self._latest is not None
        return SensorFrame(self.clock.now(), self._latest)

    def drive(self, command: DriveCommand) -> None:
        """Drive Direct with ``command``'s wheel speeds (the OI takes the right wheel first).

        While the stream is stale (no valid frame for ``stream_timeout_s``) the wheels are sent a
        stop instead: the caller is steering on sensors that no longer come, and the robot has no
        timeout of its own. The command takes effect again with the next valid frame.
        """
        now = self.clock.now()
        self._command, self._command_t = command, now
        if _is_moving(command) and now - self._fresh_t > self.timing.stream_timeout_s:
            if self._wheels_commanded or not self._blind:
                self.blind_stops += 1
            self._blind = True
            self._wheels_commanded = False
            self._send(oi.drive_direct(0, 0))
            return
        self._blind = False
        self._wheels_commanded = _is_moving(command)
        self._send(self._drive_bytes(command))

    def seek_dock(self) -> None:
        """The robot's own docking behaviour (it switches the OI to Passive as it starts)."""
        self._wheels_commanded = False
        self._command = STOP
        self.mode = OiMode.PASSIVE
        self._send(oi.seek_dock())

    def leds(self, *, dock: bool = False, check_robot: bool = False, power: tuple[int, int] = (0, 0)) -> None:
        """The dock and check-robot LEDs, and the power LED as (colour 0 green–255 red, intensity)."""
        self._send(
            oi.leds(dock=dock, check_robot=check_robot, power_colour=power[0], power_intensity=power[1])
        )

    def song(self, number: int, notes: list[tuple[int, int]]) -> None:
        """Store a song: (MIDI note, duration in 1/64 s) pairs."""
        self._send(oi.song(number, notes))

    def play(self, number: int) -> None:
        """Play a stored song (the OI plays only in Safe or Full mode)."""
        self._send(oi.play(number))

    def beep(self) -> None:
        """A short A5 beep, stored in the last song slot."""
        self._send(oi.song(BEEP_SLOT, [(81, 8)]) + oi.play(BEEP_SLOT))

    def set_mode(self, mode: OiMode) -> None:
        """Switch the OI's mode (Start first when the robot is, or may be, Off).

        Every mode change stops the wheels. Off (Stop) also ends the stream, and the stream
        watchdog rests until another mode is set.
        """
        robot_off = self.mode is OiMode.OFF or self._latest is None or self._latest.mode is OiMode.OFF
        was_off = self.mode is OiMode.OFF
        self.mode = mode
        self._wheels_commanded = False
        self._command = STOP
        payload = self._mode_bytes(mode, from_off=robot_off)
        if was_off and mode is not OiMode.OFF:
            payload += self._stream_bytes()
            self._last_frame_t = self.clock.now()
        self._send(payload)

    def service(self) -> None:
        """The link's upkeep without a frame: read and decode what arrived, run the watchdogs,
        reconnect. ``read()`` calls it; a caller that reads less often than every
        ``motion_timeout_s`` should call it in between."""
        if self._closed:
            raise MailbotError(f"{self.path}: the Create 2 driver was closed")
        if not self._started:
            self.connect()
        if self._port is None:
            self._try_reconnect()
        if self._port is not None:
            self._receive()
        now = self.clock.now()
        streaming = self._port is not None and self.mode is not OiMode.OFF
        if streaming and now - self._last_frame_t > self.timing.stream_timeout_s:
            self.stream_restarts += 1
            self._start_robot()
            # The mode change stops the wheels too; drive() holds them until frames return.
            if self._wheels_commanded:
                self._wheels_commanded = False
                self.blind_stops += 1
                self._send(oi.drive_direct(0, 0))
        if self._wheels_commanded and now - self._command_t > self.timing.motion_timeout_s:
            self._wheels_commanded = False
            self._command = STOP
            self.motion_stops += 1
            self._send(oi.drive_direct(0, 0))

    # ------------------------------------------------------------------ internals

    def _drive_bytes(self, command: DriveCommand) -> bytes:
        left, right = command.wheel_speeds(self.config.robot.wheel_base_m)
        return oi.drive_direct(right * 1000, left * 1000)

    def _wait_for_first_frame(self) -> None:
        deadline = self.clock.now() + self.timing.first_frame_timeout_s
        while self._latest is None:
            now = self.clock.now()
            if now >= deadline:
                raise MailbotError(
                    f"{self.path}: no sensor stream from the Create 2 within "
                    f"{self.timing.first_frame_timeout_s:g} s (is it on, and is this its port?)"
                )
            self.service()
            self.clock.sleep_until(now + self.timing.read_timeout_s)

    def _receive(self) -> None:
        """Read until the line is quiet, feed the parser and keep the newest decodable frame."""
        port = self._port
        assert port is not None
        newest: list[dict[int, int]] = []
        try:
            for _ in range(MAX_READS_PER_CALL):
                waiting = port.in_waiting
                chunk = port.read(waiting or 1)  # waits up to the read timeout only when nothing is waiting
                if not chunk:
                    newest += self.parser.flush()
                    break
                newest += self.parser.feed(chunk)
        except LINK_ERRORS:
            self._lose_link()
        now = self.clock.now()
        for values in newest:
            try:
                base = packets.base_sensors(values, mode_report_offset=self._mode_report_offset)
            except ValueError:
                self.bad_values += 1
                continue
            if self.gate.offer(values, now) is not None:
                self._latest = base
                self._last_frame_t = self._fresh_t = now

    def _send(self, data: bytes) -> None:
        if self._port is None or not data:
            return
        try:
            self._port.write(data)
        except LINK_ERRORS:
            self._lose_link()

    def _lose_link(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            _close_quietly(port)
        if self._disconnected_t is None:
            now = self.clock.now()
            self._disconnected_t = now
            self._backoff_s = self.timing.reconnect_backoff_s[0]
            self._next_attempt_t = now + self._backoff_s

    def _try_reconnect(self) -> None:
        now = self.clock.now()
        if not self._reopenable or self._disconnected_t is None or now < self._next_attempt_t:
            return
        try:
            self._port = self._opener(self.path, self.timing)
        except LINK_ERRORS:
            self._backoff_s = min(self._backoff_s * 2, self.timing.reconnect_backoff_s[1])
            self._next_attempt_t = now + self._backoff_s
            return
        self._disconnected_t = None
        self.reconnects += 1
        self.gate.reset()
        self._start_robot()


def _close_quietly(port: SerialLink) -> None:
    with contextlib.suppress(*LINK_ERRORS):
        port.close()


def _reason(exc: BaseException) -> str:
    """One line: pyserial's messages repeat the path around the errno text, so use the errno's."""
    if isinstance(exc, OSError) and isinstance(exc.errno, int):
        return os.strerror(exc.errno)
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__
