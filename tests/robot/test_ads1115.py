"""The ADS1115 driver and the IR reader against a register-level model of the chip."""

from __future__ import annotations

import math
import sys
import types
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from mailbot import ir
from mailbot.clock import SimClock
from mailbot.config import IrConfig, load
from mailbot.errors import MailbotError
from mailbot.robot.ads1115 import (
    CONFIG_REGISTER,
    CONVERSION_REGISTER,
    AdcTimeoutError,
    Ads1115,
    IrReader,
    config_word,
    open_bus,
)

# The datasheet's tables (TI SBAS444, config register), written out again here so the fake does not
# lean on the driver's own.
FAKE_FULL_SCALE_V = {0b000: 6.144, 0b001: 4.096, 0b010: 2.048, 0b011: 1.024, 0b100: 0.512, 0b101: 0.256}
FAKE_RATE_SPS = {0b000: 8, 0b001: 16, 0b010: 32, 0b011: 64, 0b100: 128, 0b101: 250, 0b110: 475, 0b111: 860}
RESET_CONFIG = 0x8583


class FakeAds1115Bus:
    """An ADS1115 at the register level, in single-shot mode, timed by the injected clock.

    A config write with OS=1 starts a conversion of the MUX's input (``volts[channel]``, or the next
    value of ``scripts[channel]`` when one is queued), scaled by the written PGA, rounded and clipped
    to int16. It finishes ``oscillator_factor / DR`` seconds later: until then OS reads 0 and the
    conversion register holds the previous result (reads in that window are counted).
    """

    def __init__(
        self,
        clock: SimClock,
        volts: dict[int, float] | None = None,
        *,
        address: int = 0x48,
        oscillator_factor: float = 1.0,
        stuck: bool = False,
    ) -> None:
        self.clock = clock
        self.address = address
        self.volts = dict(volts or {})
        self.scripts: dict[int, list[float]] = {}
        self.oscillator_factor = oscillator_factor
        self.stuck = stuck
        self.config = RESET_CONFIG & 0x7FFF
        self.conversion = 0
        self.config_writes: list[list[int]] = []
        self.config_reads = 0
        self.early_conversion_reads = 0
        self.conversions: list[int] = []  # channels, in order
        self._pending_code = 0
        self._done_at: float | None = None

    def _settle(self) -> None:
        if self._done_at is not None and self.clock.now() >= self._done_at:
            self.conversion = self._pending_code
            self._done_at = None

    def write_i2c_block_data(self, i2c_addr: int, register: int, data: Sequence[int]) -> None:
        assert i2c_addr == self.address
        assert register == CONFIG_REGISTER
        assert len(data) == 2
        assert all(0 <= b <= 0xFF for b in data)
        self._settle()
        self.config_writes.append(list(data))
        word = data[0] << 8 | data[1]
        self.config = word & 0x7FFF
        if not word & 0x8000:
            return
        assert word & 0x0100, "only single-shot mode is modelled"
        assert self._done_at is None, "a conversion was started while one was running"
        mux = (word >> 12) & 0b111
        assert mux >= 0b100, "only single-ended inputs are modelled"
        channel = mux - 0b100
        lsb_v = FAKE_FULL_SCALE_V[(word >> 9) & 0b111] / 32768
        rate_sps = FAKE_RATE_SPS[(word >> 5) & 0b111]
        queued = self.scripts.get(channel)
        v = queued.pop(0) if queued else self.volts.get(channel, 0.0)
        self._pending_code = max(-32768, min(32767, math.floor(v / lsb_v + 0.5)))
        self._done_at = math.inf if self.stuck else self.clock.now() + self.oscillator_factor / rate_sps
        self.conversions.append(channel)

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int) -> list[int]:
        assert i2c_addr == self.address
        assert length == 2
        self._settle()
        if register == CONFIG_REGISTER:
            self.config_reads += 1
            value = self.config | (0x8000 if self._done_at is None else 0)
        elif register == CONVERSION_REGISTER:
            if self._done_at is not None:
                self.early_conversion_reads += 1
            value = self.conversion & 0xFFFF
        else:
            raise AssertionError(f"register {register} is not modelled")
        return [value >> 8, value & 0xFF]


def make_adc(
    volts: dict[int, float] | None = None,
    full_scale_v: float = 4.096,
    *,
    oscillator_factor: float = 1.0,
    stuck: bool = False,
) -> tuple[Ads1115, FakeAds1115Bus, SimClock]:
    clock = SimClock()
    bus = FakeAds1115Bus(clock, volts, oscillator_factor=oscillator_factor, stuck=stuck)
    return Ads1115(bus, clock, full_scale_v=full_scale_v), bus, clock


