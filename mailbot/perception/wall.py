"""Where the right wall is: distance and angle from two IR ranges in an extended Kalman filter.

The state is the wall's distance from the robot's right edge, ``d``, and its angle ``a``
(positive when the robot heads towards it). Between IR samples the filter predicts from odometry:
driving ``ds`` at angle ``a`` closes the gap by ``ds·sin a``, and turning left by ``dθ`` opens the
angle by ``dθ``. Each IR reading is a measurement on its own, so the two sensors need not read at
the same instant: the expected range of a beam from its mount to the wall line is the scalene-
triangle geometry of the 2023 report (§5.4.1) for any mounts, with the beam's range noise growing
with distance as the sensor profile says.

Readings beyond the profile's far limit are no measurement at all: where the lineage chain
clamps, a wall at 40 cm and one at 76 cm both read 27 cm, and believing them put the robot on its
lane when it was half a metre off it. Readings that disagree with the wall by more than
``gate_sigma`` (Mahalanobis) are discarded: a fold-back reading (a wall too close reads far), a
person's leg. A run of discarded or out-of-range readings means the wall is gone (a junction opening);
a run of accepted ones after that means it is back. The two thresholds give the hysteresis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from mailbot.config import IrMount, RobotGeometry
from mailbot.ir import IrProfile, far_limit_m, near_limit_m, range_sigma_m
from mailbot.messages import IrSample, WallEstimate

_SIGMA_STEP_M = 0.001


@dataclass(frozen=True, slots=True)
class WallParams:
    gate_sigma: float = 3.0
    found_after: int = 3  # accepted readings in a row before the wall counts as found
    lost_after: int = 4  # rejected or empty readings in a row before it counts as lost
    max_distance_m: float = 0.6
    q_distance_per_m: float = 2e-5  # m² per metre driven: wall roughness
    q_angle_per_m: float = 4e-3  # rad² per metre driven: wall curvature
    q_angle_per_rad: float = 1e-3  # rad² per radian turned: odometry heading error
    init_distance_std_m: float = 0.02
    init_angle_std_rad: float = 0.15
    clipped_angle_std_rad: float = 0.35  # the angle's 1σ while a beam reads the ADC's full scale
    pair_window_s: float = 0.12  # two beams' readings this close in time may start the filter
    min_incidence_cos: float = 0.2  # a beam this close to parallel with the wall tells little


class _WallFilter(ExtendedKalmanFilter):  # type: ignore[misc]
    """filterpy's EKF state, with its predict and update written out for this model.

    filterpy's general steps (matrix inverse, copies of prior and posterior, callbacks for h and
    its Jacobian) cost about 60 µs per tick here, which alone would hold the simulator below the
    200× real time it must reach; for a two-state filter with one measurement at a time the same
    equations are a few multiplications (Joseph form, so P stays symmetric and positive).
    tests/perception/test_wall.py checks them against filterpy's own predict and update.
    """

    x: np.ndarray
    P: np.ndarray

    def predict_odometry(self, ds: float, dtheta: float, q_d: float, q_a: float) -> None:
        """``predict(u)`` with F = [[1, -ds·cos a], [0, 1]] and Q = diag(q_d, q_a), unrolled for
        the same reason as the update (it runs every 15 ms tick)."""
        d, a = float(self.x[0, 0]), float(self.x[1, 0])
        f01 = -ds * math.cos(a)
        (p00, p01), (_, p11) = self.P.tolist()
        self.x = np.array([[d - ds * math.sin(a)], [a - dtheta]])
        n00 = p00 + 2 * f01 * p01 + f01 * f01 * p11 + q_d
        n01 = p01 + f01 * p11
        self.P = np.array([[n00, n01], [n01, p11 + q_a]])

    def update_scalar(self, innovation: float, h: tuple[float, float], r: float) -> None:
        (p00, p01), (p10, p11) = self.P.tolist()
        h0, h1 = h
        ph0, ph1 = p00 * h0 + p01 * h1, p10 * h0 + p11 * h1  # P Hᵀ
        s = h0 * ph0 + h1 * ph1 + r
        k0, k1 = ph0 / s, ph1 / s
        d, a = float(self.x[0, 0]), float(self.x[1, 0])
        self.x = np.array([[d + k0 * innovation], [a + k1 * innovation]])
        # Joseph form: (I - K H) P (I - K H)ᵀ + K r Kᵀ
        a00, a01, a10, a11 = 1 - k0 * h0, -k0 * h1, -k1 * h0, 1 - k1 * h1
        m00, m01 = a00 * p00 + a01 * p10, a00 * p01 + a01 * p11
        m10, m11 = a10 * p00 + a11 * p10, a10 * p01 + a11 * p11
        q00 = m00 * a00 + m01 * a01 + k0 * r * k0
        q01 = m00 * a10 + m01 * a11 + k0 * r * k1
        q11 = m10 * a10 + m11 * a11 + k1 * r * k1
        self.P = np.array([[q00, q01], [q01, q11]])


class WallEstimator:
    def __init__(
        self,
        front: IrMount,
        rear: IrMount,
        profile: IrProfile,
        geometry: RobotGeometry,
        params: WallParams | None = None,
    ) -> None:
        self._mounts = [
            (m.x_m, m.y_m, math.cos(math.radians(m.angle_deg)), math.sin(math.radians(m.angle_deg)))
            for m in (front, rear)
        ]
        self._profile = profile
        self._far_m = far_limit_m(profile)
        self._near_m = near_limit_m(profile) + 0.003
        steps = int((profile.max_range_m - profile.min_range_m) / _SIGMA_STEP_M) + 1
        self._variances = [
            range_sigma_m(profile, profile.min_range_m + i * _SIGMA_STEP_M) ** 2 for i in range(steps)
        ]
        self._radius = geometry.body_radius_m
        self.params = params or WallParams()
        self._kf = _WallFilter(dim_x=2, dim_z=1)
        self._running = False
        self._ever_ran = False
        self._visible = False
        self._accepted = 0
        self._rejected = 0
        self._latest: list[tuple[float, float] | None] = [None, None]
        self._t = 0.0
        self.outliers = 0

    # ------------------------------------------------------------------ model

    def _variance(self, distance_m: float) -> float:
        """The profile's reading variance at a distance, from a millimetre table (it is asked
        for every reading; the profile's own formula is too slow for that)."""
        i = round((distance_m - self._profile.min_range_m) / _SIGMA_STEP_M)
        return self._variances[min(max(i, 0), len(self._variances) - 1)]

    def _expected(self, sensor: int, d: float, a: float) -> tuple[float, float, float, float]:
        """Expected range of a beam, its derivatives by d and a, and how squarely it meets the wall."""
        mx, my, ux, uy = self._mounts[sensor]
        nx, ny = math.sin(a), -math.cos(a)  # the wall's normal, from the robot towards it
        dnx, dny = math.cos(a), math.sin(a)
        facing = nx * ux + ny * uy
        reach = d + self._radius - (nx * mx + ny * my)
        if facing <= 1e-6:
            return math.inf, 0.0, 0.0, facing
        r = reach / facing
        dr_dd = 1.0 / facing
        dr_da = (-(dnx * mx + dny * my) * facing - reach * (dnx * ux + dny * uy)) / facing**2
        return r, dr_dd, dr_da, facing

    def _hit(self, sensor: int, r: float) -> tuple[float, float]:
        mx, my, ux, uy = self._mounts[sensor]
        return mx + r * ux, my + r * uy

    # ------------------------------------------------------------------ steps

    def predict(self, ds: float, dtheta: float) -> None:
        if not self._running:
            return
        p = self.params
        self._kf.predict_odometry(
            ds,
            dtheta,
            p.q_distance_per_m * abs(ds) + 1e-9,
            p.q_angle_per_m * abs(ds) + p.q_angle_per_rad * abs(dtheta) + 1e-9,
        )

    def update(self, sample: IrSample) -> bool:
        """Take one IR reading; True when it was used."""
        self._t = max(self._t, sample.t)
        if sample.distance_m is None or sample.distance_m > self._far_m:
            self._latest[sample.sensor] = None
            return self._reject()
        self._latest[sample.sensor] = (sample.t, sample.distance_m)
        if not self._running:
            return self._start(sample.t)
        d, a = float(self._kf.x[0, 0]), float(self._kf.x[1, 0])
        r, dr_dd, dr_da, facing = self._expected(sample.sensor, d, a)
        if facing < self.params.min_incidence_cos:
            return self._reject()
        variance = self._variance(sample.distance_m)
        if sample.distance_m <= self._near_m:
            # The ADC at full scale: the wall is at most this far, so only an estimate that puts
            # it farther learns from the reading, and only its distance (pulled in to the limit):
            # two clipped beams say nothing of the angle.
            if r > self._near_m:
                self._kf.update_scalar(self._near_m - r, (dr_dd, 0.0), variance)
            self._forget_angle()
            return self._accept()
        (p00, p01), (_, p11) = self._kf.P.tolist()
        s = dr_dd * dr_dd * p00 + 2 * dr_dd * dr_da * p01 + dr_da * dr_da * p11 + variance
        innovation = sample.distance_m - r
        if innovation * innovation > self.params.gate_sigma**2 * s:
            self.outliers += 1
            return self._reject()
        self._kf.update_scalar(innovation, (dr_dd, dr_da), variance)
        return self._accept()

    def _forget_angle(self) -> None:
        """Reset the angle's variance to the clipped prior: with a beam clipped, what the other
        beam says of the angle rests on a distance known only as an upper bound."""
        (p00, _), (_, p11) = self._kf.P.tolist()
        self._kf.P = np.array([[p00, 0.0], [0.0, max(p11, self.params.clipped_angle_std_rad**2)]])

    def _accept(self) -> bool:
        self._accepted += 1
        self._rejected = 0
        if self._accepted >= self.params.found_after and self._distance_ok():
            self._visible = True
        return True

    def _distance_ok(self) -> bool:
        return -self._radius < float(self._kf.x[0, 0]) <= self.params.max_distance_m

    def _reject(self) -> bool:
        self._rejected += 1
        self._accepted = 0
        if self._rejected >= self.params.lost_after:
            self._visible = False
            self._running = False
        return False

    def _start(self, t: float) -> bool:
        """Start the filter from the newest reading of each beam, if they are close enough in time."""
        front, rear = self._latest
        if front is None or rear is None or abs(front[0] - rear[0]) > self.params.pair_window_s:
            return False
        (fx, fy), (rx, ry) = self._hit(0, front[1]), self._hit(1, rear[1])
        wx, wy = fx - rx, fy - ry
        if wx < 0:
            wx, wy = -wx, -wy
        if math.hypot(wx, wy) < 1e-3:
            return False
        a = math.atan2(wy, wx)
        d = math.sin(a) * rx - math.cos(a) * ry - self._radius
        if not -self._radius < d <= self.params.max_distance_m:
            return False
        self._kf.x = np.array([[d], [a]])
        self._kf.P = np.diag([self.params.init_distance_std_m**2, self.params.init_angle_std_rad**2])
        if min(front[1], rear[1]) <= self._near_m:
            self._forget_angle()
        self._running = self._ever_ran = True
        self._accepted, self._rejected = 1, 0
        return True

    def update_light_bumper(self, right_signal: int, threshold: int = 500) -> None:
        """Optionally fuse the light bumper's right channel: a strong return means the wall is
        within a few centimetres, whatever the IR says (it sees inside the IR's minimum range)."""
        if not self._running or right_signal < threshold:
            return
        self._kf.update_scalar(0.02 - float(self._kf.x[0, 0]), (1.0, 0.0), 0.02**2)

    # ------------------------------------------------------------------ output

    @property
    def visible(self) -> bool:
        return self._visible

    def estimate(self, t: float) -> WallEstimate:
        if not self._ever_ran:
            return WallEstimate(t, math.nan, math.nan, math.inf, math.inf, False)
        d, a = float(self._kf.x[0, 0]), float(self._kf.x[1, 0])
        return WallEstimate(
            t,
            d,
            a,
            math.sqrt(float(self._kf.P[0, 0])),
            math.sqrt(float(self._kf.P[1, 1])),
            self._visible,
        )
