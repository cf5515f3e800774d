"""The harness: create_autonomy's latch, the bumper node, the lost-wall count, on the real
simulated robot."""

from __future__ import annotations

import pytest

from mailbot.bench.lineage import straight_map
from mailbot.lineage.harness import LATCH_S, BumperNode, LostWall, RobotIO, drive
from mailbot.messages import DriveCommand
from mailbot.sim.robot import TruePose
from mailbot.sim.world import World
from tests.lineage.conftest import FakeIO


class OneCommand:
    """Sends one command at its first tick, then nothing."""

    name = "one command"

    def __init__(self) -> None:
        self.lost = LostWall()
        self.sent = False

    def reached(self, turn: str, now: float, io: RobotIO) -> None:
        pass

    def tick(self, now: float, io: RobotIO) -> None:
        if not self.sent:
            io.cmd_vel(DriveCommand(0.2, 0.0))
            self.sent = True


def test_the_latch_stops_a_robot_left_without_commands() -> None:
    tmap, geometry = straight_map(4.04)
    run = drive(OneCommand(), World(tmap, geometry), TruePose(2.0, -0.6, 0.0), seed=1, duration_s=2.0)
    assert run.stopped_by_latch == 1
    x = [p.x for p in run.poses]
    moved = [t for t, a, b in zip(run.t[1:], x, x[1:], strict=False) if b - a > 1e-6]
    # Driving from the first frame; stopped one frame after the latch, then a 0.2 s ramp down.
    assert LATCH_S < moved[-1] < LATCH_S + 0.5
    assert x[-1] - x[0] == pytest.approx(0.2 * 0.3, abs=0.03)


def test_the_bumper_node_publishes_changes_and_repeats_after_thirty(io: FakeIO) -> None:
    node = BumperNode()
    events = []
    for k in range(80):
        io.bump = "Rpressed" if k >= 10 else "unpressed"
        events.append(node.poll(k * 0.1, io))
    published = [(k, e) for k, e in enumerate(events) if e is not None]
    assert published == [(0, "unpressed"), (10, "Rpressed"), (41, "Rpressed"), (72, "Rpressed")]


def test_a_wall_is_lost_only_once_it_was_seen() -> None:
    lost = LostWall()
    for t, valid in enumerate([False, False, True, True, False, False, True, False]):
        lost.reading(valid, float(t))
    assert lost.events == 2 and lost.times == [4.0, 7.0]
