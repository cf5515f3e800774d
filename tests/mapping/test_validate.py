"""Validation: every kind of problem, located by file and line, errors apart from warnings."""

from __future__ import annotations

from pathlib import Path

from mapping import store
from mapping.errors import Severity
from tests.conftest import lineage_file

HEADER = (
    "Junction ID,North Beacon ID,North Junction ID,East Beacon ID,East Junction ID,"
    "South Beacon ID,South Junction ID,West Beacon ID,West Junction ID"
)
EXTRA = ",Name,X,Y,Bearing,Station,Dock"


def load_dir(
    tmp_path: Path, junctions: str, beacons: str | None = None, hallways: str | None = None
) -> list[str]:
    (tmp_path / "junctions.csv").write_text(junctions)
    if beacons is not None:
        (tmp_path / "beacons.csv").write_text(beacons)
    if hallways is not None:
        (tmp_path / "hallways.csv").write_text(hallways)
    return [str(p) for p in store.load(tmp_path).problems]


def test_a_valid_map_has_no_problems(tmp_path: Path) -> None:
    text = (
        HEADER + EXTRA + "\n"
        "A,B,B,none,none,none,none,none,none,,0,0,,yes,no\n"
        "B,none,none,none,none,none,A,none,none,,0,10,,no,no\n"
    )
    assert load_dir(tmp_path, text, "B,d0:6a:d2:02:42:eb\n", "A,B,Length,Width\nA,B,10,2\n") == []


def test_asymmetric_link(tmp_path: Path) -> None:
    problems = load_dir(
        tmp_path,
        "1,none,2,none,none,none,none,none,none\n2,none,none,none,none,none,none,none,none\n",
    )
    assert f"{tmp_path.name}/junctions.csv" not in problems  # sanity: messages name the file itself
    assert any(
        p.endswith(":1: error: junction '1' side N leads to '2', but no side of '2' (line 2) leads back")
        for p in problems
    )


def test_undefined_neighbour_is_a_warning_in_a_lineage_file(tmp_path: Path) -> None:
    path = tmp_path / "map.csv"
    path.write_text("1,none,27,none,none,none,none,none,none\n")
    [problem] = store.load(path).problems
    assert problem.severity is Severity.WARNING
    assert str(problem).endswith(
        "map.csv:1: warning: junction '1' side N leads to '27', which has no row"
        " (the edge of the mapped area)"
    )


def test_undefined_neighbour_is_an_error_in_the_extended_format(tmp_path: Path) -> None:
    problems = load_dir(tmp_path, HEADER + EXTRA + "\n1,none,27,none,none,none,none,none,none,,,,,no,no\n")
    assert [p.split(": ", 1)[1] for p in problems] == [
        "error: junction '1' side N leads to '27', which has no row"
    ]


def test_side_pointing_at_its_own_junction(tmp_path: Path) -> None:
    problems = load_dir(tmp_path, "1,none,none,none,1,none,none,none,none\n")
    assert any(p.endswith(":1: error: junction '1' side E leads to itself") for p in problems)


def test_two_sides_to_one_neighbour(tmp_path: Path) -> None:
    problems = load_dir(
        tmp_path,
        "1,none,2,none,2,none,none,none,none\n2,none,none,none,none,none,1,none,none\n",
    )
    assert any(p.endswith(":1: error: junction '1' sides N and E both lead to '2'") for p in problems)


def test_unreachable_junction_is_a_warning(tmp_path: Path) -> None:
    problems = load_dir(
        tmp_path,
        "1,none,2,none,none,none,none,none,none\n"
        "2,none,none,none,none,none,1,none,none\n"
        "3,none,none,none,none,none,none,none,none\n",
    )
    assert [p.split("junctions.csv")[1] for p in problems] == [
        ":3: warning: junction '3' is unreachable from '1'"
    ]


def test_position_contradicting_the_side(tmp_path: Path) -> None:
    text = (
        HEADER + EXTRA + "\n"
        "A,none,B,none,none,none,none,none,none,,0,0,,no,no\n"
        "B,none,none,none,none,none,A,none,none,,10,0,,no,no\n"
    )
    problems = load_dir(tmp_path, text)
    assert any(
        p.endswith(
            ":2: error: junction 'A' side N leads to 'B', but 'B' lies 90° right of that side's direction"
        )
        for p in problems
    )
    assert any(":3: error: junction 'B' side S leads to 'A'" in p for p in problems)


