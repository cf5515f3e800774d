"""The bundled maps: they load cleanly, agree with the lineage files they come from, and route sensibly."""

from __future__ import annotations

import csv
import itertools
import math
from dataclasses import replace

import pytest
from shapely.geometry import LineString, Point

from mapping import planner, store
from mapping.formats import read_junctions
from mapping.model import SIDES, TunnelMap
from mapping.planner import Action
from tests.conftest import lineage_file

BEACON_CONNECTIONS = "2023-24/beacon_connections.csv"
DEVELOPMENT_MAP = "2022-23/development_map.csv"

CARLETON_IDS = {
    "Loeb",
    "Southam",
    "TunnelJunction",
    "Library",
    "Azrieli/Tory",
    "Steacie",
    "Richcraft",
    "UC",
    "Canal",
    "Nicol",
    "Mackenzie/Minto",
    "Frontenac",
    "ResComms",
    "CTTC",
    "Robertson",
}
#: The one side the lineage lacks (CTTC's row has no Nicol), chosen so Nicol, CTTC, Robertson is straight.
ASSUMED_SIDES = {("CTTC", "Nicol"): "N"}


def _carleton() -> TunnelMap:
    loaded = store.load("carleton")
    assert loaded.errors == []
    return loaded.map


def _seed() -> TunnelMap:
    loaded = store.load("seed-2023")
    assert loaded.errors == []
    return loaded.map


Crossing = frozenset[frozenset[str]]


def _crossings(tmap: TunnelMap) -> set[Crossing]:
    """Pairs of hallway centrelines that meet anywhere but at a junction they share."""
    lines: dict[tuple[str, str], LineString] = {}
    for a, _, b, _ in tmap.links():
        pa, pb = tmap.junctions[a].position, tmap.junctions[b].position
        assert pa is not None and pb is not None
        lines[(a, b)] = LineString([pa, pb])
    found: set[Crossing] = set()
    for (e, first), (f, second) in itertools.combinations(lines.items(), 2):
        shared = set(e) & set(f)
        meet = first.intersection(second)
        if meet.is_empty:
            continue
        if shared:
            end = tmap.junctions[shared.pop()].position
            assert end is not None
            if meet.equals(Point(end)):
                continue
        found.add(frozenset((frozenset(e), frozenset(f))))
    return found


# --------------------------------------------------------------------------- carleton


def test_carleton_loads_without_errors_or_warnings() -> None:
    loaded = store.load("carleton")
    assert [str(p) for p in loaded.problems] == []


def test_carleton_has_the_2023_24_locations_and_hallways() -> None:
    tmap = _carleton()
    assert set(tmap.junctions) == CARLETON_IDS
    assert len(list(tmap.links())) == 16
    assert set(tmap.hallways) == {frozenset((a, b)) for a, _, b, _ in tmap.links()}


def test_carleton_beacons_are_the_eight_physical_ones() -> None:
    tmap = _carleton()
    assert len(tmap.beacons) == 8
    assert tmap.beacons["UC"] == "e2:77:fc:f9:04:93"
    assert tmap.beacons["Nicol"] == "d0:6a:d2:02:42:eb"
    assert all(mac == mac.lower() for mac in tmap.beacons.values())
    for junction in tmap.junctions.values():
        for exit_ in junction.exits:
            if exit_.neighbour is not None:
                expected = exit_.neighbour if exit_.neighbour in tmap.beacons else None
                assert exit_.beacon == expected, (junction.id, exit_)


def test_carleton_docks_and_stations() -> None:
    tmap = _carleton()
    assert {j.id for j in tmap.junctions.values() if j.dock} == {"UC", "ResComms", "Canal", "Mackenzie/Minto"}
    assert all(j.station for j in tmap.junctions.values())


def test_carleton_hallways_have_plausible_sizes() -> None:
    tmap = _carleton()
    for hallway in tmap.hallways.values():
        assert hallway.width_m is not None and 1.5 <= hallway.width_m <= 4.0, hallway
        assert hallway.length_m is not None and hallway.length_m >= 15.0, hallway
        a, b = tmap.junctions[hallway.a].position, tmap.junctions[hallway.b].position
        assert a is not None and b is not None
        assert hallway.length_m >= math.dist(a, b), hallway


