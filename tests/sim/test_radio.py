"""The simulated beacon radio against what the lineage measured, and its timing and API contracts."""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from typing import Any

import numpy as np
import pytest
from scipy import stats

from mailbot.config import BleConfig, from_dict
from mailbot.errors import MailbotError
from mailbot.messages import BeaconSighting
from mailbot.sim.radio import (
    ADV_DELAY_MAX_S,
    FIELD_DISTANCES_M,
    BeaconRadio,
    Link,
    expected_reception,
    field_reception,
    probe,
)
from mailbot.sim.view import PEOPLE_REFRESH_S
from mailbot.sim.world import World
from mapping.model import Exit, Hallway, Junction, Side, TunnelMap, hallway_key
from tests.sim.worlds import hallway_map

# What the lineage measured (seed §3.3): the defaults must reproduce these. The consistency
# factors are received/pings over five distances out to 14.2 m, with and without people between.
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


def field_average(people: bool, samples: int = 20_000, config: BleConfig | None = None) -> float:
    """The probe's received fraction averaged over the field's five distances, as the report averaged."""
    return float(
        np.mean(
            [
                ratio(probe(d, people=people, samples=samples, seed=5 + i, config=config))
                for i, d in enumerate(FIELD_DISTANCES_M)
            ]
        )
    )


@pytest.mark.parametrize(("people", "factor"), [(False, CF_CLEAR), (True, CF_PEOPLE)])
def test_reception_over_the_field_distances_is_the_consistency_factor(people: bool, factor: float) -> None:
    """The report's 90.4 % / 84.8 % are averages over five distances out to 14.2 m, not near-range rates."""
    assert FIELD_DISTANCES_M[0] == 1.0 and FIELD_DISTANCES_M[-1] == RANGE_M and len(FIELD_DISTANCES_M) == 5
    assert field_average(people) == pytest.approx(factor, abs=0.015)


def test_the_old_near_range_fit_misses_the_field_figures() -> None:
    """Decode rates set to the field figures themselves (as fitted at 5 m or less) fall short over
    the field's range: the floor drops the weak tail at 11–14 m on top of them."""
    old = dataclasses.replace(BleConfig(), reception=CF_CLEAR, reception_with_people=CF_PEOPLE)
    assert field_average(False, config=old) < CF_CLEAR - 0.015
    assert field_average(True, config=old) < CF_PEOPLE - 0.03


def test_the_defaults_are_the_field_fit() -> None:
    clear, people = field_reception()
    assert BleConfig().reception == pytest.approx(clear, abs=0.001)
    assert BleConfig().reception_with_people == pytest.approx(people, abs=0.001)
    # A larger people loss leaves less for the decode rate to explain, and the fit follows it.
    louder = dataclasses.replace(BleConfig(), people_loss_db=4.5)
    assert field_reception(louder)[1] > people
    with pytest.raises(MailbotError, match=r"below the 84\.8%"):
        field_reception(dataclasses.replace(BleConfig(), people_loss_db=12.0))


@pytest.mark.parametrize("people", [False, True])
def test_per_distance_reception_is_plausible(people: bool) -> None:
    """Near, the decode rate; then falling with distance as the floor bites; never absurd at 14.2 m."""
    config = BleConfig()
    rates = [ratio(probe(d, people=people, samples=N, seed=20 + i)) for i, d in enumerate(FIELD_DISTANCES_M)]
    decode = config.reception_with_people if people else config.reception
    assert rates[0] == pytest.approx(decode, abs=0.015)
    assert all(b <= a + 0.015 for a, b in itertools.pairwise(rates))
    assert 0.65 < rates[-1] < decode - 0.04
    closed = [expected_reception(d, people) for d in FIELD_DISTANCES_M]
    assert rates == pytest.approx(closed, abs=0.015)


def test_people_cost_more_the_farther_the_beacon() -> None:
    near = ratio(probe(1.0, samples=N, seed=30)) - ratio(probe(1.0, people=True, samples=N, seed=30))
    far = ratio(probe(RANGE_M, samples=N, seed=31)) - ratio(probe(RANGE_M, people=True, samples=N, seed=31))
    assert 0.0 < near < 0.04
    assert far > near + 0.06


@pytest.mark.parametrize(("interval", "window"), [(0.4, 0.3), (0.4, 0.2), (0.06, 0.03), (1.0, 0.1)])
def test_scan_window_duty_cycle_reduces_reception_proportionally(interval: float, window: float) -> None:
    config = dataclasses.replace(BleConfig(), scan_interval_s=interval, scan_window_s=window)
    expected = BleConfig().reception * window / interval
    assert ratio(probe(NEAR_M, samples=20_000, seed=7, config=config)) == pytest.approx(expected, abs=0.015)


def test_heard_advertisements_fall_inside_scan_windows() -> None:
    config = dataclasses.replace(BleConfig(), scan_interval_s=0.4, scan_window_s=0.1)
    radio = BeaconRadio(config, beacons(5), np.random.default_rng(8))
    heard = listen(radio, {b: Link(2.0) for b in beacons(5)}, 30)
    assert heard
    assert all(s.t % 0.4 < 0.1 for s in heard)