def test_bearing_turns_the_junction_frame(tmp_path: Path) -> None:
    text = (
        HEADER + EXTRA + "\n"
        "A,none,B,none,none,none,none,none,none,,0,0,90,no,no\n"
        "B,none,none,none,none,none,A,none,none,,10,0,90,no,no\n"
    )
    assert load_dir(tmp_path, text) == []


def test_beacon_problems_and_unknown_beacons(tmp_path: Path) -> None:
    problems = load_dir(
        tmp_path,
        "1,9,2,none,none,none,none,none,none\n2,none,none,none,none,1,1,none,none\n",
        "1,d0:6a:d2:02:42:eb\n1,ee:16:86:9a:c2:a8\n2,D0:6A:D2:02:42:EB\n3,nope\n",
    )
    tails = sorted(p.split(".csv:", 1)[1] for p in problems)
    assert tails == [
        "1: warning: junction '1' side N names beacon '9', which "
        + f"{_rel(tmp_path / 'beacons.csv')} lacks",
        "2: error: duplicate beacon id '1' (first on line 1)",
        "3: error: MAC d0:6a:d2:02:42:eb of beacon '2' is already beacon '1''s (line 1)",
        "4: error: malformed MAC 'nope' for beacon '3'",
    ]


def _rel(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def test_hallway_problems(tmp_path: Path) -> None:
    text = (
        HEADER + EXTRA + "\n"
        "A,none,B,none,none,none,none,none,none,,0,0,,no,no\n"
        "B,none,none,none,none,none,A,none,none,,0,10,,no,no\n"
        "C,none,none,none,none,none,none,none,none,,,,,no,no\n"
    )
    problems = load_dir(tmp_path, text, None, "A,B,Length,Width\nA,B,5,2\nA,Z,3,3\nA,C,4,4\nB,A,7,1\n")
    tails = sorted(p.split("hallways.csv", 1)[1] for p in problems if "hallways.csv" in p)
    assert tails == [
        ":2: warning: hallway A–B is 5 m long, shorter than the 10.0 m between its junctions' positions",
        ":3: error: hallway A–Z: no junction 'Z'",
        ":4: error: hallway A–C: no side links the two",
        ":5: error: hallway B–A is listed twice (first on line 2)",
    ]


def test_problems_of_the_lineage_2021_map(tmp_path: Path) -> None:
    loaded = store.load(lineage_file("2021-22/map.csv"))
    assert loaded.errors == []
    undefined = sorted({p.subject[1] for p in loaded.warnings if p.code == "undefined"}, key=int)
    assert undefined == ["21", "22", "23", "24", "25", "26", "27"]


def test_a_listed_beacon_no_side_names_is_a_warning_at_its_line(tmp_path: Path) -> None:
    """A beacon in the list that no side names marks no junction: the robot hears it and learns
    nothing. It validated silently."""
    text = (
        HEADER + EXTRA + "\n"
        "A,B,B,none,none,none,none,none,none,,0,0,,no,no\n"
        "B,none,none,none,none,none,A,none,none,,0,10,,no,no\n"
    )
    problems = load_dir(tmp_path, text, "B,d0:6a:d2:02:42:eb\nLibary,ee:16:86:9a:c2:a8\n")
    assert [p.split(".csv:", 1)[1] for p in problems] == [
        f"2: warning: beacon 'Libary' is named by no side of {_rel(tmp_path / 'junctions.csv')}, "
        "so it marks no junction"
    ]


def test_a_dock_with_every_side_taken_is_a_warning(tmp_path: Path) -> None:
    """A dock stands against a side that leads nowhere; with none, it is never placed (the
    simulator and the docking tree find no dock there), which validated silently."""
    rows = [
        "C,none,N,none,E,none,S,none,W,,0,0,,no,yes",
        "N,none,none,none,none,none,C,none,none,,0,10,,no,no",
        "E,none,none,none,none,none,none,none,C,,10,0,,no,no",
        "S,none,C,none,none,none,none,none,none,,0,-10,,no,no",
        "W,none,none,none,C,none,none,none,none,,-10,0,,no,no",
    ]
    problems = load_dir(tmp_path, HEADER + EXTRA + "\n" + "\n".join(rows) + "\n")
    assert [p.split(".csv:", 1)[1] for p in problems] == [
        "2: warning: junction 'C' is a dock, but every side leads somewhere: "
        "a dock stands against a side that leads nowhere"
    ]
