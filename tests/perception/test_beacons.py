"""The beacon tracker on synthetic passes: events in order, the peak's time, drop-outs, silence."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mailbot.messages import BeaconEventKind, BeaconSighting
from mailbot.perception.beacons import BeaconTracker, white_noise_q

MAC = "d0:6a:d2:02:42:eb"


def pass_by(
    rng: np.random.Generator,
    *,
    speed: float = 0.35,
    offset: float = 1.0,
    span: float = 12.0,
    drop: float = 0.124,
    sigma: float = 4.5,
    interval: float = 0.1,
) -> list[BeaconSighting]:
    """Drive from x = -span to +span past a beacon at (0, offset); closest at t = span / speed."""
    out = []
    t = 0.0
    while t < 2 * span / speed:
        x = -span + speed * t
        d = math.hypot(x, offset)
        rssi = -69.6 - 17.8 * math.log10(max(d, 0.1)) + rng.normal(0, sigma)
        if rng.random() > drop:
            out.append(BeaconSighting(t, MAC.upper(), round(rssi)))
        t += interval
    return out


def feed(tracker: BeaconTracker, sightings: list[BeaconSighting], step: float = 0.015) -> list:
    events = []
    i = 0
    t = 0.0
    end = sightings[-1].t + 5.0
    while t < end:
        t += step
        batch = []
        while i < len(sightings) and sightings[i].t <= t:
            batch.append(sightings[i])
            i += 1
        events += tracker.update(batch, t)
    return events


def test_a_pass_gives_approaching_closest_leaving_then_lost() -> None:
    tracker = BeaconTracker({MAC: "Nicol"})
    events = feed(tracker, pass_by(np.random.default_rng(1)))
    kinds = [e.kind for e in events]
    assert kinds == [
        BeaconEventKind.APPROACHING,
        BeaconEventKind.CLOSEST,
        BeaconEventKind.LEAVING,
        BeaconEventKind.LOST,
    ]
    assert all(e.beacon == "Nicol" for e in events)
    closest = events[1]
    assert closest.peak_t is not None
    true_peak = 12.0 / 0.35
    assert abs(closest.peak_t - true_peak) * 0.35 < 1.5  # metres along the path
    assert closest.t > closest.peak_t  # it is known only after the peak


@pytest.mark.slow
def test_peak_time_error_over_many_passes_at_the_seed_drop_out_rate() -> None:
    errors = []
    for seed in range(30):
        tracker = BeaconTracker({MAC: "Nicol"})
        events = feed(tracker, pass_by(np.random.default_rng(seed)))
        closest = [e for e in events if e.kind is BeaconEventKind.CLOSEST]
        assert len(closest) == 1, seed
        assert closest[0].peak_t is not None
        errors.append(abs(closest[0].peak_t - 12.0 / 0.35) * 0.35)
    assert float(np.median(errors)) < 1.0


def test_unknown_macs_are_ignored() -> None:
    tracker = BeaconTracker({MAC: "Nicol"})
    assert tracker.update([BeaconSighting(0.1, "11:22:33:44:55:66", -60)], 0.1) == []
    assert tracker.tracks() == ()


def test_silence_ends_a_track_with_lost() -> None:
    tracker = BeaconTracker({MAC: "Nicol"})
    tracker.update([BeaconSighting(0.1, MAC, -70)], 0.1)
    assert [t.beacon for t in tracker.tracks()] == ["Nicol"]
    assert tracker.update([], 2.0) == []
    [event] = tracker.update([], 3.2)
    assert event.kind is BeaconEventKind.LOST and event.beacon == "Nicol"
    assert tracker.tracks() == ()


def test_starting_beside_a_beacon_and_driving_away_reports_leaving_only() -> None:
    rng = np.random.default_rng(5)
    sightings = [s for s in pass_by(rng) if s.t > 12.0 / 0.35]  # the second half of a pass
    sightings = [BeaconSighting(s.t - 12.0 / 0.35, s.mac, s.rssi_dbm) for s in sightings]
    kinds = [e.kind for e in feed(BeaconTracker({MAC: "Nicol"}), sightings)]
    assert kinds == [BeaconEventKind.LEAVING, BeaconEventKind.LOST]


def test_process_noise_is_filterpys_discrete_white_noise() -> None:
    """The tracker writes Q out by hand for speed; it must be the matrix filterpy would build."""
    from filterpy.common import Q_discrete_white_noise

    for dt, q in ((0.137, 0.2), (1.5, 3.0), (0.01, 0.05)):
        assert np.allclose(white_noise_q(dt, q), Q_discrete_white_noise(2, dt, q))