# --- config words -------------------------------------------------------------------------------
#
#   bit  15   14:12  11:9  8     7:5   4     3    2    1:0
#        OS   MUX    PGA   MODE  DR    MODE  POL  LAT  QUE
# AIN0   1    100    001   1     110   0     0    0    11   = 1100 0011 1100 0011 = 0xC3C3
# AIN1   1    101    001   1     110   0     0    0    11   = 1101 0011 1100 0011 = 0xD3C3
# AIN2   1    110    001   1     110   0     0    0    11   = 1110 0011 1100 0011 = 0xE3C3
# AIN3   1    111    001   1     110   0     0    0    11   = 1111 0011 1100 0011 = 0xF3C3
@pytest.mark.parametrize(("channel", "word"), [(0, 0xC3C3), (1, 0xD3C3), (2, 0xE3C3), (3, 0xF3C3)])
def test_config_word_for_each_channel_single_shot_4v096_475sps(channel: int, word: int) -> None:
    assert config_word(channel, 4.096, 475) == word


def test_config_word_other_fields() -> None:
    # AIN0 at 860 SPS: DR 111 → low byte 1110 0011 = 0xE3
    assert config_word(0, 4.096, 860) == 0xC3E3
    # AIN0 at ±2.048 V: PGA 010, MODE 1 → high byte 1100 0101 = 0xC5
    assert config_word(0, 2.048, 475) == 0xC5C3
    # AIN1 at ±6.144 V, 8 SPS: high 1101 0001 = 0xD1, low 0000 0011 = 0x03
    assert config_word(1, 6.144, 8) == 0xD103
    # without OS: nothing starts
    assert config_word(0, 4.096, 475, start=False) == 0x43C3


@pytest.mark.parametrize(
    ("channel", "full_scale_v", "rate_sps"), [(4, 4.096, 475), (0, 3.3, 475), (0, 4.096, 500)]
)
def test_config_word_rejects_what_the_chip_lacks(channel: int, full_scale_v: float, rate_sps: int) -> None:
    with pytest.raises(ValueError, match="ADS1115"):
        config_word(channel, full_scale_v, rate_sps)


def test_read_single_writes_the_config_bytes_big_endian() -> None:
    adc, bus, _ = make_adc({1: 1.0})
    adc.read_single(1)
    assert bus.config_writes == [[0xD3, 0xC3]]


# --- conversion timing ----------------------------------------------------------------------------


def test_read_single_polls_once_when_the_conversion_is_on_time() -> None:
    adc, bus, clock = make_adc({0: 1.0})
    assert adc.read_single(0) == 8000
    assert bus.config_reads == 1
    assert clock.now() == pytest.approx(1 / 475)


def test_read_single_waits_for_os_when_the_oscillator_is_slow() -> None:
    adc, bus, clock = make_adc({0: 1.0}, oscillator_factor=1.08)  # near the datasheet's -10 % corner
    assert adc.read_single(0) == 8000
    assert bus.early_conversion_reads == 0
    assert bus.config_reads == 3  # at 1.00, 1.05 and 1.10 conversion times
    assert clock.now() >= 1.08 / 475


def test_a_stuck_adc_raises_after_a_bounded_number_of_polls() -> None:
    adc, bus, _ = make_adc({0: 1.0}, stuck=True)
    with pytest.raises(AdcTimeoutError, match="channel 0 still converting"):
        adc.read_single(0)
    assert bus.config_reads == adc.max_polls
    assert bus.early_conversion_reads == 0


# --- codes ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("volts", "full_scale_v", "code"),
    [
        (1.0, 4.096, 8000),  # 1 V / 125 µV
        (-0.1, 4.096, -800),  # below ground (possible only as offset, but signed all the same)
        (5.0, 4.096, 32767),  # clipped at positive full scale (0x7FFF)
        (-5.0, 4.096, -32768),  # and at negative full scale (0x8000)
        (1.0, 2.048, 16000),  # the PGA sets the LSB: 62.5 µV
        (3.0, 2.048, 32767),
    ],
)
def test_signed_and_full_scale_codes(volts: float, full_scale_v: float, code: int) -> None:
    adc, _, _ = make_adc({2: volts}, full_scale_v=full_scale_v)
    assert adc.read_single(2) == code


# --- the IR reader --------------------------------------------------------------------------------


