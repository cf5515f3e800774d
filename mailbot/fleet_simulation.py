"""Several robots in one simulated world, each with its own stack, ticked in lockstep.

One ``SimClock`` is the fleet's time. Each tick, the world steps everything to the tick's time
(``World.advance_to``), every robot ticks in turn, in the order they were added, on that time
(each runner's clock is a ``LockstepClock``, whose sleep does not move time on for the robots
after it), and then the loop advances the clock by one period. A robot with a run ticks its
runner; a robot without one is read, its perception updated, and it stands still in Passive (so
it charges on a dock), as the service holds it between jobs.

Each robot's stack comes from the composition root (``build_stack``), in a blackboard namespace
of its own (its name: ``/mb-1``, ``/mb-2``, ...), and robot ``i`` gives way in rank ``i``
(``mailbot.config.give_way_rank``); two or more pass each other's docks clear
(``TreeContext.fleet``). Every random number comes from the seed: the
world's (fading, people) as in ``simulate()``, and robot ``i``'s sensors from
``default_rng(seed)`` for the first and ``default_rng([seed, i])`` for the others. So a fleet of
one drives exactly as ``simulate()`` does.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from mailbot.clock import LockstepClock, SimClock
from mailbot.config import Config, give_way_rank
from mailbot.messages import STOP, OiMode
from mailbot.runner import PERIOD_S, Runner
from mailbot.sim.robot import RobotParams, SensorNoise, SimRobot
from mailbot.sim.world import World
from mailbot.simulation import simulated_world
from mailbot.stack import Stack, build_stack, time_limit_s, tree_context
from mapping.geometry import Placement
from mapping.model import TunnelMap
from mapping.planner import Route
from trees.keys import Outcome, OutcomeReason


def robot_rng(seed: int, index: int) -> np.random.Generator:
    """Robot ``index``'s sensor noise in a run of ``seed``: the first robot's is ``simulate()``'s,
    so a fleet of one drives as a lone robot does."""
    return np.random.default_rng(seed if index == 0 else [seed, index])


@dataclass(slots=True)
class Member:
    """One robot of the fleet, its stack, and the run it is on (None between runs)."""

    name: str
    robot: SimRobot
    stack: Stack
    route: Route | None = None
    deadline_t: float = 0.0
    #: How each finished run ended, in order.
    outcomes: list[Outcome] = field(default_factory=list)
    _idle_mode: OiMode | None = None

    @property
    def runner(self) -> Runner:
        return self.stack.runner

    @property
    def busy(self) -> bool:
        return self.route is not None


class FleetSimulation:
    """``len(starts)`` robots in the tunnels of ``tmap``, robot ``i`` standing at ``starts[i]``."""

    def __init__(
        self,
        tmap: TunnelMap,
        starts: Sequence[Placement],
        *,
        seed: int = 0,
        noise: SensorNoise = SensorNoise.NOMINAL,
        pedestrians: int = 0,
        crowd: str = "calm",
        config: Config | None = None,
        params: RobotParams | None = None,
        charge_fraction: float = 1.0,
    ) -> None:
        self.config = config = config or Config()
        self.clock = SimClock()
        self.world: World = simulated_world(
            tmap, config, seed=seed, noise=noise, pedestrians=pedestrians, crowd=crowd
        )
        self.members: list[Member] = []
        # Robots that share the tunnels pass each other's docks clear; a fleet of one is alone.
        shared = replace(
            config, service=replace(config.service, fleet=config.service.fleet or len(starts) > 1)
        )
        for i, start in enumerate(starts):
            clock = LockstepClock(self.clock)
            robot = SimRobot(
                self.world,
                clock,
                robot_rng(seed, i),
                start=start,
                config=config,
                noise=noise,
                params=params,
                charge_fraction=charge_fraction,
            )
            name = f"mb-{i + 1}"
            ctx = tree_context(tmap, shared, self.world.geometry, give_way_rank=give_way_rank(name))
            stack = build_stack(robot, clock, ctx, config, ir_profile=robot.ir_profile, namespace=f"/{name}")
            stack.place(start)
            self.members.append(Member(name, robot, stack))

    def start(self, i: int, route: Route, max_speed_mps: float = 0.45, *, dock_at_end: bool = True) -> None:
        """Send robot ``i`` along ``route``: a fresh tree, and a time limit from the route
        (``dock_at_end``: ``Runner.start``)."""
        member = self.members[i]
        member.stack.start(route, max_speed_mps, dock_at_end=dock_at_end)
        member.route = route
        member.deadline_t = self.clock.now() + time_limit_s(route, self.world.geometry)
        member._idle_mode = None

    def tick(self) -> None:
        """One period for the whole fleet."""
        self.world.advance_to(self.clock.now())
        for member in self.members:
            if member.route is not None:
                self._drive(member)
            else:
                self._hold(member)
        self.clock.advance(PERIOD_S)

    def _drive(self, member: Member) -> None:
        runner = member.runner
        runner.tick()
        outcome = runner.outcome
        if outcome is None and self.clock.now() >= member.deadline_t:
            outcome = Outcome(False, OutcomeReason.TIMEOUT)
        if outcome is not None:
            member.outcomes.append(outcome)
            member.route = None
            member.robot.drive(STOP)

    def _hold(self, member: Member) -> None:
        frame = member.robot.read()
        member.stack.perception.update(frame)
        member.robot.drive(STOP)
        if member._idle_mode is not OiMode.PASSIVE:
            member.robot.set_mode(OiMode.PASSIVE)
            member._idle_mode = OiMode.PASSIVE

    def run_until_idle(self, max_s: float) -> bool:
        """Tick until no robot has a run, or ``max_s`` more simulated seconds; whether all ended."""
        end = self.clock.now() + max_s
        while any(m.busy for m in self.members):
            if self.clock.now() >= end:
                return False
            self.tick()
        return True
