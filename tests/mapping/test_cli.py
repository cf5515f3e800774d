"""``mailbot-map``: exit codes, messages, and edits that save atomically or not at all."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from mapping import store
from mapping.cli import main
from tests.conftest import lineage_file

HEADER = (
    "Junction ID,North Beacon ID,North Junction ID,East Beacon ID,East Junction ID,"
    "South Beacon ID,South Junction ID,West Beacon ID,West Junction ID"
)


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def snapshot(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir())}


@pytest.fixture
def mapdir(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> Path:
    """A small map built with the CLI itself: A ─E/W─ B ─N/S─ C, positioned."""
    d = tmp_path / "m"
    for argv in (
        ("new", str(d)),
        ("add", str(d), "A", "--name", "Loeb", "--at", "0,0", "--station", "--dock"),
        ("add", str(d), "B", "--at", "20,0"),
        ("add", str(d), "C", "--at", "20,15", "--station"),
        (
            "link",
            str(d),
            "A",
            "E",
            "B",
            "--beacon",
            "bB",
            "--back-beacon",
            "bA",
            "--length",
            "20",
            "--width",
            "2",
        ),
        (
            "link",
            str(d),
            "B",
            "N",
            "C",
            "--beacon",
            "bC",
            "--back-beacon",
            "bB",
            "--length",
            "15",
            "--width",
            "3",
        ),
        ("beacon", str(d), "bB", "E2:77:FC:F9:04:93"),
    ):
        code, _, err = run(capsys, *argv)
        assert code == 0, err
    return d


def test_built_map_is_valid_and_routes(mapdir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "validate", str(mapdir))
    assert code == 0
    # Beacons bA and bC have no MAC yet: two warnings, still valid.
    assert out.splitlines()[-1].endswith("valid: 3 junctions, 2 hallways, 1 beacon; 0 errors, 2 warnings")
    code, out, _ = run(capsys, "route", str(mapdir), "Loeb", "C", "--json")
    assert code == 0
    assert json.loads(out) == {
        "from": "A",
        "to": "C",
        "path": ["A", "B", "C"],
        "actions": [
            {"junction": "B", "action": "left", "beacon": "bB"},
            {"junction": "C", "action": "arrive", "beacon": "bC"},
        ],
        "length_m": 35.0,
    }
    assert (mapdir / "beacons.csv").read_text() == "bB,e2:77:fc:f9:04:93\n"
    assert (mapdir / "hallways.csv").read_text() == "A,B,Length,Width\nA,B,20,2\nB,C,15,3\n"


def test_route_all_json_lines(mapdir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "route", str(mapdir), "--all", "--json")
    assert code == 0
    pairs = [(r["from"], r["to"]) for r in map(json.loads, out.splitlines())]
    assert pairs == [("A", "B"), ("A", "C"), ("B", "A"), ("B", "C"), ("C", "A"), ("C", "B")]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (("add", "{d}", "A"), "junction 'A' already exists"),
        (("add", "{d}", "D", "--at", "20,-15"), None),  # valid, but isolated: a warning only
        (
            ("link", "{d}", "A", "N", "C", "--back", "W"),
            "but 'C' lies 53° right",
        ),  # C is east of A, not north
        (("link", "{d}", "A", "E", "C"), "side E already leads to 'B'"),
        (("link", "{d}", "C", "N", "Nowhere"), "leads to 'Nowhere', which has no row"),
        (("unlink", "{d}", "A", "N"), "side N leads nowhere"),
        (("remove", "{d}", "Q"), "no junction 'Q'"),
        (("beacon", "{d}", "other", "e2:77:fc:f9:04:93"), "already belongs to beacon 'bB'"),
        (("set", "{d}", "B", "--at", "0,10"), "lies"),
    ],
)
def test_failed_edits_leave_the_files_byte_identical(
    mapdir: Path, capsys: pytest.CaptureFixture[str], argv: tuple[str, ...], message: str | None
) -> None:
    before = snapshot(mapdir)
    code, _, err = run(capsys, *(a.format(d=mapdir) for a in argv))
    if message is None:
        assert code == 0
        return
    assert code == 1
    assert message in err
    assert snapshot(mapdir) == before
    assert "Traceback" not in err


def test_unlink_and_remove(mapdir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert run(capsys, "unlink", str(mapdir), "C", "S")[0] == 0
    tmap = store.load(mapdir).map
    assert [n for _, n in tmap.junctions["B"].neighbours()] == ["A"]
    assert (mapdir / "hallways.csv").read_text() == "A,B,Length,Width\nA,B,20,2\n"
    assert run(capsys, "remove", str(mapdir), "A")[0] == 0
    tmap = store.load(mapdir).map
    assert list(tmap.junctions) == ["B", "C"]
    assert list(tmap.junctions["B"].neighbours()) == []


def test_link_with_back_side(mapdir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "add", str(mapdir), "D", "--at", "40,0")
    assert code == 0
    code, out, err = run(capsys, "link", str(mapdir), "B", "E", "D", "--back", "W")
    assert code == 0, err
    assert "linked B E → D (D W → B)" in out


def test_edit_of_a_headerless_lineage_file_stays_in_lineage_format(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "map.csv"
    shutil.copyfile(lineage_file("2021-22/map.csv"), path)
    code, _, err = run(capsys, "add", str(path), "30")
    assert code == 0, err
    code, _, err = run(capsys, "link", str(path), "30", "W", "18")
    assert code == 1  # the back side would be 18's E, which already leads to 21
    assert "junction '18' side E already leads to '21'" in err
    code, _, err = run(capsys, "link", str(path), "30", "N", "18", "--back", "S")
    assert code == 0, err
    lines = path.read_text().splitlines()
    assert lines[0].startswith("1,")  # still headerless
    assert all(len(line.split(",")) == 9 for line in lines)
    assert lines[17] == "18,41,17,42,21,none,30,43,22"
    assert lines[20] == "30,none,18,none,none,none,none,none,none"
    assert not path.read_bytes().endswith(b"\n")  # the lineage file had no final newline


def test_bundled_maps_are_read_only(capsys: pytest.CaptureFixture[str]) -> None:
    bundled = store.bundled_maps()
    if not bundled:
        pytest.skip("no bundled maps")
    code, _, err = run(capsys, "add", bundled[0], "Z")
    assert code == 1
    assert "read-only" in err


@pytest.mark.slow
def test_malformed_file_is_reported_by_line_with_exit_1(tmp_path: Path) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(HEADER + "\n1,none,2,none,none\n2,none,none,none,none,none,1,none,none\n2,x,y\n")
    for verb in (["validate", str(path)], ["route", str(path), "1", "2"], ["show", str(path)]):
        done = subprocess.run([sys.executable, "-m", "mapping.cli", *verb], capture_output=True, text=True)
        assert done.returncode == 1, verb
        text = done.stdout + done.stderr
        assert f"{path}:2: error: expected 9 columns, found 5" in text
        assert f"{path}:4: error: expected 9 columns, found 3" in text
        assert "Traceback" not in text


@pytest.mark.slow
def test_usage_errors_exit_2(tmp_path: Path) -> None:
    for argv in (
        ["validate"],
        ["frobnicate"],
        ["add", str(tmp_path), "A", "--at", "x"],
        ["link", "m", "A", "Q", "B"],
    ):
        done = subprocess.run([sys.executable, "-m", "mapping.cli", *argv], capture_output=True, text=True)
        assert done.returncode == 2, argv
        assert "Traceback" not in done.stderr


def test_unknown_map_is_one_clear_line(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(capsys, "validate", "no-such-map")
    assert code == 1
    assert err.count("\n") == 1 and err.startswith("no-such-map: no such map")


@pytest.mark.slow
def test_every_verb_has_help() -> None:
    for verb in (
        "validate",
        "show",
        "route",
        "new",
        "add",
        "set",
        "remove",
        "link",
        "unlink",
        "beacon",
        "render",
    ):
        done = subprocess.run(
            [sys.executable, "-m", "mapping.cli", verb, "--help"], capture_output=True, text=True
        )
        assert done.returncode == 0 and "usage: mailbot-map " + verb in done.stdout


def test_no_temporary_files_are_left_behind(mapdir: Path) -> None:
    assert [p.name for p in mapdir.iterdir() if p.name.startswith(".")] == []


def test_render_and_show_on_the_bundled_map(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "carleton.svg"
    code, text, err = run(capsys, "render", "carleton", "--route", "UC", "Mackenzie/Minto", "-o", str(out))
    assert code == 0, err
    assert out.read_bytes().startswith(b"<?xml")
    code, text, _ = run(capsys, "show", "carleton", "--route", "UC", "Mackenzie/Minto")
    assert code == 0
    assert "Nicol            left" in text
    code, _, err = run(capsys, "render", "carleton", "-o", str(tmp_path / "map.gif"))
    assert code == 1
    assert ".gif" in err and not (tmp_path / "map.gif").exists()


@pytest.mark.parametrize("content", ["", "\n\n  \n"])
def test_an_empty_junction_file_is_an_error_not_a_valid_map(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: str
) -> None:
    """A truncated or never-written file used to validate as a map of 0 junctions."""
    path = tmp_path / "map.csv"
    path.write_text(content)
    code, out, _ = run(capsys, "validate", str(path))
    assert code == 1
    assert f"{path}: error: empty file: no header and no junctions" in out


def test_a_new_map_is_valid_while_it_has_no_junctions(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert run(capsys, "new", str(tmp_path / "fresh"))[0] == 0
    code, out, _ = run(capsys, "validate", str(tmp_path / "fresh"))
    assert code == 0 and "valid: 0 junctions" in out


def test_a_control_character_in_a_cell_is_an_error_never_printed_raw(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Ids went to the terminal as written: an escape sequence in one could clear the screen."""
    path = tmp_path / "map.csv"
    path.write_text("A\x1b[2J,none,none,none,none,none,none,none,none\n")
    code, out, _ = run(capsys, "validate", str(path))
    assert code == 1 and "\x1b" not in out
    assert f"{path}:1: error: a cell holds a control character: 'A\\x1b[2J'" in out


