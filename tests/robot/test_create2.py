"""The Create 2 driver: against the OI emulator on a real pty in real time (short runs), and against
a fake serial object on a SimClock where the test is about exact bytes or exact timing."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import serial

from mailbot.clock import MonotonicClock, SimClock
from mailbot.config import Config
from mailbot.errors import MailbotError
from mailbot.messages import BaseSensors, ChargingState, DriveCommand, OiMode
from mailbot.robot import oi, packets
from mailbot.robot.create2 import Create2, DriverTiming
from mailbot.robot.stream import StreamParser, build_frame
from mailbot.sim.emulator import Faults, OiEmulator, base_packet_values
from mailbot.sim.robot import SensorNoise
from mailbot.sim.station import robot_at_station
from mapping import store
from mapping.model import TunnelMap

PERIOD_S = 0.015
WHEEL_BASE_M = Config().robot.wheel_base_m


@pytest.fixture(scope="module")
def tmap() -> TunnelMap:
    return store.load("carleton").require_valid()


def real_emulator(tmap: TunnelMap, *, faults: Faults | None = None, link: Path | None = None) -> OiEmulator:
    robot = robot_at_station(tmap, None, seed=1, clock=MonotonicClock(), noise=SensorNoise.NONE)
    emu = OiEmulator(robot, faults=faults, rng=np.random.default_rng(7), link=link)
    emu.start()
    return emu


@pytest.fixture
def emulator(tmap: TunnelMap) -> Iterator[OiEmulator]:
    emu = real_emulator(tmap)
    yield emu
    emu.close()
    assert emu.error is None


@pytest.fixture
def driver(emulator: OiEmulator) -> Iterator[Create2]:
    create = Create2(emulator.device, clock=MonotonicClock())
    create.connect()
    yield create
    create.close()


def loop(create: Create2, seconds: float, command: DriveCommand | None = None) -> list[BaseSensors]:
    """The runner's loop: (drive and) read every 15 ms; the BaseSensors read."""
    clock = create.clock
    tick = clock.now()
    end = tick + seconds
    seen: list[BaseSensors] = []
    while clock.now() < end:
        if command is not None:
            create.drive(command)
        seen.append(create.read().base)
        tick += PERIOD_S
        clock.sleep_until(tick)
    return seen


def requested_wheels(emulator: OiEmulator) -> tuple[int, int]:
    """(right, left) mm/s of the emulator's last drive command (packets 41, 42)."""
    values = emulator.packet_values((41, 42))
    return values[41], values[42]


def drives(emulator: OiEmulator) -> list[bytes]:
    return [c for c in list(emulator.commands) if c[0] == oi.Opcode.DRIVE_DIRECT]


# ------------------------------------------------------------------ on the emulator, in real time


def test_connect_starts_full_streams_and_drive_moves_the_encoders(
    emulator: OiEmulator, driver: Create2
) -> None:
    first = driver.read()
    assert first.base.mode is OiMode.FULL and emulator.robot.mode is OiMode.FULL
    assert list(emulator.commands[:3]) == [oi.start(), oi.full(), oi.stream(packets.BASE_SENSOR_IDS)]
    seen = loop(driver, 0.5, DriveCommand(0.2, 0.0))
    assert seen[-1].left_encoder - first.base.left_encoder > 100  # 0.1 m at ~0.44 mm a count
    assert seen[-1].right_encoder - first.base.right_encoder > 100
    assert set(drives(emulator)) == {oi.drive_direct(200, 200)}
    assert 25 <= driver.frames <= 40  # one per 15 ms
    assert driver.corrupt == driver.bad_values == driver.stream_restarts == driver.reconnects == 0


def test_a_left_turn_drives_the_right_wheel_faster(emulator: OiEmulator, driver: Create2) -> None:
    first = driver.read().base
    command = DriveCommand(0.1, 1.0)  # counter-clockwise
    last = loop(driver, 0.4, command)[-1]
    left, right = command.wheel_speeds(WHEEL_BASE_M)
    assert drives(emulator)[-1] == oi.drive_direct(right * 1000, left * 1000)
    assert requested_wheels(emulator) == (round(right * 1000), round(left * 1000)) == (218, -17)
    assert last.right_encoder - first.right_encoder > 100
    assert last.left_encoder - first.left_encoder < last.right_encoder - first.right_encoder - 100


