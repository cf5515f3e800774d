"""The tunnels as shapes: free space the robot may occupy, and the walls that bound it.

Only junctions with positions take part. Each hallway is its straight centreline buffered by half
its width (flat ends); each junction is a square as wide as its widest hallway, turned to the
junction's bearing, so hallways meet in a room rather than in a notch and dead ends are closed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import shapely
from shapely import affinity
from shapely.geometry import LineString, MultiLineString, MultiPolygon, Point, Polygon
from shapely.geometry.base import BaseGeometry

from mapping.model import SIDES, TunnelMap

#: Width used for a hallway whose width the map does not give (the lineage's tunnels run 1.5–4 m).
DEFAULT_WIDTH_M = 2.0


@dataclass(frozen=True, slots=True)
class TunnelGeometry:
    free_space: Polygon | MultiPolygon
    walls: MultiLineString
    centrelines: dict[tuple[str, str], LineString]
    junction_areas: dict[str, Polygon]
    widths: dict[tuple[str, str], float]

    def contains(self, x: float, y: float) -> bool:
        return bool(self.free_space.covers(Point(x, y)))

    def clearance(self, x: float, y: float) -> float:
        """Distance from a point to the nearest wall (metres)."""
        return float(self.walls.distance(Point(x, y)))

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
    areas: dict[str, Polygon] = {}
    for junction in tmap.junctions.values():
        if junction.position is None:
            continue
        incident = [w for (a, b), w in widths.items() if junction.id in (a, b)]
        size = max(incident, default=default_width_m)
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
        half = math.sqrt(geometry.junction_areas[junction.id].area) / 2
        # Compass bearing (clockwise from +y) to a map angle (counter-clockwise from +x).
        out = math.radians(90.0 - (junction.bearing_deg + free[0].bearing_deg))
        x, y = junction.position
        poses[junction.id] = (x + half * math.cos(out), y + half * math.sin(out), out + math.pi)
    return poses
