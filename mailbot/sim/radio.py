"""Simulated BLE beacons as the robot's scanner hears them.

The model (numbers and their sources in docs/ble.md): each beacon advertises every
``advertising_interval_s`` plus the Bluetooth spec's random 0–10 ms advDelay; the scanner hears an
advertisement only inside its scan window; a heard advertisement is decoded with probability
``reception`` (``reception_with_people`` when a person stands in the line of sight) and only if its
power is above the receiver's sensitivity; its RSSI follows log-distance path loss from the beacon's
own 1 m power, less ``people_loss_db`` for a person in the way, with Gaussian per-packet noise,
rounded to whole dB as HCI reports it.

The two decode probabilities are not the field's consistency factors themselves: those (90.4 % and
84.8 % received, seed §3.3) are averages over five distances out to 14.2 m, where the sensitivity
floor also drops packets. :func:`field_reception` solves for the probabilities that reproduce them
over :data:`FIELD_DISTANCES_M`; the defaults are its answer for the default level model.

Each beacon draws from its own random stream, seeded once from the injected generator, and draws
the same numbers for every advertisement whether or not it is heard. So what a beacon sends does
not depend on how the caller slices time or on which other beacons are in range: a run is a pure
function of the seed, and slicing a second into 15 ms steps hears exactly what one call hears.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from mailbot.config import BleConfig
from mailbot.errors import MailbotError
from mailbot.messages import BeaconSighting

#: The Bluetooth Core spec's advDelay: 0–10 ms of pseudo-random delay added to every advertising event.
ADV_DELAY_MAX_S = 0.010
#: Path loss is not defined at zero range; closer than this a beacon reads as at this distance.
MIN_DISTANCE_M = 0.1
# Random numbers are drawn in blocks and read as Python floats: per-advertisement numpy calls
# would cost more than the arithmetic they feed.
_BLOCK = 512
# A caller that skips ahead by more than this many advertisements jumps the schedule by the mean
# period instead of drawing through the gap.
_MAX_CATCH_UP = 64
_PROBE_MAC = "00:00:00:00:00:00"

#: The 2023 report's beacon test (seed §3.3): five beacons, each read at five distances with nobody
#: between beacon and Pi and with people standing between them; its consistency factors are the
#: received/pings of each beacon, averaged over the beacons. The report does not list the
#: distances, only that they span where the robot meets a beacon and give a −90 dBm threshold at
#: 14.2 m; these are five evenly spaced from 1 m out to that threshold (docs/ble.md).
FIELD_DISTANCES_M = (1.0, 4.3, 7.6, 10.9, 14.2)
#: The report's consistency factors: received/pings without people, and with people in the way.
FIELD_RECEPTION = 0.904
FIELD_RECEPTION_WITH_PEOPLE = 0.848


@dataclass(frozen=True, slots=True)
class Link:
    """What lies between the robot and one beacon right now, as the world computed it."""

    distance_m: float
    extra_loss_db: float = 0.0  # walls, corners, the robot's own body
    people: bool = False  # someone stands in the line of sight (World.links decides who does)


class _Receiver:
    """The config's numbers, checked once and held as plain floats for the per-packet path."""

    __slots__ = (
        "continuous",
        "interval",
        "people_loss",
        "reception",
        "reception_people",
        "scan_interval",
        "scan_window",
        "sensitivity",
        "sigma",
        "slope",
    )

    def __init__(self, config: BleConfig) -> None:
        self.slope = 10.0 * config.path_loss_exponent
        self.sigma = config.packet_sigma_db
        self.reception = config.reception
        self.reception_people = config.reception_with_people
        self.people_loss = config.people_loss_db
        self.sensitivity = config.sensitivity_dbm
        self.interval = config.advertising_interval_s
        self.scan_interval = config.scan_interval_s
        self.scan_window = config.scan_window_s
        self.continuous = config.scan_window_s >= config.scan_interval_s

    def receive(self, t: float, p1m: float, link: Link, z: float, u: float) -> float | None:
        """The RSSI the scanner reports for an advertisement sent at ``t``, or None if it is missed."""
        if not self.continuous and t % self.scan_interval >= self.scan_window:
            return None
        if u >= (self.reception_people if link.people else self.reception):
            return None
        rssi = (
            p1m
            - self.slope * math.log10(max(link.distance_m, MIN_DISTANCE_M))
            - link.extra_loss_db
            - (self.people_loss if link.people else 0.0)
            + self.sigma * z
        )
        if rssi < self.sensitivity:
            return None
        return float(math.floor(rssi + 0.5))


