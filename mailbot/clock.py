"""Time for the one loop: simulated (advanced by the loop itself) or monotonic (the wall clock).

Every component that needs the time asks an injected :class:`Clock`, so a simulated run is a pure
function of its seed and nothing reads ``time.time()`` behind the loop's back.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float:
        """Seconds since an arbitrary start; never goes backwards."""
        ...

    def sleep_until(self, t: float) -> None:
        """Return once :meth:`now` has reached ``t`` (at once if it already has)."""
        ...


class SimClock:
    """Simulated time: sleeping advances it instantly, so a run goes as fast as the CPU allows."""

    def __init__(self, start: float = 0.0) -> None:
        self._t = start

    def now(self) -> float:
        return self._t

    def sleep_until(self, t: float) -> None:
        self._t = max(self._t, t)

    def advance(self, dt: float) -> float:
        if dt < 0:
            raise ValueError(f"time cannot go backwards (dt={dt})")
        self._t += dt
        return self._t


class MonotonicClock:
    """The hardware's clock: ``time.monotonic`` from the moment it was made."""

    def __init__(self) -> None:
        self._origin = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._origin

    def sleep_until(self, t: float) -> None:
        delay = t - self.now()
        if delay > 0:
            time.sleep(delay)


class LockstepClock:
    """One robot's clock in a fleet that a single loop ticks in turn (``mailbot.fleet_simulation``).

    ``now()`` is the shared clock's. ``sleep_until()`` does not wait: the robots tick one after
    another at the same time, and the loop advances the shared clock once all have ticked. A
    robot's own sleep must not move time on for the robots after it.
    """

    def __init__(self, shared: SimClock) -> None:
        self._shared = shared

    def now(self) -> float:
        return self._shared.now()

    def sleep_until(self, t: float) -> None:
        pass
