"""Routes through the tunnels: the junctions to pass, what to do at each, and the beacon to expect.

A route minimises hallway length when every hallway's length is known and hop count otherwise
(mixing metres with hops would prefer unmeasured hallways). At each junction the action follows
from the side the robot enters by and the side it leaves by (``turn``); the destination's
action is ``arrive``. The origin has no action: the robot leaves it through :attr:`Route.depart`.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from enum import StrEnum
from itertools import pairwise
from typing import Any

import networkx as nx
import numpy as np
from scipy.sparse import csr_array
from scipy.sparse.csgraph import dijkstra

from mapping.errors import MapError
from mapping.model import Side, TunnelMap


class Action(StrEnum):
    STRAIGHT = "straight"
    LEFT = "left"
    RIGHT = "right"
    U_TURN = "u-turn"
    ARRIVE = "arrive"


_TURNS: dict[Side, dict[Side, Action]] = {
    Side.N: {Side.N: Action.U_TURN, Side.E: Action.LEFT, Side.S: Action.STRAIGHT, Side.W: Action.RIGHT},
    Side.E: {Side.N: Action.RIGHT, Side.E: Action.U_TURN, Side.S: Action.LEFT, Side.W: Action.STRAIGHT},
    Side.S: {Side.N: Action.STRAIGHT, Side.E: Action.RIGHT, Side.S: Action.U_TURN, Side.W: Action.LEFT},
    Side.W: {Side.N: Action.LEFT, Side.E: Action.STRAIGHT, Side.S: Action.RIGHT, Side.W: Action.U_TURN},
}


def turn(entered: Side, leaving: Side) -> Action:
    """The action at a junction entered through side ``entered`` and left through ``leaving``."""
    return _TURNS[entered][leaving]


@dataclass(frozen=True, slots=True)
class Step:
    junction: str
    action: Action
    beacon: str | None
    entered: Side
    leaving: Side | None

    def to_json(self) -> dict[str, Any]:
        return {"junction": self.junction, "action": str(self.action), "beacon": self.beacon}


@dataclass(frozen=True, slots=True)
class Leg:
    """One leg of a route: the hallway from ``previous`` to ``junction``, and what to do there
    (``following`` is the junction after it, None at the destination)."""

    previous: str
    junction: str
    following: str | None
    action: Action


@dataclass(frozen=True, slots=True)
class Route:
    origin: str
    destination: str
    path: tuple[str, ...]
    steps: tuple[Step, ...]
    length_m: float | None
    depart: Side | None

    def leg(self, index: int) -> Leg | None:
        """Leg ``index``: the one leading to ``steps[index]``; None past the last step (and for a
        step with no junction before it on the path)."""
        if index >= len(self.steps):
            return None
        step = self.steps[index]
        at = self.path.index(step.junction, index)
        if at == 0:
            return None
        following = self.path[at + 1] if at + 1 < len(self.path) else None
        return Leg(self.path[at - 1], step.junction, following, step.action)

    def to_json(self) -> dict[str, Any]:
        return {
            "from": self.origin,
            "to": self.destination,
            "path": list(self.path),
            "actions": [s.to_json() for s in self.steps],
            "length_m": self.length_m,
        }


def expected_beacon(tmap: TunnelMap, junction: str, entered: Side) -> str | None:
    """The beacon a robot entering ``junction`` through ``entered`` should see there.

    It is the beacon the junction behind names on its side towards this one; when that side is
    unknown, the beacon most of the junction's neighbours name for it.
    """
    behind = tmap.junctions[junction].exit(entered).neighbour
    previous = tmap.junctions.get(behind) if behind is not None else None
    side = previous.side_towards(junction) if previous is not None else None
    if previous is None or side is None:
        return tmap.junction_beacon(junction)
    return previous.exit(side).beacon


def _route(tmap: TunnelMap, path: list[str], entered: Side | None) -> Route:
    graph = tmap.graph
    steps: list[Step] = []
    for i, jid in enumerate(path):
        if i == 0 and entered is None:
            continue
        into = entered if i == 0 else graph.edges[path[i - 1], jid]["sides"][jid]
        assert into is not None
        beacon = expected_beacon(tmap, jid, into)
        if i == len(path) - 1:
            steps.append(Step(jid, Action.ARRIVE, beacon, into, None))
        else:
            out = graph.edges[jid, path[i + 1]]["sides"][jid]
            steps.append(Step(jid, turn(into, out), beacon, into, out))
    lengths = [graph.edges[a, b]["length_m"] for a, b in pairwise(path)]
    length = None if any(v is None for v in lengths) else float(sum(lengths))
    depart = graph.edges[path[0], path[1]]["sides"][path[0]] if len(path) > 1 else None
    return Route(path[0], path[-1], tuple(path), tuple(steps), length, depart)


@dataclass(frozen=True, slots=True)
class _SearchIndex:
    """The routable graph as a sparse matrix, so shortest paths run in scipy's C code."""

    nodes: list[str]
    index: dict[str, int]
    matrix: csr_array


