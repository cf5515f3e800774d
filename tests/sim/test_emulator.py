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
from mailbot.errors import MailbotError
from mailbot.messages import BaseSensors, OiMode
from mailbot.robot import oi, packets
from mailbot.robot.stream import StreamParser
from mailbot.sim.emulator import RESET_BANNER, Faults, OiEmulator, base_packet_values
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
    client.send(oi.start() + oi.safe() + oi.leds(dock=True, power_colour=255, power_intensity=128))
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


def test_a_link_that_cannot_be_made_is_one_line_and_leaves_no_pty(tmap: TunnelMap) -> None:
    """/proc is a directory where no link can be made: that was an internal error (FileNotFoundError)."""
    before = len(list(Path("/proc/self/fd").iterdir()))
    with pytest.raises(MailbotError, match=r"^/proc/create2: cannot make the device link: No such file"):
        OiEmulator(robot_on(tmap, SimClock()), link=Path("/proc/create2"))
    assert len(list(Path("/proc/self/fd").iterdir())) == before  # both ends of the pty closed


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


# ------------------------------------------------------------------ hostile-input review: regressions


def test_drive_with_radius_zero_drives_straight_rather_than_killing_the_emulator(
    emulator: OiEmulator, client: Client
) -> None:
    start = emulator.robot.truth
    client.send(oi.start() + oi.full() + oi.drive(200, 0))  # 0 is inside the spec's ±2000 mm
    steps(emulator, 60)
    now = emulator.robot.truth
    assert forward_of(start, now) > 0.1
    assert abs(math.sin(now.heading - start.heading)) < 1e-6
    assert query(emulator, client, [39, 40, 41, 42]) == {39: 200, 40: 0, 41: 200, 42: 200}


def test_a_query_list_naming_a_packet_twice_is_answered_twice(emulator: OiEmulator, client: Client) -> None:
    client.send(oi.start() + bytes([oi.Opcode.QUERY_LIST, 3, 35, 35, 35]))
    emulator.step()
    assert client.receive() == bytes([OiMode.PASSIVE] * 3)
    # A group and one of its members: the group's 26 bytes, then packet 7's again.
    emulator.robot.set_hazard(wheel_drop=True)
    emulator.step()
    client.send(bytes([oi.Opcode.QUERY_LIST, 2, 0, 7]) + bytes([oi.Opcode.SENSORS, 7]))
    emulator.step()
    reply = client.receive()
    assert len(reply) == packets.GROUPS[0].size + 1 + 1
    group = packets.decode_packets([0], reply[:26])
    assert group[7] == 0b1100 and reply[26:] == bytes([0b1100, 0b1100])


def test_a_stream_naming_a_packet_twice_streams_it_twice(emulator: OiEmulator, client: Client) -> None:
    client.send(oi.start() + bytes([oi.Opcode.STREAM, 2, 35, 35]))
    steps(emulator, 3)
    body = bytes([35, OiMode.PASSIVE, 35, OiMode.PASSIVE])
    frame = bytes([19, len(body)]) + body
    frame += bytes([-sum(frame) & 0xFF])
    assert client.receive() == frame * 3
    assert emulator.packet_values((38,)) == {38: 2}


def test_unknown_packet_ids_return_nothing_and_the_known_ones_are_answered(
    emulator: OiEmulator, client: Client
) -> None:
    client.send(oi.start() + bytes([oi.Opcode.QUERY_LIST, 3, 35, 200, 43]) + bytes([oi.Opcode.SENSORS, 59]))
    client.send(bytes([oi.Opcode.STREAM, 3, 1, 99, 35]))
    emulator.step()
    reply = client.receive()
    assert reply[:3] == bytes([OiMode.PASSIVE, 0, 0])  # 35, then 43 (two bytes); 200 and 59: nothing
    assert StreamParser([1, 35], confirm=False).feed(reply[3:])[0][35] == OiMode.PASSIVE
    assert emulator.stream_ids == (1, 35)


