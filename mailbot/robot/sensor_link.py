"""The emulator's sensor link: the IR voltages and beacon sightings of the simulated robot, for a
driver process that has no ADC and no Bluetooth adapter.

The OI emulator serves the Create's own serial protocol; the two right-side IR sensors and the
beacons are not the Create's, so on the real robot they reach the Pi by I²C and BlueZ. To run the
real ``Create2Robot`` against the emulator (``mailbot run --port``), the emulator also serves, on
a Unix socket, what those two hardware edges would see: each sensor's output voltage and every
advertisement heard. On the other side ``SimulatedAdcBus`` is an ADS1115 at the register level
whose pins carry those voltages, and ``simulated_scanner`` a bleak scanner that hears those
advertisements, so the real ``Ads1115``/``IrReader`` and ``BeaconScanner`` run unchanged.

The wire format is one JSON object per line, one per emulator tick:
``{"t": 12.345, "volts": [1.23, 0.98], "beacons": [["fc:e2:2e:62:9b:3d", -71.0], ...]}``.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import socket
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

from bleak.args.bluez import BlueZScannerArgs
from bleak.backends.device import BLEDevice
from bleak.backends.scanner import AdvertisementData

from mailbot.clock import Clock
from mailbot.errors import MailbotError
from mailbot.messages import BeaconSighting
from mailbot.robot.ads1115 import (
    CONFIG_REGISTER,
    CONVERSION_REGISTER,
    DATA_RATE_BITS,
    DR_SHIFT,
    MUX_SHIFT,
    MUX_SINGLE_ENDED,
    OS_BIT,
    PGA_BITS,
    PGA_SHIFT,
)
from mailbot.robot.ble import DetectionCallback, Scanner

log = logging.getLogger("mailbot.sensor_link")

#: Bytes a slow client may fall behind before the server drops it (about 10 s of ticks).
MAX_BACKLOG_BYTES = 64 * 1024


class SensorLinkServer:
    """The emulator's side: accepts clients on ``path`` and sends each tick's sensors to all."""

    def __init__(self, path: Path) -> None:
        self.path = path
        if path.exists() or path.is_symlink():
            if not path.is_socket():
                raise MailbotError(f"{path}: exists and is not a socket; not replacing it")
            path.unlink()
        self._listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            self._listener.bind(str(path))
        except OSError as exc:
            self._listener.close()
            raise MailbotError(f"{path}: cannot listen: {exc.strerror}") from None
        self._listener.listen(4)
        self._listener.setblocking(False)
        self._clients: list[socket.socket] = []

    def publish(self, t: float, volts: Sequence[float], beacons: Sequence[BeaconSighting]) -> None:
        """Send one tick (never blocks: a client that cannot keep up is dropped)."""
        self._accept()
        if not self._clients:
            return
        line = json.dumps(
            {
                "t": round(t, 4),
                "volts": [round(v, 5) for v in volts],
                "beacons": [[b.mac, b.rssi_dbm] for b in beacons],
            },
            separators=(",", ":"),
        )
        data = (line + "\n").encode()
        for client in list(self._clients):
            try:
                client.sendall(data)
            except (BlockingIOError, OSError):
                self._drop(client)

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self._listener.accept()
            except (BlockingIOError, OSError):
                return
            client.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, MAX_BACKLOG_BYTES)
            client.setblocking(False)
            self._clients.append(client)

    def _drop(self, client: socket.socket) -> None:
        self._clients.remove(client)
        client.close()

    def close(self) -> None:
        for client in list(self._clients):
            self._drop(client)
        self._listener.close()
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()


#: The first this many bad lines are logged; the rest only counted (``SensorLinkClient.rejected``).
MAX_LOGGED_REJECTS = 5
#: A pin of the ADS1115 never sees more than its supply: anything beyond is not a reading.
MAX_LINK_VOLTS = 6.0


def parse_tick(line: str) -> tuple[list[float], list[tuple[str, float]]]:
    """One line of the link: the pins' voltages and the sightings, or ValueError saying why not
    (a line comes from another process: it is checked like any outside input)."""
    try:
        tick = json.loads(line)
    except (ValueError, RecursionError):
        raise ValueError("not a JSON object") from None
    if not isinstance(tick, dict):
        raise ValueError("not a JSON object")
    volts, beacons = tick.get("volts", []), tick.get("beacons", [])
    if not isinstance(volts, list) or not all(_real(v) and abs(v) <= MAX_LINK_VOLTS for v in volts):
        raise ValueError(f"volts: must be a list of numbers within ±{MAX_LINK_VOLTS} V")
    if not isinstance(beacons, list) or not all(
        isinstance(b, list) and len(b) == 2 and isinstance(b[0], str) and _real(b[1]) for b in beacons
    ):
        raise ValueError("beacons: must be a list of [mac, rssi] pairs")
    return [float(v) for v in volts], [(mac, float(rssi)) for mac, rssi in beacons]


def _real(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


class SensorLinkClient:
    """The driver's side: a thread reading the link, keeping the latest voltages and handing each
    sighting to whoever listens (the simulated scanner)."""

    def __init__(self, path: Path, channels: int = 2) -> None:
        self.path = path
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            self._sock.connect(str(path))
        except OSError as exc:
            self._sock.close()
            raise MailbotError(
                f"{path}: cannot connect to the emulator's sensor link: {exc.strerror} "
                "(start `mailbot emulate --sensors PATH` first)"
            ) from None
        self._lock = threading.Lock()
        self._volts: list[float] = [0.0] * channels
        self._listeners: list[Callable[[str, float], None]] = []
        self.ticks = 0
        self.rejected = 0  # lines that were not a tick
        self.closed = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sensor-link", daemon=True)
        self._thread.start()

    def volts(self, channel: int) -> float:
        with self._lock:
            return self._volts[channel] if channel < len(self._volts) else 0.0

    def listen(self, callback: Callable[[str, float], None]) -> None:
        with self._lock:
            self._listeners.append(callback)

    def unlisten(self, callback: Callable[[str, float], None]) -> None:
        with self._lock, contextlib.suppress(ValueError):
            self._listeners.remove(callback)

    def _run(self) -> None:
        try:
            with self._sock.makefile("r", encoding="utf-8", errors="replace") as lines:
                for line in lines:
                    try:
                        volts, beacons = parse_tick(line)
                    except ValueError as exc:  # one bad line is skipped; the link goes on
                        self.rejected += 1
                        if self.rejected <= MAX_LOGGED_REJECTS:
                            log.warning("sensor link %s: line skipped: %s", self.path, exc)
                        continue
                    self._take(volts, beacons)
        except OSError as exc:
            log.warning("sensor link %s: %s", self.path, exc)
        finally:
            self.closed.set()

    def _take(self, volts: list[float], beacons: list[tuple[str, float]]) -> None:
        with self._lock:
            self._volts[: len(volts)] = volts[: len(self._volts)]
            listeners = list(self._listeners)
            self.ticks += 1
        for mac, rssi in beacons:
            for callback in listeners:
                callback(mac, rssi)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._sock.shutdown(socket.SHUT_RDWR)
        self._sock.close()
        self._thread.join(timeout=2.0)


class SimulatedAdcBus:
    """An ADS1115 on an I²C bus, at the register level, whose inputs are the link's voltages.

    A config write with OS set starts a single-shot conversion of the MUX's channel with the
    written PGA and data rate; it finishes one conversion period later by ``clock``. The result is
    the pin voltage scaled to int16 and clipped at full scale, as the chip's is.
    """

    def __init__(self, link: SensorLinkClient, clock: Clock, *, address: int = 0x48) -> None:
        self.link = link
        self.clock = clock
        self.address = address
        self._config = 0x0583
        self._conversion = 0
        self._pending: int | None = None
        self._done_at = 0.0

    def _settle(self) -> None:
        if self._pending is not None and self.clock.now() >= self._done_at:
            self._conversion, self._pending = self._pending, None

    def write_i2c_block_data(self, i2c_addr: int, register: int, data: Sequence[int]) -> None:
        self._check_address(i2c_addr)
        if register != CONFIG_REGISTER or len(data) != 2:
            raise OSError(f"ADS1115: unsupported write to register {register} of {len(data)} bytes")
        self._settle()
        word = data[0] << 8 | data[1]
        self._config = word & ~OS_BIT
        if not word & OS_BIT:
            return
        mux = (word >> MUX_SHIFT) & 0b111
        full_scale = next(v for v, bits in PGA_BITS.items() if bits == (word >> PGA_SHIFT) & 0b111)
        rate = next(r for r, bits in DATA_RATE_BITS.items() if bits == (word >> DR_SHIFT) & 0b111)
        channel = MUX_SINGLE_ENDED.index(mux) if mux in MUX_SINGLE_ENDED else 0
        code = round(self.link.volts(channel) / full_scale * 32768)
        self._pending = max(-32768, min(32767, code))
        self._done_at = self.clock.now() + 1.0 / rate

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int) -> list[int]:
        self._check_address(i2c_addr)
        self._settle()
        if register == CONFIG_REGISTER:
            value = self._config | (0 if self._pending is not None else OS_BIT)
        elif register == CONVERSION_REGISTER:
            value = self._conversion & 0xFFFF
        else:
            raise OSError(f"ADS1115: unsupported read of register {register}")
        return [value >> 8, value & 0xFF][:length]

    def _check_address(self, i2c_addr: int) -> None:
        if i2c_addr != self.address:
            raise OSError(os.strerror(121))  # EREMOTEIO: no device acknowledged the address


class _LinkScanner:
    """A bleak scanner whose radio is the link: each sighting becomes an advertisement."""

    def __init__(self, link: SensorLinkClient, callback: DetectionCallback) -> None:
        self._link = link
        self._callback = callback

    def _heard(self, mac: str, rssi: float) -> None:
        advertisement = AdvertisementData(
            local_name=None,
            manufacturer_data={},
            service_data={},
            service_uuids=[],
            tx_power=None,
            rssi=round(rssi),
            platform_data=(),
        )
        self._callback(BLEDevice(mac, None, None), advertisement)

    async def start(self) -> None:
        if self._link.closed.is_set():
            raise OSError(f"{self._link.path}: the emulator's sensor link is closed")
        self._link.listen(self._heard)

    async def stop(self) -> None:
        self._link.unlisten(self._heard)


def simulated_scanner(link: SensorLinkClient) -> Callable[[DetectionCallback, BlueZScannerArgs], Scanner]:
    """A ``BeaconScanner`` scanner factory that listens to the link instead of an adapter."""

    def factory(callback: DetectionCallback, bluez: BlueZScannerArgs) -> Scanner:
        return _LinkScanner(link, callback)

    return factory
