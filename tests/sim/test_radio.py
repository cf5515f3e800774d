"""The simulated beacon radio against what the lineage measured, and its timing and API contracts."""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np
import pytest
from scipy import stats

from mailbot.config import BleConfig, from_dict
from mailbot.errors import MailbotError
from mailbot.messages import BeaconSighting
from mailbot.sim.radio import ADV_DELAY_MAX_S, BeaconRadio, Link, probe

# What the lineage measured (seed §3.3): the defaults must reproduce these.
CF_CLEAR = 0.904
CF_PEOPLE = 0.848
SPREAD_DB = 2.69
RANGE_M, RANGE_RSSI_DBM = 14.2, -90.0
N = 4000
NEAR_M = 2.0  # where sensitivity cannot bite: the mean is 30 dB above the floor


def model_mean(config: BleConfig, distance_m: float) -> float:
    return config.rssi_at_1m_dbm - 10 * config.path_loss_exponent * math.log10(distance_m)


def ratio(result: dict[str, float | int | None]) -> float:
    received, pings = result["received"], result["pings"]
    assert isinstance(received, int) and isinstance(pings, int)
    return received / pings


def mean(result: dict[str, float | int | None]) -> float:
    value = result["rssi_mean"]
    assert isinstance(value, float)
    return value


def beacons(count: int) -> dict[str, str]:
    return {f"b{i}": f"AA:BB:CC:00:{i // 256:02X}:{i % 256:02X}" for i in range(count)}


def listen(
    radio: BeaconRadio, links: dict[str, Link], seconds: float, step: float = 0.015
) -> list[BeaconSighting]:
    heard: list[BeaconSighting] = []
    for k in range(round(seconds / step)):
        heard += radio.hear(k * step, (k + 1) * step, links)
    return heard


# ------------------------------------------------------------------ level


@pytest.mark.parametrize("distance", [1.0, 5.0, 10.0, RANGE_M])
def test_probe_reproduces_the_fitted_means(distance: float) -> None:
    result = probe(distance, samples=N, seed=0)
    assert mean(result) == pytest.approx(model_mean(BleConfig(), distance), abs=1.0)


def test_probe_reads_minus_90_dbm_at_the_reports_range() -> None:
    assert mean(probe(RANGE_M, samples=N, seed=0)) == pytest.approx(RANGE_RSSI_DBM, abs=1.5)


def test_spread_per_packet_is_the_packet_sigma() -> None:
    result = probe(NEAR_M, samples=N, seed=1)
    std = result["rssi_std"]
    assert isinstance(std, float)
    # Rounding to whole dB adds 1/12 dB² of variance.
    assert std == pytest.approx(math.hypot(BleConfig().packet_sigma_db, math.sqrt(1 / 12)), rel=0.05)


def test_sensitivity_truncates_weak_packets_as_a_normal_tail() -> None:
    """Near the floor the received mean rises and the count falls exactly as a cut normal predicts."""
    config = dataclasses.replace(BleConfig(), sensitivity_dbm=-88.0, reception=1.0)
    mu, sigma = model_mean(config, 10.0), config.packet_sigma_db
    a = (config.sensitivity_dbm - mu) / sigma
    kept = stats.norm.sf(a)
    expected_mean = mu + sigma * stats.norm.pdf(a) / kept
    result = probe(10.0, samples=20_000, seed=2, config=config)
    assert ratio(result) == pytest.approx(kept, abs=0.015)
    assert mean(result) == pytest.approx(expected_mean, abs=0.3)
    assert mean(result) > mu + 1.0  # the cut is visible


def test_people_and_walls_lower_the_level() -> None:
    config = BleConfig()
    clear = mean(probe(NEAR_M, samples=N, seed=3))
    crowded = mean(probe(NEAR_M, people=True, samples=N, seed=3))
    assert clear - crowded == pytest.approx(config.people_loss_db, abs=0.5)
    radio = BeaconRadio(config, {"a": "aa:00:00:00:00:01"}, np.random.default_rng(0))
    open_ = listen(radio, {"a": Link(NEAR_M)}, 60)
    radio = BeaconRadio(config, {"a": "aa:00:00:00:00:01"}, np.random.default_rng(0))
    walled = listen(radio, {"a": Link(NEAR_M, extra_loss_db=10.0)}, 60)
    assert np.mean([s.rssi_dbm for s in open_]) - np.mean([s.rssi_dbm for s in walled]) == pytest.approx(
        10.0, abs=0.1
    )


def test_rssi_is_whole_db_and_mac_lower_case() -> None:
    radio = BeaconRadio(BleConfig(), {"a": "AA:BB:CC:DD:EE:FF"}, np.random.default_rng(0))
    heard = listen(radio, {"a": Link(3.0)}, 5)
    assert heard
    assert all(s.rssi_dbm == int(s.rssi_dbm) and s.mac == "aa:bb:cc:dd:ee:ff" for s in heard)


def test_very_close_reads_as_the_minimum_distance() -> None:
    assert probe(1e-6, samples=500, seed=4) == probe(0.1, samples=500, seed=4)


# ------------------------------------------------------------------ packet reception