def test_reset_prints_the_banner_and_forgets_the_stream_and_songs(
    emulator: OiEmulator, client: Client
) -> None:
    client.send(oi.start() + oi.song(0, [(60, 8)]) + oi.stream([35]))
    steps(emulator, 2)
    client.receive()
    client.send(oi.reset())
    steps(emulator, 3)
    banner = client.receive()
    assert banner == RESET_BANNER and b"r3_robot/tags/release-3.3.0" in banner
    assert emulator.robot.mode is OiMode.OFF
    assert emulator.songs == {} and emulator.stream_ids == () and emulator.resets == 1
    client.send(oi.start() + oi.resume_stream() + oi.query_list([35, 38]))
    steps(emulator, 3)
    assert client.receive() == bytes([OiMode.PASSIVE, 0])  # the stream does not come back


def test_passive_ignores_leds_play_and_the_motors_as_the_spec_does(
    emulator: OiEmulator, client: Client
) -> None:
    leds = oi.leds(dock=True, power_intensity=255)
    motors = bytes([oi.Opcode.MOTORS, 0b111])
    digits = bytes([oi.Opcode.DIGIT_LEDS_ASCII]) + b"MAIL"
    client.send(oi.start() + leds + oi.song(0, [(60, 8)]) + oi.play(0) + motors + digits)
    emulator.step()
    assert (emulator.leds, emulator.played) == (None, [])
    assert emulator.songs == {0: ((60, 8),)}  # Song itself is Passive's
    assert emulator.ignored == [leds, oi.play(0), motors, digits]
    client.send(oi.safe() + leds + oi.play(0))
    emulator.step()
    assert (emulator.leds, emulator.played) == ((4, 0, 255), [0])


def test_off_listens_for_start_even_after_a_stray_byte(emulator: OiEmulator, client: Client) -> None:
    # A stray Query List opcode before the driver's Start: in Off it is not parsed, so it cannot
    # take the Start (128) as its count and swallow the next 128 bytes.
    client.send(bytes([oi.Opcode.QUERY_LIST]) + oi.start() + oi.query_list([35]))
    emulator.step()
    assert client.receive() == bytes([OiMode.PASSIVE])
    # Data bytes of a command sent in Off are not data either: a 128 among them is a Start.
    client.send(oi.stop() + bytes([oi.Opcode.DRIVE, 0, oi.Opcode.START]) + oi.query_list([35]))
    emulator.step()
    assert client.receive() == bytes([OiMode.PASSIVE])


def test_baud_and_song_outside_the_spec_ranges_are_read_whole_and_ignored(
    emulator: OiEmulator, client: Client
) -> None:
    bad_baud = bytes([oi.Opcode.BAUD, 12])
    bad_slot = bytes([oi.Opcode.SONG, 5, 1, 60, 8])
    no_notes = bytes([oi.Opcode.SONG, 1, 0])
    client.send(oi.start() + bad_baud + bad_slot + no_notes + oi.baud(19200) + oi.query_list([35]))
    emulator.step()
    assert client.receive() == bytes([OiMode.PASSIVE])  # each command took exactly its bytes
    assert emulator.ignored == [bad_baud, bad_slot, no_notes]
    assert emulator.baud_code == oi.BAUD_RATES.index(19200) and emulator.songs == {}


def test_song_playing_reads_one_for_the_songs_length(emulator: OiEmulator, client: Client) -> None:
    client.send(oi.start() + oi.safe() + oi.song(2, [(60, 32), (62, 32)]) + oi.play(2))  # 1 s
    emulator.step()
    steps(emulator, 60)  # 0.9 s in
    assert query(emulator, client, [36, 37]) == {36: 2, 37: 1}
    steps(emulator, 10)
    assert query(emulator, client, [36, 37]) == {36: 2, 37: 0}


def test_encoder_packets_wrap_a_raw_unsigned_count(emulator: OiEmulator) -> None:
    emulator.latest = BaseSensors(left_encoder=40000, right_encoder=65535)  # "raw 16-bit count, wraps"
    assert emulator.packet_values((43, 44)) == {43: 40000 - 65536, 44: -1}  # not clamped to 32767


def test_feed_runs_the_same_input_handling_in_process(emulator: OiEmulator, client: Client) -> None:
    assert emulator.feed(oi.start() + oi.query_list([35, 43])[:-1]) == b""  # the last id still to come
    assert emulator.pending_input == 3
    assert emulator.feed(bytes([43])) == bytes([OiMode.PASSIVE, 0, 0])
    assert emulator.feed(oi.reset()) == RESET_BANNER
    emulator.step()
    assert client.receive() == b""  # feed's replies went back to the caller, not to the pty
