"""The tunnels as shapes: free space the robot may occupy, and the walls that bound it.

Only junctions with positions take part. Each hallway is its straight centreline buffered by half
its width (flat ends); each junction is a square as wide as its widest hallway, turned to the
junction's bearing, so hallways meet in a room rather than in a notch and dead ends are closed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from itertools import pairwise
from typing import NamedTuple

import numpy as np
import shapely
from shapely import affinity
from shapely.geometry import LineString, MultiLineString, MultiPolygon, Point, Polygon
from shapely.geometry.base import BaseGeometry

from mapping.model import SIDES, TunnelMap

#: Width used for a hallway whose width the map does not give (the lineage's tunnels run 1.5–4 m).
DEFAULT_WIDTH_M = 2.0
#: A robot starting at a station starts this far past the edge of the station's square.
STATION_START_M = 0.3
#: A robot starting at a dock station starts on the dock's contacts: its centre this far in front.
DOCK_START_M = 0.19


class Placement(NamedTuple):
    """A pose in the map frame: metres, and the heading counter-clockwise from +x."""

    x: float
    y: float
    heading: float


@dataclass(frozen=True, slots=True)
class TunnelGeometry:
    free_space: Polygon | MultiPolygon
    walls: MultiLineString
    centrelines: dict[tuple[str, str], LineString]
    junction_areas: dict[str, Polygon]
    widths: dict[tuple[str, str], float]
    #: Each junction's square side, from its area once (asked several times a tick).
    squares: dict[str, float] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        squares = {junction: float(area.area) ** 0.5 for junction, area in self.junction_areas.items()}
        object.__setattr__(self, "squares", squares)

    def contains(self, x: float, y: float) -> bool:
        return bool(self.free_space.covers(Point(x, y)))

    def width(self, a: str, b: str) -> float:
        """The hallway between ``a`` and ``b`` (either way round): its width, metres."""
        return self.widths.get((a, b), self.widths.get((b, a), DEFAULT_WIDTH_M))

    def square_m(self, junction: str) -> float:
        """The side of ``junction``'s square (the default width for a junction with none)."""
        return self.squares.get(junction, DEFAULT_WIDTH_M)

    def hallway_ends(self, a: str, b: str) -> tuple[tuple[float, float], tuple[float, float]]:
        """The centres of junctions ``a`` and ``b``, in that order (the hallway must be placed)."""
        line = self.centrelines.get((a, b))
        if line is not None:
            start, end = line.coords
        else:
            line = self.centrelines.get((b, a))
            if line is None:
                raise KeyError(f"hallway {a}–{b} has no positions")
            end, start = line.coords
        return (float(start[0]), float(start[1])), (float(end[0]), float(end[1]))

    def heading(self, a: str, b: str) -> float:
        """The heading down hallway ``a`` → ``b``: from ``a``'s centre towards ``b``'s."""
        pa, pb = self.hallway_ends(a, b)
        return math.atan2(pb[1] - pa[1], pb[0] - pa[0])

    def path_length_m(self, path: tuple[str, ...]) -> float | None:
        """Centre to centre along ``path`` (None when a hallway on it has no positions)."""
        total = 0.0
        for a, b in pairwise(path):
            try:
                pa, pb = self.hallway_ends(a, b)
            except KeyError:
                return None
            total += math.dist(pa, pb)
        return total

    def hallway_pose(self, a: str, b: str, along_m: float, right_gap_m: float) -> Placement:
        """``along_m`` down the hallway from ``a`` towards ``b``, facing ``b``, with the robot's
        centre ``right_gap_m`` from the right-hand wall."""
        try:
            pa, _ = self.hallway_ends(a, b)
        except KeyError:
            raise ValueError(f"hallway {a}–{b} has no positions") from None
        width = self.widths[(a, b) if (a, b) in self.widths else (b, a)]
        heading = self.heading(a, b)
        ux, uy = math.cos(heading), math.sin(heading)
        lateral = width / 2 - right_gap_m  # to the right of the centreline, negative = right
        return Placement(pa[0] + ux * along_m + uy * lateral, pa[1] + uy * along_m - ux * lateral, heading)

    def station_start(self, origin: str, towards: str, lane_offset_m: float) -> Placement:
        """Where a run from ``origin`` towards ``towards`` starts when not on a dock: just past
        the origin's square, in the lane ``lane_offset_m`` from the right wall."""
        return self.hallway_pose(origin, towards, self.square_m(origin) / 2 + STATION_START_M, lane_offset_m)

    def clearance(self, x: float, y: float) -> float:
        """Distance from a point to the nearest wall (metres)."""
        return float(self.walls.distance(Point(x, y)))

    def free_clearances(self, xy: np.ndarray) -> np.ndarray:
        """Each point's distance to the nearest wall, or 0 where it is not in the free space
        (``xy`` is an (n, 2) array: one vectorised query rather than n)."""
        inside = shapely.contains_xy(self.free_space, xy[:, 0], xy[:, 1])
        distance: np.ndarray = np.where(inside, shapely.distance(self.walls, shapely.points(xy)), 0.0)
        return distance

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        minx, miny, maxx, maxy = self.free_space.bounds
        return (float(minx), float(miny), float(maxx), float(maxy))


