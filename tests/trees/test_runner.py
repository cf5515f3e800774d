"""The runner's safety filter, its blackboard tick by tick, and whole deliveries through
``mailbot.simulation.simulate``."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import py_trees
import pytest
from py_trees.common import Status

from mailbot.clock import SimClock
from mailbot.config import Config, RobotGeometry
from mailbot.messages import (
    EXCUSE_ME,
    BeaconEvent,
    BeaconEventKind,
    DriveCommand,
    OiMode,
    PerceptionState,
    SensorFrame,
    Song,
)
from mailbot.perception.localiser import Localiser
from mailbot.perception.pipeline import Perception
from mailbot.runner import Runner, SafetyFilter
from mailbot.sim.crowd import Standing
from mailbot.simulation import simulate
from mapping.model import Junction, Side, TunnelMap
from mapping.planner import plan
from tests.trees.conftest import DT, context, sensor_frame
from tests.trees.test_blocked import loop_map
from trees import keys

ZERO = DriveCommand(0.0, 0.0)
FORWARD = DriveCommand(0.3, 0.4)
REVERSE = DriveCommand(-0.1, 0.0)
TURN = DriveCommand(0.0, -1.2)


@pytest.fixture
def safety() -> SafetyFilter:
    return SafetyFilter(max_speed_mps=0.5)


# ----------------------------------------------------------------------------------- SafetyFilter


def test_passes_a_clean_command(safety: SafetyFilter) -> None:
    for cmd in (FORWARD, REVERSE, TURN, ZERO):
        assert safety(cmd, sensor_frame(), False, False) == cmd


@pytest.mark.parametrize("side", ["bump_left", "bump_right"])
@pytest.mark.parametrize("cmd", [FORWARD, REVERSE, TURN])
def test_zero_in_the_tick_a_bumper_closes(safety: SafetyFilter, side: str, cmd: DriveCommand) -> None:
    assert safety(cmd, sensor_frame(**{side: True}), False, False) == ZERO


@pytest.mark.parametrize("side", ["bump_left", "bump_right"])
def test_while_closed_no_forward_but_reverse_and_turning(safety: SafetyFilter, side: str) -> None:
    frame = sensor_frame(**{side: True})
    assert safety(FORWARD, frame, True, False) == DriveCommand(0.0, 0.4)
    assert safety(REVERSE, frame, True, False) == REVERSE
    assert safety(TURN, frame, True, False) == TURN


def test_tick_sequence_as_the_runner_tracks_the_bumper(safety: SafetyFilter) -> None:
    """Runner.tick passes the previous frame's bumper as ``bumped_before``."""
    bumped_before = False
    out = []
    for bumped, cmd in [
        (False, FORWARD),
        (True, REVERSE),
        (True, REVERSE),
        (True, FORWARD),
        (False, FORWARD),
    ]:
        frame = sensor_frame(bump_left=bumped)
        out.append(safety(cmd, frame, bumped_before, False))
        bumped_before = frame.base.bumped
    assert out == [FORWARD, ZERO, REVERSE, DriveCommand(0.0, 0.4), FORWARD]


HAZARDS: list[tuple[dict[str, Any], bool]] = [
    ({"cliff": True}, False),
    ({"wheel_drop_left": True}, False),
    ({"wheel_drop_right": True}, False),
    ({}, True),
    ({"cliff": True, "bump_left": True}, False),
]


@pytest.mark.parametrize(("frame", "estop"), HAZARDS)
@pytest.mark.parametrize("bumped_before", [False, True])
@pytest.mark.parametrize("cmd", [FORWARD, REVERSE, TURN])
def test_hazards_stop_everything(
    safety: SafetyFilter, frame: dict[str, Any], estop: bool, bumped_before: bool, cmd: DriveCommand
) -> None:
    assert safety(cmd, sensor_frame(**frame), bumped_before, estop) == ZERO


@pytest.mark.parametrize(
    ("cmd", "expected"),
    [
        (DriveCommand(0.9, 0.1), DriveCommand(0.5, 0.1)),
        (DriveCommand(-0.9, 0.0), DriveCommand(-0.5, 0.0)),
        (DriveCommand(0.5, 0.0), DriveCommand(0.5, 0.0)),
    ],
)
def test_linear_speed_is_held_to_the_limit(
    safety: SafetyFilter, cmd: DriveCommand, expected: DriveCommand
) -> None:
    assert safety(cmd, sensor_frame(), False, False) == expected


# ------------------------------------------------------------------------------ the runner's ticks


@dataclass
class ScriptedRobot:
    """Reads a still robot's frames, 15 ms apart; keeps every command it is sent."""

    t: float = 0.0
    sent: list[DriveCommand] = field(default_factory=list)
    sung: list[Song] = field(default_factory=list)

    def read(self) -> SensorFrame:
        frame = sensor_frame(self.t)
        self.t += DT
        return frame

    def drive(self, command: DriveCommand) -> None:
        self.sent.append(command)

    def set_mode(self, mode: OiMode) -> None:
        pass

    def sing(self, notes: Song) -> None:
        self.sung.append(notes)


