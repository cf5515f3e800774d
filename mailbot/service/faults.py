"""Faults: conditions a person has to see to, with what happened and what to do.

``FaultWatch.update()`` looks at each frame (and at how the last job ended) and says which faults
began and which ended. The service publishes each change as a ``fault`` event and the faults
still active in its state (docs/mqtt.md), so a dashboard that joins late still sees them.
"""

from __future__ import annotations

from dataclasses import dataclass

from mailbot.messages import ChargingState, SensorFrame

#: A bumper held closed this long is stuck (a recovery backs off within a second or two).
BUMPER_STUCK_S = 5.0
#: Below this charge, off a dock, the battery is low.
BATTERY_LOW_FRACTION = 0.15


@dataclass(frozen=True, slots=True)
class Fault:
    code: str
    what: str
    do: str
    #: The robot cannot drive until a person sees to it: VDA 5050 FATAL, so the dispatcher gives
    #: it no order meanwhile.
    stops: bool = False

    def as_dict(self) -> dict[str, str]:
        return {"fault": self.code, "what": self.what, "do": self.do}


CLIFF = Fault(
    "cliff",
    "a cliff sensor sees a drop: the robot stopped",
    "move it back from the edge or stairs, then resume",
    stops=True,
)
WHEEL_DROP = Fault(
    "wheel_drop",
    "a wheel has dropped: the robot is lifted or stuck on something",
    "set it down flat on the floor, then resume",
    stops=True,
)
BUMPER_STUCK = Fault(
    "bumper_stuck",
    f"the bumper has been pressed for over {BUMPER_STUCK_S:.0f} s",
    "clear what it is pushing against, or free the bumper",
    stops=True,
)
BATTERY_LOW = Fault(
    "battery_low",
    f"the battery is below {BATTERY_LOW_FRACTION:.0%} and the robot is not charging",
    "send it to a dock (dock), or put it on one",
)
CHARGING_FAULT = Fault(
    "charging_fault",
    "the dock reports a charging fault",
    "lift the robot off the dock and set it back; check the dock's power",
)


def job_failed(job_id: int, reason: str) -> Fault:
    return Fault(
        "job_failed",
        f"job {job_id} failed: {reason}",
        "find the robot (the map shows where it was), then send the job again or cancel it",
    )


class FaultWatch:
    """The faults active now, by code; ``update`` returns (began, ended)."""

    def __init__(self) -> None:
        self.active: dict[str, Fault] = {}
        self._bumped_since: float | None = None
        self._failed: Fault | None = None

    def job_ended(self, job_id: int, delivered: bool, reason: str) -> None:
        """A failed job is a fault until the next run starts (``run_started``)."""
        self._failed = None if delivered else job_failed(job_id, reason)

    def run_started(self) -> None:
        self._failed = None

    def update(self, frame: SensorFrame) -> tuple[list[Fault], list[Fault]]:
        base = frame.base
        if base.bumped:
            self._bumped_since = frame.t if self._bumped_since is None else self._bumped_since
        else:
            self._bumped_since = None
        now: list[Fault] = []
        if base.cliff:
            now.append(CLIFF)
        if base.wheel_drop_left or base.wheel_drop_right:
            now.append(WHEEL_DROP)
        if self._bumped_since is not None and frame.t - self._bumped_since >= BUMPER_STUCK_S:
            now.append(BUMPER_STUCK)
        if base.charging_state is ChargingState.FAULT:
            now.append(CHARGING_FAULT)
        elif (
            base.battery_capacity_ah > 0
            and base.battery_fraction < BATTERY_LOW_FRACTION
            and not base.charging_state.charging
        ):
            now.append(BATTERY_LOW)
        if self._failed is not None:
            now.append(self._failed)
        current = {f.code: f for f in now}
        began = [f for code, f in current.items() if self.active.get(code) != f]
        ended = [f for code, f in self.active.items() if code not in current]
        self.active = current
        return began, ended
