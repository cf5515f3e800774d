"""The beacon scanner: its detection callback called directly, and its thread over a fake scanner."""

from __future__ import annotations

import time
from collections.abc import Callable

import pytest
from bleak import BleakScanner
from bleak.args.bluez import BlueZScannerArgs
from bleak.backends.device import BLEDevice
from bleak.backends.scanner import AdvertisementData
from bleak.exc import BleakError

from mailbot.clock import MonotonicClock, SimClock
from mailbot.messages import BeaconSighting
from mailbot.robot.ble import (
    BeaconScanner,
    DetectionCallback,
    IBeacon,
    ScannerStatus,
    bleak_scanner,
    parse_ibeacon,
)

BEACONS = {"D0:6A:D2:02:42:eB": "b7", "e2:77:fc:f9:04:93": "uc"}  # as the beacon lists spell them

IBEACON_UUID = bytes.fromhex("f7826da64fa24e988024bc5b71e0893e")
# 02 15 | UUID | major 0x1234 | minor 0xabcd | measured power 0xc5 = -59 dBm
IBEACON_FRAME = b"\x02\x15" + IBEACON_UUID + b"\x12\x34\xab\xcd\xc5"


def advert(rssi: int, manufacturer_data: dict[int, bytes] | None = None) -> AdvertisementData:
    return AdvertisementData(
        local_name=None,
        manufacturer_data=manufacturer_data or {},
        service_data={},
        service_uuids=[],
        tx_power=None,
        rssi=rssi,
        platform_data=(),
    )


def device(mac: str) -> BLEDevice:
    return BLEDevice(mac, None, None)


# --- the callback ---------------------------------------------------------------------------------


def test_allowlist_is_case_insensitive_and_sightings_are_lower_case() -> None:
    scanner = BeaconScanner(BEACONS, SimClock())
    scanner.on_advertisement(device("d0:6a:d2:02:42:EB"), advert(-70))
    scanner.on_advertisement(device("E2:77:FC:F9:04:93"), advert(-80))
    scanner.on_advertisement(device("11:22:33:44:55:66"), advert(-40))  # not a beacon of the map
    assert [(s.mac, s.rssi_dbm) for s in scanner.drain()] == [
        ("d0:6a:d2:02:42:eb", -70.0),
        ("e2:77:fc:f9:04:93", -80.0),
    ]
    assert scanner.beacon_ids["d0:6a:d2:02:42:eb"] == "b7"


def test_sightings_are_stamped_by_the_injected_clock_and_drained_once() -> None:
    clock = SimClock(10.0)
    scanner = BeaconScanner(BEACONS, clock)
    scanner.on_advertisement(device("e2:77:fc:f9:04:93"), advert(-75))
    clock.advance(0.1)
    scanner.on_advertisement(device("e2:77:fc:f9:04:93"), advert(-77))
    assert scanner.drain() == (
        BeaconSighting(t=10.0, mac="e2:77:fc:f9:04:93", rssi_dbm=-75.0),
        BeaconSighting(t=10.0 + 0.1, mac="e2:77:fc:f9:04:93", rssi_dbm=-77.0),
    )
    assert scanner.drain() == ()


def test_a_full_queue_drops_the_oldest_and_counts_them() -> None:
    clock = SimClock()
    scanner = BeaconScanner(BEACONS, clock, max_queued=2)
    for rssi in (-60, -61, -62):
        scanner.on_advertisement(device("e2:77:fc:f9:04:93"), advert(rssi))
    assert [s.rssi_dbm for s in scanner.drain()] == [-61.0, -62.0]
    assert scanner.dropped == 1


# --- iBeacon frames -------------------------------------------------------------------------------


def test_parse_ibeacon() -> None:
    assert parse_ibeacon({0x004C: IBEACON_FRAME}) == IBeacon(
        uuid="f7826da6-4fa2-4e98-8024-bc5b71e0893e", major=0x1234, minor=0xABCD, measured_power_dbm=-59
    )


@pytest.mark.parametrize(
    "data",
    [
        {},
        {0x0059: IBEACON_FRAME},  # another company
        {0x004C: b"\x10\x05\x01\x18\x44\x00\x00"},  # Apple "nearby", not an iBeacon
        {0x004C: IBEACON_FRAME[:-1]},  # truncated
    ],
)
def test_what_is_not_an_ibeacon(data: dict[int, bytes]) -> None:
    assert parse_ibeacon(data) is None


