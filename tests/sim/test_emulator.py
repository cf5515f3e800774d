"""The OI emulator: commands over a real pty, stepped on a SimClock (one test runs it in real time
behind a pyserial client)."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import serial

from mailbot.cli import main
from mailbot.clock import Clock, MonotonicClock, SimClock
from mailbot.messages import OiMode
from mailbot.robot import oi, packets
from mailbot.robot.stream import StreamParser
from mailbot.sim.emulator import Faults, OiEmulator, base_packet_values
from mailbot.sim.robot import SensorNoise, SimRobot, TruePose
from mailbot.sim.station import robot_at_station
from mapping import store
from mapping.model import TunnelMap


@pytest.fixture(scope="module")
def tmap() -> TunnelMap:
    return store.load("carleton").require_valid()


def robot_on(tmap: TunnelMap, clock: Clock) -> SimRobot:
    return robot_at_station(tmap, None, seed=1, clock=clock, noise=SensorNoise.NONE)


class Client:
    """The other end of the pty, opened by path as a driver would."""

    def __init__(self, device: str) -> None:
        self.fd = os.open(device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)

    def send(self, data: bytes) -> None:
        os.write(self.fd, data)

    def receive(self) -> bytes:
        out = bytearray()
        while True:
            try:
                chunk = os.read(self.fd, 4096)
            except BlockingIOError:
                return bytes(out)
            if not chunk:
                return bytes(out)
            out += chunk

    def close(self) -> None:
        os.close(self.fd)


@pytest.fixture
def emulator(tmap: TunnelMap) -> Iterator[OiEmulator]:
    emu = OiEmulator(robot_on(tmap, SimClock()))
    yield emu
    emu.close()


@pytest.fixture
def client(emulator: OiEmulator) -> Iterator[Client]:
    c = Client(emulator.device)
    yield c
    c.close()


def steps(emulator: OiEmulator, count: int) -> None:
    for _ in range(count):
        emulator.step()


def forward_of(start: TruePose, now: TruePose) -> float:
    return (now.x - start.x) * math.cos(start.heading) + (now.y - start.y) * math.sin(start.heading)


def query(emulator: OiEmulator, client: Client, ids: list[int]) -> dict[int, int]:
    client.send(oi.query_list(ids))
    emulator.step()
    return packets.decode_packets(ids, client.receive())


def test_full_mode_drive_direct_moves_the_robot_forward(emulator: OiEmulator, client: Client) -> None:
    start = emulator.robot.truth
    client.send(oi.start())
    before = query(emulator, client, [43, 44])
    client.send(oi.full() + oi.drive_direct(200, 200))
    steps(emulator, 100)  # 1.5 s
    after = query(emulator, client, [35, 43, 44])
    assert forward_of(start, emulator.robot.truth) > 0.2
    assert after[35] == OiMode.FULL
    assert after[43] - before[43] > 400 and after[44] - before[44] > 400  # ~0.44 mm a count
    assert abs(after[43] - after[44]) < 5


def test_drive_direct_is_right_wheel_first(emulator: OiEmulator, client: Client) -> None:
    start = emulator.robot.truth
    client.send(oi.start() + oi.full() + oi.drive_direct(100, -100))
    steps(emulator, 40)
    values = query(emulator, client, [41, 42, 43, 44])
    assert (values[41], values[42]) == (100, -100)
    assert values[44] > 50 and values[43] < -50
    assert (
        math.sin(emulator.robot.truth.heading - start.heading) > 0.1
    )  # right wheel forward turns left (counter-clockwise)


def test_drive_spins_in_place_on_the_special_radius(emulator: OiEmulator, client: Client) -> None:
    start = emulator.robot.truth
    client.send(oi.start() + oi.safe() + oi.drive(150, oi.RADIUS_SPIN_CCW))
    steps(emulator, 40)
    now = emulator.robot.truth
    turned = (now.heading - start.heading + math.pi) % (2 * math.pi) - math.pi
    assert turned > 0.3
    assert math.hypot(now.x - start.x, now.y - start.y) < 0.01


def test_drive_direct_in_passive_does_nothing(emulator: OiEmulator, client: Client) -> None:
    start = emulator.robot.truth
    command = oi.drive_direct(200, 200)
    client.send(oi.start() + command)
    steps(emulator, 40)
    assert emulator.robot.truth == start
    assert query(emulator, client, [35, 43, 44]) == {35: OiMode.PASSIVE, 43: 0, 44: 0}
    assert emulator.ignored == [command]


def test_off_listens_only_for_start(emulator: OiEmulator, client: Client) -> None:
    client.send(oi.full() + oi.query_list([35]))
    steps(emulator, 2)
    assert client.receive() == b""  # Off: not even sensors
    assert emulator.robot.mode is OiMode.OFF
    client.send(oi.start() + oi.query_list([35]))
    emulator.step()
    assert client.receive() == bytes([OiMode.PASSIVE])


def test_query_list_reply_decodes_to_the_robots_sensors(emulator: OiEmulator, client: Client) -> None:
    client.send(oi.start() + oi.full() + oi.drive_direct(150, 100))
    steps(emulator, 30)
    base = emulator.latest
    ids = list(packets.BASE_SENSOR_IDS)
    client.send(oi.query_list(ids))
    emulator.step()
    values = packets.decode_packets(ids, client.receive())
    expected = base_packet_values(base)
    assert values == {pid: expected[pid] for pid in packets.expand(ids)}
    decoded = packets.base_sensors(values)
    assert (decoded.left_encoder, decoded.right_encoder) == (base.left_encoder, base.right_encoder)
    assert decoded.left_encoder > 0 and decoded.right_encoder > decoded.left_encoder
    assert decoded.mode is OiMode.FULL
    assert decoded.battery_voltage_v == pytest.approx(base.battery_voltage_v, abs=1e-3)
    assert decoded.battery_charge_ah == pytest.approx(base.battery_charge_ah, abs=1e-3)


def test_sensors_reply_for_a_group_packet(emulator: OiEmulator, client: Client) -> None:
    client.send(oi.start() + oi.sensors(6))
    emulator.step()
    values = packets.decode_packets([6], client.receive())
    assert len(values) == len(packets.GROUPS[6].members)
    assert values[35] == OiMode.PASSIVE and values[26] == round(emulator.latest.battery_capacity_ah * 1000)


def test_distance_counts_from_its_previous_report(emulator: OiEmulator, client: Client) -> None:
    client.send(oi.start() + oi.full() + oi.drive_direct(200, 200))
    steps(emulator, 60)
    first = query(emulator, client, [19])[19]
    client.send(oi.drive_direct(0, 0))
    steps(emulator, 30)
    query(emulator, client, [19])
    assert first > 100
    assert query(emulator, client, [19])[19] == 0  # stopped, and reset by the last report


def test_stream_sends_one_frame_a_step_with_mode_and_encoders(emulator: OiEmulator, client: Client) -> None:
    ids = [35, 43, 44]
    parser = StreamParser(ids)
    client.send(oi.start() + oi.full() + oi.stream(ids) + oi.drive_direct(100, 100))
    emulator.step()
    assert parser.feed(client.receive()) == []  # the first frame waits for the next header
    frames: list[dict[int, int]] = []
    for _ in range(40):
        emulator.step()
        got = parser.feed(client.receive())
        assert len(got) == 1
        frames.extend(got)
    assert len(emulator.sent_frames) == 41
    assert all(f[35] == OiMode.FULL for f in frames)
    lefts = [f[43] for f in frames]
    assert lefts == sorted(lefts) and lefts[-1] > lefts[0] + 50
    assert frames[-1][44] > frames[0][44] + 50
    assert parser.corrupt == 0 and parser.skipped_bytes == 0


def test_pause_and_resume_stream(emulator: OiEmulator, client: Client) -> None:
    client.send(oi.start() + oi.stream([35]) + oi.pause_stream())
    steps(emulator, 5)
    assert client.receive() == b""
    client.send(oi.resume_stream())
    steps(emulator, 5)
    assert len(client.receive()) == 5 * oi.stream_frame_bytes([35])


def test_a_command_split_across_writes_runs_only_when_complete(emulator: OiEmulator, client: Client) -> None:
    client.send(oi.start() + oi.full())
    emulator.step()
    start = emulator.robot.truth
    command = oi.drive_direct(200, 200)
    client.send(command[:3])
    steps(emulator, 10)
    assert emulator.commands[-1] == oi.full()
    assert emulator.robot.truth == start and emulator.latest.left_encoder == 0
    client.send(command[3:])
    steps(emulator, 10)
    assert emulator.commands[-1] == command
    assert query(emulator, client, [43])[43] > 0


def test_a_query_split_in_its_id_list_waits_for_the_last_id(emulator: OiEmulator, client: Client) -> None:
    command = oi.start() + oi.query_list([35, 43, 44])
    client.send(command[:-1])
    steps(emulator, 3)
    assert client.receive() == b""
    client.send(command[-1:])
    emulator.step()
    assert packets.decode_packets([35, 43, 44], client.receive()) == {35: 1, 43: 0, 44: 0}


def test_unknown_opcodes_are_skipped(emulator: OiEmulator, client: Client) -> None:
    client.send(bytes([0, 147, 200]) + oi.start() + bytes([255]) + oi.query_list([35]))
    emulator.step()
    assert client.receive() == bytes([OiMode.PASSIVE])
    assert emulator.dropped_bytes == 4
    assert emulator.commands == [oi.start(), oi.query_list([35])]


def test_safe_mode_trips_to_passive_on_a_cliff(emulator: OiEmulator, client: Client) -> None:
    client.send(oi.start() + oi.safe() + oi.drive_direct(100, 100))
    steps(emulator, 10)
    emulator.robot.set_hazard(cliff=True)
    steps(emulator, 2)
    values = query(emulator, client, [9, 35])
    assert values == {9: 1, 35: OiMode.PASSIVE}
    client.send(oi.drive_direct(100, 100))
    emulator.step()
    assert emulator.ignored == [oi.drive_direct(100, 100)]


def test_leds_songs_and_play_are_recorded(emulator: OiEmulator, client: Client) -> None:
    client.send(oi.start() + oi.leds(dock=True, power_colour=255, power_intensity=128))
    client.send(oi.song(1, [(60, 16), (64, 16)]) + oi.play(1) + oi.play(2) + oi.seek_dock())
    emulator.step()
    assert emulator.leds == (4, 255, 128)
    assert emulator.songs == {1: ((60, 16), (64, 16))}
    assert emulator.played == [1]
    assert emulator.ignored == [oi.play(2)]  # no song 2 stored
    assert emulator.seek_dock_requests == 1


@pytest.mark.parametrize("fault", ["corrupt=0.01", "drop=0.005", "insert=0.005"])
def test_the_parser_never_yields_a_frame_the_emulator_did_not_send(tmap: TunnelMap, fault: str) -> None:
    ids = list(packets.BASE_SENSOR_IDS)
    emu = OiEmulator(robot_on(tmap, SimClock()), faults=Faults.parse(fault), rng=np.random.default_rng(5))
    client = Client(emu.device)
    try:
        parser = StreamParser(ids)
        client.send(oi.start() + oi.full() + oi.stream(ids) + oi.drive_direct(150, 120))
        received: list[dict[int, int]] = []
        for _ in range(300):
            emu.step()
            received += parser.feed(client.receive())
    finally:
        client.close()
        emu.close()
    clean = [StreamParser(ids).feed(frame + frame[:2])[0] for frame in emu.sent_frames]
    assert len(clean) == 300
    position = 0
    for frame in received:  # each delivered frame is a clean one, in order
        position = clean.index(frame, position) + 1
    assert 120 < len(received) < 300  # a byte fault costs its frame and may cost the one before
    assert parser.corrupt + parser.unconfirmed > 0


def test_silence_stops_all_output_until_resume(emulator: OiEmulator, client: Client) -> None:
    client.send(oi.start() + oi.stream([35, 43]))
    steps(emulator, 3)
    assert client.receive()
    emulator.silence()
    client.send(oi.query_list([35]) + oi.full())
    steps(emulator, 10)
    assert client.receive() == b""
    assert emulator.robot.mode is OiMode.FULL  # commands still run
    emulator.resume()
    steps(emulator, 2)
    assert len(client.receive()) == 2 * oi.stream_frame_bytes([35, 43])


def test_faults_parse() -> None:
    assert Faults.parse("corrupt=0.01, drop=0.001") == Faults(corrupt=0.01, drop=0.001)
    assert Faults.parse("") == Faults()
    for bad in ("corrupt", "noise=0.1", "drop=x", "insert=2"):
        with pytest.raises(ValueError):
            Faults.parse(bad)


def test_emulate_refuses_a_bad_fault_or_station(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["emulate", "--fault", "noise=0.1"]) == 1
    assert main(["emulate", "--at", "Nowhere"]) == 1
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2 and err[0].startswith("--fault:") and "Nowhere" in err[1]


def test_real_time_with_a_pyserial_client_and_unplug(tmap: TunnelMap) -> None:
    ids = [35, 43, 44]
    with OiEmulator(robot_on(tmap, MonotonicClock())) as emu:
        port = serial.Serial(emu.device, 115200, timeout=0.05)
        port.write(oi.start() + oi.full() + oi.stream(ids) + oi.drive_direct(200, 200))
        parser = StreamParser(ids)
        frames: list[dict[int, int]] = []
        end = time.monotonic() + 0.6
        while time.monotonic() < end:
            frames += parser.feed(port.read(256))
        assert 25 <= len(frames) <= 45  # 40 in 0.6 s at one per 15 ms
        assert frames[-1][35] == OiMode.FULL and frames[-1][43] > frames[0][43] > 0
        emu.unplug()
        with pytest.raises(serial.SerialException):
            port.read(256)
        port.close()
        device = emu.replug()
        port = serial.Serial(device, 115200, timeout=0.2)
        port.reset_input_buffer()
        port.write(oi.pause_stream() + oi.query_list([35]))
        time.sleep(0.05)
        port.reset_input_buffer()
        port.write(oi.query_list([35]))
        assert port.read(1) == bytes([OiMode.FULL])  # the robot kept its mode through the unplug
        port.close()
        assert emu.error is None


def test_the_link_follows_the_device_through_a_replug(tmap: TunnelMap, tmp_path: Path) -> None:
    link = tmp_path / "create2"
    emu = OiEmulator(robot_on(tmap, SimClock()), link=link)
    try:
        assert str(link.readlink()) == emu.device
        emu.unplug()
        assert emu.replug() == emu.device  # a fresh pty; its number may be the one just freed
        assert str(link.readlink()) == emu.device
        assert Path(emu.device).exists()
    finally:
        emu.close()
    assert not link.is_symlink()
