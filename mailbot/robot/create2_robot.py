"""The real robot behind the runner's ``Robot`` protocol: the Create 2's serial OI, the IR ADC on
I²C and the beacon scanner, composed into one ``SensorFrame`` per tick.

``open_robot`` builds it two ways. On the Pi the ADC is the ADS1115 on the I²C bus and the beacons
come from BlueZ. Against the OI emulator (``--sensors PATH``) the same ``Ads1115``/``IrReader``
and ``BeaconScanner`` read the emulator's sensor link instead (``mailbot.robot.sensor_link``), so
only the two hardware edges this machine lacks are simulated.

A failing ADC never stops the loop: a tick without IR readings is what a dead sensor looks like to
perception too (the wall estimate loses confidence and the tree slows), and the error is kept
for the service's status. The base's own link failures are the driver's (``Create2``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from mailbot.clock import Clock
from mailbot.config import Config
from mailbot.errors import MailbotError
from mailbot.ir import PROFILES
from mailbot.messages import DriveCommand, OiMode, SensorFrame, Song
from mailbot.robot.ads1115 import Ads1115, I2cBus, IrReader, open_bus
from mailbot.robot.ble import BeaconScanner, ScannerFactory, bleak_scanner
from mailbot.robot.create2 import Create2
from mailbot.robot.sensor_link import SensorLinkClient, SimulatedAdcBus, simulated_scanner

log = logging.getLogger("mailbot.robot")

#: ADC conversions per tick at most: two single-shot reads at 475 SPS take about 4.5 ms of the
#: 15 ms tick, one reading per sensor per round.
ADC_READS_PER_TICK = 2
#: The song slot ``sing`` stores its song in (the driver's beep has slot 3).
SONG_SLOT = 2


@dataclass(frozen=True, slots=True)
class RobotStatus:
    """How the robot's links are, for the service's state and logs."""

    base_connected: bool
    frames: int
    corrupt_frames: int
    reconnects: int
    ir_errors: int
    ir_error: str | None
    beacons: str
    beacon_error: str | None


class Create2Robot:
    """``read`` / ``drive`` / ``set_mode`` / ``sing``, as ``SimRobot`` has them, over the real parts."""

    def __init__(
        self,
        base: Create2,
        ir: IrReader,
        beacons: BeaconScanner,
        *,
        sensor_link: SensorLinkClient | None = None,
    ) -> None:
        self.base = base
        self.ir = ir
        self.beacons = beacons
        self._sensor_link = sensor_link
        self.ir_errors = 0
        self.ir_error: str | None = None

    def connect(self) -> None:
        """Start the base (Start, Full, Stream) and the beacon scan."""
        self.base.connect()
        self.beacons.start()

    def read(self) -> SensorFrame:
        frame = self.base.read()
        try:
            ir = self.ir.poll(max_readings=ADC_READS_PER_TICK)
        except (MailbotError, OSError) as exc:
            self.ir_errors += 1
            if self.ir_error is None:
                log.warning("IR ADC: %s", exc)
            self.ir_error = str(exc)
            ir = ()
        else:
            if ir and self.ir_error is not None:
                log.info("IR ADC readable again")
                self.ir_error = None
        return SensorFrame(frame.t, frame.base, ir, self.beacons.drain())

    def drive(self, command: DriveCommand) -> None:
        self.base.drive(command)

    def set_mode(self, mode: OiMode) -> None:
        self.base.set_mode(mode)

    def sing(self, notes: Song) -> None:
        """Store the song in its slot and play it (the OI plays in Safe and Full mode)."""
        self.base.song(SONG_SLOT, list(notes))
        self.base.play(SONG_SLOT)

    def status(self) -> RobotStatus:
        return RobotStatus(
            base_connected=self.base.connected,
            frames=self.base.frames,
            corrupt_frames=self.base.corrupt,
            reconnects=self.base.reconnects,
            ir_errors=self.ir_errors,
            ir_error=self.ir_error,
            beacons=str(self.beacons.status),
            beacon_error=self.beacons.error,
        )

    def close(self) -> None:
        """Wheels stopped and the robot Passive (so it charges), then the scanner and link."""
        try:
            self.base.close()
        finally:
            self.beacons.stop()
            if self._sensor_link is not None:
                self._sensor_link.close()


def open_robot(
    config: Config,
    macs: dict[str, str],
    clock: Clock,
    *,
    port: str | None = None,
    sensors: Path | None = None,
) -> Create2Robot:
    """The robot on ``port`` (default the config's serial port), connected and streaming.

    ``macs`` maps beacon MACs to beacon ids (the map's beacon list). With ``sensors`` the IR and
    beacons come from the emulator's sensor link at that path, else from the I²C bus and BlueZ.
    """
    profile = PROFILES[config.ir.profile]
    link: SensorLinkClient | None = None
    bus: I2cBus
    factory: ScannerFactory
    if sensors is not None:
        link = SensorLinkClient(sensors)
        bus, factory = SimulatedAdcBus(link, clock), simulated_scanner(link)
    else:
        bus, factory = open_bus(config.service.i2c_bus), bleak_scanner
    ir = IrReader(Ads1115(bus, clock), profile, clock, samples_per_period=1, calibration=config.ir)
    beacons = BeaconScanner(macs, clock, scanner_factory=factory)
    robot = Create2Robot(
        Create2(port or config.service.serial_port, clock=clock, config=config),
        ir,
        beacons,
        sensor_link=link,
    )
    try:
        robot.connect()
    except BaseException:
        robot.close()
        raise
    return robot