def test_the_scanner_keeps_each_beacons_last_ibeacon_frame() -> None:
    scanner = BeaconScanner(BEACONS, SimClock())
    scanner.on_advertisement(device("E2:77:FC:F9:04:93"), advert(-70, {0x004C: IBEACON_FRAME}))
    scanner.on_advertisement(device("11:22:33:44:55:66"), advert(-70, {0x004C: IBEACON_FRAME}))
    assert set(scanner.ibeacons) == {"e2:77:fc:f9:04:93"}
    assert scanner.ibeacons["e2:77:fc:f9:04:93"].minor == 0xABCD


# --- the scanning thread --------------------------------------------------------------------------


class FakeScanner:
    def __init__(self, failure: Exception | None) -> None:
        self.failure = failure
        self.started = self.stopped = False

    async def start(self) -> None:
        if self.failure is not None:
            raise self.failure
        self.started = True

    async def stop(self) -> None:
        self.stopped = True


class FakeScannerFactory:
    """Starts fail with ``failures`` in turn, then succeed."""

    def __init__(self, *failures: Exception) -> None:
        self.failures = list(failures)
        self.made: list[FakeScanner] = []
        self.callbacks: list[DetectionCallback] = []
        self.bluez: list[BlueZScannerArgs] = []

    def __call__(self, callback: DetectionCallback, bluez: BlueZScannerArgs) -> FakeScanner:
        self.callbacks.append(callback)
        self.bluez.append(bluez)
        self.made.append(FakeScanner(self.failures.pop(0) if self.failures else None))
        return self.made[-1]


def wait_for(condition: Callable[[], bool], timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.005)


def make_scanner(factory: FakeScannerFactory, silence_restart_s: float = 30.0) -> BeaconScanner:
    return BeaconScanner(
        BEACONS,
        MonotonicClock(),
        adapter="hci1",
        retry_initial_s=0.01,
        retry_max_s=0.04,
        silence_restart_s=silence_restart_s,
        scanner_factory=factory,
    )


def test_start_scans_with_a_discovery_filter_and_stop_stops() -> None:
    factory = FakeScannerFactory()
    scanner = make_scanner(factory)
    scanner.start()
    try:
        wait_for(lambda: scanner.status is ScannerStatus.SCANNING)
        assert factory.bluez == [{"filters": {"RSSI": -127, "DuplicateData": True}, "adapter": "hci1"}]
        assert factory.callbacks == [scanner.on_advertisement]
    finally:
        scanner.stop()
    assert scanner.status is ScannerStatus.STOPPED
    assert factory.made[0].stopped


def test_adapter_errors_are_reported_retried_and_never_raised() -> None:
    factory = FakeScannerFactory(BleakError("No Bluetooth adapters found."), OSError(19, "No such device"))
    scanner = make_scanner(factory)
    scanner.start()
    try:
        wait_for(lambda: scanner.status is ScannerStatus.SCANNING)
    finally:
        scanner.stop()
    assert scanner.attempts == 3
    assert scanner.error is None  # cleared by the scan that started


def test_an_adapter_that_keeps_failing_shows_in_status_and_error() -> None:
    factory = FakeScannerFactory(*[BleakError("org.bluez.Error.NotReady\nResource Not Ready")] * 1000)
    scanner = make_scanner(factory)
    scanner.start()
    try:
        wait_for(lambda: scanner.attempts >= 3)
        status, error = scanner.status, scanner.error
        assert status is ScannerStatus.RETRYING
        assert error is not None
        assert error.startswith("BleakError: org.bluez.Error.NotReady")
        assert "\n" not in error
    finally:
        scanner.stop()
    assert scanner.status is ScannerStatus.STOPPED


def test_a_silent_scan_is_restarted() -> None:
    factory = FakeScannerFactory()
    scanner = make_scanner(factory, silence_restart_s=0.02)
    scanner.start()
    try:
        wait_for(lambda: len(factory.made) >= 2)
    finally:
        scanner.stop()
    assert factory.made[0].stopped


def test_the_default_factory_builds_an_active_bleak_scanner() -> None:
    made = bleak_scanner(lambda _device, _advert: None, {"filters": {"RSSI": -127, "DuplicateData": True}})
    assert isinstance(made, BleakScanner)
