"""Small maps built in code, shared by the rendering and terminal tests."""

from __future__ import annotations

from collections.abc import Sequence

from mapping.model import Junction, Side, TunnelMap


def placed_map(ids: Sequence[str] = ("A", "B", "C", "D", "E"), *, last_is_dock: bool = False) -> TunnelMap:
    """Five junctions on a loop with a spur out of the mapped area, sides matching positions."""
    a, b, c, d, e = ids
    tmap = TunnelMap()
    for jid, name, pos, station, dock in [
        (a, "Mail room", (0.0, 0.0), False, True),
        (b, None, (30.0, 0.0), False, False),
        (c, "Tory", (30.0, 20.0), True, False),
        (d, None, (60.0, 0.0), False, False),
        (e, "Library", (60.0, 20.0), True, last_is_dock),
    ]:
        tmap.add_junction(Junction(jid, name=name, position=pos, station=station, dock=dock))
    beacon = dict(zip(ids, ("b1", "b2", "b3", "b4", "b5"), strict=True))
    for one, side, other, length in [
        (a, Side.E, b, 30.0),
        (b, Side.N, c, 20.0),
        (b, Side.E, d, 30.0),
        (d, Side.N, e, 20.0),
        (c, Side.E, e, 35.0),
    ]:
        tmap.link(
            one, side, other, beacon=beacon[other], back_beacon=beacon[one], length_m=length, width_m=3.0
        )
    tmap.link(d, Side.E, "99", beacon="b9")
    return tmap


def unplaced_map(*, last_is_station: bool = False) -> TunnelMap:
    """Junctions with sides only, as the lineage wrote them, and a side off the mapped area."""
    tmap = TunnelMap()
    for jid in ("1", "2", "3", "4"):
        tmap.add_junction(Junction(jid, station=last_is_station and jid == "4"))
    tmap.link("1", Side.N, "2", beacon="12", back_beacon="21")
    tmap.link("2", Side.E, "3", back=Side.S, beacon="23", back_beacon="32")
    tmap.link("3", Side.N, "4", back=Side.W, beacon="34", back_beacon="43")
    tmap.link("1", Side.W, "25", beacon="15")
    return tmap