def build_geometry(tmap: TunnelMap, default_width_m: float = DEFAULT_WIDTH_M) -> TunnelGeometry:
    graph = tmap.graph
    centrelines: dict[tuple[str, str], LineString] = {}
    widths: dict[tuple[str, str], float] = {}
    for a, b, data in graph.edges(data=True):
        pa, pb = tmap.junctions[a].position, tmap.junctions[b].position
        if pa is None or pb is None:
            continue
        key = (a, b)
        centrelines[key] = LineString([pa, pb])
        widths[key] = data["width_m"] if data["width_m"] is not None else default_width_m
    widest: dict[str, float] = {}  # each junction's widest hallway, in one pass over them
    for (a, b), width in widths.items():
        for end in (a, b):
            widest[end] = max(widest[end], width) if end in widest else width
    areas: dict[str, Polygon] = {}
    for junction in tmap.junctions.values():
        if junction.position is None:
            continue
        size = widest.get(junction.id, default_width_m)
        square = shapely.box(-size / 2, -size / 2, size / 2, size / 2)
        # shapely rotates counter-clockwise; a bearing turns clockwise from +y.
        turned = affinity.rotate(square, -junction.bearing_deg, origin=(0, 0))
        areas[junction.id] = affinity.translate(turned, *junction.position)
    pieces: list[BaseGeometry] = [
        line.buffer(widths[key] / 2, cap_style="flat", join_style="mitre")
        for key, line in centrelines.items()
    ]
    pieces += list(areas.values())
    union = shapely.union_all(pieces) if pieces else Polygon()
    free = union if isinstance(union, Polygon | MultiPolygon) else MultiPolygon()
    return TunnelGeometry(free, _walls(free), centrelines, areas, widths)


def _walls(free: Polygon | MultiPolygon) -> MultiLineString:
    polygons = [free] if isinstance(free, Polygon) else list(free.geoms)
    rings: list[LineString] = []
    for polygon in polygons:
        if polygon.is_empty:
            continue
        rings.append(LineString(polygon.exterior.coords))
        rings += [LineString(interior.coords) for interior in polygon.interiors]
    return MultiLineString(rings)


def dock_poses(tmap: TunnelMap, geometry: TunnelGeometry) -> dict[str, tuple[float, float, float]]:
    """Where each dock junction's Home Base stands: junction id → (x, y, facing), map frame.

    The dock stands against the first free side (N, E, S, W order) of the junction's square, at
    that side's midpoint, and faces into the square (``facing`` counter-clockwise from +x). A dock
    junction with no free side (a four-way junction has no wall to stand a dock against) or no
    position has none. The simulator places its docks by this rule and the tree finds them by it.
    """
    poses: dict[str, tuple[float, float, float]] = {}
    for junction in tmap.junctions.values():
        if not junction.dock or junction.position is None or junction.id not in geometry.junction_areas:
            continue
        free = [side for side in SIDES if junction.exit(side).neighbour is None]
        if not free:
            continue
        half = geometry.square_m(junction.id) / 2
        # Compass bearing (clockwise from +y) to a map angle (counter-clockwise from +x).
        out = math.radians(90.0 - (junction.bearing_deg + free[0].bearing_deg))
        x, y = junction.position
        poses[junction.id] = (x + half * math.cos(out), y + half * math.sin(out), out + math.pi)
    return poses


def on_dock(pose: tuple[float, float, float]) -> Placement:
    """Where a robot on the contacts of a dock standing at ``pose`` (x, y, facing) is, facing it."""
    x, y, facing = pose
    heading = (facing + 2 * math.pi) % (2 * math.pi) - math.pi  # facing + π, wrapped
    return Placement(x + DOCK_START_M * math.cos(facing), y + DOCK_START_M * math.sin(facing), heading)


def dock_start(tmap: TunnelMap, geometry: TunnelGeometry, junction: str) -> Placement | None:
    """On the contacts of the dock at ``junction`` (None when it has none), facing the dock."""
    pose = dock_poses(tmap, geometry).get(junction)
    return on_dock(pose) if pose is not None else None


def start_placement(
    tmap: TunnelMap, geometry: TunnelGeometry, route_path: tuple[str, ...], lane_offset_m: float
) -> Placement:
    """Where a run along ``route_path`` starts: on its first junction's dock when it has one, else
    in the lane of its first hallway (:meth:`TunnelGeometry.station_start`)."""
    return dock_start(tmap, geometry, route_path[0]) or geometry.station_start(
        route_path[0], route_path[1], lane_offset_m
    )
