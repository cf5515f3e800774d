"""The one loop (docs/architecture.md), for the simulator and the robot alike.

Each tick: read the robot, update perception and the map pose, write them to the blackboard,
tick the tree, pass its command through the safety filter, drive, record. Nothing else loops;
time is the injected clock's, and the period is the Create's stream period.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, is_dataclass, replace
from pathlib import Path
from typing import IO, Any, Protocol

import py_trees
from py_trees.blackboard import Client

from mailbot.clock import Clock
from mailbot.errors import MailbotError
from mailbot.messages import BeaconEvent, DriveCommand, OiMode, PerceptionState, SensorFrame, Song
from mailbot.perception.localiser import Localiser
from mailbot.perception.pipeline import Perception
from mapping.model import TunnelMap
from mapping.planner import Leg, Route
from trees import keys, snapshot

PERIOD_S = 0.015
#: The keys the runner writes every tick (the sensed inputs, and the stop a tick starts from),
#: the relocation and the song it clears once done, and what it reads.
WRITES = (
    keys.FRAME,
    keys.PERCEPTION,
    keys.POSE,
    keys.NOW,
    keys.ESTOP,
    keys.COMMAND,
    keys.RELOCATE,
    keys.SONG,
)
READS = (
    keys.ROUTE,
    keys.LEG,
    keys.MANOEUVRE,
    keys.RECOVERY,
    keys.MODE,
    keys.OUTCOME,
    keys.JUNCTIONS,
    keys.BLOCKED,
    keys.TURN_BACK,
)


class Robot(Protocol):
    def read(self) -> SensorFrame: ...
    def drive(self, command: DriveCommand) -> None: ...
    def set_mode(self, mode: OiMode) -> None: ...
    def sing(self, notes: Song) -> None: ...


@dataclass(frozen=True, slots=True)
class SafetyFilter:
    """Stops motion in the very tick a hazard appears, whatever the tree asked for.

    A bumper stops everything on the tick it closes and, while it stays closed, forward motion
    (backing off and turning are how the robot gets free). A wheel drop, a cliff or an e-stop
    stops everything. Speeds are held to the limits.
    """

    max_speed_mps: float = 0.5

    def __call__(
        self, command: DriveCommand, frame: SensorFrame, bumped_before: bool, estop: bool
    ) -> DriveCommand:
        base = frame.base
        if estop or base.cliff or base.wheel_drop_left or base.wheel_drop_right:
            return DriveCommand()
        if base.bumped and not bumped_before:
            return DriveCommand()
        v = max(-self.max_speed_mps, min(self.max_speed_mps, command.linear_mps))
        if base.bumped and v > 0:
            v = 0.0
        return DriveCommand(v, command.angular_radps)


class Recorder:
    """Each tick as one JSON line: time, blackboard values, tree statuses, the command sent.

    With ``every`` N, only every N-th tick is written (``mailbot sim --record-every``): the first,
    the (N+1)-th and so on, and the run's last tick too, so that a replay ends where the run ended.
    A tick not written costs next to nothing: it is only held, the latest one, until the next tick
    or :meth:`close`, which writes it. Close straight after the last tick, then: the held tick's line
    is made from the tree and blackboard as they are when it is written.
    """

    def __init__(self, stream: IO[str], every: int = 1) -> None:
        self._stream = stream
        self._every = _every(every)
        self._ticks = 0  # ticks seen, written or not
        self._held: tuple[float, py_trees.trees.BehaviourTree, DriveCommand, str] | None = None
        self._shape_of: object = None  # the root whose shape was written last

    @classmethod
    def to_file(cls, path: Path, every: int = 1) -> Recorder:
        every = _every(every)  # before the file is opened: a bad value must not leave it open
        try:
            return cls(path.open("w", encoding="utf-8"), every)
        except OSError as exc:
            raise MailbotError(f"{path}: cannot write the record: {exc.strerror or exc}") from None

    def write(
        self, t: float, tree: py_trees.trees.BehaviourTree, command: DriveCommand, namespace: str = ""
    ) -> None:
        """Record one tick of the stack whose keys are under ``namespace`` (``keys.namespace``):
        written now if it is an ``every``-th one, else held (see the class)."""
        due = self._ticks % self._every == 0
        self._ticks += 1
        if due:
            self._held = None
            self._line(t, tree, command, namespace)
        else:
            self._held = (t, tree, command, namespace)

    def _line(
        self, t: float, tree: py_trees.trees.BehaviourTree, command: DriveCommand, namespace: str
    ) -> None:
        """Write one tick's line: every key a line has is made here. The tree's shape
        (``trees.snapshot``) is in the first line and whenever the tree is a new one; its statuses,
        one letter per node, in every line."""
        line: dict[str, Any] = {"t": round(t, 3), "command": asdict(command)}
        if tree.root is not self._shape_of:
            self._shape_of = tree.root
            line["tree"] = snapshot.shape(tree.root)
        line["tree_status"] = snapshot.statuses(tree.root)
        storage = py_trees.blackboard.Blackboard.storage
        frame = storage.get(keys.stored_at(keys.FRAME, namespace))
        if isinstance(frame, SensorFrame):
            base = frame.base
            line["battery"] = {
                "fraction": round(base.battery_fraction, 3),
                "charging": base.charging_state.name.lower(),
                "docked": base.home_base,
            }
        line["blackboard"] = {
            key.path: _jsonable(storage[keys.stored_at(key, namespace)])
            for key in keys.ALL
            if keys.stored_at(key, namespace) in storage and key not in (keys.FRAME,)
        }
        self._stream.write(json.dumps(line) + "\n")

    def close(self) -> None:
        """Write the held tick, if any (the run's last, when thinned), and close the file."""
        if self._held is not None:
            held, self._held = self._held, None
            self._line(*held)
        self._stream.close()


def _every(every: int) -> int:
    if every < 1:
        raise ValueError(f"Recorder every must be 1 or more (every tick), not {every}")
    return every


def _jsonable(value: Any) -> Any:
    if is_dataclass(value) and not isinstance(value, type):
        return {k: _jsonable(v) for k, v in asdict(value).items()}
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, float):
        return None if not math.isfinite(value) else round(value, 4)
    if isinstance(value, str | int | bool) or value is None:
        return value
    return str(value)


