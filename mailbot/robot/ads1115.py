"""The ADS1115 ADC on I²C and the two right-side Sharp IR sensors read through it.

Register map (TI SBAS444): pointer 0x00 is the conversion result, 0x01 the config register; both
are 16-bit big-endian. A write is ``[pointer, MSB, LSB]`` (smbus2 ``write_i2c_block_data``), a
read sets the pointer and fetches two bytes (``read_i2c_block_data(addr, reg, 2)``; not
``read_word_data``, which is little-endian). Config bits:

- 15 OS: write 1 to start a single-shot conversion; reads 0 while converting, 1 when idle.
- 14:12 MUX: 100–111 = AIN0–AIN3 against GND.
- 11:9 PGA: the full-scale range, ±6.144 … ±0.256 V (see ``PGA_BITS``).
- 8 MODE: 1 = single-shot (power down after one conversion).
- 7:5 DR: 8 … 860 samples per second (see ``DATA_RATE_BITS``).
- 4:2 comparator mode, polarity, latch: 0 (traditional, active low, non-latching).
- 1:0 COMP_QUE: 11 = comparator disabled.

Single-shot AIN0 at ±4.096 V and 475 SPS is therefore ``0xC3C3`` (``0xD3C3``, ``0xE3C3``, ``0xF3C3``
for AIN1–3). One conversion takes 1/DR (2.1 ms at 475 SPS, ±10 % with the internal oscillator), and
the I²C traffic at 100 kHz around it (config write, one or two OS polls, result read: 14–19 bytes
with addresses and pointers) adds roughly 1.3–1.7 ms, so a reading costs about 3.5 ms. A 15 ms loop tick has
room for about four readings, i.e. two per sensor; ``IrReader.poll`` spreads a round of
``samples_per_period`` readings per channel over several ticks for that reason (three per channel
is six readings, about 21 ms: two ticks, well inside the 38 ms of a GP2Y0A21 but more than the
16.5 ms of a GP2Y0A41, whose rounds then come every second tick, 30 ms apart).

The bus is injected (anything with smbus2's two block methods), so tests run against a register
model; ``open_bus`` opens the real one and needs the ``pi`` extra.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Mapping, Sequence
from typing import Literal, Protocol

from mailbot.clock import Clock
from mailbot.config import IrConfig
from mailbot.errors import MailbotError
from mailbot.ir import IrProfile, counts, distance_from_counts
from mailbot.messages import IrSample

DEFAULT_ADDRESS = 0x48  # ADDR to GND (VDD 0x49, SDA 0x4A, SCL 0x4B)

CONVERSION_REGISTER = 0x00
CONFIG_REGISTER = 0x01

OS_BIT = 1 << 15
MUX_SHIFT = 12
MUX_SINGLE_ENDED = (0b100, 0b101, 0b110, 0b111)  # AIN0..AIN3 against GND
PGA_SHIFT = 9
#: Full-scale range (±V) → PGA field.
PGA_BITS: Mapping[float, int] = {
    6.144: 0b000,
    4.096: 0b001,
    2.048: 0b010,
    1.024: 0b011,
    0.512: 0b100,
    0.256: 0b101,
}
MODE_SINGLE_SHOT = 1 << 8
DR_SHIFT = 5
#: Samples per second → DR field.
DATA_RATE_BITS: Mapping[int, int] = {
    8: 0b000,
    16: 0b001,
    32: 0b010,
    64: 0b011,
    128: 0b100,
    250: 0b101,
    475: 0b110,
    860: 0b111,
}
COMPARATOR_DISABLED = 0b11  # COMP_QUE; mode, polarity and latch stay 0

#: Polls of OS after the nominal conversion time before the ADC is declared stuck.
DEFAULT_MAX_POLLS = 20
#: Wait between OS polls, as a fraction of the conversion time (the oscillator is within ±10 %).
POLL_INTERVAL_FRACTION = 0.05


class I2cBus(Protocol):
    """The two smbus2 ``SMBus`` methods the driver uses."""

    def write_i2c_block_data(self, i2c_addr: int, register: int, data: Sequence[int]) -> None: ...

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int) -> list[int]: ...


class AdcTimeoutError(MailbotError):
    """The ADS1115 never reported a finished conversion."""


def config_word(channel: int, full_scale_v: float = 4.096, rate_sps: int = 475, start: bool = True) -> int:
    """The config register value for one single-shot conversion of ``channel`` against GND."""
    if channel not in range(len(MUX_SINGLE_ENDED)):
        raise ValueError(f"ADS1115 channel must be 0–3, not {channel}")
    if full_scale_v not in PGA_BITS:
        raise ValueError(f"ADS1115 full scale must be one of {sorted(PGA_BITS)} V, not {full_scale_v}")
    if rate_sps not in DATA_RATE_BITS:
        raise ValueError(f"ADS1115 data rate must be one of {sorted(DATA_RATE_BITS)} SPS, not {rate_sps}")
    return (
        (OS_BIT if start else 0)
        | MUX_SINGLE_ENDED[channel] << MUX_SHIFT
        | PGA_BITS[full_scale_v] << PGA_SHIFT
        | MODE_SINGLE_SHOT
        | DATA_RATE_BITS[rate_sps] << DR_SHIFT
        | COMPARATOR_DISABLED
    )


def open_bus(bus_number: int = 1) -> I2cBus:
    """The Pi's I²C bus ``bus_number`` through smbus2 (imported only here)."""
    try:
        from smbus2 import SMBus  # type: ignore[import-not-found,unused-ignore]
    except ImportError:
        raise MailbotError(
            "smbus2 is missing, so the IR ADC cannot be read: install the 'pi' extra: pip install mailbot[pi]"
        ) from None
    try:
        bus: I2cBus = SMBus(bus_number)
    except OSError as exc:
        raise MailbotError(f"cannot open I2C bus {bus_number}: {exc}") from None
    return bus