class _Beacon:
    """One beacon's advertising schedule and its private random stream."""

    __slots__ = ("_delay", "_i", "_loss", "_noise", "_rng", "mac", "next_t", "p1m")

    def __init__(self, mac: str, p1m: float, rng: np.random.Generator) -> None:
        self.mac = mac
        self.p1m = p1m
        self.next_t = math.nan  # set by start(): the schedule begins where the caller's time does
        self._rng = rng
        self._delay: list[float] = []
        self._noise: list[float] = []
        self._loss: list[float] = []
        self._i = _BLOCK
        self._refill()

    def _refill(self) -> None:
        self._delay = (self._rng.random(_BLOCK) * ADV_DELAY_MAX_S).tolist()
        self._noise = self._rng.standard_normal(_BLOCK).tolist()
        self._loss = self._rng.random(_BLOCK).tolist()
        self._i = 0

    def start(self, t0: float, interval: float) -> None:
        """First advertisement at a random phase after ``t0``: beacons are not synchronised."""
        self.next_t = t0 + float(self._rng.random()) * interval

    def step(self, interval: float) -> tuple[float, float, float]:
        """The time, noise and loss draw of the next advertisement; schedules the one after."""
        if self._i == _BLOCK:
            self._refill()
        i = self._i
        self._i = i + 1
        t = self.next_t
        self.next_t = t + interval + self._delay[i]
        return t, self._noise[i], self._loss[i]

    def skip_to(self, t: float, interval: float) -> None:
        """Jump a long silence (the caller skipped time) at the mean period, keeping the phase random."""
        period = interval + ADV_DELAY_MAX_S / 2
        behind = int((t - self.next_t) / period)
        if behind > _MAX_CATCH_UP:
            self.next_t += (behind - 1) * period


class BeaconRadio:
    """The beacons of a map as the robot's BLE scanner hears them, advertisement by advertisement.

    ``beacons`` maps each beacon id to its MAC. A beacon's 1 m power is its entry in
    ``config.rssi_at_1m_by_beacon`` when it was calibrated on its own, else the nominal power
    plus an offset drawn once from N(0, beacon_spread_sigma_db), so beacons differ as the
    lineage's did. The radio keeps each beacon's schedule between calls: call :meth:`hear` with
    consecutive intervals of simulated time.
    """

    def __init__(self, config: BleConfig, beacons: Mapping[str, str], rng: np.random.Generator) -> None:
        self._rx = _Receiver(config)
        ids = list(beacons)
        offsets = rng.normal(0.0, config.beacon_spread_sigma_db, size=len(ids))
        seeds = rng.integers(0, 2**63 - 1, size=len(ids))
        self._beacons: dict[str, _Beacon] = {}
        for beacon_id, offset, seed in zip(ids, offsets.tolist(), seeds.tolist(), strict=True):
            p1m = config.rssi_at_1m_by_beacon.get(beacon_id, config.rssi_at_1m_dbm + offset)
            self._beacons[beacon_id] = _Beacon(beacons[beacon_id].lower(), p1m, np.random.default_rng(seed))
        self._ids = frozenset(ids)
        self._started = False
        self._horizon = -math.inf

    def rssi_at_1m(self, beacon_id: str) -> float:
        """The 1 m power this radio gave ``beacon_id`` (its calibrated value or nominal plus offset)."""
        return self._beacons[beacon_id].p1m

    def hear(self, t_from: float, t_to: float, links: Mapping[str, Link]) -> list[BeaconSighting]:
        """Every advertisement heard in (t_from, t_to], in time order.

        Only beacons with an entry in ``links`` can be heard; the others keep advertising unheard.
        An interval reaching back before the previous call's end does not repeat what was heard.
        """
        if t_to < t_from:
            raise ValueError(f"hear: t_to {t_to} is before t_from {t_from}")
        if not links.keys() <= self._ids:
            unknown = sorted(set(links) - self._ids)
            raise ValueError(f"hear: links for unknown beacons {unknown}")
        rx = self._rx
        interval = rx.interval
        if not self._started:
            for beacon in self._beacons.values():
                beacon.start(t_from, interval)
            self._started = True
        start = max(t_from, self._horizon)
        self._horizon = max(self._horizon, t_to)
        heard: list[BeaconSighting] = []
        for beacon_id, beacon in self._beacons.items():
            if beacon.next_t > t_to:
                continue
            if start - beacon.next_t > _MAX_CATCH_UP * interval:
                beacon.skip_to(start, interval)
            link = links.get(beacon_id)
            while beacon.next_t <= t_to:
                t, z, u = beacon.step(interval)
                if link is None or t <= start:
                    continue
                rssi = rx.receive(t, beacon.p1m, link, z, u)
                if rssi is not None:
                    heard.append(BeaconSighting(t, beacon.mac, rssi))
        if len(heard) > 1:
            heard.sort(key=_time)
        return heard