class DriveOnTicks(py_trees.behaviour.Behaviour):
    """Writes ``command`` on the ticks numbered in ``ticks`` (from 0), and nothing on the others."""

    def __init__(self, command: DriveCommand, ticks: set[int]) -> None:
        super().__init__("DriveOnTicks")
        self.command, self.ticks, self.count = command, ticks, 0
        self.bb = keys.attach(self, write=(keys.COMMAND,))

    def update(self) -> Status:
        if self.count in self.ticks:
            keys.put(self.bb, keys.COMMAND, self.command)
        self.count += 1
        return Status.RUNNING


def test_a_tick_that_writes_no_command_sends_a_stop() -> None:
    ctx = context()
    config = Config()
    robot = ScriptedRobot()
    forward = DriveCommand(0.2, 0.1)
    tree = py_trees.trees.BehaviourTree(DriveOnTicks(forward, {0, 2, 3}))
    runner = Runner(robot, SimClock(), Perception(config, {}), Localiser(ctx.geometry, config), tree, ctx.map)
    runner.start(plan(ctx.map, "W", "E"), 0.35)
    bb = keys.client("test", read=(keys.COMMAND,))
    seen = []
    for _ in range(5):
        runner.tick()
        seen.append(keys.get(bb, keys.COMMAND))
    stop = DriveCommand()
    assert robot.sent == [forward, stop, forward, forward, stop]
    assert seen == robot.sent  # what the tree left on the blackboard is what was sent


class SeeAndDrive(py_trees.behaviour.Behaviour):
    """Writes a command that counts its own ticks, and keeps what each tick saw."""

    def __init__(self) -> None:
        super().__init__("SeeAndDrive")
        self.seen: list[tuple[float, bool, tuple[str, ...]]] = []  # (t, bumped, beacon events)
        self.bb = keys.attach(self, read=(keys.FRAME, keys.PERCEPTION), write=(keys.COMMAND,))

    def update(self) -> Status:
        frame, state = keys.get(self.bb, keys.FRAME), keys.get(self.bb, keys.PERCEPTION)
        self.seen.append((round(frame.t, 3), frame.base.bumped, tuple(e.beacon for e in state.events)))
        keys.put(self.bb, keys.COMMAND, DriveCommand(0.1 * len(self.seen), 0.0))
        return Status.RUNNING


class EventsOnTicks:
    """Perception as the runner uses it, with a beacon event on the given frames."""

    def __init__(self, config: Config, events: dict[int, str]) -> None:
        self.inner = Perception(config, {})
        self.events, self.count = events, 0

    def update(self, frame: SensorFrame) -> PerceptionState:
        state = self.inner.update(frame)
        beacon = self.events.get(self.count)
        self.count += 1
        if beacon is None:
            return state
        return replace(state, events=(BeaconEvent(frame.t, beacon, BeaconEventKind.CLOSEST, -70.0, frame.t),))

    @property
    def last_motion(self) -> tuple[float, float]:
        return self.inner.last_motion


class BumpOnTicks(ScriptedRobot):
    """A still robot whose left bumper is closed on the given frames."""

    def __init__(self, bumps: set[int]) -> None:
        super().__init__()
        self.bumps, self.count = bumps, 0

    def read(self) -> SensorFrame:
        frame = sensor_frame(self.t, bump_left=self.count in self.bumps)
        self.t += DT
        self.count += 1
        return frame


def test_a_tree_every_third_frame_holds_its_command_and_misses_no_bump_or_beacon() -> None:
    ctx = context()
    config = Config()
    robot = BumpOnTicks({1})
    behaviour = SeeAndDrive()
    perception = EventsOnTicks(config, {1: "J", 4: "N"})
    runner = Runner(
        robot,
        SimClock(),
        perception,
        Localiser(ctx.geometry, config),  # type: ignore[arg-type]
        py_trees.trees.BehaviourTree(behaviour),
        ctx.map,
        tree_every=3,
    )
    runner.start(plan(ctx.map, "W", "E"), 0.35)
    first, second, third = (DriveCommand(0.1 * k, 0.0) for k in (1, 2, 3))
    expected = [first, ZERO, first, second, second, second, third]  # tick 1: the bumper closes
    for tick, command in enumerate(expected):
        runner.tick()
        assert robot.sent[-1] == command, tick
    # The tree ticked on frames 0, 3 and 6, and heard at 3 the bump and the beacon of frame 1,
    # and at 6 the beacon of frame 4.
    assert behaviour.seen == [(0.0, False, ()), (0.045, True, ("J",)), (0.09, False, ("N",))]


