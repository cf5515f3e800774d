"""The consistency gate: checksum-valid frames the robot could not have sent are never used."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mailbot.robot.consistency import ConsistencyGate, consistent

PERIOD_S = 0.015


def frame(
    left: int = 1000, right: int = 2000, bumps: int = 0, volts: int = 15000, **more: int
) -> dict[int, int]:
    return {7: bumps, 43: left, 44: right, 22: volts, 35: 3}


def test_small_motion_is_consistent_and_encoders_wrap() -> None:
    assert consistent(frame(), frame(left=1017, right=1983))
    assert consistent(frame(left=65530), frame(left=10))  # 16 counts across the wrap
    assert not consistent(frame(), frame(left=1000 + 256))  # a high byte changed
    assert consistent(frame(), frame(left=1000 + 100), frames_apart=3)  # three periods allow 120
    assert not consistent(frame(), frame(bumps=1))  # a discrete field must be equal
    assert not consistent(frame(), frame(volts=15000 + 4096))


def test_a_lone_impossible_frame_is_held_and_never_used() -> None:
    gate = ConsistencyGate()
    t = 0.0
    assert gate.offer(frame(), t) is not None
    t += PERIOD_S
    assert gate.offer(frame(left=1000 + 4096), t) is None  # passed the checksum, not the physics
    t += PERIOD_S
    assert gate.offer(frame(left=1010), t) == frame(left=1010)  # agrees with the last one used
    assert gate.held == 1 and gate.confirmed == 0


def test_a_real_change_is_used_once_the_next_frame_confirms_it() -> None:
    gate = ConsistencyGate()
    assert gate.offer(frame(), 0.0) is not None
    assert gate.offer(frame(bumps=1), PERIOD_S) is None  # the bumper closes: held one frame
    assert gate.offer(frame(bumps=1, left=1005), 2 * PERIOD_S) == frame(bumps=1, left=1005)
    assert gate.confirmed == 1 and gate.held == 0


def test_frames_lost_on_the_way_widen_the_bounds() -> None:
    gate = ConsistencyGate()
    assert gate.offer(frame(), 0.0) is not None
    # 10 periods without a valid frame at full speed: 170 counts is possible.
    assert gate.offer(frame(left=1170, right=2170), 10 * PERIOD_S) is not None


def test_after_a_reset_the_next_frame_is_taken() -> None:
    gate = ConsistencyGate()
    gate.offer(frame(), 0.0)
    gate.reset()
    assert gate.offer(frame(left=30000), PERIOD_S) is not None


@settings(max_examples=200, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    packet=st.sampled_from([7, 22, 35, 43, 44]),
    high_byte=st.integers(1, 255),
)
def test_one_corrupted_frame_in_a_smooth_run_is_never_used(seed: int, packet: int, high_byte: int) -> None:
    """A corrupted high byte (a change of 256 or more) in any of these fields is never used."""
    error = high_byte * 256
    rng = np.random.default_rng(seed)
    gate = ConsistencyGate()
    left, used = 1000, []
    bad_at = int(rng.integers(1, 40))
    sent = []
    for i in range(50):
        left = (left + int(rng.integers(-17, 18))) % 0x10000
        values = frame(left=left)
        sent.append(values)
        if i == bad_at:
            values = {**values, packet: (values[packet] + error) % 0x10000}
        chosen = gate.offer(values, i * PERIOD_S)
        if chosen is not None:
            used.append(chosen)
    assert all(u in sent for u in used)
    assert len(used) >= 48  # the bad one, and at most its neighbour, are held
