"""One simulated delivery: the world, the robot, perception, the tree and the runner, assembled.

``simulate()`` is what ``mailbot sim`` and ``mailbot bench`` run; its result is the summary
``mailbot sim --json`` prints (issue 4). A run is a function of its arguments: every random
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
import py_trees

from mailbot.clock import SimClock
from mailbot.config import Config
from mailbot.messages import BeaconEventKind, ChargingState
from mailbot.perception.localiser import Localiser
from mailbot.perception.pipeline import Perception
from mailbot.runner import Recorder, Runner
from mailbot.sim.crowd import Crowd
from mailbot.sim.robot import RobotParams, SensorNoise, SimRobot, TruePose
from mailbot.sim.world import World
from mapping.geometry import dock_poses
from mapping.model import TunnelMap
from mapping.planner import Route, plan
from trees.context import TreeContext
from trees.motion import WallFollowGains
from trees.root import create_root

#: A delivery that has not ended after this many simulated seconds per metre of route has failed
#: (a route replaced on the way, for a charge stop, adds its own length's worth).
TIME_PER_METRE_S = 12.0
#: A robot starting at a dock station starts on the dock's contacts: its centre this far in front.
DOCK_START_M = 0.19


CHARGING = (ChargingState.FULL_CHARGING, ChargingState.TRICKLE_CHARGING)


@dataclass(slots=True)
class Trace:
    """What the plot needs: the driven trajectory and where junction events happened."""

    xy: list[tuple[float, float]] = field(default_factory=list)
    events: list[tuple[float, float, str]] = field(default_factory=list)


def start_pose(world: World, ctx: TreeContext, origin: str, towards: str) -> TruePose:
    along = ctx.square_m(origin) / 2 + 0.3
    x, y, heading = world.hallway_pose(origin, towards, along, ctx.lane_offset_m)
    return TruePose(x, y, heading)


def dock_start_pose(world: World, junction: str) -> TruePose | None:
    """On the contacts of the dock at ``junction`` (None when it has none), facing the dock."""
    pose = dock_poses(world.map, world.geometry).get(junction)
    if pose is None:
        return None
    x, y, facing = pose
    heading = (facing + 2 * math.pi) % (2 * math.pi) - math.pi  # facing + π, wrapped
    return TruePose(x + DOCK_START_M * math.cos(facing), y + DOCK_START_M * math.sin(facing), heading)


def _charge_limit_s(params: RobotParams) -> float:
    """Time enough to charge an empty battery full on a dock, with half again to spare."""
    net_a = max(params.charge_current_a - params.idle_current_a, 1e-3)
    return 1.5 * params.battery_capacity_ah / net_a * 3600.0 + 600.0


def simulate(
    tmap: TunnelMap,
    origin: str,
    destination: str,
    *,
    seed: int = 0,
    noise: SensorNoise = SensorNoise.NOMINAL,
    pedestrians: int = 0,
    max_speed: float = 0.45,
    config: Config | None = None,
    record: Path | None = None,
    progress: Callable[[float, float], None] | None = None,
    trace: Trace | None = None,
    max_sim_s: float | None = None,
    start: TruePose | None = None,
    route: Route | None = None,
    charge_fraction: float = 1.0,
    params: RobotParams | None = None,
) -> dict[str, Any]:
    """``start`` and ``route`` override the station start and the shortest route (benchmarks
    start mid-hallway and drive routes no planner would choose, such as a u-turn and back).

    Without ``start``, a robot leaving a dock station starts on the dock's contacts, else in the
    first hallway's lane by the origin. ``charge_fraction`` is the battery's charge at the start;
    ``params`` the simulated robot's (its battery and charger among them). Time spent charging
    on a dock does not count against the time limit (it has a limit of its own: an empty battery's
    charge, and half again).
    """
    params = params or RobotParams()
    config = config or Config()
    route = route or plan(tmap, origin, destination)
    rng = np.random.default_rng(seed)
    world = World(
        tmap, fading_rng=np.random.default_rng(seed + 10_000) if noise is not SensorNoise.NONE else None
    )
    crowd = (
        Crowd(tmap, pedestrians, np.random.default_rng(seed + 20_000), world.geometry.widths)
        if pedestrians
        else None
    )
    ctx = TreeContext(tmap, world.geometry, gains=WallFollowGains.from_config(config.wall_follow))
    clock = SimClock()
    start = (
        start or dock_start_pose(world, route.path[0]) or start_pose(world, ctx, route.path[0], route.path[1])
    )
    robot = SimRobot(
        world,
        clock,
        rng,
        start=start,
        config=config,
        noise=noise,
        crowd=crowd,
        params=params,
        charge_fraction=charge_fraction,
    )
    perception = Perception(config, {mac: b for b, mac in tmap.beacons.items()}, profile=robot.ir_profile)
    localiser = Localiser(tmap, World(tmap), config)
    localiser.reset(start.x, start.y, start.heading)
    py_trees.blackboard.Blackboard.clear()
    tree = py_trees.trees.BehaviourTree(create_root(ctx))
    recorder = Recorder.to_file(record) if record else None
    runner = Runner(robot, clock, perception, localiser, tree, tmap, recorder=recorder)
    runner.start(route, max_speed)
    length = route.length_m or sum(
        math.dist(tmap.junctions[a].position or (0, 0), tmap.junctions[b].position or (0, 0))
        for a, b in zip(route.path, route.path[1:], strict=False)
    )
    limit_s = max_sim_s or max(120.0, length * TIME_PER_METRE_S)
    charge_limit_s = _charge_limit_s(params)
    charging_s = 0.0
    driving = route
    travelled, last = 0.0, (start.x, start.y)
    wall0 = time.perf_counter()
    reason = "timeout"
    delivered = False
    frame = None
    while clock.now() - charging_s < limit_s and charging_s < charge_limit_s:
        frame = runner.tick()
        if frame.base.charging_state in CHARGING:
            charging_s += runner.period_s
        current = runner.route
        if current is not None and current is not driving and max_sim_s is None:
            limit_s += max(current.length_m or 0.0, 60.0) * TIME_PER_METRE_S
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
        if progress is not None and runner.ticks % 200 == 0:
            progress(travelled, length)
        outcome = runner.outcome
        if outcome is not None:
            delivered, reason = outcome.delivered, outcome.reason
            break
    if recorder is not None:
        recorder.close()
    sim_s = clock.now()
    return {
        "outcome": "delivered" if delivered else "failed",
        "reason": reason,
        "from": origin,
        "to": destination,
        "path": list(route.path),
        "sim_time_s": round(sim_s, 2),
        "wall_time_s": round(time.perf_counter() - wall0, 3),
        "distance_m": round(travelled, 2),
        "mean_speed_mps": round(travelled / sim_s, 3) if sim_s > 0 else 0.0,
        "collisions": robot.collisions,
        "min_clearance_m": round(robot.min_clearance_m, 3) if math.isfinite(robot.min_clearance_m) else None,
        "junctions": runner.junctions,
        "docked": bool(frame is not None and frame.base.home_base),
        "battery_fraction": round(float(frame.base.battery_fraction), 3) if frame is not None else None,
    }
