"""Which beacon the robot is passing, and where in the pass it is.

One Kalman filter per beacon on [RSSI, RSSI rate], predicted with each packet's own interval
(advertisements arrive irregularly and many are lost). The rate's sign, weighed by its own
uncertainty, says whether the robot nears or leaves the beacon; with hysteresis that gives the
events approaching → closest → leaving, and silence longer than a timeout gives lost. Because the
filter's rate lags, the closest event reports ``peak_t`` from a quadratic fit to the raw packets
around the peak, which is not lagged.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import KalmanFilter

from mailbot.messages import BeaconEvent, BeaconEventKind, BeaconSighting, BeaconTrack

#: Packets before a new track's filtered level is steady enough to measure a rise from.
SETTLED_PACKETS = 10


def white_noise_q(dt: float, variance: float) -> np.ndarray:
    """filterpy's ``Q_discrete_white_noise(2, dt, variance)``, written out: it is built for every
    packet, and the general helper costs more than the filter step itself."""
    q3, q2 = variance * dt**3 / 2, variance * dt**2
    return np.array([[variance * dt**4 / 4, q3], [q3, q2]])


@dataclass(frozen=True, slots=True)
class TrackerParams:
    rssi_sigma_db: float = 4.5  # per-packet noise (docs/ble.md)
    rate_noise: float = 0.2  # white-noise variance of the rate's change, dB²/s³
    initial_rate_std_dbps: float = 2.0
    trend_sigma: float = 3.0  # |rate| / σ(rate) needed to call a trend
    closest_sigma: float = 2.5  # after approaching, a falling trend this clear …
    closest_drop_db: float = 2.0  # … with the level this far below its peak: the peak is past
    rise_db: float = 8.0  # a settled level risen this much, then falling: a pass too slow to trend
    leave_drop_db: float = 6.0  # below the peak by this much after closest: leaving
    floor_dbm: float = -97.0  # weaker than this, a trend is not trusted
    silence_timeout_s: float = 3.0
    history_s: float = 40.0  # packets kept for finding the peak
    peak_window_s: float = 6.0  # packets this near the filtered maximum shape the peak fit


@dataclass(slots=True)
class _Track:
    beacon: str
    kf: KalmanFilter
    last_t: float
    phase: BeaconEventKind = BeaconEventKind.HEARD
    peak_rssi: float = -math.inf
    history: deque[tuple[float, float, float]] = field(default_factory=deque)  # t, raw, filtered
    low_rssi: float = math.inf  # the filtered level's lowest so far, once it has settled
    rise_db: float = 0.0  # the largest climb of the filtered level above an earlier low


class BeaconTracker:
    def __init__(self, macs: Mapping[str, str], params: TrackerParams | None = None) -> None:
        """``macs`` maps a MAC (any case) to the map's beacon id; other advertisers are ignored."""
        self._ids = {mac.lower(): beacon for mac, beacon in macs.items()}
        self.params = params or TrackerParams()
        self._tracks: dict[str, _Track] = {}
        self._snapshot: tuple[BeaconTrack, ...] | None = None

    def _new(self, beacon: str, sighting: BeaconSighting) -> _Track:
        kf = KalmanFilter(dim_x=2, dim_z=1)
        kf.x = np.array([[sighting.rssi_dbm], [0.0]])
        kf.P = np.diag([self.params.rssi_sigma_db**2, self.params.initial_rate_std_dbps**2])
        kf.H = np.array([[1.0, 0.0]])
        kf.R = np.array([[self.params.rssi_sigma_db**2]])
        return _Track(beacon, kf, sighting.t)

    def update(self, sightings: Iterable[BeaconSighting], now: float) -> list[BeaconEvent]:
        events: list[BeaconEvent] = []
        for sighting in sightings:
            self._snapshot = None
            beacon = self._ids.get(sighting.mac.lower())
            if beacon is None:
                continue
            track = self._tracks.get(beacon)
            if track is None:
                track = self._tracks[beacon] = self._new(beacon, sighting)
            else:
                dt = max(sighting.t - track.last_t, 1e-3)
                track.kf.predict(
                    F=np.array([[1.0, dt], [0.0, 1.0]]), Q=white_noise_q(dt, self.params.rate_noise)
                )
                track.kf.update(sighting.rssi_dbm)
                track.last_t = sighting.t
            track.history.append((sighting.t, sighting.rssi_dbm, float(track.kf.x[0, 0])))
            while track.history and track.history[0][0] < sighting.t - self.params.history_s:
                track.history.popleft()
            events += self._advance(track, sighting.t)
        for beacon, track in list(self._tracks.items()):
            if now - track.last_t > self.params.silence_timeout_s:
                del self._tracks[beacon]
                self._snapshot = None
                events.append(BeaconEvent(now, beacon, BeaconEventKind.LOST, float(track.kf.x[0, 0])))
        return events

    def _advance(self, track: _Track, t: float) -> list[BeaconEvent]:
        p = self.params
        rssi, rate = float(track.kf.x[0, 0]), float(track.kf.x[1, 0])
        trend = rate / math.sqrt(float(track.kf.P[1, 1]))
        if len(track.history) >= SETTLED_PACKETS:  # a new track's first levels are mostly noise
            track.peak_rssi = max(track.peak_rssi, rssi)
            track.low_rssi = min(track.low_rssi, rssi)
            track.rise_db = max(track.rise_db, rssi - track.low_rssi)  # a rise, low first, then high
        rising, falling = trend > p.trend_sigma and rssi > p.floor_dbm, trend < -p.trend_sigma
        past_peak = trend < -p.closest_sigma and rssi <= track.peak_rssi - p.closest_drop_db
        kind = None
        if track.phase in (BeaconEventKind.HEARD, BeaconEventKind.LEAVING) and rising:
            kind = BeaconEventKind.APPROACHING
            track.peak_rssi = rssi
        elif track.phase is BeaconEventKind.HEARD and falling:
            if track.rise_db >= p.rise_db:
                # It rose clearly but too slowly to call a trend: still a pass.
                track.phase = BeaconEventKind.CLOSEST
                return [
                    BeaconEvent(
                        t, track.beacon, BeaconEventKind.CLOSEST, track.peak_rssi, self._peak_time(track)
                    )
                ]
            kind = BeaconEventKind.LEAVING  # it started near the beacon: no pass to report
        elif track.phase is BeaconEventKind.APPROACHING and past_peak:
            track.phase = BeaconEventKind.CLOSEST
            return [
                BeaconEvent(t, track.beacon, BeaconEventKind.CLOSEST, track.peak_rssi, self._peak_time(track))
            ]
        elif track.phase is BeaconEventKind.CLOSEST and rssi <= track.peak_rssi - p.leave_drop_db:
            kind = BeaconEventKind.LEAVING
        if kind is None:
            return []
        track.phase = kind
        return [BeaconEvent(t, track.beacon, kind, rssi)]

    def _peak_time(self, track: _Track) -> float | None:
        """When the robot was nearest: the vertex of a parabola fitted to the raw packets around
        the filtered level's maximum (the maximum itself lags by the filter's delay), or that
        maximum's time when the packets there show no clear peak."""
        if not track.history:
            return None
        data = np.array(track.history)
        t_max = float(data[int(np.argmax(data[:, 2])), 0])
        w = self.params.peak_window_s
        near = data[np.abs(data[:, 0] - t_max) <= w]
        if len(near) < 8:
            return t_max
        c2, c1, _ = np.polyfit(near[:, 0] - t_max, near[:, 1], 2)
        vertex = -c1 / (2 * c2) if c2 < 0 else math.inf
        return t_max + float(vertex) if abs(vertex) <= w else t_max

    def tracks(self) -> tuple[BeaconTrack, ...]:
        """Every beacon heard lately, strongest first, as its filter stood at its last packet."""
        if self._snapshot is None:
            self._snapshot = tuple(
                sorted(
                    (
                        BeaconTrack(
                            t.beacon,
                            float(t.kf.x[0, 0]),
                            float(t.kf.x[1, 0]),
                            math.sqrt(float(t.kf.P[0, 0])),
                            t.phase,
                            t.last_t,
                        )
                        for t in self._tracks.values()
                    ),
                    key=lambda b: -b.rssi_dbm,
                )
            )
        return self._snapshot