@dataclass(slots=True)
class Runner:
    robot: Robot
    clock: Clock
    perception: Perception
    localiser: Localiser
    tree: py_trees.trees.BehaviourTree
    tmap: TunnelMap
    safety: SafetyFilter = field(default_factory=SafetyFilter)
    recorder: Recorder | None = None
    on_tick: Callable[[Runner, SensorFrame], None] | None = None
    period_s: float = PERIOD_S
    #: The tree ticks on every ``tree_every``-th frame (``[loop] tree_every``); between, the
    #: command it wrote is held, and the safety filter still sees every frame.
    tree_every: int = 1
    estop: bool = False
    #: Where this stack's keys are kept (``keys.namespace``): "" for a lone robot.
    namespace: str = ""
    _bb: Client = field(init=False)
    _bumped: bool = False
    _mode: OiMode | None = None
    _beacon_junction: dict[str, str] = field(default_factory=dict)
    ticks: int = 0
    perception_state: PerceptionState | None = None
    #: Between the tree's ticks: the command it wrote, and what it has not seen yet (the beacon
    #: events and whether each bumper closed, in the frames it skipped).
    _held: DriveCommand = field(default_factory=DriveCommand)
    _unseen_events: list[BeaconEvent] = field(default_factory=list)
    _unseen_bumps: tuple[bool, bool] = (False, False)

    def __post_init__(self) -> None:
        with keys.namespace(self.namespace):
            self._bb = keys.client("runner", read=READS, write=WRITES)
        self._beacon_junction = self.tmap.beacon_junctions()

    def start(self, route: Route, max_speed: float, *, dock_at_end: bool = True) -> None:
        """Begin a run of ``self.tree`` along ``route``: every key at its start (``keys.reset``);
        ``dock_at_end`` false ends it at the station even where that has a dock.
        A new tree after a cleared blackboard needs the runner's client registered again, so it
        is, every start."""
        with keys.namespace(self.namespace):
            self._bb = keys.client("runner", read=READS, write=WRITES)
            keys.reset(route, max_speed, dock_at_end=dock_at_end)
        self._bumped = False
        self._mode = None
        self.ticks = 0
        self.perception_state = None
        self._held = DriveCommand()
        self._unseen_events, self._unseen_bumps = [], (False, False)
        self.safety = SafetyFilter(max_speed_mps=max(max_speed, 0.1))

    def _hallway(self) -> None:
        leg = keys.leg_ahead(self._bb)
        if leg is not None:
            self.localiser.set_hallway(leg.previous, leg.junction)

    def _in_hallway(self) -> bool:
        """Between junctions, not in a manoeuvre, a recovery or a turn back: where the wall seen is
        the hallway's own right wall."""
        if any(
            keys.get(self._bb, key) is not None for key in (keys.MANOEUVRE, keys.RECOVERY, keys.TURN_BACK)
        ):
            return False
        pose = self.localiser.pose
        if pose.hallway is None:
            return False
        margin = 1.0
        start, end = (self.localiser.geometry.square_m(j) / 2 + margin for j in pose.hallway)
        return start <= pose.along_m <= pose.length_m - end

    def tick(self) -> SensorFrame:
        frame = self.robot.read()
        state = self.perception_state = self.perception.update(frame)
        self._hallway()
        self.localiser.predict(frame.t, *self.perception.last_motion)
        if self._in_hallway():
            # Only between junctions: inside one, the wall seen is not the hallway's, and moving
            # the pose under a manoeuvre's feet would throw it off its path.
            self.localiser.correct_wall(state.wall)
            for event in state.events:
                if event.peak_t is not None and event.beacon in self._beacon_junction:
                    self.localiser.correct_beacon(event.peak_t, self._beacon_junction[event.beacon])
        if self.ticks % self.tree_every == 0:
            self._held = self._think(*self._unseen(frame, state))
        else:
            self._skip(frame, state)
        command = self.safety(self._held, frame, self._bumped, self.estop)
        self._bumped = frame.base.bumped
        self.robot.drive(command)
        if self.recorder is not None:
            self.recorder.write(frame.t, self.tree, command, self.namespace)
        if self.on_tick is not None:
            self.on_tick(self, frame)
        self.ticks += 1
        self.clock.sleep_until(frame.t + self.period_s)
        return frame

    def _think(self, frame: SensorFrame, state: PerceptionState) -> DriveCommand:
        """One tick of the tree on what the robot sensed: the blackboard written, the tree
        ticked, what it asked the runner for done; the command it wrote."""
        keys.put(self._bb, keys.FRAME, frame)
        keys.put(self._bb, keys.PERCEPTION, state)
        keys.put(self._bb, keys.POSE, self.localiser.pose)
        keys.put(self._bb, keys.NOW, frame.t)
        keys.put(self._bb, keys.ESTOP, self.estop)
        keys.put(self._bb, keys.COMMAND, DriveCommand())  # a tick that writes none stops
        self._tick_tree()
        relocation = keys.get(self._bb, keys.RELOCATE)
        if relocation is not None:
            self.localiser.relocate(relocation.came_from, relocation.junction, relocation.peak_t)
            keys.put(self._bb, keys.RELOCATE, None)
        song = keys.get(self._bb, keys.SONG)
        if song is not None:
            self.robot.sing(song)
            keys.put(self._bb, keys.SONG, None)
        mode = keys.get(self._bb, keys.MODE)
        if mode is not self._mode:
            self.robot.set_mode(mode)
            self._mode = mode
        return keys.get(self._bb, keys.COMMAND)

    def _skip(self, frame: SensorFrame, state: PerceptionState) -> None:
        """A frame the tree does not tick on: keep what it must still hear of it."""
        self._unseen_events.extend(state.events)
        left, right = self._unseen_bumps
        self._unseen_bumps = (left or frame.base.bump_left, right or frame.base.bump_right)

    def _unseen(self, frame: SensorFrame, state: PerceptionState) -> tuple[SensorFrame, PerceptionState]:
        """This frame and state with what the skipped frames saw: their beacon events first, and
        a bumper that closed in any of them closed."""
        if not self._unseen_events and not any(self._unseen_bumps):
            return frame, state
        events = (*self._unseen_events, *state.events)
        left, right = self._unseen_bumps
        base = replace(
            frame.base, bump_left=frame.base.bump_left or left, bump_right=frame.base.bump_right or right
        )
        self._unseen_events, self._unseen_bumps = [], (False, False)
        return replace(frame, base=base), replace(state, events=events)

    def _tick_tree(self) -> None:
        """``BehaviourTree.tick()``, less its second walk over every node for visitors when none
        is attached (the loop's case): that walk was a tenth of the simulator's time."""
        tree = self.tree
        if tree.visitors or tree.pre_tick_handlers or tree.post_tick_handlers:
            tree.tick()
            return
        tree.root.tick_once()
        tree.count += 1

    # (Read between runs too, by the service: None until a start.)

    @property
    def blocked(self) -> bool:
        """Stopped for something in the way long enough to have asked it to move (or with no
        way round it): what the service reports as the ``blocked`` activity."""
        blocked = keys.get(self._bb, keys.BLOCKED, None)
        return blocked is not None and (blocked.sung or blocked.no_way_round)

    @property
    def outcome(self) -> keys.Outcome | None:
        return keys.get(self._bb, keys.OUTCOME, None)

    @property
    def route(self) -> Route | None:
        """The route being driven now (a charge stop, or a replan, replaces the one started)."""
        return keys.get(self._bb, keys.ROUTE, None)

    @property
    def leg(self) -> int | None:
        """The index of the route step ahead (route progress, kept across preemption)."""
        return keys.get(self._bb, keys.LEG, None)

    @property
    def current_leg(self) -> Leg | None:
        """The route's leg the robot is on: the hallway it drives, and the junction ahead."""
        route, leg = self.route, self.leg
        return route.leg(leg) if route is not None and leg is not None else None

    @property
    def junctions(self) -> list[dict[str, Any]]:
        return [*keys.get(self._bb, keys.JUNCTIONS, [])]