def make_reader(
    profile: str = "gp2y0a41", full_scale_v: float = 4.096, combine: str = "median", samples: int = 3
) -> tuple[IrReader, FakeAds1115Bus, SimClock]:
    adc, bus, clock = make_adc(full_scale_v=full_scale_v)
    reader = IrReader(
        adc,
        ir.PROFILES[profile],
        clock,
        samples_per_period=samples,
        combine=combine,  # type: ignore[arg-type]
    )
    return reader, bus, clock


NOISY_FRONT_V = [1.00, 2.60, 1.02]  # the middle reading caught an LED pulse
NOISY_REAR_V = [0.80, 0.81, 0.79]


def test_median_removes_a_spike() -> None:
    reader, bus, _ = make_reader(combine="median")
    bus.scripts = {0: list(NOISY_FRONT_V), 1: list(NOISY_REAR_V)}
    front, rear = reader.read_round()
    profile = ir.PROFILES["gp2y0a41"]
    assert front.distance_m == pytest.approx(ir.distance_from_counts(profile, 8160))  # 1.02 V
    assert rear.distance_m == pytest.approx(ir.distance_from_counts(profile, 6400))  # 0.80 V
    assert bus.conversions == [0, 1, 0, 1, 0, 1]  # interleaved


def test_min_picks_the_lowest_reading() -> None:
    reader, bus, _ = make_reader(combine="min")
    bus.scripts = {0: list(NOISY_FRONT_V), 1: list(NOISY_REAR_V)}
    front, rear = reader.read_round()
    profile = ir.PROFILES["gp2y0a41"]
    assert front.distance_m == pytest.approx(ir.distance_from_counts(profile, 8000))  # 1.00 V
    assert rear.distance_m == pytest.approx(ir.distance_from_counts(profile, 6320))  # 0.79 V


def test_out_of_range_and_negative_readings_are_none() -> None:
    reader, bus, _ = make_reader()
    bus.volts = {0: ir.PROFILES["gp2y0a41"].far_floor_v, 1: -0.05}  # nothing in reach; below ground
    front, rear = reader.read_round()
    assert front.distance_m is None
    assert rear.distance_m is None


@pytest.mark.parametrize("volts", np.linspace(0.4, 3.0, 27).tolist())
def test_distances_match_the_simulator_when_the_pga_matches(volts: float) -> None:
    reader, bus, _ = make_reader("gp2y0a41", full_scale_v=4.096, samples=1)
    bus.volts = {0: volts, 1: volts}
    profile = ir.PROFILES["gp2y0a41"]
    converted = ir.distance_from_counts(profile, ir.counts(profile, volts))
    in_range = profile.min_range_m <= converted <= profile.max_range_m
    front, _ = reader.read_round()
    assert front.distance_m == (converted if in_range else None)


@pytest.mark.parametrize("volts", np.linspace(0.5, 2.0, 31).tolist())
def test_lineage_profile_read_at_4v096_agrees_within_one_adc_lsb(volts: float) -> None:
    """The lineage's conversion assumes ±2.048 V counts; read at ±4.096 V the LSB doubles, so the
    reading may differ from the simulator's chain by what one 125 µV step is worth in metres."""
    reader, bus, _ = make_reader("lineage", full_scale_v=4.096, samples=1)
    bus.volts = {0: volts, 1: volts}
    profile = ir.PROFILES["lineage"]
    expected = ir.distance_from_counts(profile, ir.counts(profile, volts))
    one_lsb_m = abs(expected - ir.distance_from_counts(profile, ir.counts(profile, volts + 4.096 / 32768)))
    front, _ = reader.read_round()
    assert front.distance_m is not None
    assert front.distance_m == pytest.approx(expected, abs=one_lsb_m)


def test_lineage_profile_saturates_as_its_2v048_range_did() -> None:
    reader, bus, _ = make_reader("lineage", full_scale_v=4.096, samples=1)
    bus.volts = {0: 2.5, 1: 2.5}  # measurable at ±4.096 V, beyond the lineage's ±2.048 V
    front, _ = reader.read_round()
    assert front.distance_m == pytest.approx(ir.near_limit_m(ir.PROFILES["lineage"]))


def test_poll_spreads_a_round_over_ticks_and_keeps_the_sensor_period() -> None:
    reader, bus, clock = make_reader("gp2y0a21")  # 38 ms period; 3 readings × 2 channels per round
    bus.volts = {0: 1.0, 1: 1.0}
    assert reader.poll(max_readings=4) == ()
    assert len(bus.conversions) == 4
    samples = reader.poll(max_readings=4)
    assert [s.sensor for s in samples] == [0, 1]
    assert all(s.t == clock.now() for s in samples)
    assert clock.now() == pytest.approx(6 / 475)
    clock.advance(0.015)
    assert reader.poll(max_readings=4) == ()  # 28 ms into the period: no new round yet
    assert len(bus.conversions) == 6
    clock.advance(0.015)
    assert reader.poll(max_readings=6) != ()


