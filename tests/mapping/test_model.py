"""The map model's derived views: which beacon marks a junction, kept current through edits."""

from __future__ import annotations

from mapping.model import Exit, Junction, Side, TunnelMap


def _map() -> TunnelMap:
    """B is named beacon 'x' from A and C, and 'y' from D; 'E' has no row (the mapped edge)."""
    tmap = TunnelMap()
    for jid in "ABCD":
        tmap.add_junction(Junction(jid))
    tmap.link("A", Side.E, "B", beacon="x", back_beacon="a")
    tmap.link("C", Side.N, "B", beacon="x")
    tmap.link("D", Side.W, "B", beacon="y", back=Side.E)
    tmap.link("A", Side.N, "E", beacon="e")
    return tmap


def test_a_junction_is_marked_by_the_beacon_most_sides_into_it_name() -> None:
    tmap = _map()
    assert tmap.junction_beacon("B") == "x"
    assert tmap.junction_beacon("A") == "a"
    assert tmap.junction_beacon("C") is None
    assert tmap.junction_beacon("E") == "e"  # a side's target without a row has one too
    assert tmap.beacon_junctions() == {"a": "A", "x": "B"}


def test_of_beacons_named_equally_often_the_first_in_file_order_marks_the_junction() -> None:
    tmap = TunnelMap()
    for jid in "PQR":
        tmap.add_junction(Junction(jid))
    tmap.link("R", Side.W, "Q", beacon="from-R", back=Side.N)  # linked first, but R's row is last
    tmap.link("P", Side.E, "Q", beacon="from-P")
    assert tmap.junction_beacon("Q") == "from-P"


def test_the_beacon_of_a_junction_follows_every_edit() -> None:
    """The beacons are worked out once for the whole map (a lookup per junction scanned every
    side, which made show and render quadratic); each edit must start them afresh."""
    tmap = _map()
    assert tmap.junction_beacon("B") == "x"
    tmap.link("D", Side.W, "B", beacon="y", back=Side.E)  # linking again only resets the beacon
    tmap.unlink("A", Side.E)
    tmap.unlink("C", Side.N)
    assert tmap.junction_beacon("B") == "y"
    tmap.remove_junction("D")
    assert tmap.junction_beacon("B") is None
    tmap.add_junction(Junction("F", exits=(Exit("z", "B"), Exit(), Exit(), Exit())))
    assert tmap.junction_beacon("B") == "z"
    tmap.update_junction(Junction("F"))
    assert tmap.junction_beacon("B") is None