def test_a_name_a_spreadsheet_would_run_is_refused_and_the_map_left_unchanged(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    d = tmp_path / "m"
    assert run(capsys, "new", str(d))[0] == 0
    assert run(capsys, "add", str(d), "A", "--at", "0,0")[0] == 0
    before = snapshot(d)
    code, out, err = run(capsys, "add", str(d), "B", "--name", '=HYPERLINK("http://x")', "--at", "5,0")
    assert code != 0 and "Traceback" not in out + err
    assert "so a spreadsheet would run it as a formula" in out + err
    assert "not saved; the files are unchanged" in out + err
    assert snapshot(d) == before


def _two_junction_map(directory: Path, y: str, hallways: str | None = None) -> Path:
    directory.mkdir()
    (directory / "junctions.csv").write_text(
        HEADER + ",Name,X,Y,Bearing,Station,Dock\n"
        f"A,none,B,none,none,none,none,none,none,,0,-{y},,no,no\n"
        f"B,none,C,none,none,none,A,none,none,,0,{y},,no,no\n"
        f"C,none,none,none,none,none,B,none,none,,0,{y}0,,no,no\n"
    )
    if hallways is not None:
        (directory / "hallways.csv").write_text(hallways)
    return directory


def test_coordinates_too_large_to_subtract_are_errors_not_an_internal_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Y = ±1e308 validated; `show` then failed with 'internal error: ValueError' (exit 3)."""
    directory = _two_junction_map(tmp_path / "m", "1e308")
    code, out, err = run(capsys, "show", str(directory))
    assert code == 1 and out == ""
    lines = err.splitlines()
    assert len(lines) == 3 and not any("internal error" in line for line in lines)
    assert lines[0].endswith(
        "junctions.csv:2: error: Y -1e308 is out of range: it must lie between -10000000 and 10000000"
    )


def test_hallways_too_long_to_add_are_errors_not_a_missing_route(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Two hallways of 1e308 m validated, and `route` said there was no route from A to C (their
    sum overflowed to infinity): a wrong answer about a map that looked valid."""
    directory = _two_junction_map(tmp_path / "m", "1", "A,B,Length,Width\nA,B,1e308,2\nB,C,1e308,2\n")
    code, out, err = run(capsys, "route", str(directory), "A", "C")
    assert code == 1 and out == ""
    assert [line.split("hallways.csv", 1)[1] for line in err.splitlines()] == [
        ":2: error: Length 1e308 is out of range: it must lie between -10000000 and 10000000",
        ":3: error: Length 1e308 is out of range: it must lie between -10000000 and 10000000",
    ]
