"""The tunnel map: junctions with four sides each, the hallways between them, and the beacon list.

Sides are in each junction's own frame (the lineage's N/E/S/W are per-section, not compass), so a
junction may carry ``bearing_deg``: the map bearing of its North side (0 = +y, 90 = +x). That is
what lets positions be checked against sides and drawn.

A side's beacon is the beacon the robot meets when it leaves through that side, i.e. the beacon at
the centre of the neighbouring junction (the 2022–23 convention, where each junction has one
beacon at its centre). The planner reports it as the beacon expected on arrival at that neighbour.

Junctions named as neighbours but never given a row (the 2021–22 map's 21–27) are not junctions of
the map: they mark where the mapped area ends. The sides that lead there are kept so a file is
written back unchanged, but routes never pass through them.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from enum import StrEnum

import networkx as nx

from mapping.errors import MapError


class Side(StrEnum):
    N = "N"
    E = "E"
    S = "S"
    W = "W"

    @property
    def opposite(self) -> Side:
        return SIDES[(SIDES.index(self) + 2) % 4]

    @property
    def word(self) -> str:
        return {"N": "North", "E": "East", "S": "South", "W": "West"}[self.value]

    @property
    def bearing_deg(self) -> float:
        """Bearing of this side in its junction's frame, clockwise from the junction's North."""
        return 90.0 * SIDES.index(self)

    @classmethod
    def parse(cls, text: str) -> Side:
        key = text.strip().upper()
        for side in SIDES:
            if key in (side.value, side.word.upper()):
                return side
        raise MapError(f"unknown side {text!r}: use N, E, S or W")


SIDES: tuple[Side, ...] = (Side.N, Side.E, Side.S, Side.W)


@dataclass(frozen=True, slots=True)
class Exit:
    """What one side of a junction holds: the beacon met beyond it and the neighbour it leads to."""

    beacon: str | None = None
    neighbour: str | None = None

    @property
    def is_empty(self) -> bool:
        return self.beacon is None and self.neighbour is None


EMPTY_EXIT = Exit()


@dataclass(frozen=True, slots=True)
class Junction:
    id: str
    name: str | None = None
    position: tuple[float, float] | None = None
    bearing_deg: float = 0.0
    station: bool = False
    dock: bool = False
    exits: tuple[Exit, Exit, Exit, Exit] = (EMPTY_EXIT, EMPTY_EXIT, EMPTY_EXIT, EMPTY_EXIT)
    line: int | None = field(default=None, compare=False)

    def exit(self, side: Side) -> Exit:
        return self.exits[SIDES.index(side)]

    def with_exit(self, side: Side, exit_: Exit) -> Junction:
        exits = list(self.exits)
        exits[SIDES.index(side)] = exit_
        return replace(self, exits=(exits[0], exits[1], exits[2], exits[3]))

    def neighbours(self) -> Iterator[tuple[Side, str]]:
        for side, exit_ in zip(SIDES, self.exits, strict=True):
            if exit_.neighbour is not None:
                yield side, exit_.neighbour

    def side_towards(self, neighbour: str) -> Side | None:
        for side, other in self.neighbours():
            if other == neighbour:
                return side
        return None

    def side_direction(self, side: Side) -> tuple[float, float]:
        """Unit vector, in map coordinates, of the direction ``side`` points."""
        bearing = math.radians(self.bearing_deg + side.bearing_deg)
        return (math.sin(bearing), math.cos(bearing))

    @property
    def label(self) -> str:
        return self.name or self.id


@dataclass(frozen=True, slots=True)
class Hallway:
    """The tunnel between two junctions; ``a``/``b`` in file order, lengths and widths in metres."""

    a: str
    b: str
    length_m: float | None = None
    width_m: float | None = None
    line: int | None = field(default=None, compare=False)

    @property
    def key(self) -> frozenset[str]:
        return frozenset((self.a, self.b))


def hallway_key(a: str, b: str) -> frozenset[str]:
    return frozenset((a, b))


@dataclass(slots=True)
class TunnelMap:
    """Junctions (in file order), hallway attributes and the beacon list, with a networkx view.

    The per-junction sides are the truth, as in the file; :attr:`graph` is derived from them and
    holds only links both ends agree on, which is what the planner may use.
    """

    junctions: dict[str, Junction] = field(default_factory=dict)
    hallways: dict[frozenset[str], Hallway] = field(default_factory=dict)
    beacons: dict[str, str] = field(default_factory=dict)
    _graph: nx.Graph | None = field(default=None, repr=False, compare=False)
    _marks: dict[str, str] | None = field(default=None, repr=False, compare=False)

    # ----------------------------------------------------------------- queries

    def junction(self, ref: str) -> Junction:
        """Look a junction up by id, or else by its name (case-insensitively, when unique)."""
        if ref in self.junctions:
            return self.junctions[ref]
        folded = ref.casefold()
        matches = [
            j for j in self.junctions.values() if folded in (j.id.casefold(), (j.name or "").casefold())
        ]
        if len(matches) == 1:
            return matches[0]
        if matches:
            raise MapError(f"junction {ref!r} is ambiguous: {', '.join(j.id for j in matches)}")
        raise MapError(f"no junction {ref!r} in the map")

    def hallway(self, a: str, b: str) -> Hallway | None:
        return self.hallways.get(hallway_key(a, b))

    def links(self) -> Iterator[tuple[str, Side, str, Side]]:
        """Every link both ends agree on, once, as (a, side of a, b, side of b)."""
        seen: set[frozenset[str]] = set()
        for junction in self.junctions.values():
            for side, other_id in junction.neighbours():
                other = self.junctions.get(other_id)
                key = hallway_key(junction.id, other_id)
                if other is None or other_id == junction.id or key in seen:
                    continue
                back = other.side_towards(junction.id)
                if back is not None:
                    seen.add(key)
                    yield junction.id, side, other_id, back

    def junction_beacon(self, junction_id: str) -> str | None:
        """The beacon that marks a junction: the one its neighbours' sides name on the way in
        (the most named; of those equally named, the first met in file order)."""
        return self._junction_marks().get(junction_id)

    def _junction_marks(self) -> dict[str, str]:
        """Junction id (or side target) → its beacon, for every one at once: built in one pass
        over the sides and kept until the map changes, as :attr:`graph` is."""
        if self._marks is None:
            named: dict[str, Counter[str]] = {}
            for junction in self.junctions.values():
                for exit_ in junction.exits:
                    if exit_.neighbour is not None and exit_.beacon is not None:
                        named.setdefault(exit_.neighbour, Counter())[exit_.beacon] += 1
            self._marks = {target: seen.most_common(1)[0][0] for target, seen in named.items()}
        return self._marks

    def beacon_junctions(self) -> dict[str, str]:
        """Beacon id → the junction it marks (:meth:`junction_beacon`, inverted)."""
        marks: dict[str, str] = {}
        for junction in self.junctions:
            beacon = self.junction_beacon(junction)
            if beacon is not None:
                marks[beacon] = junction
        return marks

    def beacon_macs(self) -> dict[str, str]:
        """Beacon MAC → beacon id (the map's beacon list, inverted): what a scanner hears."""
        return {mac: beacon for beacon, mac in self.beacons.items()}

    @property
    def lengths_known(self) -> bool:
        """True when every usable hallway has a length, so routes can minimise distance."""
        return bool(self.graph.graph["lengths_known"])

    @property
    def graph(self) -> nx.Graph:
        if self._graph is None:
            self._graph = self._build_graph()
        return self._graph

    def _build_graph(self) -> nx.Graph:
        graph = nx.Graph()
        for junction in self.junctions.values():
            graph.add_node(junction.id)
        for a, side_a, b, side_b in self.links():
            hallway = self.hallway(a, b)
            graph.add_edge(
                a,
                b,
                sides={a: side_a, b: side_b},
                length_m=hallway.length_m if hallway else None,
                width_m=hallway.width_m if hallway else None,
            )
        graph.graph["lengths_known"] = all(d["length_m"] is not None for _, _, d in graph.edges(data=True))
        return graph

    # ------------------------------------------------------------------- edits

    def _changed(self) -> None:
        self._graph = None
        self._marks = None

    def add_junction(self, junction: Junction) -> None:
        if junction.id in self.junctions:
            raise MapError(f"junction {junction.id!r} already exists")
        if not junction.id.strip():
            raise MapError("a junction id cannot be empty")
        self.junctions[junction.id] = junction
        self._changed()

    def update_junction(self, junction: Junction) -> None:
        if junction.id not in self.junctions:
            raise MapError(f"no junction {junction.id!r} in the map")
        self.junctions[junction.id] = junction
        self._changed()

    def remove_junction(self, junction_id: str) -> None:
        """Remove a junction, every side that led to it, and its hallways."""
        if junction_id not in self.junctions:
            raise MapError(f"no junction {junction_id!r} in the map")
        del self.junctions[junction_id]
        for other in list(self.junctions.values()):
            cleared = other
            for side, neighbour in other.neighbours():
                if neighbour == junction_id:
                    cleared = cleared.with_exit(side, EMPTY_EXIT)
            self.junctions[other.id] = cleared
        for key in [k for k in self.hallways if junction_id in k]:
            del self.hallways[key]
        self._changed()

    def link(
        self,
        a: str,
        side: Side,
        b: str,
        *,
        back: Side | None = None,
        beacon: str | None = None,
        back_beacon: str | None = None,
        length_m: float | None = None,
        width_m: float | None = None,
    ) -> None:
        """Join ``a`` through ``side`` to ``b``; ``b`` leads back through ``back`` (default: opposite).

        ``b`` may be an undefined junction (the edge of the mapped area), in which case only
        ``a``'s side is set.
        """
        if a == b:
            raise MapError(f"junction {a!r} cannot link to itself")
        ja = self.junction_strict(a)
        taken = ja.exit(side).neighbour
        if taken is not None and taken != b:
            raise MapError(f"junction {a!r} side {side} already leads to {taken!r}; unlink it first")
        self.junctions[a] = ja.with_exit(
            side, Exit(beacon if beacon is not None else ja.exit(side).beacon, b)
        )
        jb = self.junctions.get(b)
        if jb is not None:
            back_side = back if back is not None else side.opposite
            taken = jb.exit(back_side).neighbour
            if taken is not None and taken != a:
                raise MapError(f"junction {b!r} side {back_side} already leads to {taken!r}; unlink it first")
            old = jb.exit(back_side)
            self.junctions[b] = jb.with_exit(
                back_side, Exit(back_beacon if back_beacon is not None else old.beacon, a)
            )
            if length_m is not None or width_m is not None:
                old_hall = self.hallway(a, b) or Hallway(a, b)
                self.hallways[hallway_key(a, b)] = replace(
                    old_hall,
                    length_m=length_m if length_m is not None else old_hall.length_m,
                    width_m=width_m if width_m is not None else old_hall.width_m,
                )
        elif length_m is not None or width_m is not None:
            raise MapError(f"{b!r} is not a junction of the map, so the hallway to it has no length or width")
        self._changed()

    def unlink(self, a: str, side: Side) -> str:
        """Clear ``a``'s side and the side of the neighbour that led back; returns the neighbour."""
        ja = self.junction_strict(a)
        b = ja.exit(side).neighbour
        if b is None:
            raise MapError(f"junction {a!r} side {side} leads nowhere")
        self.junctions[a] = ja.with_exit(side, EMPTY_EXIT)
        jb = self.junctions.get(b)
        if jb is not None:
            back = jb.side_towards(a)
            if back is not None:
                self.junctions[b] = jb.with_exit(back, EMPTY_EXIT)
        self.hallways.pop(hallway_key(a, b), None)
        self._changed()
        return b

    def set_beacon(self, beacon_id: str, mac: str) -> None:
        self.beacons[beacon_id] = mac
        self._changed()

    def junction_strict(self, junction_id: str) -> Junction:
        try:
            return self.junctions[junction_id]
        except KeyError:
            raise MapError(f"no junction {junction_id!r} in the map") from None
