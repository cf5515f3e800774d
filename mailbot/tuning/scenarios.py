"""The scenarios the wall-follow gains are scored on: short closed-loop runs along a straight wall.

Each run puts the simulated robot in a straight 2 m hallway and drives it with the tree's own
wall-follow subtree (:func:`trees.wall_follow.create_wall_follow`), tick by tick as the runner
does: read the sensors, update perception, write the blackboard, tick the subtree, drive the
command it wrote. So what is scored is the controller's code path, not a copy of its law. Where
the estimate is not to be trusted the subtree steers on the map pose; here the robot's true pose
stands in for the localiser's (the localiser is not part of what is tuned), so a wall gap tests
what the law does when the wall goes and comes back, not how well the pose holds.

The error scored is the TRUE distance from the robot's right edge (its body circle) to the line
of the right wall, never the estimate. Every random number comes from the scenario's own seed,
so every candidate is scored on the same sensor draws, and time from the simulated clock only.
"""

from __future__ import annotations

import functools
import math
from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np
import py_trees

from mailbot.clock import SimClock
from mailbot.config import Config, WallFollowConfig
from mailbot.messages import DriveCommand, MapPose, OiMode
from mailbot.runner import PERIOD_S
from mailbot.sim.robot import SensorNoise, SimRobot, TruePose
from mailbot.sim.world import World
from mapping.geometry import TunnelGeometry, build_geometry
from mapping.model import Hallway, Junction, Side, TunnelMap, hallway_key
from trees import keys
from trees.context import TreeContext
from trees.wall_follow import create_wall_follow

HALLWAY_WIDTH_M = 2.0
HALLWAY_LENGTH_M = 12.0
#: The hallway runs along +x; its right-hand wall, seen driving along +x, is the line y = WALL_Y.
WALL_Y = -HALLWAY_WIDTH_M / 2
START_X_M = 2.0  # clear of the first junction's square
#: The headline step, and how far the speed variants lie from the speed being tuned for.
STEP_M = 0.08
SPEED_FACTORS = (0.6, 1.3)
MAX_SPEED_MPS = 0.5


@dataclass(frozen=True, slots=True)
class Scenario:
    """One run. ``start_m`` is the right edge's distance from the wall at the start; while
    ``warmup_s`` lasts the robot holds that distance, then the setpoint steps to ``setpoint_m``
    and scoring starts (with no warm-up it starts at once, from rest)."""

    name: str
    speed_mps: float
    start_m: float
    setpoint_m: float
    duration_s: float  # scored time, after the step
    seed: int
    warmup_s: float = 0.0
    angle_rad: float = 0.0  # the start heading, positive towards the wall
    latency_ticks: int = 0  # commands reach the wheels this many loop periods late
    gap_m: float = 0.0  # an opening in the wall this wide (a side passage) ...
    gap_at_m: float = 0.0  # ... beginning this far ahead of the start
    noise: SensorNoise = SensorNoise.NOMINAL


@dataclass(slots=True)
class Run:
    """What one scenario gave: per scored tick, the time since the step, the true distance to the
    wall, whether the command saturated (curvature clipped, or a wheel at its limit) and whether
    perception saw the wall."""

    scenario: Scenario
    t: list[float] = field(default_factory=list)
    distance_m: list[float] = field(default_factory=list)
    saturated: list[bool] = field(default_factory=list)
    visible: list[bool] = field(default_factory=list)
    contacts: int = 0


def headline_step(speed_mps: float, setpoint_m: float) -> Scenario:
    """The step the issue's targets are stated for: 8 cm too far out (23 → 15 cm by default)."""
    return Scenario(
        f"step {100 * (setpoint_m + STEP_M):.0f} → {100 * setpoint_m:.0f} cm",
        speed_mps,
        setpoint_m + STEP_M,
        setpoint_m,
        duration_s=2.5,
        seed=1,
        warmup_s=0.6,
    )


def scenario_set(speed_mps: float, setpoint_m: float) -> tuple[Scenario, ...]:
    """The fixed set: offset steps both ways, two other speeds, angled starts, a latency, a gap."""
    v, d = speed_mps, setpoint_m
    slow, fast = (min(MAX_SPEED_MPS, round(v * f, 3)) for f in SPEED_FACTORS)
    head = headline_step(v, d)
    return (
        head,
        replace(head, name=f"step {100 * (d - 0.05):.0f} → {100 * d:.0f} cm", start_m=d - 0.05, seed=2),
        replace(head, name=f"{head.name} at {slow:.2f} m/s", speed_mps=slow, duration_s=3.0, seed=3),
        replace(head, name=f"{head.name} at {fast:.2f} m/s", speed_mps=fast, seed=4),
        replace(head, name=f"{head.name}, 45 ms late", latency_ticks=3, seed=5),
        Scenario("start 15° towards the wall", v, d, d, 3.0, seed=6, angle_rad=math.radians(15.0)),
        Scenario("start 15° away from the wall", v, d, d, 3.0, seed=7, angle_rad=math.radians(-15.0)),
        replace(
            head,
            name=f"step {100 * (d + 0.05):.0f} → {100 * d:.0f} cm across a 0.5 m gap",
            start_m=d + 0.05,
            duration_s=3.0,
            seed=8,
            gap_m=0.5,
            gap_at_m=0.3,
        ),
    )