def _search_index(tmap: TunnelMap) -> _SearchIndex:
    graph = tmap.graph
    cached = graph.graph.get("search_index")
    if isinstance(cached, _SearchIndex):
        return cached
    nodes = list(graph.nodes)
    index = {node: i for i, node in enumerate(nodes)}
    weighted = tmap.lengths_known
    rows, cols, costs = [], [], []
    for a, b, data in graph.edges(data=True):
        cost = float(data["length_m"]) if weighted else 1.0
        rows += [index[a], index[b]]
        cols += [index[b], index[a]]
        costs += [cost, cost]
    matrix = csr_array(
        (np.asarray(costs), (np.asarray(rows, dtype=np.int64), np.asarray(cols, dtype=np.int64))),
        shape=(len(nodes), len(nodes)),
    )
    built = _SearchIndex(nodes, index, matrix)
    graph.graph["search_index"] = built
    return built


def _unwind(
    search: _SearchIndex, predecessors: np.ndarray, origin: int, destination: int
) -> list[str] | None:
    path = [destination]
    while path[-1] != origin:
        previous = int(predecessors[path[-1]])
        if previous < 0:
            return None
        path.append(previous)
    return [search.nodes[i] for i in reversed(path)]


def _shortest(tmap: TunnelMap, origin: str, destination: str) -> list[str]:
    for ref in (origin, destination):
        tmap.junction_strict(ref)
    search = _search_index(tmap)
    start, goal = search.index[origin], search.index[destination]
    _, predecessors = dijkstra(search.matrix, indices=start, return_predecessors=True)
    path = _unwind(search, predecessors, start, goal)
    if path is None:
        raise MapError(f"no route from {origin!r} to {destination!r}")
    return path


def plan(tmap: TunnelMap, origin: str, destination: str) -> Route:
    """The shortest route between two junctions, by id."""
    return _route(tmap, _shortest(tmap, origin, destination), None)


def route_along(tmap: TunnelMap, path: Sequence[str]) -> Route:
    """The route that drives ``path`` as it stands, from a station at its start (as :func:`plan`'s
    routes do): what a dispatcher's order says to drive. MapError when two junctions in a row are
    not joined by a hallway, or a junction is not on the map."""
    for jid in path:
        tmap.junction_strict(jid)
    if len(path) < 2:
        raise MapError(f"a route needs at least two junctions, not {list(path)!r}")
    for a, b in pairwise(path):
        if not tmap.graph.has_edge(a, b):
            raise MapError(f"no hallway joins {a!r} and {b!r}")
    return _route(tmap, list(path), None)


def replan(tmap: TunnelMap, at: str, entered: Side, destination: str) -> Route:
    """A route from a junction the robot has just entered through ``entered``.

    Its first step is the action at ``at`` itself, which is what the robot needs when a beacon
    it did not expect tells it where it is. The route may begin with a u-turn.
    """
    if tmap.junction_strict(at).exit(entered).neighbour is None:
        raise MapError(
            f"junction {at!r} side {entered} leads nowhere, so the robot cannot have entered by it"
        )
    return _route(tmap, _shortest(tmap, at, destination), entered)


def plan_from_hallway(tmap: TunnelMap, behind: str, ahead: str, destination: str) -> Route:
    """A route for a robot standing in the hallway from ``behind`` to ``ahead``, facing ``ahead``.

    Its path starts with ``behind`` (the route's origin is the junction the robot last passed),
    and its first step is the action at ``ahead``: a u-turn there when the way is back. A robot
    stopped mid-hallway (a cancelled job, a restarted service) drives on from where it is.
    """
    entry_side(tmap, ahead, behind)  # raises when the two are not joined
    if destination == behind:
        path = [behind, ahead, behind]
    else:
        path = [behind, *_shortest(tmap, ahead, destination)]
    return _route(tmap, path, None)


def plan_around(tmap: TunnelMap, behind: str, ahead: str, destination: str) -> Route:
    """A route for a robot in the hallway from ``behind`` to ``ahead`` that cannot go on: back
    through ``behind`` and on to ``destination`` without that hallway (a person stands in it).

    Its path starts with ``ahead`` (the way the robot now faces away from) and its first step is
    the action at ``behind``. MapError when the map has no other way.
    """
    entry_side(tmap, ahead, behind)  # raises when the two are not joined
    blocked = {behind, ahead}
    weighted = tmap.lengths_known

    def cost(a: str, b: str, data: dict[str, Any]) -> float | None:
        if {a, b} == blocked:
            return None  # networkx's way of leaving an edge out
        return float(data["length_m"]) if weighted else 1.0

    if destination == behind:
        return _route(tmap, [ahead, behind], None)
    try:
        rest = nx.shortest_path(tmap.graph, behind, destination, weight=cost)
    except (nx.NetworkXNoPath, nx.NodeNotFound):
        raise MapError(f"no way from {behind!r} to {destination!r} but through {ahead!r}") from None
    return _route(tmap, [ahead, *rest], None)


def entry_side(tmap: TunnelMap, junction: str, came_from: str) -> Side:
    """The side of ``junction`` through which a robot coming from ``came_from`` enters."""
    side = tmap.junction_strict(junction).side_towards(came_from)
    if side is None:
        raise MapError(f"no side of junction {junction!r} leads to {came_from!r}")
    return side


def all_routes(tmap: TunnelMap) -> Iterator[Route]:
    """The route for every ordered pair of distinct junctions that has one, in file order."""
    search = _search_index(tmap)
    for origin in tmap.junctions:
        start = search.index[origin]
        _, predecessors = dijkstra(search.matrix, indices=start, return_predecessors=True)
        for destination in tmap.junctions:
            path = _unwind(search, predecessors, start, search.index[destination])
            if destination != origin and path is not None:
                yield _route(tmap, path, None)