def _time(sighting: BeaconSighting) -> float:
    return sighting.t


def probe(
    distance_m: float,
    people: bool = False,
    samples: int = 1000,
    seed: int = 0,
    config: BleConfig | None = None,
) -> dict[str, float | int | None]:
    """What the scanner hears of ``samples`` advertisements from a nominal beacon at a fixed distance.

    The beacon has the nominal 1 m power (no spread offset), so the result compares directly with
    the fitted path-loss curve and the lineage's averages; the scan window, packet loss and
    sensitivity apply as in the simulator. Mean and standard deviation are over the received
    (rounded) RSSI values, in dBm and dB to 0.01, and None when nothing was received.
    """
    config = config or BleConfig()
    if isinstance(distance_m, bool) or not isinstance(distance_m, int | float) or not distance_m > 0:
        raise MailbotError(f"probe: distance must be a positive number of metres, not {distance_m!r}")
    if not math.isfinite(distance_m):
        raise MailbotError(f"probe: distance must be finite, not {distance_m!r}")
    if isinstance(samples, bool) or not isinstance(samples, int) or not 1 <= samples <= 10_000_000:
        raise MailbotError(f"probe: samples must be a whole number from 1 to 10000000, not {samples!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise MailbotError(f"probe: seed must be a non-negative whole number, not {seed!r}")
    rx = _Receiver(config)
    beacon = _Beacon(_PROBE_MAC, config.rssi_at_1m_dbm, np.random.default_rng(seed))
    beacon.start(0.0, rx.interval)
    link = Link(float(distance_m), people=bool(people))
    values: list[float] = []
    for _ in range(samples):
        t, z, u = beacon.step(rx.interval)
        rssi = rx.receive(t, beacon.p1m, link, z, u)
        if rssi is not None:
            values.append(rssi)
    if not values:
        return {"pings": samples, "received": 0, "rssi_mean": None, "rssi_std": None}
    data = np.asarray(values)
    std = float(data.std(ddof=1)) if len(values) > 1 else 0.0
    return {
        "pings": samples,
        "received": len(values),
        "rssi_mean": round(float(data.mean()), 2),
        "rssi_std": round(std, 2),
    }


def expected_reception(distance_m: float, people: bool = False, config: BleConfig | None = None) -> float:
    """The fraction of a nominal beacon's advertisements the scanner reports at ``distance_m``.

    What :func:`probe` counts, in closed form: the scan duty cycle, times the decode probability,
    times the share of packets whose level (normal about the path-loss curve, less the people
    loss) is above the sensitivity.
    """
    config = config or BleConfig()
    duty = min(1.0, config.scan_window_s / config.scan_interval_s)
    decode = config.reception_with_people if people else config.reception
    return duty * decode * _above_floor(config, distance_m, people)


def field_reception(config: BleConfig | None = None) -> tuple[float, float]:
    """The ``reception`` and ``reception_with_people`` that reproduce the field's consistency factors.

    With them, a nominal beacon's received fraction averaged over :data:`FIELD_DISTANCES_M` is
    90.4 % in the clear and 84.8 % with a person in the way, given the level model in ``config``
    (path loss, packet noise, people loss, sensitivity). Scanning is taken as continuous, as the
    defaults have it. Refused when the sensitivity floor alone drops more than the field lost.
    """
    config = config or BleConfig()
    fitted = []
    for people, target in ((False, FIELD_RECEPTION), (True, FIELD_RECEPTION_WITH_PEOPLE)):
        kept = sum(_above_floor(config, d, people) for d in FIELD_DISTANCES_M) / len(FIELD_DISTANCES_M)
        if kept < target:
            raise MailbotError(
                f"field_reception: the level model keeps {kept:.1%} of packets "
                f"{'with' if people else 'without'} people over the field's distances, "
                f"below the {target:.1%} the field received"
            )
        fitted.append(target / kept)
    return fitted[0], fitted[1]


def _above_floor(config: BleConfig, distance_m: float, people: bool) -> float:
    """The probability that a packet's level, before rounding, is at or above the sensitivity."""
    level = (
        config.rssi_at_1m_dbm
        - 10.0 * config.path_loss_exponent * math.log10(max(distance_m, MIN_DISTANCE_M))
        - (config.people_loss_db if people else 0.0)
    )
    margin = level - config.sensitivity_dbm
    if config.packet_sigma_db == 0:
        return 1.0 if margin >= 0 else 0.0
    return 0.5 * math.erfc(-margin / (config.packet_sigma_db * math.sqrt(2.0)))