# ------------------------------------------------------------------ people in the line of sight

ROBOT_X = 8.0  # in the hallway, 12 m from the beacon at (20, 0)


def people_world() -> World:
    return World(hallway_map(length=20.0, width=2.0, beacon_at_end=True))


def stand(world: World, *people: tuple[float, float]) -> None:
    world.set_moving_discs(np.array([(x, y, 0.25) for x, y in people], dtype=float).reshape(-1, 3))


def blocked(*people: tuple[float, float]) -> bool:
    world = people_world()
    stand(world, *people)
    return world.links(ROBOT_X, 0.0)["B"].people


@pytest.mark.parametrize("at", [(8.6, 0.1), (14.0, 0.45), (14.0, -0.3), (19.2, 0.2)])
def test_a_person_on_the_line_of_sight_at_12_m_blocks_it(at: tuple[float, float]) -> None:
    assert blocked(at)


@pytest.mark.parametrize(
    "at",
    [
        (14.0, 0.8),  # 0.8 m off the line, past the body plus 60 % of the 0.6 m Fresnel radius
        (8.0, 0.5),  # beside the robot: the old rule (anyone within 1 m) counted them
        (6.0, 0.0),  # behind the robot
        (19.9, 0.4),  # beside the beacon, where the zone narrows to nothing
    ],
)
def test_a_person_off_the_line_of_sight_does_not(at: tuple[float, float]) -> None:
    assert not blocked(at)
    assert not blocked()


def test_on_a_long_link_only_people_near_the_line_count() -> None:
    """Halfway along 55 m the 60 % zone is 0.8 m wide, but the clearance stays at the field's 0.4 m."""
    world = World(hallway_map(length=60.0, width=3.0, beacon_at_end=True))
    stand(world, (32.5, 0.6))
    assert world.links(5.0, 0.0)["B"].people
    stand(world, (32.5, 0.9))
    assert not world.links(5.0, 0.0)["B"].people


def hear_through(world: World, seconds: float = 120.0) -> list[BeaconSighting]:
    radio = BeaconRadio(BleConfig(), {"B": "aa:bb:cc:dd:ee:ff"}, np.random.default_rng(40))
    heard: list[BeaconSighting] = []
    step = 0.015
    for k in range(round(seconds / step)):
        heard += radio.hear(k * step, (k + 1) * step, world.links(ROBOT_X, 0.0, k * step))
    return heard


def test_reception_at_12_m_falls_only_for_a_person_in_the_way() -> None:
    alone = people_world()
    aside = people_world()
    stand(aside, (14.0, 0.85), (8.0, 0.5), (5.0, 0.0))
    between = people_world()
    stand(between, (14.0, 0.1))
    clear = hear_through(alone)
    assert hear_through(aside) == clear  # the same advertisements, heard alike
    crowded = hear_through(between)
    assert len(crowded) < 0.92 * len(clear)
    assert np.mean([s.rssi_dbm for s in crowded]) < np.mean([s.rssi_dbm for s in clear]) - 1.0


def test_people_are_rechecked_every_refresh_period_of_sim_time() -> None:
    world = people_world()
    assert not world.links(ROBOT_X, 0.0, 0.0)["B"].people
    stand(world, (14.0, 0.0))  # steps into the line of sight
    assert not world.links(ROBOT_X, 0.0, 0.5 * PEOPLE_REFRESH_S)["B"].people  # not looked at yet
    assert world.links(ROBOT_X, 0.0, PEOPLE_REFRESH_S)["B"].people
    stand(world)  # and away again: without a time, every call looks
    assert not world.links(ROBOT_X, 0.0)["B"].people


def test_round_a_corner_people_on_the_straight_line_do_not_count() -> None:
    a = Junction("A", position=(0.0, 0.0)).with_exit(Side.E, Exit(None, "B"))
    b = (
        Junction("B", position=(20.0, 0.0))
        .with_exit(Side.W, Exit(None, "A"))
        .with_exit(Side.N, Exit("C", "C"))
    )
    c = Junction("C", position=(20.0, 20.0)).with_exit(Side.S, Exit(None, "B"))
    tmap = TunnelMap(
        junctions={"A": a, "B": b, "C": c},
        hallways={
            hallway_key("A", "B"): Hallway("A", "B", 20.0, 2.0),
            hallway_key("B", "C"): Hallway("B", "C", 20.0, 2.0),
        },
    )
    tmap.beacons["C"] = "aa:bb:cc:dd:ee:01"
    world = World(tmap)
    stand(world, (15.0, 10.0))  # on the straight line from (10, 0) to (20, 20), inside rock
    link = world.links(10.0, 0.0)["C"]
    assert link.extra_loss_db > 0.0  # the corner hides it
    assert not link.people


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