def test_the_motion_watchdog_stops_the_wheels_when_drive_calls_stop(
    emulator: OiEmulator, driver: Create2
) -> None:
    loop(driver, 0.1, DriveCommand(0.2, 0.0))
    driver.drive(DriveCommand(0.2, 0.0))
    last_drive = time.monotonic()
    while requested_wheels(emulator) != (0, 0):
        driver.read()
        assert time.monotonic() - last_drive < 1.0
        time.sleep(0.001)
    latency = time.monotonic() - last_drive
    # Not before the 200 ms timeout; the upper bound is loose because this runs in real time on
    # a shared machine (the SimClock test below pins the timing, the closing note the figure).
    assert 0.2 <= latency < 1.0
    assert driver.motion_stops == 1 and drives(emulator)[-1] == oi.drive_direct(0, 0)
    stopped = loop(driver, 0.25)[-1]  # the simulated wheels brake at 1 m/s²
    after = loop(driver, 0.1)[-1]
    assert (after.left_encoder, after.right_encoder) == (stopped.left_encoder, stopped.right_encoder)


def test_the_stream_watchdog_restarts_a_paused_stream(emulator: OiEmulator, driver: Create2) -> None:
    driver.read()
    with emulator._lock:
        emulator.stream_paused = True  # as if the robot dropped the stream
    frames = driver.frames
    loop(driver, 0.35)
    assert driver.stream_restarts >= 1 and not emulator.stream_paused
    assert driver.frames > frames + 3
    assert emulator.robot.mode is OiMode.FULL


def test_the_stream_watchdog_survives_silence(emulator: OiEmulator, driver: Create2) -> None:
    before = driver.read()
    emulator.silence()
    silent = loop(driver, 0.3)
    assert all(base == before.base for base in silent)  # the last frame, held
    emulator.resume()
    frames = driver.frames
    loop(driver, 0.15)
    assert driver.stream_restarts >= 1 and driver.frames > frames + 5


def test_corrupt_bytes_never_reach_the_base_sensors(tmap: TunnelMap) -> None:
    emu = real_emulator(tmap, faults=Faults(corrupt=0.01))
    create = Create2(emu.device, clock=MonotonicClock())
    try:
        create.connect()
        seen = loop(create, 1.0, DriveCommand(0.15, 0.3))
    finally:
        create.close()
        emu.close()
    ids = packets.BASE_SENSOR_IDS
    clean = {packets.base_sensors(StreamParser(ids).feed(f + f[:2])[0]) for f in emu.sent_frames}
    assert set(seen) <= clean
    assert len(set(seen)) > 20  # fresh frames kept coming
    assert create.corrupt + create.unconfirmed > 0 and create.bad_values == 0
    assert create.frames > 25


def test_it_reconnects_by_itself_after_an_unplug(tmap: TunnelMap, tmp_path: Path) -> None:
    link = tmp_path / "create2"
    emu = real_emulator(tmap, link=link)
    create = Create2(str(link), clock=MonotonicClock())
    try:
        create.connect()
        held = loop(create, 0.1)[-1]
        emu.unplug()
        assert all(base == held for base in loop(create, 0.15))  # the last frame while it is gone
        assert not create.connected
        emu.replug()
        replugged = time.monotonic()
        frames = create.frames
        while create.frames <= frames:
            create.read()
            assert time.monotonic() - replugged < 1.0
        reconnect_s = time.monotonic() - replugged
        loop(create, 0.1)
    finally:
        create.close()
        emu.close()
    assert create.reconnects == 1 and create.frames > frames + 3
    assert reconnect_s < 0.6  # backoff ≤ 0.5 s, then one frame
    assert emu.robot.mode is OiMode.PASSIVE  # close() after the reconnect reached the new pty