@functools.lru_cache(maxsize=8)
def _hallway(gap_m: float, gap_at_m: float) -> tuple[TunnelMap, TunnelGeometry]:
    """A (0, 0) ─ B (HALLWAY_LENGTH_M, 0), with a side passage ``gap_m`` wide to the right when
    asked for: the passage cuts the opening in the wall (its junction's square, sized by the
    wider hallway, lies inside the main one)."""
    tmap = TunnelMap()
    tmap.add_junction(Junction("A", position=(0.0, 0.0)))
    tmap.add_junction(Junction("B", position=(HALLWAY_LENGTH_M, 0.0)))
    links = [("A", "B")]
    if gap_m > 0:
        x = START_X_M + gap_at_m + gap_m / 2
        tmap.add_junction(Junction("X", position=(x, 0.0)))
        tmap.add_junction(Junction("S", position=(x, -4.0)))
        tmap.link("A", Side.E, "X")
        tmap.link("X", Side.E, "B")
        tmap.link("X", Side.S, "S")
        links = [("A", "X"), ("X", "B"), ("X", "S")]
    else:
        tmap.link("A", Side.E, "B")
    for a, b in links:
        width = gap_m if "S" in (a, b) else HALLWAY_WIDTH_M
        tmap.hallways[hallway_key(a, b)] = Hallway(a, b, None, width)
    return tmap, build_geometry(tmap)


def run(scenario: Scenario, gains: WallFollowConfig, config: Config) -> Run:
    """Drive ``scenario`` with ``gains`` (their setpoint is the scenario's, not theirs)."""
    from mailbot.perception.pipeline import Perception

    s = scenario
    radius = config.robot.body_radius_m
    tmap, geometry = _hallway(s.gap_m, s.gap_at_m)
    clock = SimClock()
    start = TruePose(START_X_M, WALL_Y + radius + s.start_m, -s.angle_rad)
    robot = SimRobot(
        World(tmap, geometry), clock, np.random.default_rng(s.seed), start=start, config=config, noise=s.noise
    )
    robot.set_mode(OiMode.FULL)
    perception = Perception(config, {}, profile=robot.ir_profile)
    py_trees.blackboard.Blackboard.clear()  # a run's subtrees and clients, nothing left of the last
    bb = keys.client("tuning-scenario", write=(keys.FRAME, keys.PERCEPTION, keys.POSE, keys.MAX_SPEED))
    keys.put(bb, keys.MAX_SPEED, s.speed_mps)
    holding, stepped = (
        create_wall_follow(
            TreeContext(tmap, geometry, gains=replace(gains, setpoint_m=setpoint_m), robot=config.robot)
        )
        for setpoint_m in (s.start_m, s.setpoint_m)
    )
    command_of = keys.client("tuning-command", read=(keys.COMMAND,))
    pending: deque[DriveCommand] = deque()
    result = Run(s)
    ticks = round((s.warmup_s + s.duration_s) / PERIOD_S)
    for _ in range(ticks):
        frame = robot.read()
        state = perception.update(frame)
        pose = robot.truth
        # The true pose as the map pose, on the hallway A → B (the gap's junction is no stop).
        keys.put(bb, keys.FRAME, frame)
        keys.put(bb, keys.PERCEPTION, state)
        keys.put(bb, keys.POSE, MapPose(pose.x, pose.y, pose.heading, ("A", "B"), pose.x, HALLWAY_LENGTH_M))
        after = frame.t >= s.warmup_s - 1e-9
        (stepped if after else holding).tick_once()
        command: DriveCommand = keys.get(command_of, keys.COMMAND)
        if after:
            result.t.append(frame.t - s.warmup_s)
            result.distance_m.append(pose.y - WALL_Y - radius)
            result.saturated.append(_saturated(command, gains, config))
            result.visible.append(state.wall.visible)
        pending.append(command)
        if len(pending) > s.latency_ticks:
            robot.drive(pending.popleft())
        clock.advance(PERIOD_S)
    result.contacts = robot.collisions
    return result


def _saturated(command: DriveCommand, gains: WallFollowConfig, config: Config) -> bool:
    """Did the law hit a limit: the curvature clipped, or a wheel at the Create's top speed?"""
    v, w = command.linear_mps, command.angular_radps
    if v <= 0.0:
        return False
    left, right = command.wheel_speeds(config.robot.wheel_base_m)
    return abs(w / v) >= gains.max_curvature * (1 - 1e-9) or max(abs(left), abs(right)) >= (
        config.robot.max_wheel_mps * (1 - 1e-9)
    )