class SingOnTick(py_trees.behaviour.Behaviour):
    """Asks for ``song`` on tick ``at`` (from 0)."""

    def __init__(self, song: Song, at: int) -> None:
        super().__init__("SingOnTick")
        self.song, self.at, self.count = song, at, 0
        self.bb = keys.attach(self, write=(keys.SONG,))

    def update(self) -> Status:
        if self.count == self.at:
            keys.put(self.bb, keys.SONG, self.song)
        self.count += 1
        return Status.RUNNING


def test_a_song_asked_for_is_sent_once_and_cleared() -> None:
    ctx = context()
    config = Config()
    robot = ScriptedRobot()
    tree = py_trees.trees.BehaviourTree(SingOnTick(EXCUSE_ME, 2))
    runner = Runner(robot, SimClock(), Perception(config, {}), Localiser(ctx.geometry, config), tree, ctx.map)
    runner.start(plan(ctx.map, "W", "E"), 0.35)
    bb = keys.client("test", read=(keys.SONG,))
    for tick in range(5):
        runner.tick()
        assert robot.sung == ([EXCUSE_ME] if tick >= 2 else []), tick
        assert keys.get(bb, keys.SONG) is None


# --------------------------------------------------------------------------------- whole deliveries


# (The bundled carleton map's UC → Canal delivers too, but takes ~5 s of wall time with no junction
# to turn at; the L map below drives a right and a left turn in ~1.2 s each.)


def l_map() -> TunnelMap:
    """A (0, 0) ─E─ J (8, 0) ─S─ B (8, −8): two 8 m hallways, 2 m wide, one right-angle junction."""
    tmap = TunnelMap()
    for jid, position in (("A", (0.0, 0.0)), ("J", (8.0, 0.0)), ("B", (8.0, -8.0))):
        tmap.add_junction(Junction(jid, position=position))
    tmap.link("A", Side.E, "J", length_m=8.0, width_m=2.0)
    tmap.link("J", Side.S, "B", length_m=8.0, width_m=2.0)
    return tmap


@pytest.mark.slow
@pytest.mark.parametrize(("origin", "destination", "action"), [("A", "B", "right"), ("B", "A", "left")])
def test_simulated_delivery_through_a_junction(origin: str, destination: str, action: str) -> None:
    summary = simulate(l_map(), origin, destination, seed=0, max_sim_s=120.0)
    assert summary.outcome == "delivered", summary
    assert summary.reason == "delivered"
    assert summary.collisions == 0
    assert summary.path == (origin, "J", destination)
    assert list(summary.junctions) == [
        {"junction": "J", "action": action, "ok": True},
        {"junction": destination, "action": "arrive", "ok": True},
    ]
    assert summary.min_clearance_m > 0.05
    assert 0.1 < summary.mean_speed_mps <= 0.45


@pytest.mark.slow
def test_a_person_standing_in_a_one_metre_hallway_is_never_touched_and_the_robot_goes_round() -> None:
    """The whole stack in the simulator: A → C, a person standing in the lane half-way to B. The
    robot stops short, says "excuse me", turns back and delivers round by D."""
    tmap = loop_map()
    lane_y = -(1.0 / 2 - (RobotGeometry().body_radius_m + 0.15))
    summary = simulate(tmap, "A", "C", seed=0, people=Standing([(5.0, lane_y)]), max_sim_s=240.0)
    assert summary.delivered, summary
    assert summary.person_contacts == 0
    assert summary.collisions == 0
    assert summary.songs == 1
    assert summary.min_person_clearance_m is not None and summary.min_person_clearance_m >= 0.1
    assert [r["junction"] for r in summary.junctions] == ["A", "D", "C"]


@pytest.mark.parametrize("busy", [None, keys.MANOEUVRE, keys.RECOVERY, keys.TURN_BACK])
def test_the_wall_corrects_the_pose_only_between_junctions_with_nothing_under_way(
    monkeypatch: pytest.MonkeyPatch, busy: Any
) -> None:
    """Turning back (like a manoeuvre or a recovery) the wall seen is not the hallway's right wall
    yet: it must not move the map pose."""
    ctx = context()
    config = Config()
    localiser = Localiser(ctx.geometry, config)
    corrected: list[object] = []
    monkeypatch.setattr(localiser, "correct_wall", corrected.append)
    tree = py_trees.trees.BehaviourTree(DriveOnTicks(DriveCommand(), set()))
    runner = Runner(ScriptedRobot(), SimClock(), Perception(config, {}), localiser, tree, ctx.map)
    runner.start(plan(ctx.map, "W", "E"), 0.35)
    localiser.reset(-5.0, -0.68, 0.0)  # mid-way along W → J, on the lane
    if busy is not None:
        keys.put(keys.client("test", write=(busy,)), busy, object())
    runner.tick()
    assert len(corrected) == (1 if busy is None else 0)
