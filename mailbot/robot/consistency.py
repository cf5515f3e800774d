"""Frames that pass the checksum but not the physics: the last guard before a frame is used.

The OI's checksum is one byte. Two corrupted bytes in one frame whose errors cancel mod 256 pass
it: at 1 % byte corruption that is about one 57-byte frame in 2,000. Each such frame carries
values the robot never had, typically far off (a high byte changed), which the wall follower,
the odometry or the safety filter would act on.

``ConsistencyGate`` commits a checksum-valid frame only when it agrees with the last committed
one: every value within what the robot can physically change in the frames between (encoders at
most ``MAX_COUNTS_PER_FRAME`` each way, the battery's slow values within their bounds, and every
discrete field — bumps, cliffs, wheel drops, mode, charging, dock IR — exactly equal). A frame
that disagrees waits: the next valid frame that agrees with it confirms it (two frames corrupted
identically are vanishingly rare), and one that agrees with the committed frame shows it was
wrong. A real change of a discrete field (a bumper closing, a dock beam appearing) is therefore
used one frame, 15 ms, later; a corrupted one never.
"""

from __future__ import annotations

from collections.abc import Mapping

from mailbot.messages import count_delta

#: 0.5 m/s at 0.445 mm a count is 17 counts in 15 ms; twice that, for a late frame and slip.
MAX_COUNTS_PER_FRAME = 40
#: How far a value may move in one 15 ms frame. Packets not listed must be equal.
MAX_CHANGE_PER_FRAME: Mapping[int, int] = {
    43: MAX_COUNTS_PER_FRAME,  # left encoder (counts, 16-bit wrap)
    44: MAX_COUNTS_PER_FRAME,  # right encoder
    22: 150,  # battery voltage (mV): a motor's start sags it over several frames
    23: 2000,  # battery current (mA)
    24: 2,  # temperature (°C)
    25: 20,  # battery charge (mAh)
    46: 4095,  # light-bumper signals (0–4095): change as fast as a surface approaches; unbounded
    47: 4095,
    48: 4095,
    49: 4095,
    50: 4095,
    51: 4095,
}
WRAPPING = frozenset({43, 44})
#: A gap longer than this many frames (a lost link) bounds nothing: the next frame is taken.
MAX_FRAMES_APART = 20
STREAM_PERIOD_S = 0.015


def consistent(a: Mapping[int, int], b: Mapping[int, int], frames_apart: int = 1) -> bool:
    """Could the robot have gone from ``a`` to ``b`` in ``frames_apart`` stream periods?"""
    if frames_apart > MAX_FRAMES_APART:
        return True
    for packet, value in b.items():
        before = a.get(packet)
        if before is None:
            continue
        change = value - before
        if packet in WRAPPING:
            change = count_delta(change)
        if abs(change) > MAX_CHANGE_PER_FRAME.get(packet, 0) * frames_apart:
            return False
    return True


class ConsistencyGate:
    """Which checksum-valid frames to use, fed in the order they arrived."""

    def __init__(self) -> None:
        self._committed: dict[int, int] | None = None
        self._committed_t = 0.0
        self._since = 0  # frames since the committed one
        self._pending: dict[int, int] | None = None
        self.held = 0  # frames held back as inconsistent (and never confirmed)
        self.confirmed = 0  # frames that changed a value beyond its bound, confirmed by the next

    def reset(self) -> None:
        """After a reconnection or a restart: the next frame is taken as it comes."""
        self._committed, self._pending, self._since = None, None, 0

    def offer(self, values: dict[int, int], t: float) -> dict[int, int] | None:
        """The frame to use now (``values`` itself), or None to keep the last one. ``t`` is when
        it arrived: frames lost on the way widen the bounds by the periods that passed."""
        self._since += 1
        apart = max(self._since, round((t - self._committed_t) / STREAM_PERIOD_S))
        if self._committed is None or consistent(self._committed, values, apart):
            if self._pending is not None:
                self.held += 1  # the frame that disagreed was the odd one out
            return self._commit(values, t)
        pending, self._pending = self._pending, values
        if pending is not None and consistent(pending, values):
            self.confirmed += 1
            return self._commit(values, t)
        if pending is not None:
            self.held += 1
        return None

    def _commit(self, values: dict[int, int], t: float) -> dict[int, int]:
        self._committed, self._committed_t, self._pending, self._since = values, t, None, 0
        return values
