"""The 2022–23 ``PID`` class, as written, with the clock injected instead of ``time.time()``.

``out = Kp·e + Ki·∫e + Kd·de/dt`` with ``e = SetPoint − feedback``, the integral clamped to ±20,
computed only when at least ``sample_time`` has passed since the last computation (otherwise
``output`` keeps its last value). The robot ran ``PID(1.1, 0, 0)`` with a sample time of 0.07 s.
"""

from __future__ import annotations


class LineagePid:
    def __init__(
        self, p: float, i: float, d: float, now: float, *, setpoint: float, sample_time: float
    ) -> None:
        self.kp, self.ki, self.kd = p, i, d
        self.setpoint = setpoint
        self.sample_time = sample_time
        self.last_time = now
        self.windup_guard = 20.0
        self.i_term = 0.0
        self.last_error = 0.0
        self.output = 0.0

    def update(self, feedback: float, now: float) -> None:
        error = self.setpoint - feedback
        delta_time = now - self.last_time
        delta_error = error - self.last_error
        if delta_time >= self.sample_time:
            p_term = self.kp * error
            self.i_term = max(-self.windup_guard, min(self.windup_guard, self.i_term + error * delta_time))
            d_term = delta_error / delta_time if delta_time > 0 else 0.0
            self.last_time = now
            self.last_error = error
            self.output = p_term + self.ki * self.i_term + self.kd * d_term