def test_reception_without_people_is_the_consistency_factor() -> None:
    assert ratio(probe(NEAR_M, samples=N, seed=5)) == pytest.approx(CF_CLEAR, abs=0.02)


def test_reception_with_people_is_the_consistency_factor() -> None:
    assert ratio(probe(NEAR_M, people=True, samples=N, seed=6)) == pytest.approx(CF_PEOPLE, abs=0.02)


@pytest.mark.parametrize(("interval", "window"), [(0.4, 0.3), (0.4, 0.2), (0.06, 0.03), (1.0, 0.1)])
def test_scan_window_duty_cycle_reduces_reception_proportionally(interval: float, window: float) -> None:
    config = dataclasses.replace(BleConfig(), scan_interval_s=interval, scan_window_s=window)
    expected = CF_CLEAR * window / interval
    assert ratio(probe(NEAR_M, samples=20_000, seed=7, config=config)) == pytest.approx(expected, abs=0.015)


def test_heard_advertisements_fall_inside_scan_windows() -> None:
    config = dataclasses.replace(BleConfig(), scan_interval_s=0.4, scan_window_s=0.1)
    radio = BeaconRadio(config, beacons(5), np.random.default_rng(8))
    heard = listen(radio, {b: Link(2.0) for b in beacons(5)}, 30)
    assert heard
    assert all(s.t % 0.4 < 0.1 for s in heard)


# ------------------------------------------------------------------ timing


@pytest.mark.parametrize("interval", [0.1, 0.35, 1.0])
def test_advertising_rate_matches_the_interval(interval: float) -> None:
    config = dataclasses.replace(BleConfig(), advertising_interval_s=interval, reception=1.0)
    radio = BeaconRadio(config, {"a": "aa:00:00:00:00:01"}, np.random.default_rng(9))
    seconds = 400 * interval
    heard = listen(radio, {"a": Link(1.0)}, seconds)
    per_second = len(heard) / seconds
    assert per_second == pytest.approx(1 / (interval + ADV_DELAY_MAX_S / 2), rel=0.01)
    gaps = np.diff([s.t for s in heard])
    assert gaps.min() >= interval
    assert gaps.max() <= interval + ADV_DELAY_MAX_S


def test_beacons_are_not_synchronised() -> None:
    radio = BeaconRadio(BleConfig(reception=1.0), beacons(20), np.random.default_rng(10))
    heard = radio.hear(0.0, 0.1, {b: Link(1.0) for b in beacons(20)})
    phases = sorted(s.t for s in heard)
    assert len(phases) >= 18  # nearly every beacon advertises once in its first interval
    assert np.ptp(phases) > 0.05


# ------------------------------------------------------------------ hear() contract


def test_hear_returns_time_ordered_sightings_inside_the_interval() -> None:
    ids = beacons(15)
    links = {b: Link(1.0 + i) for i, b in enumerate(ids)}
    radio = BeaconRadio(BleConfig(), ids, np.random.default_rng(11))
    step = 0.015
    for k in range(2000):
        t_from, t_to = k * step, (k + 1) * step
        heard = radio.hear(t_from, t_to, links)
        assert all(t_from < s.t <= t_to for s in heard)
        assert [s.t for s in heard] == sorted(s.t for s in heard)


def test_each_advertisement_is_heard_once_however_time_is_sliced() -> None:
    ids = beacons(15)
    links = {b: Link(1.0 + i) for i, b in enumerate(ids)}
    whole = BeaconRadio(BleConfig(), ids, np.random.default_rng(12)).hear(0.0, 30.0, links)
    sliced = listen(BeaconRadio(BleConfig(), ids, np.random.default_rng(12)), links, 30.0)
    assert sliced == whole
    assert len({(s.mac, s.t) for s in sliced}) == len(sliced)


def test_an_overlapping_interval_does_not_repeat_sightings() -> None:
    radio = BeaconRadio(BleConfig(reception=1.0), {"a": "aa:00:00:00:00:01"}, np.random.default_rng(13))
    first = radio.hear(0.0, 1.0, {"a": Link(1.0)})
    again = radio.hear(0.5, 1.5, {"a": Link(1.0)})
    assert first
    assert again
    assert min(s.t for s in again) > 1.0


def test_only_linked_beacons_are_heard_and_others_keep_their_schedule() -> None:
    ids = {"near": "aa:00:00:00:00:01", "far": "aa:00:00:00:00:02"}
    both = {"near": Link(1.0), "far": Link(2.0)}
    step, split = 0.015, 667  # steps out of range, then in range
    reference = listen(BeaconRadio(BleConfig(), ids, np.random.default_rng(14)), both, 20)
    radio = BeaconRadio(BleConfig(), ids, np.random.default_rng(14))
    first = listen(radio, {"near": Link(1.0)}, split * step)
    assert {s.mac for s in first} == {"aa:00:00:00:00:01"}
    later: list[BeaconSighting] = []
    for k in range(split, round(20 / step)):
        later += radio.hear(k * step, (k + 1) * step, both)
    # Back in range, the far beacon is heard exactly as if it had been in range all along.
    far_later = [s for s in later if s.mac.endswith("02")]
    assert far_later
    assert far_later == [s for s in reference if s.mac.endswith("02") and s.t > split * step]


