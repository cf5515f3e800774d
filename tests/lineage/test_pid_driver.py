"""The 2022–23 nodes tick by tick: the IR node's timing, the driver's states, the translator."""

from __future__ import annotations

import pytest

from mailbot.lineage.pid_driver import PidController, State, translate
from mailbot.messages import DriveCommand
from tests.lineage.conftest import FakeIO, run_readings, run_until


def test_translate_as_the_2022_translator() -> None:
    assert translate("0.2:-1.0") == DriveCommand(0.2, -1.0)
    assert translate("0.05:0.15:70.0") == DriveCommand(0.2, 0.1)  # the PID form: angular 2·out
    assert translate("0.2,0") == DriveCommand()  # one field: a zero Twist, a stop


def test_the_first_ten_readings_are_lost_and_find_wall_arcs_right(io: FakeIO) -> None:
    ctl = PidController()
    run_readings(ctl, io, 10)
    assert ctl.state is State.FIND_WALL
    assert [c for _, c in io.commands] == [DriveCommand(0.2, -0.15)] * 10
    assert ctl.lost.events == 0  # no valid reading yet: nothing was lost
    # Each call reads channel 0, then channel 1 some 38 ms later.
    (t0, c0), (t1, c1) = io.reads[:2]
    assert (c0, c1) == (0, 1) and t1 - t0 == pytest.approx(0.045, abs=0.016)


def test_valid_readings_follow_the_wall_with_the_pid(io: FakeIO) -> None:
    ctl = PidController()
    run_readings(ctl, io, 11)
    assert ctl.state is State.WALL_FOLLOWING and len(io.commands) == 10  # found: nothing sent
    io.ranges_m = [0.1064, 0.10]  # parallel, 10 cm off the wall: too close
    run_readings(ctl, io, 1)
    _, command = io.commands[-1]
    assert command.linear_mps == 0.2
    assert command.angular_radps == pytest.approx(2 * 1.1 * (0.15 - 0.10), abs=0.01)  # away, left


def test_a_lost_wall_goes_to_find_wall_then_arcs_right(io: FakeIO) -> None:
    ctl = PidController()
    run_readings(ctl, io, 12)
    sent = len(io.commands)
    io.ranges_m = [0.30, 0.15]  # the front beam past 0.225 m
    run_readings(ctl, io, 1)
    assert ctl.state is State.FIND_WALL and len(io.commands) == sent  # no command this call
    assert ctl.lost.events == 1
    run_readings(ctl, io, 1)
    assert io.commands[-1][1] == DriveCommand(0.2, -0.15)


def test_straight_through_a_junction_stops_on_the_second_lost_reading(io: FakeIO) -> None:
    ctl = PidController()
    run_readings(ctl, io, 12)
    ctl.reached("straight", io.now, io)  # type: ignore[arg-type]
    assert ctl.state is State.STRAIGHT_FOLLOWING
    io.ranges_m = [0.40, 0.40]
    run_readings(ctl, io, 1)
    assert ctl.state is State.STRAIGHT_LOST and io.commands[-1][1] == DriveCommand(0.2, 0.0)
    run_readings(ctl, io, 1)
    # "0.2,0": a comma where a colon was meant, so a stop; and then FindWall's arc to the right.
    assert ctl.state is State.FIND_WALL and io.commands[-1][1] == DriveCommand()


def test_right_turn_stops_then_arcs_until_the_wall_is_found(io: FakeIO) -> None:
    ctl = PidController()
    run_readings(ctl, io, 12)
    ctl.reached("right", io.now, io)  # type: ignore[arg-type]
    io.ranges_m = [0.40, 0.40]
    run_readings(ctl, io, 2)
    assert [c for _, c in io.commands[-2:]] == [DriveCommand(0.0, 0.0), DriveCommand(0.2, -1.0)]
    io.ranges_m = [0.16, 0.15]
    run_readings(ctl, io, 2)
    assert ctl.state is State.RIGHT_FOLLOWING  # and it stays in the turn's states from now on


def test_a_collision_sends_nothing_until_the_next_collision_event(io: FakeIO) -> None:
    ctl = PidController()
    run_readings(ctl, io, 12)
    io.bump = "Cpressed"
    run_until(ctl, io, io.now + 0.2)
    assert ctl.state is State.COLLISION
    sent = len(io.commands)
    io.ranges_m = [0.40, 0.40]  # pressed against it, turned away: the wall is lost
    run_until(ctl, io, io.now + 2.5)
    assert len(io.commands) == sent  # readings change nothing: create_autonomy's latch stops it
    run_until(ctl, io, io.now + 1.0)  # the bumper node repeats the event after 30 messages
    assert ctl.state is State.FIND_WALL and io.commands[-1][1] == DriveCommand(0.2, -0.15)
