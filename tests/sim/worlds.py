"""Small worlds for simulator and perception tests, built in code."""

from __future__ import annotations

import numpy as np

from mailbot.clock import SimClock
from mailbot.config import Config
from mailbot.sim.robot import SensorNoise, SimRobot, TruePose
from mailbot.sim.world import Disc, World
from mapping.model import Exit, Hallway, Junction, Side, TunnelMap, hallway_key


def hallway_map(length: float = 20.0, width: float = 2.0, beacon_at_end: bool = False) -> TunnelMap:
    """A (0, 0) ─E/W─ B (length, 0): one straight hallway, walls at y = ±width/2."""
    a = Junction("A", position=(0.0, 0.0)).with_exit(Side.E, Exit("B" if beacon_at_end else None, "B"))
    b = Junction("B", position=(length, 0.0), dock=True).with_exit(Side.W, Exit(None, "A"))
    tmap = TunnelMap(
        junctions={"A": a, "B": b}, hallways={hallway_key("A", "B"): Hallway("A", "B", length, width)}
    )
    if beacon_at_end:
        tmap.beacons["B"] = "aa:bb:cc:dd:ee:ff"
    return tmap


def robot_in(
    tmap: TunnelMap,
    start: TruePose,
    *,
    noise: SensorNoise = SensorNoise.NOMINAL,
    seed: int = 0,
    config: Config | None = None,
    obstacles: tuple[Disc, ...] = (),
) -> tuple[SimRobot, SimClock]:
    clock = SimClock()
    robot = SimRobot(
        World(tmap, obstacles=obstacles),
        clock,
        np.random.default_rng(seed),
        start=start,
        noise=noise,
        config=config,
    )
    robot.start()
    robot.safe()
    return robot, clock


def run(robot: SimRobot, clock: SimClock, seconds: float, step: float = 0.015) -> None:
    for _ in range(round(seconds / step)):
        clock.advance(step)
        robot.read()