def test_close_leaves_it_passive_and_stopped_and_is_idempotent(emulator: OiEmulator) -> None:
    create = Create2(emulator.device, clock=MonotonicClock())
    create.connect()
    loop(create, 0.1, DriveCommand(0.2, 0.0))
    create.close()
    create.close()
    time.sleep(0.05)
    assert emulator.robot.mode is OiMode.PASSIVE
    assert requested_wheels(emulator) == (0, 0) and emulator.stream_paused
    assert list(emulator.commands[-3:]) == [oi.drive_direct(0, 0), oi.pause_stream(), oi.passive()]
    with pytest.raises(MailbotError):
        create.read()


def test_a_missing_port_is_one_line_naming_it() -> None:
    create = Create2("/dev/no-such-create2", clock=MonotonicClock())
    with pytest.raises(MailbotError) as caught:
        create.connect()
    assert len(caught.value.lines) == 1 and "/dev/no-such-create2" in caught.value.lines[0]
    create.close()


# ------------------------------------------------------------------ on a fake port, in simulated time


class FakePort:
    """A serial object: ``incoming`` is what the robot sent, ``written`` what the driver sent."""

    def __init__(self) -> None:
        self.incoming = bytearray()
        self.written = bytearray()
        self.broken = False
        self.closed = False

    @property
    def in_waiting(self) -> int:
        return len(self.incoming)

    def read(self, size: int = 1) -> bytes:
        if self.broken:
            raise serial.SerialException("device disconnected")
        data = bytes(self.incoming[:size])
        del self.incoming[:size]
        return data

    def write(self, data: bytes, /) -> int:
        if self.broken:
            raise serial.SerialException("write failed")
        self.written += data
        return len(data)

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self.closed = True

    def take(self) -> bytes:
        out = bytes(self.written)
        self.written.clear()
        return out


def frame_of(base: BaseSensors) -> bytes:
    return build_frame(packets.BASE_SENSOR_IDS, base_packet_values(base))


def fake_driver(**timing: float) -> tuple[Create2, FakePort, SimClock]:
    port, clock = FakePort(), SimClock()
    create = Create2(port, clock=clock, timing=DriverTiming(**timing))  # type: ignore[arg-type]
    create.connect()
    return create, port, clock


def test_connect_and_drive_write_exactly_these_bytes() -> None:
    create, port, _ = fake_driver()
    assert port.take() == oi.start() + oi.full() + oi.stream(packets.BASE_SENSOR_IDS)
    create.drive(DriveCommand(0.1, 0.5))  # left 41.25 mm/s, right 158.75 mm/s
    assert port.take() == bytes([145, 0, 159, 0, 41]) == oi.drive_direct(158.75, 41.25)
    create.drive(DriveCommand(0.0, -1.0))  # clockwise: the left wheel forward
    assert port.take() == oi.drive_direct(-117.5, 117.5)


def test_set_mode_sends_start_first_only_when_off() -> None:
    create, port, _ = fake_driver()
    port.take()
    port.incoming += frame_of(BaseSensors(0, 0, mode=OiMode.FULL))
    create.read()
    create.set_mode(OiMode.SAFE)
    assert port.take() == oi.safe()
    create.set_mode(OiMode.OFF)
    assert port.take() == oi.stop()
    create.set_mode(OiMode.FULL)
    assert port.take() == oi.start() + oi.full() + oi.stream(packets.BASE_SENSOR_IDS)


def test_the_motion_watchdog_stops_on_the_first_read_after_200_ms() -> None:
    create, port, clock = fake_driver()
    port.incoming += frame_of(BaseSensors(0, 0, mode=OiMode.FULL))
    create.read()
    create.drive(DriveCommand(0.2, 0.0))
    port.take()
    clock.advance(0.1)
    port.incoming += frame_of(BaseSensors(0, 0, mode=OiMode.FULL))  # the stream goes on
    create.service()
    clock.advance(0.095)
    create.service()
    assert port.take() == b""
    clock.advance(0.01)
    create.service()
    assert port.take() == oi.drive_direct(0, 0) and create.motion_stops == 1
    clock.advance(1.0)
    create.drive(DriveCommand())  # a stop needs no watchdog
    clock.advance(1.0)
    create.service()
    assert create.motion_stops == 1


