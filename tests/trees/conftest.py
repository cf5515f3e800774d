"""Shared pieces for the behaviour-tree tests: a clean blackboard, a small junction map built in
code, and helpers that script the runner's blackboard inputs and move a scripted pose (a mission
starts as the runner starts one, with ``keys.reset``).

The map is a T / cross junction with 2 m hallways, 10 m long::

                N (0, 10)
                |
    W (-10, 0) -J (0, 0)- E (10, 0)
                |
                S (0, -10)

A robot running from W towards J along the right wall's lane is at y = -(1 - lane offset).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import py_trees
import pytest
from py_trees.common import Status

from mailbot.config import RobotGeometry
from mailbot.messages import (
    BaseSensors,
    DriveCommand,
    MapPose,
    PerceptionState,
    Pose,
    SensorFrame,
    WallEstimate,
)
from mapping.geometry import build_geometry
from mapping.model import Junction, Side, TunnelMap
from trees import keys
from trees.context import TreeContext

#: The runner's period: scripted poses move by the command for this long between ticks.
DT = 0.015
HALLWAY_M = 10.0
WIDTH_M = 2.0


@pytest.fixture(autouse=True)
def clean_blackboard() -> Iterator[None]:
    """py_trees' blackboard is process-global: start and leave every test with it empty."""
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


# ---------------------------------------------------------------------------------------- the map


def junction_map() -> TunnelMap:
    """J at the origin with W, N, S and E 10 m away, every hallway 2 m wide."""
    tmap = TunnelMap()
    tmap.add_junction(Junction("J", position=(0.0, 0.0)))
    for jid, position, side in (
        ("W", (-HALLWAY_M, 0.0), Side.W),
        ("N", (0.0, HALLWAY_M), Side.N),
        ("S", (0.0, -HALLWAY_M), Side.S),
        ("E", (HALLWAY_M, 0.0), Side.E),
    ):
        tmap.add_junction(Junction(jid, position=position))
        tmap.link("J", side, jid, length_m=HALLWAY_M, width_m=WIDTH_M)
    return tmap


def context(tmap: TunnelMap | None = None) -> TreeContext:
    tmap = tmap or junction_map()
    return TreeContext(tmap, build_geometry(tmap))


@pytest.fixture
def ctx() -> TreeContext:
    return context()


def lane_y(ctx: TreeContext) -> float:
    """The lane's y on the W→J hallway: the right wall (y = -1) plus the lane offset."""
    return -(WIDTH_M / 2 - ctx.lane_offset_m)


# ------------------------------------------------------------------------------- blackboard inputs


def board() -> Any:
    """A client that may write every key, to script the runner's inputs and the mission state."""
    return keys.client("test-script", write=keys.ALL)


@pytest.fixture
def bb() -> Any:
    return board()


def sensor_frame(t: float = 0.0, **base: Any) -> SensorFrame:
    """A frame with the given BaseSensors fields (bump_left=True, cliff=True, light_bumper=...)."""
    return SensorFrame(t, BaseSensors(0, 0, **base))


def wall(
    distance_m: float = 0.15,
    angle_rad: float = 0.0,
    *,
    visible: bool = True,
    std_m: float = 0.005,
    angle_std_rad: float = 0.01,
    t: float = 0.0,
) -> WallEstimate:
    return WallEstimate(t, distance_m, angle_rad, std_m, angle_std_rad, visible)


def perception(estimate: WallEstimate | None = None, t: float = 0.0) -> PerceptionState:
    return PerceptionState(t, Pose(), estimate if estimate is not None else wall(t=t))


def map_pose(
    tmap: TunnelMap, x: float, y: float, heading: float, hallway: tuple[str, str] | None = None
) -> MapPose:
    """A pose as the localiser reports it: ``along_m``/``length_m`` measured on ``hallway``."""
    if hallway is None:
        return MapPose(x, y, heading)
    pa, pb = (tmap.junctions[j].position for j in hallway)
    assert pa is not None and pb is not None
    length = math.dist(pa, pb)
    ux, uy = (pb[0] - pa[0]) / length, (pb[1] - pa[1]) / length
    along = (x - pa[0]) * ux + (y - pa[1]) * uy
    return MapPose(x, y, heading, hallway, along, length)


def moved(tmap: TunnelMap, pose: MapPose, command: DriveCommand, dt: float = DT) -> MapPose:
    """``pose`` after driving ``command`` for ``dt`` (the localiser's mid-point prediction)."""
    heading = pose.heading + command.angular_radps * dt
    mid = (pose.heading + heading) / 2
    x = pose.x + command.linear_mps * dt * math.cos(mid)
    y = pose.y + command.linear_mps * dt * math.sin(mid)
    heading = (heading + math.pi) % (2 * math.pi) - math.pi
    return map_pose(tmap, x, y, heading, pose.hallway)


def script(
    bb: Any,
    *,
    frame: SensorFrame | None = None,
    state: PerceptionState | None = None,
    pose: MapPose | None = None,
    now: float | None = None,
    estop: bool | None = None,
) -> None:
    """Write the runner's per-tick inputs (only those given)."""
    for key, value in (
        (keys.FRAME, frame),
        (keys.PERCEPTION, state),
        (keys.POSE, pose),
        (keys.NOW, now),
        (keys.ESTOP, estop),
    ):
        if value is not None:
            keys.put(bb, key, value)


# ------------------------------------------------------------------------------------- assertions


def command(bb: Any) -> DriveCommand:
    value = keys.get(bb, keys.COMMAND)
    assert isinstance(value, DriveCommand), f"no command written: {value!r}"
    return value


def statuses(root: py_trees.behaviour.Behaviour) -> dict[str, Status]:
    """Every node's status by name (names are unique in these trees)."""
    nodes = list(root.iterate())
    names = [node.name for node in nodes]
    assert len(names) == len(set(names)), f"duplicate node names: {names}"
    return {node.name: node.status for node in nodes}


def assert_statuses(root: py_trees.behaviour.Behaviour, **expected: Status) -> None:
    """Compare the named nodes' statuses; names with '?' or spaces are passed via ``**{...}``."""
    actual = statuses(root)
    got = {name: actual[name] for name in expected}
    assert got == expected, py_trees.display.unicode_tree(root, show_status=True)


def sign(value: float, eps: float = 1e-9) -> int:
    return 0 if abs(value) <= eps else (1 if value > 0 else -1)


def assert_within_limits(cmd: DriveCommand, max_speed: float) -> None:
    """trees.motion.limit's contract: the body within ``max_speed``, no wheel beyond the Create's."""
    assert abs(cmd.linear_mps) <= max_speed + 1e-9, cmd
    robot = RobotGeometry()
    left, right = cmd.wheel_speeds(robot.wheel_base_m)
    assert max(abs(left), abs(right)) <= robot.max_wheel_mps + 1e-9, cmd
