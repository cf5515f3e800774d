"""The composition root: one robot's autonomy stack, built the same way whatever drives it.

``build_stack`` assembles perception, the localiser, the behaviour tree and the runner over any
``Robot`` (the simulator's, the emulator's behind the Open Interface, or the Create 2 itself).
``simulate()``, the service and ``mailbot emulate`` start from here, and so will the dashboard and
the fleet: N stacks over N robots that share one simulated ``World`` each get their own perception,
localiser and blackboard namespace, and share the map's geometry (built once, passed in). See
docs/architecture.md.

Nothing here imports the simulator: a robot on the Pi loads only what it runs.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import py_trees

from mailbot.clock import Clock
from mailbot.config import Config
from mailbot.ir import PROFILES, IrProfile
from mailbot.perception.localiser import Localiser
from mailbot.perception.pipeline import Perception
from mailbot.runner import PERIOD_S, Recorder, Robot, Runner
from mapping.geometry import Placement, TunnelGeometry, build_geometry
from mapping.model import TunnelMap
from mapping.planner import Route
from trees import keys
from trees.context import TreeContext
from trees.root import create_root

#: A run that has not ended after this many seconds per metre of route has failed (a route
#: replaced on the way, for a charge stop, adds its own length's worth).
TIME_PER_METRE_S = 12.0
#: The least time a run is given, however short its route.
MIN_RUN_S = 120.0


def route_length_m(route: Route, geometry: TunnelGeometry) -> float:
    """The route's length: the map's hallway lengths, else centre to centre (0 when neither is
    known)."""
    return route.length_m or geometry.path_length_m(route.path) or 0.0


def time_limit_s(route: Route, geometry: TunnelGeometry) -> float:
    """How long a run along ``route`` may take before it has failed."""
    return max(MIN_RUN_S, route_length_m(route, geometry) * TIME_PER_METRE_S)


@dataclass(slots=True)
class Stack:
    """One robot's autonomy. Perception and the localiser live as long as the robot (odometry
    and the map pose carry over from one run to the next); each run gets a fresh tree."""

    ctx: TreeContext
    perception: Perception
    localiser: Localiser
    runner: Runner

    def start(self, route: Route, max_speed_mps: float, *, dock_at_end: bool = True) -> None:
        """Begin a run along ``route``: a new tree, and this stack's blackboard reset for it
        (``dock_at_end``: ``Runner.start``)."""
        self.runner.tree = fresh_tree(self.ctx, self.runner.namespace)
        self.runner.start(route, max_speed_mps, dock_at_end=dock_at_end)

    def place(self, pose: Placement) -> None:
        """Put the map pose at ``pose`` (where the robot is known to stand)."""
        self.localiser.reset(pose.x, pose.y, pose.heading)


def new_tree(ctx: TreeContext) -> py_trees.trees.BehaviourTree:
    return py_trees.trees.BehaviourTree(create_root(ctx))


def fresh_tree(ctx: TreeContext, namespace: str) -> py_trees.trees.BehaviourTree:
    """A new tree for a stack's next run: the stack's old keys and clients forgotten, the tree's
    registered in its ``namespace`` (``trees.keys.namespace``)."""
    keys.clear(namespace)
    with keys.namespace(namespace):
        return new_tree(ctx)


def tree_context(
    tmap: TunnelMap, config: Config, geometry: TunnelGeometry | None = None, *, give_way_rank: int = 0
) -> TreeContext:
    """What the subtrees know of the map, with the wall-follow gains the robot's config holds;
    ``give_way_rank``: ``TreeContext.give_way_rank``; ``TreeContext.fleet`` is the config's
    ``[service] fleet``. A tree that ticks only every few frames
    holds its command for the frames between, so its clearance rule's latency grows by them."""
    held_s = (config.loop.tree_every - 1) * PERIOD_S
    return TreeContext(
        tmap,
        geometry or build_geometry(tmap),
        gains=config.wall_follow,
        robot=config.robot,
        clearance=replace(config.clearance, latency_s=config.clearance.latency_s + held_s),
        give_way_rank=give_way_rank,
        fleet=config.service.fleet,
    )


def build_stack(
    robot: Robot,
    clock: Clock,
    ctx: TreeContext,
    config: Config,
    *,
    ir_profile: IrProfile | None = None,
    recorder: Recorder | None = None,
    namespace: str = "",
) -> Stack:
    """The stack for ``robot`` on the map ``ctx`` holds (:func:`tree_context`; stacks over robots
    in one world share its geometry). ``ir_profile`` is the sensor model the robot's IR readings
    follow (default the config's profile). ``namespace`` keeps its blackboard keys apart from other
    stacks' in the process (``trees.keys.namespace``, such as ``"/mb-1"``); "" for a lone robot."""
    perception = Perception(config, ctx.map.beacon_macs(), profile=ir_profile or PROFILES[config.ir.profile])
    localiser = Localiser(ctx.geometry, config)
    tree = fresh_tree(ctx, namespace)
    runner = Runner(
        robot,
        clock,
        perception,
        localiser,
        tree,
        ctx.map,
        recorder=recorder,
        namespace=namespace,
        tree_every=config.loop.tree_every,
    )
    return Stack(ctx, perception, localiser, runner)
