"""Listening for the junction beacons with BlueZ, through bleak, in a thread of its own.

``BeaconScanner`` runs a ``BleakScanner`` (active scanning, since passive needs BlueZ's
experimental advertisement monitors) on its own asyncio loop in a daemon thread. Its detection
callback keeps only the allowlisted MACs, stamps each advertisement with the injected clock and
queues it; the runner's tick takes what has arrived with ``drain()``.

BlueZ reports a device's RSSI only when it changed by 8 dB or more unless a discovery filter is
set, so the scanner always sets one (``RSSI`` at the floor, ``DuplicateData`` on). The kernel's
HCI duplicate filter still applies: measure the per-beacon callback rate with ``btmon`` on the Pi.

Adapter failures (``BleakError``, ``OSError``: no adapter, BlueZ restarting, adapter busy) never
reach the caller. They set ``status`` to ``RETRYING`` and ``error`` to a one-line message, and the
scan is retried with exponential backoff. A scan that has heard nothing at all for
``silence_restart_s`` is restarted the same way, since a vanished adapter does not always raise.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol

from bleak import BleakScanner
from bleak.args.bluez import BlueZScannerArgs
from bleak.backends.device import BLEDevice
from bleak.backends.scanner import AdvertisementData
from bleak.exc import BleakError

from mailbot.clock import Clock
from mailbot.messages import BeaconSighting

APPLE_COMPANY_ID = 0x004C
IBEACON_PREFIX = b"\x02\x15"  # type 0x02, length 0x15 (21 bytes follow)
IBEACON_LENGTH = 23  # prefix + 16-byte UUID + major + minor + measured power
RSSI_FLOOR_DBM = -127  # the lowest value a discovery filter accepts: report everything


@dataclass(frozen=True, slots=True)
class IBeacon:
    """The fields of an iBeacon frame (major and minor are big-endian on air)."""

    uuid: str  # 8-4-4-4-12 lower-case hex
    major: int
    minor: int
    measured_power_dbm: int  # the beacon's own calibrated RSSI at 1 m


def parse_ibeacon(manufacturer_data: Mapping[int, bytes]) -> IBeacon | None:
    """The iBeacon frame in bleak's ``manufacturer_data`` (company id already stripped), if any;
    Apple's other 0x004C subtypes (AirDrop, Find My, …) are ignored."""
    data = manufacturer_data.get(APPLE_COMPANY_ID)
    if data is None or len(data) != IBEACON_LENGTH or not data.startswith(IBEACON_PREFIX):
        return None
    raw = data[2:18].hex()
    uuid = f"{raw[:8]}-{raw[8:12]}-{raw[12:16]}-{raw[16:20]}-{raw[20:]}"
    major = int.from_bytes(data[18:20], "big")
    minor = int.from_bytes(data[20:22], "big")
    return IBeacon(uuid, major, minor, int.from_bytes(data[22:23], "big", signed=True))


class ScannerStatus(StrEnum):
    STOPPED = "stopped"
    STARTING = "starting"
    SCANNING = "scanning"
    RETRYING = "retrying"


class Scanner(Protocol):
    """What the scanner needs of a ``BleakScanner``."""

    async def start(self) -> None: ...

    async def stop(self) -> None: ...


DetectionCallback = Callable[[BLEDevice, AdvertisementData], None]
ScannerFactory = Callable[[DetectionCallback, BlueZScannerArgs], Scanner]


def bleak_scanner(callback: DetectionCallback, bluez: BlueZScannerArgs) -> Scanner:
    return BleakScanner(detection_callback=callback, scanning_mode="active", bluez=bluez)


class _SilenceError(Exception):
    """The scan heard nothing for too long."""