def test_a_frame_with_an_unknown_code_is_counted_and_the_last_one_kept() -> None:
    create, port, clock = fake_driver()
    good = BaseSensors(10, 20, mode=OiMode.FULL)
    port.incoming += frame_of(good)
    assert create.read().base == good
    port.incoming += build_frame(packets.BASE_SENSOR_IDS, {**base_packet_values(good), 21: 9, 43: 11})
    clock.advance(PERIOD_S)
    frame = create.read()
    assert frame.base == good and frame.t == clock.now() and create.bad_values == 1
    assert create.frames == 2


def test_no_first_frame_is_one_line_naming_the_port() -> None:
    create, _, clock = fake_driver(first_frame_timeout_s=0.5)
    with pytest.raises(MailbotError) as caught:
        create.read()
    assert len(caught.value.lines) == 1 and "serial object" in caught.value.lines[0]
    assert 0.5 <= clock.now() < 0.52


def test_a_lost_injected_port_holds_the_last_frame_then_raises() -> None:
    create, port, clock = fake_driver(disconnected_timeout_s=1.0)
    good = BaseSensors(5, 6, charging_state=ChargingState.NOT_CHARGING, mode=OiMode.FULL)
    port.incoming += frame_of(good)
    create.read()
    port.broken = True
    assert create.read().base == good and not create.connected and port.closed
    clock.advance(0.9)
    assert create.read().base == good
    clock.advance(0.2)
    with pytest.raises(MailbotError, match="lost the Create 2"):
        create.read()
    create.close()


def test_a_stale_stream_stops_the_wheels_and_holds_them_until_frames_return() -> None:
    create, port, clock = fake_driver()
    port.incoming += frame_of(BaseSensors(0, 0, mode=OiMode.FULL))
    create.read()
    moving = DriveCommand(0.2, 0.0)
    create.drive(moving)
    assert port.take().endswith(oi.drive_direct(200, 200))
    # The robot's TX goes quiet; the loop keeps commanding every 15 ms on the frame it last had.
    sent = b""
    while clock.now() < 0.195:
        clock.advance(PERIOD_S)
        create.read()
        create.drive(moving)
        sent += port.take()
    assert oi.drive_direct(0, 0) not in sent  # fresh enough until 200 ms
    clock.advance(0.015)
    create.read()  # 0.21 s: the stream watchdog restarts the robot and stops the wheels
    assert port.take() == oi.start() + oi.full() + oi.stream(packets.BASE_SENSOR_IDS) + oi.drive_direct(0, 0)
    for _ in range(10):
        clock.advance(PERIOD_S)
        create.read()
        create.drive(moving)
        assert port.take().endswith(oi.drive_direct(0, 0))  # held: never the moving command
    assert create.blind_stops == 2  # the restart's stop and the first refused command
    port.incoming += frame_of(BaseSensors(0, 0, mode=OiMode.FULL))
    clock.advance(PERIOD_S)
    create.read()
    create.drive(moving)
    assert port.take().endswith(oi.drive_direct(200, 200))  # frames again: it drives


def test_seek_dock_leds_songs_and_beep_reach_the_robot(emulator: OiEmulator, driver: Create2) -> None:
    driver.read()
    driver.leds(dock=True, power=(255, 128))
    driver.song(0, [(60, 16), (64, 16)])
    driver.play(0)
    driver.beep()
    loop(driver, 0.06)
    assert emulator.leds == (0b0100, 255, 128)
    assert emulator.songs[0] == ((60, 16), (64, 16))
    assert emulator.songs[3] == ((81, 8),)
    assert emulator.played == [0, 3]
    driver.seek_dock()
    loop(driver, 0.06)
    assert emulator.seek_dock_requests == 1
    assert emulator.robot.mode is OiMode.PASSIVE and driver.mode is OiMode.PASSIVE
