"""One simulated delivery: a world, a simulated robot in it, and the stack (``mailbot.stack``).

``simulate()`` is what ``mailbot sim`` and ``mailbot bench`` run; its result is a ``RunSummary``,
whose ``to_json()`` is what ``mailbot sim --json`` prints. A run is a function of its arguments: every random
number comes from generators seeded by ``seed``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mailbot.clock import SimClock
from mailbot.config import Config
from mailbot.messages import BeaconEventKind, PerceptionState
from mailbot.runner import Recorder
from mailbot.sim.crowd import Crowd, People
from mailbot.sim.robot import RobotParams, SensorNoise, SimRobot
from mailbot.sim.world import World
from mailbot.stack import TIME_PER_METRE_S, build_stack, route_length_m, time_limit_s, tree_context
from mapping.geometry import Placement
from mapping.model import TunnelMap
from mapping.planner import Route, plan
from trees.keys import Outcome, OutcomeReason


@dataclass(slots=True)
class Trace:
    """What the plot needs: the driven trajectory and where junction events happened."""

    xy: list[tuple[float, float]] = field(default_factory=list)
    events: list[tuple[float, float, str]] = field(default_factory=list)


@dataclass(frozen=True, slots=True)
class RunSummary:
    """How one simulated delivery went: what ``mailbot sim --json`` prints (:meth:`to_json`)."""

    origin: str
    destination: str
    path: tuple[str, ...]
    ended: Outcome  # how the mission ended: the tree's outcome, or a timeout
    sim_time_s: float
    wall_time_s: float
    distance_m: float
    mean_speed_mps: float
    collisions: int  # contacts with walls and obstacles
    min_clearance_m: float | None  # closest the body came to anything; None if never near
    person_contacts: int  # touches of a person, counted apart: each is a failure
    min_person_clearance_m: float | None  # closest the body came to a person; None without people
    songs: int  # "excuse me"s played (trees.blocked)
    junctions: tuple[dict[str, Any], ...]  # the junction reports, in order
    docked: bool  # ended on a dock's contacts
    battery_fraction: float | None

    @property
    def delivered(self) -> bool:
        return self.ended.delivered

    @property
    def reason(self) -> str:
        return self.ended.text

    @property
    def outcome(self) -> str:
        return "delivered" if self.delivered else "failed"

    def to_json(self) -> dict[str, Any]:
        return {
            "outcome": self.outcome,
            "reason": self.reason,
            "from": self.origin,
            "to": self.destination,
            "path": list(self.path),
            "sim_time_s": self.sim_time_s,
            "wall_time_s": self.wall_time_s,
            "distance_m": self.distance_m,
            "mean_speed_mps": self.mean_speed_mps,
            "collisions": self.collisions,
            "min_clearance_m": self.min_clearance_m,
            "person_contacts": self.person_contacts,
            "min_person_clearance_m": self.min_person_clearance_m,
            "songs": self.songs,
            "junctions": list(self.junctions),
            "docked": self.docked,
            "battery_fraction": self.battery_fraction,
        }


def _rounded(clearance_m: float) -> float | None:
    return round(clearance_m, 3) if math.isfinite(clearance_m) else None


def _charge_limit_s(params: RobotParams) -> float:
    """Time enough to charge an empty battery full on a dock, with half again to spare."""
    net_a = max(params.charge_current_a - params.idle_current_a, 1e-3)
    return 1.5 * params.battery_capacity_ah / net_a * 3600.0 + 600.0


def simulated_world(
    tmap: TunnelMap,
    config: Config,
    *,
    seed: int = 0,
    noise: SensorNoise = SensorNoise.NOMINAL,
    pedestrians: int = 0,
    crowd: str = "calm",
) -> World:
    """The tunnels of ``tmap`` for a run of ``seed``: the beacons' fading (none with ideal
    sensors) and ``pedestrians`` people of the mix ``crowd``, each drawn from its own generator."""
    world = World(
        tmap, fading_rng=np.random.default_rng(seed + 10_000) if noise is not SensorNoise.NONE else None
    )
    if pedestrians:
        world.populate(
            Crowd(
                tmap,
                pedestrians,
                np.random.default_rng(seed + 20_000),
                world.geometry,
                mix=crowd,
                robot_radius_m=config.robot.body_radius_m,
            )
        )
    return world


def simulate(
    tmap: TunnelMap,
    origin: str,
    destination: str,
    *,
    seed: int = 0,
    noise: SensorNoise = SensorNoise.NOMINAL,
    pedestrians: int = 0,
    crowd: str = "calm",
    max_speed: float = 0.45,
    config: Config | None = None,
    record: Path | None = None,
    record_every: int = 1,
    progress: Callable[[float, float], None] | None = None,
    trace: Trace | None = None,
    max_sim_s: float | None = None,
    start: Placement | None = None,
    route: Route | None = None,
    charge_fraction: float = 1.0,
    params: RobotParams | None = None,
    people: People | None = None,
    observe: Callable[[float, Placement, PerceptionState | None], None] | None = None,
) -> RunSummary:
    """``start`` and ``route`` override the station start and the shortest route (benchmarks
    start mid-hallway and drive routes no planner would choose, such as a u-turn and back).
    ``record_every`` N writes only every N-th tick to ``record`` (and the last: ``Recorder``).

    Without ``start``, a robot leaving a dock station starts on the dock's contacts, else in the
    first hallway's lane by the origin. ``charge_fraction`` is the battery's charge at the start;
    ``params`` the simulated robot's (its battery and charger among them). Time spent charging
    on a dock does not count against the time limit (it has a limit of its own: an empty battery's
    charge, and half again). ``pedestrians`` people of the mix ``crowd`` walk the tunnels, or
    ``people`` (a scenario's own, such as ``Standing`` ones) stand in them. ``observe(t, pose,
    perception)`` is called after every tick with the true pose and what perception made of it
    (benchmarks judge a run by it: ``mailbot.bench.lineage``).
    """
    params = params or RobotParams()
    config = config or Config()
    route = route or plan(tmap, origin, destination)
    rng = np.random.default_rng(seed)
    world = simulated_world(tmap, config, seed=seed, noise=noise, pedestrians=pedestrians, crowd=crowd)
    if people is not None:
        world.populate(people)
    clock = SimClock()
    ctx = tree_context(tmap, config, world.geometry)
    placement = start or ctx.start_placement(route.path)
    robot = SimRobot(
        world,
        clock,
        rng,
        start=placement,
        config=config,
        noise=noise,
        params=params,
        charge_fraction=charge_fraction,
    )
    recorder = Recorder.to_file(record, every=record_every) if record else None
    stack = build_stack(robot, clock, ctx, config, ir_profile=robot.ir_profile, recorder=recorder)
    stack.place(placement)
    runner = stack.runner
    stack.start(route, max_speed)
    length = route_length_m(route, world.geometry)
    limit_s = max_sim_s or time_limit_s(route, world.geometry)
    charge_limit_s = _charge_limit_s(params)
    charging_s = 0.0
    driving = route
    travelled, last = 0.0, (placement.x, placement.y)
    wall0 = time.perf_counter()
    ended = Outcome(False, OutcomeReason.TIMEOUT)
    frame = None
    while clock.now() - charging_s < limit_s and charging_s < charge_limit_s:
        frame = runner.tick()
        if frame.base.charging_state.charging:
            charging_s += runner.period_s
        current = runner.route
        if current is not None and current is not driving and max_sim_s is None:
            limit_s += max(route_length_m(current, world.geometry), 60.0) * TIME_PER_METRE_S
            driving = current
        pose = robot.truth
        travelled += math.hypot(pose.x - last[0], pose.y - last[1])
        last = (pose.x, pose.y)
        if trace is not None:
            if runner.ticks % 10 == 0:
                trace.xy.append(last)
            state = runner.perception_state
            if state is not None:
                for event in state.events:
                    if event.kind is BeaconEventKind.CLOSEST:
                        trace.events.append((pose.x, pose.y, event.beacon))
        if observe is not None:
            observe(clock.now(), pose, runner.perception_state)
        if progress is not None and runner.ticks % 200 == 0:
            progress(travelled, length)
        outcome = runner.outcome
        if outcome is not None:
            ended = outcome
            break
    if recorder is not None:
        recorder.close()
    sim_s = clock.now()
    return RunSummary(
        origin=origin,
        destination=destination,
        path=route.path,
        ended=ended,
        sim_time_s=round(sim_s, 2),
        wall_time_s=round(time.perf_counter() - wall0, 3),
        distance_m=round(travelled, 2),
        mean_speed_mps=round(travelled / sim_s, 3) if sim_s > 0 else 0.0,
        collisions=robot.collisions,
        min_clearance_m=_rounded(robot.min_clearance_m),
        person_contacts=robot.person_contacts,
        min_person_clearance_m=_rounded(robot.min_person_clearance_m),
        songs=len(robot.songs),
        junctions=tuple(runner.junctions),
        docked=bool(frame is not None and frame.base.home_base),
        battery_fraction=round(float(frame.base.battery_fraction), 3) if frame is not None else None,
    )
