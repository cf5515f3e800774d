"""A simulated robot standing at a station, as ``mailbot emulate`` and ``mailbot run --sim`` start it."""

from __future__ import annotations

import numpy as np

from mailbot.clock import Clock
from mailbot.config import Config
from mailbot.errors import MailbotError
from mailbot.sim.robot import SensorNoise, SimRobot
from mailbot.sim.world import World
from mapping.geometry import Placement, TunnelGeometry, dock_start
from mapping.model import TunnelMap
from trees.context import lane_offset_m


def robot_at_station(
    tmap: TunnelMap,
    station: str | None,
    *,
    seed: int,
    clock: Clock,
    noise: SensorNoise,
    config: Config | None = None,
) -> SimRobot:
    """A SimRobot at ``station`` (default the map's first station): on its dock's contacts when it
    has one, else in the lane of its first hallway, facing away from it."""
    if station is None:
        station = next((j.id for j in tmap.junctions.values() if j.station), None)
        if station is None:
            raise MailbotError("the map has no stations: give --at")
    junction = tmap.junction(station)
    if junction.position is None:
        raise MailbotError(
            f"junction {junction.id!r} has no position: the emulator needs a map drawn to scale"
        )
    world = World(tmap)
    start, _ = station_start(tmap, world.geometry, junction.id, config or Config())
    return SimRobot(world, clock, np.random.default_rng(seed), start=start, noise=noise, config=config)


def station_start(
    tmap: TunnelMap, geometry: TunnelGeometry, station: str, config: Config
) -> tuple[Placement, str | None]:
    """Where a robot put at ``station`` stands: on its dock's contacts when it has one (facing
    None), else in the lane of its first placed neighbour's hallway, facing down it (that
    neighbour: the service's ``Place.facing``)."""
    start = dock_start(tmap, geometry, station)
    if start is not None:
        return start, None
    towards = station_facing(tmap, station)
    return geometry.station_start(station, towards, lane_offset_m(config.robot, config.wall_follow)), towards


def station_facing(tmap: TunnelMap, station: str) -> str:
    """The neighbour down whose hallway :func:`robot_at_station` faces a robot at a station
    without a dock (the first placed one): what the service must be told (``Place.facing``)."""
    junction = tmap.junction_strict(station)
    towards = next((n for _, n in junction.neighbours() if tmap.junctions[n].position is not None), None)
    if towards is None:
        raise MailbotError(f"junction {junction.id!r} has no placed neighbour to start towards")
    return towards
