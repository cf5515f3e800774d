"""The 2021–22 nodes tick by tick: its start state, its right turn, its alternating corrections."""

from __future__ import annotations

from mailbot.lineage.threshold_driver import State, ThresholdController, translate
from mailbot.messages import DriveCommand
from tests.lineage.conftest import FakeIO, run_readings, run_until

FORWARD, SRIGHT, RIGHT, STOP = (
    DriveCommand(0.2, 0.0),
    DriveCommand(0.05, -0.5),
    DriveCommand(0.0, -3.5),
    DriveCommand(),
)


def commands_after(io: FakeIO, t: float) -> list[DriveCommand]:
    return [c for when, c in io.commands if when > t]


def test_translate_as_the_2021_translator() -> None:
    assert translate("sleft") == DriveCommand(0.05, 0.5)
    assert translate("") == DriveCommand()  # an action never set: a zero Twist


def test_in_band_it_drives_forward_every_driver_tick(io: FakeIO) -> None:
    ctl = ThresholdController()
    run_until(ctl, io, 2.0)
    assert ctl.state is State.RIGHT_TURN_APPROACH  # where the driver starts, as written
    assert commands_after(io, 0.0) == [FORWARD] * 10  # one every 0.2 s
    assert not any(ctl.flags.values())


def drift_out(ctl: ThresholdController, io: FakeIO, until: State) -> None:
    """Move the wall away a reading at a time (slowly enough for the 1.5× filter) until the
    driver is in ``until``."""
    r = 0.15
    while ctl.state is not until:
        r += 0.01
        io.ranges_m = [r / 0.94, r]
        run_readings(ctl, io, 1)


def test_too_far_at_the_start_turns_right_on_the_spot_then_stops(io: FakeIO) -> None:
    ctl = ThresholdController()
    run_until(ctl, io, 1.0)
    drift_out(ctl, io, State.RIGHT_TURN_ARRIVED)
    assert ctl.flags["too_far"]
    start = io.now
    run_until(ctl, io, io.now + 1.2)
    assert commands_after(io, start) == [RIGHT, RIGHT, RIGHT, FORWARD, FORWARD, STOP]
    assert ctl.state is State.WALL_FOLLOW


def test_a_correction_alternates_with_forward(io: FakeIO) -> None:
    ctl = ThresholdController()
    ctl.state = State.WALL_FOLLOW
    run_until(ctl, io, 1.0)
    while not ctl.flags["too_far"]:  # drifting out, slowly enough for the 1.5× filter
        io.ranges_m = [x + 0.01 for x in io.ranges_m]
        run_readings(ctl, io, 1)
    start = io.now
    run_until(ctl, io, io.now + 0.8)
    assert commands_after(io, start) == [SRIGHT, FORWARD, SRIGHT, FORWARD]


def test_the_right_turn_counter_is_never_reset(io: FakeIO) -> None:
    ctl = ThresholdController()
    run_until(ctl, io, 1.0)
    drift_out(ctl, io, State.RIGHT_TURN_ARRIVED)
    run_until(ctl, io, io.now + 1.4)  # the first turn, and back to WallFollow
    assert ctl.state is State.WALL_FOLLOW
    ctl.reached("right", io.now, io)  # type: ignore[arg-type]
    assert ctl.state is State.RIGHT_TURN_APPROACH
    io.ranges_m = [x + 0.01 for x in io.ranges_m]  # still too far
    run_readings(ctl, io, 1)
    start = io.now
    run_until(ctl, io, io.now + 0.2)
    assert commands_after(io, start) == [STOP]  # the second right turn: no turn at all