def test_determinism_by_seed() -> None:
    ids = beacons(10)
    links = {b: Link(3.0, people=i % 2 == 0) for i, b in enumerate(ids)}
    a = BeaconRadio(BleConfig(), ids, np.random.default_rng(15)).hear(0.0, 20.0, links)
    b = BeaconRadio(BleConfig(), ids, np.random.default_rng(15)).hear(0.0, 20.0, links)
    c = BeaconRadio(BleConfig(), ids, np.random.default_rng(16)).hear(0.0, 20.0, links)
    assert a == b
    assert a != c
    assert probe(5.0, samples=300, seed=3) == probe(5.0, samples=300, seed=3)
    assert probe(5.0, samples=300, seed=3) != probe(5.0, samples=300, seed=4)


def test_a_late_start_and_a_long_silence_are_cheap() -> None:
    radio = BeaconRadio(BleConfig(), beacons(15), np.random.default_rng(17))
    links = {b: Link(2.0) for b in beacons(15)}
    started = time.perf_counter()
    assert radio.hear(1e6, 1e6 + 1.0, links)
    assert radio.hear(2e6, 2e6 + 1.0, links)
    assert time.perf_counter() - started < 0.1


def test_hear_rejects_time_running_backwards_and_unknown_beacons() -> None:
    radio = BeaconRadio(BleConfig(), {"a": "aa:00:00:00:00:01"}, np.random.default_rng(0))
    with pytest.raises(ValueError, match="before"):
        radio.hear(1.0, 0.5, {})
    with pytest.raises(ValueError, match="unknown"):
        radio.hear(0.0, 1.0, {"zz": Link(1.0)})


# ------------------------------------------------------------------ beacon differences


def test_beacon_to_beacon_spread_matches_the_report() -> None:
    count = 200
    ids = beacons(count)
    config = BleConfig()
    radio = BeaconRadio(config, ids, np.random.default_rng(19))
    heard = listen(radio, {b: Link(1.0) for b in ids}, 20.0, step=0.1)
    by_mac: dict[str, list[float]] = {}
    for s in heard:
        by_mac.setdefault(s.mac, []).append(s.rssi_dbm)
    means = np.array([np.mean(v) for v in by_mac.values()])
    assert len(means) == count
    assert float(np.std(means, ddof=1)) == pytest.approx(SPREAD_DB, abs=0.5)
    assert float(np.mean(means)) == pytest.approx(config.rssi_at_1m_dbm, abs=0.6)


def test_a_calibrated_beacon_uses_its_own_power() -> None:
    config = BleConfig(rssi_at_1m_by_beacon={"b1": -50.0})
    radio = BeaconRadio(config, beacons(3), np.random.default_rng(20))
    assert radio.rssi_at_1m("b1") == -50.0
    assert radio.rssi_at_1m("b0") != config.rssi_at_1m_dbm
    heard = listen(radio, {"b1": Link(1.0)}, 30)
    assert np.mean([s.rssi_dbm for s in heard]) == pytest.approx(-50.0, abs=0.5)


# ------------------------------------------------------------------ errors


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"distance_m": 0.0}, "distance"),
        ({"distance_m": -3.0}, "distance"),
        ({"distance_m": math.nan}, "distance"),
        ({"distance_m": math.inf}, "distance"),
        ({"distance_m": 1.0, "samples": 0}, "samples"),
        ({"distance_m": 1.0, "samples": 2.5}, "samples"),
        ({"distance_m": 1.0, "seed": -1}, "seed"),
    ],
)
def test_probe_rejects_bad_arguments(kwargs: dict[str, float], message: str) -> None:
    with pytest.raises(MailbotError, match=message) as caught:
        probe(**kwargs)  # type: ignore[arg-type]
    assert len(caught.value.lines) == 1


def test_probe_with_nothing_received_has_no_mean() -> None:
    assert probe(1.0, samples=10, config=BleConfig(reception=0.0)) == {
        "pings": 10,
        "received": 0,
        "rssi_mean": None,
        "rssi_std": None,
    }


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"reception": 1.5}, "[ble] reception:"),
        ({"reception_with_people": -0.1}, "[ble] reception_with_people:"),
        ({"advertising_interval_s": 0.0}, "[ble] advertising_interval_s:"),
        ({"scan_interval_s": 0.1, "scan_window_s": 0.2}, "[ble] scan_window_s:"),
        ({"packet_sigma_db": math.nan}, "[ble] packet_sigma_db:"),
        ({"path_loss_exponent": -1.66}, "[ble] path_loss_exponent:"),  # a rising fit's
    ],
)
def test_impossible_config_is_a_user_error(change: dict[str, Any], key: str) -> None:
    """The config refuses what the radio model cannot run with, so no BeaconRadio ever gets it."""
    with pytest.raises(MailbotError) as caught:
        from_dict({"ble": change}, "robot.toml")
    assert caught.value.lines[0].startswith(f"robot.toml: {key}")
    with pytest.raises(ValueError):
        dataclasses.replace(BleConfig(), **change)