class BeaconScanner:
    """Sightings of the allowlisted beacons, gathered in a background thread.

    ``macs`` maps beacon MACs (any case) to beacon ids, as the map's beacon list does. ``drain()``,
    ``status``, ``error``, ``ibeacons`` and ``dropped`` may be used from any thread.
    """

    def __init__(
        self,
        macs: Mapping[str, str],
        clock: Clock,
        *,
        adapter: str | None = None,
        rssi_floor_dbm: int = RSSI_FLOOR_DBM,
        retry_initial_s: float = 1.0,
        retry_max_s: float = 30.0,
        silence_restart_s: float = 30.0,
        max_queued: int = 4096,
        scanner_factory: ScannerFactory = bleak_scanner,
    ) -> None:
        if not 0 < retry_initial_s <= retry_max_s:
            raise ValueError("need 0 < retry_initial_s <= retry_max_s")
        self.beacon_ids: dict[str, str] = {mac.lower(): beacon_id for mac, beacon_id in macs.items()}
        self.clock = clock
        self.retry_initial_s = retry_initial_s
        self.retry_max_s = retry_max_s
        self.silence_restart_s = silence_restart_s
        self.attempts = 0  # scanner starts tried
        self._scanner_factory = scanner_factory
        self._bluez: BlueZScannerArgs = {"filters": {"RSSI": rssi_floor_dbm, "DuplicateData": True}}
        if adapter is not None:
            self._bluez["adapter"] = adapter
        self._lock = threading.Lock()
        self._queue: deque[BeaconSighting] = deque(maxlen=max_queued)
        self._dropped = 0
        self._ibeacons: dict[str, IBeacon] = {}
        self._status = ScannerStatus.STOPPED
        self._error: str | None = None
        self._last_heard_t = 0.0
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop_event: asyncio.Event | None = None
        self._ready = threading.Event()

    # --- what the caller sees ---------------------------------------------------------------------

    @property
    def status(self) -> ScannerStatus:
        with self._lock:
            return self._status

    @property
    def error(self) -> str | None:
        """The last adapter error, one line; None once a scan has started again."""
        with self._lock:
            return self._error

    @property
    def dropped(self) -> int:
        """Sightings lost because nobody drained the queue in time."""
        with self._lock:
            return self._dropped

    @property
    def ibeacons(self) -> dict[str, IBeacon]:
        """The last iBeacon frame seen from each allowlisted MAC that sends one."""
        with self._lock:
            return dict(self._ibeacons)

    def drain(self) -> tuple[BeaconSighting, ...]:
        """Every sighting since the last call, oldest first."""
        with self._lock:
            sightings = tuple(self._queue)
            self._queue.clear()
        return sightings

    def start(self) -> None:
        """Start scanning in the background; returns at once (failures show in ``status``)."""
        if self._thread is not None:
            return
        self._ready.clear()
        self._set_status(ScannerStatus.STARTING)
        self._thread = threading.Thread(target=self._run, name="beacon-scanner", daemon=True)
        self._thread.start()
        self._ready.wait(timeout=5.0)

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop scanning and wait (up to ``timeout_s``) for the thread to end."""
        thread, loop, stop_event = self._thread, self._loop, self._stop_event
        if thread is None:
            return
        if loop is not None and stop_event is not None:
            with contextlib.suppress(RuntimeError):  # the loop has already closed
                loop.call_soon_threadsafe(stop_event.set)
        thread.join(timeout_s)
        self._thread = None

    # --- the scanner thread -----------------------------------------------------------------------

    def on_advertisement(self, device: BLEDevice, advertisement: AdvertisementData) -> None:
        """bleak's detection callback (called on the scanner's loop; tests call it directly)."""
        t = self.clock.now()
        mac = device.address.lower()
        with self._lock:
            self._last_heard_t = t
            if mac not in self.beacon_ids:
                return
            if len(self._queue) == self._queue.maxlen:
                self._dropped += 1
            self._queue.append(BeaconSighting(t=t, mac=mac, rssi_dbm=float(advertisement.rssi)))
            ibeacon = parse_ibeacon(advertisement.manufacturer_data)
            if ibeacon is not None:
                self._ibeacons[mac] = ibeacon

    def _set_status(self, status: ScannerStatus, error: str | None = None) -> None:
        with self._lock:
            self._status = status
            if error is not None or status is ScannerStatus.SCANNING:
                self._error = error

    def _run(self) -> None:
        asyncio.run(self._scan_until_stopped())

    async def _scan_until_stopped(self) -> None:
        stop_event = asyncio.Event()
        self._loop, self._stop_event = asyncio.get_running_loop(), stop_event
        self._ready.set()
        delay_s = self.retry_initial_s
        try:
            while not stop_event.is_set():
                try:
                    await self._scan_once(stop_event)
                    delay_s = self.retry_initial_s
                except (BleakError, OSError, _SilenceError) as exc:
                    message = f"{type(exc).__name__}: {exc}".splitlines()[0]
                    self._set_status(ScannerStatus.RETRYING, f"{message} (retrying in {delay_s:g} s)")
                    await _wait(stop_event, delay_s)
                    delay_s = min(delay_s * 2, self.retry_max_s)
        finally:
            self._set_status(ScannerStatus.STOPPED)
            self._loop = self._stop_event = None

    async def _scan_once(self, stop_event: asyncio.Event) -> None:
        """One scan from start to stop request; raises when it fails or falls silent."""
        self.attempts += 1
        scanner = self._scanner_factory(self.on_advertisement, self._bluez)
        await scanner.start()
        try:
            with self._lock:
                self._last_heard_t = self.clock.now()
            self._set_status(ScannerStatus.SCANNING)
            while not await _wait(stop_event, min(1.0, self.silence_restart_s)):
                with self._lock:
                    silent_s = self.clock.now() - self._last_heard_t
                if silent_s > self.silence_restart_s:
                    raise _SilenceError(f"no advertisements for {silent_s:.0f} s")
        finally:
            with contextlib.suppress(BleakError, OSError):  # the adapter is gone; the next start says so
                await scanner.stop()


async def _wait(event: asyncio.Event, timeout_s: float) -> bool:
    """Wait for ``event`` up to ``timeout_s``; whether it was set."""
    try:
        await asyncio.wait_for(event.wait(), timeout_s)
    except TimeoutError:
        return False
    return True