def test_reader_rejects_bad_settings() -> None:
    adc, _, clock = make_adc()
    profile = ir.PROFILES["gp2y0a41"]
    with pytest.raises(ValueError, match="samples_per_period"):
        IrReader(adc, profile, clock, samples_per_period=0)
    with pytest.raises(ValueError, match="combine"):
        IrReader(adc, profile, clock, combine="mean")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="channel"):
        IrReader(adc, profile, clock, channels=(0, 4))


# --- opening the bus ------------------------------------------------------------------------------


def test_missing_smbus2_is_a_one_line_mailbot_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "smbus2", None)  # import now raises ImportError
    with pytest.raises(MailbotError) as caught:
        open_bus(1)
    assert len(caught.value.lines) == 1
    assert "pip install mailbot[pi]" in caught.value.lines[0]


def test_open_bus_uses_smbus2_when_present(monkeypatch: pytest.MonkeyPatch) -> None:
    opened: list[int] = []

    class SMBus:
        def __init__(self, bus: int) -> None:
            opened.append(bus)

    module = types.ModuleType("smbus2")
    module.SMBus = SMBus  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "smbus2", module)
    assert isinstance(open_bus(1), SMBus)
    assert opened == [1]


# --- a sensor's own calibration -------------------------------------------------------------------

# Front fitted as d_cm = 18·V^-2 (round numbers, so the expectations can be worked by hand); rear not.
CALIBRATED = IrConfig(front_fit_a_cm=18.0, front_fit_b=-2.0)


def make_calibrated_reader(
    profile: str = "gp2y0a41", full_scale_v: float = 4.096, calibration: IrConfig | None = CALIBRATED
) -> tuple[IrReader, FakeAds1115Bus]:
    adc, bus, clock = make_adc(full_scale_v=full_scale_v)
    return IrReader(adc, ir.PROFILES[profile], clock, samples_per_period=1, calibration=calibration), bus


@pytest.mark.parametrize(
    ("full_scale_v", "code"),
    [(4.096, 12000), (2.048, 24000)],  # 1.5 V in 125 µV and in 62.5 µV steps
)
def test_a_calibrated_sensor_converts_its_volts_with_its_own_fit(full_scale_v: float, code: int) -> None:
    reader, bus = make_calibrated_reader(full_scale_v=full_scale_v)
    bus.volts = {0: 1.5, 1: 1.5}
    front, rear = reader.read_round()
    assert front.distance_m == pytest.approx(0.08)  # 18 / 1.5² = 8 cm
    assert reader.distance_m(code, sensor=0) == pytest.approx(0.08)
    profile = ir.PROFILES["gp2y0a41"]
    assert rear.distance_m == pytest.approx(ir.distance_from_counts(profile, 12000))  # the profile's
    assert reader.fits == ((18.0, -2.0), None)


@pytest.mark.parametrize("volts", [0.75, 3.0, 0.0, -0.05])  # 32 cm, 2 cm, no return, below ground
def test_a_calibrated_reading_outside_the_valid_range_is_none(volts: float) -> None:
    reader, bus = make_calibrated_reader()
    bus.volts = {0: volts, 1: 1.0}
    front, rear = reader.read_round()
    assert front.distance_m is None
    assert rear.distance_m is not None


def test_a_calibration_is_not_clipped_at_the_lineage_range() -> None:
    """The lineage's conversion saturates at its old ±2.048 V; a fit made in volts does not."""
    reader, bus = make_calibrated_reader("lineage", calibration=IrConfig(rear_fit_a_cm=75.0, rear_fit_b=-2.0))
    bus.volts = {0: 2.5, 1: 2.5}
    front, rear = reader.read_round()
    assert front.distance_m == pytest.approx(ir.near_limit_m(ir.PROFILES["lineage"]))
    assert rear.distance_m == pytest.approx(0.12)  # 75 / 2.5² = 12 cm


def test_the_robot_config_written_by_calibrate_reaches_the_reader(tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    path.write_text("[ir]\nrear_fit_a_cm = 18.0\nrear_fit_b = -2.0\n")
    reader, bus = make_calibrated_reader(calibration=load(path).ir)
    bus.volts = {0: 1.5, 1: 1.5}
    front, rear = reader.read_round()
    assert rear.distance_m == pytest.approx(0.08)
    assert front.distance_m == pytest.approx(ir.distance_from_counts(ir.PROFILES["gp2y0a41"], 12000))