class Ads1115:
    """Single-shot reads of one ADS1115; time (for the conversion wait) comes from ``clock``."""

    def __init__(
        self,
        bus: I2cBus,
        clock: Clock,
        *,
        address: int = DEFAULT_ADDRESS,
        full_scale_v: float = 4.096,
        rate_sps: int = 475,
        max_polls: int = DEFAULT_MAX_POLLS,
    ) -> None:
        config_word(0, full_scale_v, rate_sps)  # validates both
        if max_polls < 1:
            raise ValueError(f"max_polls must be at least 1, not {max_polls}")
        self.bus = bus
        self.clock = clock
        self.address = address
        self.full_scale_v = full_scale_v
        self.rate_sps = rate_sps
        self.max_polls = max_polls

    @property
    def lsb_v(self) -> float:
        return self.full_scale_v / 32768

    @property
    def conversion_time_s(self) -> float:
        return 1.0 / self.rate_sps

    def _read_register(self, register: int) -> int:
        hi, lo = self.bus.read_i2c_block_data(self.address, register, 2)
        return (hi << 8) | lo

    def read_single(self, channel: int) -> int:
        """Start one conversion of ``channel``, wait for OS, and return the signed counts."""
        word = config_word(channel, self.full_scale_v, self.rate_sps)
        self.bus.write_i2c_block_data(self.address, CONFIG_REGISTER, [word >> 8, word & 0xFF])
        started = self.clock.now()
        self.clock.sleep_until(started + self.conversion_time_s)
        poll_interval_s = self.conversion_time_s * POLL_INTERVAL_FRACTION
        for _ in range(self.max_polls):
            if self._read_register(CONFIG_REGISTER) & OS_BIT:
                raw = self._read_register(CONVERSION_REGISTER)
                return raw - 0x10000 if raw & 0x8000 else raw
            self.clock.sleep_until(self.clock.now() + poll_interval_s)
        raise AdcTimeoutError(
            f"ADS1115 at 0x{self.address:02x}: channel {channel} still converting after "
            f"{self.clock.now() - started:.4f} s"
        )


Combine = Literal["median", "min"]


