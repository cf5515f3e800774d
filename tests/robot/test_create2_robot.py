"""Create2Robot over the emulator: the serial OI on a pty, the IR and beacons over the sensor link.

The ADS1115 and the BLE adapter are the only simulated parts; Create2, Ads1115, IrReader and
BeaconScanner are the ones the Pi runs.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from mailbot.clock import MonotonicClock, SimClock
from mailbot.config import Config
from mailbot.errors import MailbotError
from mailbot.ir import PROFILES, distance_from_counts
from mailbot.messages import EXCUSE_ME, BeaconSighting, DriveCommand, IrSample
from mailbot.robot.ads1115 import Ads1115, IrReader
from mailbot.robot.create2_robot import SONG_SLOT, open_robot
from mailbot.robot.sensor_link import SensorLinkClient, SensorLinkServer, SimulatedAdcBus
from mailbot.sim.emulator import OiEmulator
from mailbot.sim.robot import SensorNoise
from mailbot.sim.station import robot_at_station
from mapping import store
from mapping.model import TunnelMap

PERIOD_S = 0.015


@pytest.fixture(scope="module")
def tmap() -> TunnelMap:
    return store.load("carleton").require_valid()


def wait_for(condition: object, timeout_s: float = 2.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if callable(condition) and condition():
            return
        time.sleep(0.01)
    raise AssertionError("condition not met in time")


# --- the link on its own --------------------------------------------------------------------------


def test_link_carries_volts_and_sightings_to_every_listener(tmp_path: Path) -> None:
    server = SensorLinkServer(tmp_path / "s.sock")
    client = SensorLinkClient(tmp_path / "s.sock")
    heard: list[tuple[str, float]] = []
    client.listen(lambda mac, rssi: heard.append((mac, rssi)))
    try:
        server.publish(1.0, [1.25, 0.5], [BeaconSighting(1.0, "fc:e2:2e:62:9b:3d", -71.0)])
        wait_for(lambda: client.ticks == 1)
        assert client.volts(0) == 1.25
        assert client.volts(1) == 0.5
        assert heard == [("fc:e2:2e:62:9b:3d", -71.0)]
        server.publish(1.015, [1.0, 0.75], [])
        wait_for(lambda: client.ticks == 2)
        assert (client.volts(0), client.volts(1)) == (1.0, 0.75)
        assert len(heard) == 1
    finally:
        client.close()
        server.close()
    assert not (tmp_path / "s.sock").exists()


def test_a_malformed_line_is_skipped_and_the_link_goes_on(tmp_path: Path) -> None:
    """A bad line used to end the client's thread, and the robot drove on stale IR readings; a NaN
    reached the simulated ADC and killed the service."""
    path = tmp_path / "s.sock"
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    listener.bind(str(path))
    listener.listen(1)
    client = SensorLinkClient(path)
    peer, _ = listener.accept()
    try:
        peer.sendall(b'{"volts": [1.0, 0.5], "beacons": []}\n')
        wait_for(lambda: client.ticks == 1)
        for bad in (
            b"not json\n",
            b"[1, 2]\n",
            b'{"volts": [NaN, 0.5]}\n',
            b'{"volts": ["1.0"]}\n',
            b'{"volts": [1e300]}\n',
            b'{"beacons": [["fc:e2:2e:62:9b:3d"]]}\n',
            b'{"beacons": [[3, -70]]}\n',
            b"\xff\xfe\n",
            b"[" * 5000 + b"\n",
        ):
            peer.sendall(bad)
        peer.sendall(b'{"volts": [2.0, 0.25], "beacons": [["fc:e2:2e:62:9b:3d", -70]]}\n')
        wait_for(lambda: client.ticks == 2)
        assert client.rejected == 9
        assert (client.volts(0), client.volts(1)) == (2.0, 0.25)
        assert not client.closed.is_set()
    finally:
        peer.close()
        client.close()
        listener.close()


def test_client_without_a_server_names_the_path_and_the_fix(tmp_path: Path) -> None:
    with pytest.raises(MailbotError, match=r"s\.sock: cannot connect .*mailbot emulate --sensors"):
        SensorLinkClient(tmp_path / "s.sock")


def test_server_refuses_to_replace_a_file_that_is_not_a_socket(tmp_path: Path) -> None:
    path = tmp_path / "notes.txt"
    path.write_text("keep me")
    with pytest.raises(MailbotError, match="not a socket"):
        SensorLinkServer(path)
    assert path.read_text() == "keep me"


def test_server_drops_a_client_that_stops_reading_instead_of_blocking(tmp_path: Path) -> None:
    server = SensorLinkServer(tmp_path / "s.sock")
    stalled = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    stalled.connect(str(tmp_path / "s.sock"))
    try:
        started = time.monotonic()
        for i in range(20_000):  # far beyond the socket buffers
            server.publish(i * PERIOD_S, [1.0, 1.0], [])
        assert time.monotonic() - started < 5.0
        assert server._clients == []
    finally:
        stalled.close()
        server.close()


def test_simulated_adc_converts_the_pin_voltage_as_the_chip_does(tmp_path: Path) -> None:
    server = SensorLinkServer(tmp_path / "s.sock")
    client = SensorLinkClient(tmp_path / "s.sock")
    clock = SimClock()
    try:
        server.publish(0.0, [1.5, 5.0], [])
        wait_for(lambda: client.ticks == 1)
        adc = Ads1115(SimulatedAdcBus(client, clock), clock)  # ±4.096 V, 475 SPS
        assert adc.read_single(0) == round(1.5 / 4.096 * 32768)
        assert adc.read_single(1) == 32767  # above full scale: clipped, as the chip clips
        assert clock.now() == pytest.approx(2 / 475, rel=0.1)  # each conversion took its time
        reader = IrReader(adc, PROFILES["gp2y0a41"], clock, samples_per_period=1)
        front, _rear = reader.read_round()
        expected = distance_from_counts(PROFILES["gp2y0a41"], round(1.5 / 4.096 * 32768))
        assert front.distance_m == pytest.approx(expected)
    finally:
        client.close()
        server.close()


# --- Create2Robot against the emulator ------------------------------------------------------------


@pytest.fixture
def emulated(tmap: TunnelMap, tmp_path: Path) -> Iterator[tuple[OiEmulator, Path]]:
    sim = robot_at_station(tmap, "CTTC", seed=2, clock=MonotonicClock(), noise=SensorNoise.NOMINAL)
    sensors = tmp_path / "sensors.sock"
    emulator = OiEmulator(sim, rng=np.random.default_rng(3), sensor_link=SensorLinkServer(sensors))
    emulator.start()
    yield emulator, sensors
    emulator.close()
    assert emulator.error is None


def test_create2_robot_reads_base_ir_and_beacons_and_drives(
    emulated: tuple[OiEmulator, Path], tmap: TunnelMap
) -> None:
    emulator, sensors = emulated
    clock = MonotonicClock()
    macs = {mac: beacon for beacon, mac in tmap.beacons.items()}
    robot = open_robot(Config(), macs, clock, port=emulator.device, sensors=sensors)
    ir: list[IrSample] = []
    heard: list[BeaconSighting] = []
    try:
        tick = clock.now()
        start_encoder = None
        for _ in range(round(1.5 / PERIOD_S)):
            robot.drive(DriveCommand(0.1, 0.0))
            frame = robot.read()
            start_encoder = start_encoder if start_encoder is not None else frame.base.left_encoder
            ir += frame.ir
            heard += frame.beacons
            tick += PERIOD_S
            clock.sleep_until(tick)
        moved = (frame.base.left_encoder - start_encoder) & 0xFFFF
        status = robot.status()
    finally:
        robot.close()
    # The wheels turned: 0.1 m/s for most of 1.5 s is about 300 counts of 0.445 mm.
    assert 150 < moved < 400
    # Both sensors report, each reading with the sensor's own conversion.
    assert {s.sensor for s in ir} == {0, 1}
    # A round per sensor period (16.5 ms) lands every other 15 ms tick: one sample per tick in all.
    assert len(ir) >= 0.8 * 1.5 / PERIOD_S
    # The robot starts on the CTTC dock: its beacon, at the junction, is heard and nothing else is
    # passed on that is not on the map's list.
    assert heard and {s.mac for s in heard} <= set(macs)
    assert tmap.beacons["CTTC"] in {s.mac for s in heard}
    assert all(s.rssi_dbm == round(s.rssi_dbm) for s in heard)  # BlueZ reports whole dBm
    assert status.base_connected and status.corrupt_frames == 0 and status.ir_errors == 0
    assert status.beacons == "scanning"
    # close() left the robot Passive with the wheels stopped, so it charges.
    wait_for(lambda: emulator.robot.mode.name == "PASSIVE")
    assert emulator._requested[2:] == (0, 0)


def test_ir_readings_follow_the_emulated_sensor(emulated: tuple[OiEmulator, Path]) -> None:
    """The distances the robot reads through the simulated ADC are the emulator's own readings:
    on the CTTC dock both right-side sensors see the wall about 16 cm away."""
    emulator, sensors = emulated
    clock = MonotonicClock()
    robot = open_robot(Config(), {}, clock, port=emulator.device, sensors=sensors)
    read: dict[int, list[float]] = {0: [], 1: []}
    try:
        tick = clock.now()
        for _ in range(60):
            for sample in robot.read().ir:
                assert sample.distance_m is not None
                read[sample.sensor].append(sample.distance_m)
            tick += PERIOD_S
            clock.sleep_until(tick)
    finally:
        robot.close()
    own: dict[int, list[float]] = {0: [], 1: []}
    for _ in range(40):  # the robot stands still now; the simulator's own readings of the same wall
        time.sleep(PERIOD_S)
        for sample in emulator.robot.read().ir:
            assert sample.distance_m is not None
            own[sample.sensor].append(sample.distance_m)
    for sensor in (0, 1):
        assert len(read[sensor]) >= 25  # a round per sensor period (16.5 ms): every other 15 ms tick
        assert 0.10 < float(np.median(own[sensor])) < 0.25
        assert float(np.median(read[sensor])) == pytest.approx(float(np.median(own[sensor])), abs=0.005)


def test_sing_stores_the_song_and_plays_it_over_the_serial_link(emulated: tuple[OiEmulator, Path]) -> None:
    """The runner's "excuse me" reaches the Create as Song (140) into slot 2, then Play (141)."""
    emulator, sensors = emulated
    clock = MonotonicClock()
    robot = open_robot(Config(), {}, clock, port=emulator.device, sensors=sensors)
    try:
        robot.read()
        robot.sing(EXCUSE_ME)
        wait_for(lambda: emulator.played == [SONG_SLOT])
        robot.sing(EXCUSE_ME)
        wait_for(lambda: emulator.played == [SONG_SLOT, SONG_SLOT])
    finally:
        robot.close()
    assert emulator.songs[SONG_SLOT] == EXCUSE_ME