def test_carleton_canal_to_mackenzie_minto_is_about_210_m() -> None:
    route = planner.plan(_carleton(), "Canal", "Mackenzie/Minto")
    assert route.path == ("Canal", "Nicol", "Mackenzie/Minto")
    assert route.length_m is not None
    assert 205.0 <= route.length_m <= 215.0


def test_carleton_sides_match_beacon_connections() -> None:
    path = lineage_file(BEACON_CONNECTIONS)
    with path.open(encoding="utf-8-sig", newline="") as handle:
        rows = list(csv.reader(handle))
    columns = [c.strip() for c in rows[0][1:]]
    cells = {
        (row[0].strip(), prev): cell.strip()
        for row in rows[1:]
        for prev, cell in zip(columns, row[1:], strict=True)
    }
    tmap = _carleton()
    assert set(columns) == set(tmap.junctions)
    for (here, prev), cell in cells.items():
        if cell in {"1", "2", "3", "4"}:
            side = SIDES[int(cell) - 1]
            assert tmap.junctions[here].exit(side).neighbour == prev, (here, prev, cell)
    for junction in tmap.junctions.values():
        for side, neighbour in junction.neighbours():
            assumed = ASSUMED_SIDES.get((junction.id, neighbour))
            if assumed is not None:
                assert cells[(junction.id, neighbour)] == "-"
                assert side == assumed
            else:
                assert cells[(junction.id, neighbour)] == str(SIDES.index(side) + 1), (junction.id, neighbour)


def test_carleton_nicol_cttc_robertson_is_straight() -> None:
    route = planner.plan(_carleton(), "Nicol", "Robertson")
    assert [step.action for step in route.steps] == [Action.STRAIGHT, Action.ARRIVE]


@pytest.mark.parametrize("name", ["carleton", "seed-2023"])
def test_hallways_cross_only_at_junctions(name: str) -> None:
    tmap = store.load(name).map
    assert _crossings(tmap) == set()


def test_crossing_check_finds_a_crossing() -> None:
    tmap = _carleton()
    # Richcraft moved to the far side of Loeb: the Steacie hallway to it cuts the Loeb to Southam one.
    tmap.update_junction(replace(tmap.junctions["Richcraft"], position=(-100.0, 40.0)))
    assert frozenset((frozenset(("Steacie", "Richcraft")), frozenset(("Loeb", "Southam")))) in _crossings(
        tmap
    )


# --------------------------------------------------------------------------- seed-2023


def test_seed_loads_with_only_missing_beacon_warnings() -> None:
    loaded = store.load("seed-2023")
    assert loaded.errors == []
    assert {p.code for p in loaded.warnings} == {"unknown-beacon"}
    named = {exit_.beacon for j in loaded.map.junctions.values() for exit_ in j.exits if exit_.beacon}
    assert named - set(loaded.map.beacons) == {"4", "5", "6", "7", "8"}
    assert loaded.map.beacons == {
        "1": "d0:6a:d2:02:42:eb",
        "2": "ee:16:86:9a:c2:a8",
        "3": "fc:e2:2e:62:9b:3d",
    }


def test_seed_flags_and_hallways() -> None:
    tmap = _seed()
    assert list(tmap.junctions) == [str(i) for i in range(1, 9)]
    assert {j.id for j in tmap.junctions.values() if j.station} == {"1", "5", "8"}
    assert {j.id for j in tmap.junctions.values() if j.dock} == {"1"}
    assert set(tmap.hallways) == {frozenset((a, b)) for a, _, b, _ in tmap.links()}
    for hallway in tmap.hallways.values():
        assert hallway.width_m is not None and 1.5 <= hallway.width_m <= 3.0, hallway
        assert hallway.length_m is not None


def test_seed_sides_match_the_development_map() -> None:
    path = lineage_file(DEVELOPMENT_MAP)
    lineage = read_junctions(path.read_bytes(), path.name)
    assert lineage.problems == []
    tmap = _seed()
    assert list(tmap.junctions) == list(lineage.junctions)
    for jid, junction in lineage.junctions.items():
        assert tmap.junctions[jid].exits == junction.exits, jid


def test_seed_route_1_to_5_matches_the_2023_report() -> None:
    route = planner.plan(_seed(), "1", "5")
    assert route.path == ("1", "2", "3", "4", "5")
    assert [(step.junction, step.action) for step in route.steps] == [
        ("2", Action.STRAIGHT),
        ("3", Action.RIGHT),
        ("4", Action.LEFT),
        ("5", Action.ARRIVE),
    ]
