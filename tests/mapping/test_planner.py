"""The route planner: shortest routes, the turn rule at every junction, beacons, replanning."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import pytest

from mapping import store
from mapping.errors import MapError
from mapping.formats import read_junctions
from mapping.model import Exit, Hallway, Junction, Side, TunnelMap, hallway_key
from mapping.planner import Action, Leg, all_routes, entry_side, plan, plan_around, replan, turn
from tests.conftest import lineage_file

# The turn table (mapping.planner.turn): row = side entered, column = side left.
TABLE = """
N u-turn left straight right
E right u-turn left straight
S straight right u-turn left
W left straight right u-turn
"""


def test_turn_table_matches_the_design() -> None:
    for row in TABLE.strip().splitlines():
        entered, *actions = row.split()
        for leaving, action in zip("NESW", actions, strict=True):
            assert turn(Side(entered), Side(leaving)) == Action(action)


def grid(lengths: dict[tuple[str, str], float | None]) -> TunnelMap:
    """A ─ B ─ C on a row with D below A and C:  A–D–C is one hop longer than A–B–C.

    ::

        A(E)──(W)B(E)──(W)C
        (S)                (S)
         └──(W)D(E)────────┘     D's sides: W→A, E→C
    """
    sides = {
        "A": {Side.E: "B", Side.S: "D"},
        "B": {Side.W: "A", Side.E: "C"},
        "C": {Side.W: "B", Side.S: "D"},
        "D": {Side.W: "A", Side.E: "C"},
    }
    junctions = {}
    for jid, exits in sides.items():
        junction = Junction(jid)
        for side, other in exits.items():
            junction = junction.with_exit(side, Exit(f"b{other}", other))
        junctions[jid] = junction
    hallways = {hallway_key(a, b): Hallway(a, b, length) for (a, b), length in lengths.items()}
    return TunnelMap(junctions=junctions, hallways=hallways)


def test_route_minimises_length_when_every_length_is_known() -> None:
    tmap = grid({("A", "B"): 50, ("B", "C"): 50, ("A", "D"): 10, ("D", "C"): 10})
    route = plan(tmap, "A", "C")
    assert route.path == ("A", "D", "C")
    assert route.length_m == 20
    assert route.depart is Side.S
    # D entered by its W side, left by E: straight; C entered by S: arrive.
    assert [(s.junction, s.action, s.beacon) for s in route.steps] == [
        ("D", Action.STRAIGHT, "bD"),
        ("C", Action.ARRIVE, "bC"),
    ]


def detour(cd_length: float | None) -> TunnelMap:
    """A ─(100 m)─ B directly, or A ─ C ─ D ─ B in three 10 m hops."""
    sides = {
        "A": {Side.E: "B", Side.S: "C"},
        "B": {Side.W: "A", Side.S: "D"},
        "C": {Side.N: "A", Side.E: "D"},
    }
    sides["D"] = {Side.W: "C", Side.N: "B"}
    junctions = {}
    for jid, exits in sides.items():
        junction = Junction(jid)
        for side, other in exits.items():
            junction = junction.with_exit(side, Exit(None, other))
        junctions[jid] = junction
    lengths = {("A", "B"): 100.0, ("A", "C"): 10.0, ("C", "D"): cd_length, ("D", "B"): 10.0}
    hallways = {hallway_key(a, b): Hallway(a, b, length) for (a, b), length in lengths.items()}
    return TunnelMap(junctions=junctions, hallways=hallways)


def test_route_counts_hops_when_a_length_is_unknown() -> None:
    assert plan(detour(10.0), "A", "B").path == ("A", "C", "D", "B")
    route = plan(detour(None), "A", "B")
    assert route.path == ("A", "B")
    assert route.length_m == 100.0  # the lengths on the chosen path are known, so it has one
    assert plan(detour(None), "C", "D").length_m is None


def test_route_json_matches_the_interface() -> None:
    tmap = grid({("A", "B"): 50, ("B", "C"): 50, ("A", "D"): 10, ("D", "C"): 10})
    assert plan(tmap, "A", "C").to_json() == {
        "from": "A",
        "to": "C",
        "path": ["A", "D", "C"],
        "actions": [
            {"junction": "D", "action": "straight", "beacon": "bD"},
            {"junction": "C", "action": "arrive", "beacon": "bC"},
        ],
        "length_m": 20.0,
    }


def test_replan_from_an_unexpected_junction_starts_with_its_action() -> None:
    tmap = grid({("A", "B"): 50, ("B", "C"): 50, ("A", "D"): 10, ("D", "C"): 10})
    # At B having come from A (entered by W), heading for D: back to A (u-turn) is 60 m, via C 60 m;
    # heading for C: straight on.
    route = replan(tmap, "B", Side.W, "C")
    assert [(s.junction, s.action) for s in route.steps] == [("B", Action.STRAIGHT), ("C", Action.ARRIVE)]
    assert route.steps[0].beacon == "bB"
    back = replan(tmap, "D", Side.E, "A")
    assert [(s.junction, s.action) for s in back.steps] == [("D", Action.STRAIGHT), ("A", Action.ARRIVE)]
    uturn = replan(tmap, "D", Side.W, "A")
    assert [(s.junction, s.action) for s in uturn.steps] == [("D", Action.U_TURN), ("A", Action.ARRIVE)]


def test_replan_at_the_destination_arrives() -> None:
    tmap = grid({("A", "B"): 1, ("B", "C"): 1, ("A", "D"): 1, ("D", "C"): 1})
    route = replan(tmap, "C", Side.W, "C")
    assert [(s.junction, s.action) for s in route.steps] == [("C", Action.ARRIVE)]


def test_replan_refuses_a_side_that_leads_nowhere() -> None:
    tmap = grid({("A", "B"): 1, ("B", "C"): 1, ("A", "D"): 1, ("D", "C"): 1})
    with pytest.raises(MapError, match="side N leads nowhere"):
        replan(tmap, "A", Side.N, "C")


def test_entry_side() -> None:
    tmap = grid({})
    assert entry_side(tmap, "D", "A") is Side.W
    with pytest.raises(MapError):
        entry_side(tmap, "A", "C")


def test_no_route_and_unknown_junction_are_user_errors() -> None:
    tmap = grid({})
    tmap.add_junction(Junction("Z"))
    with pytest.raises(MapError, match="no route from 'A' to 'Z'"):
        plan(tmap, "A", "Z")
    with pytest.raises(MapError, match="no junction 'Q'"):
        plan(tmap, "A", "Q")


def test_development_map_route_is_the_2023_reports_example() -> None:
    loaded = store.load(lineage_file("2022-23/development_map.csv"))
    route = plan(loaded.require_valid(), "1", "5")
    assert route.path == ("1", "2", "3", "4", "5")
    # The report: "At beacon 2 -> straight, at beacon 3 -> right, at beacon 4 -> left, at beacon 5 arrived".
    assert [(s.junction, s.action, s.beacon) for s in route.steps] == [
        ("2", Action.STRAIGHT, "2"),
        ("3", Action.RIGHT, "3"),
        ("4", Action.LEFT, "4"),
        ("5", Action.ARRIVE, "5"),
    ]


def _independent_actions(path: list[str], rows: dict[str, list[str]]) -> list[str]:
    """The turn rule applied straight to the CSV cells, sharing no code with the planner."""
    order = "NESW"
    table = {row.split()[0]: row.split()[1:] for row in TABLE.strip().splitlines()}

    def side(of: str, towards: str) -> str:
        cells = rows[of]
        return next(order[i] for i in range(4) if cells[2 + 2 * i] == towards)

    actions = []
    for i in range(1, len(path)):
        entered = side(path[i], path[i - 1])
        if i == len(path) - 1:
            actions.append("arrive")
        else:
            actions.append(table[entered][order.index(side(path[i], path[i + 1]))])
    return actions


@pytest.mark.slow
@pytest.mark.parametrize("relative", ["2021-22/map.csv", "2022-23/development_map.csv"])
def test_cli_all_routes_on_lineage_maps_follow_the_turn_rule(relative: str) -> None:
    path = lineage_file(relative)
    with path.open(newline="") as handle:
        rows = {r[0]: r for r in csv.reader(handle) if r and r[0] != "Junction ID"}
    out = subprocess.run(
        [sys.executable, "-m", "mapping.cli", "route", str(path), "--all", "--json"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.splitlines()
    routes = [json.loads(line) for line in out]
    n = len(rows)
    assert len(routes) == n * (n - 1)  # both lineage maps are connected
    assert {(r["from"], r["to"]) for r in routes} == {(a, b) for a in rows for b in rows if a != b}
    for route in routes:
        assert route["path"][0] == route["from"] and route["path"][-1] == route["to"]
        assert [a["junction"] for a in route["actions"]] == route["path"][1:]
        assert [a["action"] for a in route["actions"]] == _independent_actions(route["path"], rows)
        assert route["length_m"] is None


def test_all_routes_are_shortest_by_hops_on_the_2021_map() -> None:
    import networkx as nx

    tmap = store.load(lineage_file("2021-22/map.csv")).require_valid()
    lengths = dict(nx.all_pairs_shortest_path_length(tmap.graph))
    for route in all_routes(tmap):
        assert len(route.path) - 1 == lengths[route.origin][route.destination]


def test_headerless_map_routes_from_its_first_junction() -> None:
    """The lineage loaders dropped row 1 of a headerless file; junction 1 must be routable."""
    parsed = read_junctions(lineage_file("2021-22/map.csv").read_bytes(), "map.csv")
    tmap = TunnelMap(junctions=parsed.junctions)
    route = plan(tmap, "1", "20")
    assert route.origin == "1" and route.steps[-1].action is Action.ARRIVE


def test_plan_around_turns_back_and_leaves_the_blocked_hallway_out() -> None:
    tmap = grid({("A", "B"): 10, ("B", "C"): 10, ("A", "D"): 50, ("D", "C"): 50})
    # Blocked between A and B, facing B, bound for C: back through A and round by D.
    route = plan_around(tmap, "A", "B", "C")
    assert route.path == ("B", "A", "D", "C")
    assert route.leg(0) == Leg("B", "A", "D", Action.LEFT)  # entered A from B (its E), left by S
    assert route.length_m == 110.0
    # Bound for the junction behind: just back there.
    assert plan_around(tmap, "A", "B", "A").path == ("B", "A")
    # Bound for the junction ahead: round to it from the other side.
    assert plan_around(tmap, "A", "B", "B").path == ("B", "A", "D", "C", "B")


def test_plan_around_says_when_there_is_no_other_way() -> None:
    tmap = grid({("A", "B"): 10, ("B", "C"): 10, ("A", "D"): 50, ("D", "C"): 50})
    tmap.unlink("A", Side.S)
    with pytest.raises(MapError, match="no way from 'A' to 'C' but through 'B'"):
        plan_around(tmap, "A", "B", "C")
    with pytest.raises(MapError):
        plan_around(tmap, "A", "C", "D")  # not joined: no hallway to be in