class IrReader:
    """The right-side Sharp sensors: rounds of single-shot readings, combined, converted to metres.

    Each round takes ``samples_per_period`` readings of every channel, interleaved, and combines
    each channel's with the median (removes the LED-pulse spikes that read high) or the minimum
    (the lowest voltage, i.e. a spike-free sample, as mcc-robotics/sharp-distance does). Rounds
    start at most once per ``profile.period_s``: sampling faster than the sensor updates adds no
    information. ``channels[i]`` is sensor ``i`` of the ``IrSample`` (0 = front, 1 = rear).

    With ``calibration`` (the config's ``[ir]``), a sensor that has a fit of its own
    (``mailbot calibrate ir``) is converted with it, from the volts the ADC measured, since the
    fit was made in volts whatever the PGA; the others keep the profile's conversion. Either way
    a reading outside the profile's valid range is None.
    """

    def __init__(
        self,
        adc: Ads1115,
        profile: IrProfile,
        clock: Clock,
        *,
        channels: Sequence[int] = (0, 1),
        samples_per_period: int = 3,
        combine: Combine = "median",
        calibration: IrConfig | None = None,
    ) -> None:
        if samples_per_period < 1:
            raise ValueError(f"samples_per_period must be at least 1, not {samples_per_period}")
        if combine not in ("median", "min"):
            raise ValueError(f"combine must be 'median' or 'min', not {combine!r}")
        for channel in channels:
            config_word(channel)
        self.adc = adc
        self.profile = profile
        self.clock = clock
        self.channels = tuple(channels)
        self.samples_per_period = samples_per_period
        self.combine = combine
        self.fits: tuple[tuple[float, float] | None, ...] = tuple(
            None if calibration is None else calibration.sensor_fit(sensor)
            for sensor in range(len(self.channels))
        )
        self._readings: list[list[int]] = [[] for _ in self.channels]
        self._in_round = False
        self._next_round_t = -math.inf

    @property
    def readings_per_round(self) -> int:
        return self.samples_per_period * len(self.channels)

    def profile_counts(self, adc_counts: int) -> int:
        """ADC counts in the profile's own scale (its conversion assumes ``profile.full_scale_v``).

        With the same PGA the counts pass unchanged; otherwise they go to volts and back through
        ``mailbot.ir.counts``, which clips as the profile's chain would (the lineage's ±2.048 V
        range saturates at 2.048 V even when the ADC is read at ±4.096 V).
        """
        if math.isclose(self.adc.full_scale_v, self.profile.full_scale_v):
            return adc_counts
        return counts(self.profile, adc_counts * self.adc.lsb_v)

    def distance_m(self, adc_counts: int, sensor: int = 0) -> float | None:
        """Metres for one (combined) ADC code of ``sensor``, or None outside the profile's valid range."""
        fit = self.fits[sensor] if 0 <= sensor < len(self.fits) else None
        if fit is None:
            d = distance_from_counts(self.profile, self.profile_counts(adc_counts))
        else:
            v = adc_counts * self.adc.lsb_v
            a_cm, b = fit
            d = a_cm * v**b / 100 if v > 0 else math.inf
        return d if self.profile.min_range_m <= d <= self.profile.max_range_m else None

    def _combined(self, readings: Sequence[int]) -> int:
        if self.combine == "min":
            return min(readings)
        return math.floor(statistics.median(readings) + 0.5)  # an even count averages the middle two

    def poll(self, max_readings: int | None = None) -> tuple[IrSample, ...]:
        """Take up to ``max_readings`` readings (all that the round still needs when None); return
        one sample per sensor when that completes a round, stamped with the clock at completion,
        and nothing otherwise. Call it every loop tick."""
        if not self._in_round:
            now = self.clock.now()
            if now < self._next_round_t:
                return ()
            self._in_round = True
            self._next_round_t = now + self.profile.period_s
        budget = self.readings_per_round if max_readings is None else max_readings
        for _ in range(budget):
            index = min(range(len(self.channels)), key=lambda i: len(self._readings[i]))
            if len(self._readings[index]) >= self.samples_per_period:
                break
            self._readings[index].append(self.adc.read_single(self.channels[index]))
        if any(len(r) < self.samples_per_period for r in self._readings):
            return ()
        t = self.clock.now()
        samples = tuple(
            IrSample(t=t, sensor=sensor, distance_m=self.distance_m(self._combined(readings), sensor))
            for sensor, readings in enumerate(self._readings)
        )
        self._readings = [[] for _ in self.channels]
        self._in_round = False
        return samples

    def read_round(self) -> tuple[IrSample, ...]:
        """One whole round now, whatever the period (blocks for ``readings_per_round`` readings)."""
        self._in_round = True
        self._next_round_t = self.clock.now() + self.profile.period_s
        return self.poll()
