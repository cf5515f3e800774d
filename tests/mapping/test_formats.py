"""The lineage file formats: reading every variant the lineage wrote, writing it back unchanged."""

from __future__ import annotations

import pytest

from mapping.formats import (
    Dialect,
    read_beacons,
    read_hallways,
    read_junctions,
    write_beacons,
    write_hallways,
    write_junctions,
)
from mapping.model import Exit, Hallway, Junction, Side
from tests.conftest import lineage_file

HEADER = (
    "Junction ID,North Beacon ID,North Junction ID,East Beacon ID,East Junction ID,"
    "South Beacon ID,South Junction ID,West Beacon ID,West Junction ID"
)


def test_headerless_file_keeps_its_first_row() -> None:
    parsed = read_junctions(
        "1,1,2,none,none,none,none,none,none\n2,none,none,none,none,2,1,none,none\n", "m.csv"
    )
    assert list(parsed.junctions) == ["1", "2"]
    assert parsed.dialect.header is False
    assert parsed.junctions["1"].exit(Side.N) == Exit("1", "2")
    assert parsed.junctions["2"].exit(Side.S) == Exit("2", "1")
    assert parsed.problems == []


def test_header_bom_crlf_and_blank_cells_are_read_and_kept() -> None:
    text = "\ufeff" + HEADER + "\r\n1,7,2,,,,,,\r\n2,,,,,8,1,,\r\n"
    parsed = read_junctions(text.encode("utf-8"), "m.csv")
    assert list(parsed.junctions) == ["1", "2"]
    assert parsed.dialect == Dialect(bom=True, newline="\r\n", final_newline=True, header=True, empty="")
    assert parsed.junctions["1"].exit(Side.E).is_empty
    out = write_junctions(parsed.junctions.values(), parsed.dialect, parsed.extended)
    assert out == text.encode("utf-8")


def test_none_token_is_case_insensitive_and_whitespace_is_stripped() -> None:
    parsed = read_junctions("1, NONE ,None,none,none,none,none, 3 , 2 \n", "m.csv")
    junction = parsed.junctions["1"]
    assert junction.exit(Side.N).is_empty
    assert junction.exit(Side.W) == Exit("3", "2")


def test_extended_columns_round_trip() -> None:
    text = (
        HEADER
        + ",Name,X,Y,Bearing,Station,Dock\n"
        + "UC,Canal,Canal,none,none,none,none,none,none,University Centre,10,-2.5,90,yes,yes\n"
        + "Canal,none,none,none,none,UC,UC,none,none,,40,-2.5,,no,no\n"
    )
    parsed = read_junctions(text, "m.csv")
    assert parsed.problems == []
    uc = parsed.junctions["UC"]
    assert (uc.name, uc.position, uc.bearing_deg, uc.station, uc.dock) == (
        "University Centre",
        (10.0, -2.5),
        90.0,
        True,
        True,
    )
    assert parsed.junctions["Canal"].name is None
    assert write_junctions(parsed.junctions.values(), parsed.dialect, parsed.extended).decode() == text


def test_extras_force_a_header_on_a_headerless_file() -> None:
    parsed = read_junctions("1,none,none,none,none,none,none,none,none\n", "m.csv")
    named = [Junction("1", name="Loeb")]
    out = write_junctions(named, parsed.dialect, parsed.extended).decode()
    assert out.splitlines()[0].startswith("Junction ID,")
    assert out.splitlines()[1] == "1,none,none,none,none,none,none,none,none,Loeb,,,,no,no"


def test_missing_final_newline_is_kept() -> None:
    text = "1,none,none,none,none,none,none,none,none"
    parsed = read_junctions(text, "m.csv")
    assert write_junctions(parsed.junctions.values(), parsed.dialect, False).decode() == text


def test_junction_problems_carry_file_and_line() -> None:
    text = (
        HEADER + ",X,Y,Station\n"
        "1,none,none,none,none,none,none,none,none,1,2,yes\n"
        "2,none,none,none,none,none,none,none\n"
        "1,none,none,none,none,none,none,none,none,3,4,no\n"
        "3,none,none,none,none,none,none,none,none,abc,4,maybe\n"
        "4,none,none,none,none,none,none,none,none,5,,no\n"
    )
    problems = [str(p) for p in read_junctions(text, "m.csv").problems]
    assert problems == [
        "m.csv:3: error: expected 12 columns, found 8",
        "m.csv:4: error: duplicate junction id '1' (first defined on line 2)",
        "m.csv:5: error: bad number 'abc' for X",
        "m.csv:5: error: bad Station value 'maybe': use yes or no",
        "m.csv:6: error: junction '4' has only one of X and Y",
    ]


def test_unknown_header_column_is_an_error() -> None:
    problems = read_junctions(HEADER + ",Colour\n", "m.csv").problems
    assert [p.line for p in problems] == [1]
    assert "unknown column 'Colour'" in problems[0].message


def test_headerless_row_with_extra_columns_says_a_header_is_needed() -> None:
    problems = read_junctions("1,none,none,none,none,none,none,none,none,Loeb\n", "m.csv").problems
    assert str(problems[0]) == (
        "m.csv:1: error: expected 9 columns, found 10 (extra columns need a header naming them)"
    )


def test_beacon_list_macs_are_case_insensitive_and_stored_lower_case() -> None:
    parsed = read_beacons("1,d0:6a:d2:02:42:eB\n2,EE:16:86:9A:C2:A8\n", "b.csv")
    assert parsed.beacons == {"1": "d0:6a:d2:02:42:eb", "2": "ee:16:86:9a:c2:a8"}
    assert parsed.problems == []
    assert write_beacons(parsed.beacons, parsed.dialect) == b"1,d0:6a:d2:02:42:eb\n2,ee:16:86:9a:c2:a8\n"


def test_beacon_list_problems() -> None:
    text = "1,d0:6a:d2:02:42:eb\n2,zz:16:86:9a:c2:a8\n1,ee:16:86:9a:c2:a8\n3,D0:6A:D2:02:42:EB\n4\n"
    problems = [str(p) for p in read_beacons(text, "b.csv").problems]
    assert problems == [
        "b.csv:2: error: malformed MAC 'zz:16:86:9a:c2:a8' for beacon '2'",
        "b.csv:3: error: duplicate beacon id '1' (first on line 1)",
        "b.csv:4: error: MAC d0:6a:d2:02:42:eb of beacon '3' is already beacon '1''s (line 1)",
        "b.csv:5: error: expected 2 columns (id,MAC), found 1",
    ]


def test_named_beacon_list_in_mac_first_order_round_trips() -> None:
    text = "e2:77:fc:f9:04:93,UC\r\nea:2f:93:a6:98:20,ResComms\r\n"
    parsed = read_beacons(text, "b.csv")
    assert parsed.beacons == {"UC": "e2:77:fc:f9:04:93", "ResComms": "ea:2f:93:a6:98:20"}
    assert write_beacons(parsed.beacons, parsed.dialect).decode() == text


def test_hallways_file() -> None:
    text = "A,B,Length,Width\n1,2,12.5,2\n2,3,,1.5\n3,1,-4,x\n2,1,3,3\n"
    parsed = read_hallways(text, "h.csv")
    assert parsed.hallways[frozenset(("1", "2"))] == Hallway("1", "2", 12.5, 2.0)
    assert parsed.hallways[frozenset(("2", "3"))].length_m is None
    assert [str(p) for p in parsed.problems] == [
        "h.csv:4: error: bad number 'x' for Width",
        "h.csv:4: error: hallway 3–1 length must be positive, not -4",
        "h.csv:5: error: hallway 2–1 is listed twice (first on line 2)",
    ]
    kept = [parsed.hallways[frozenset(("1", "2"))], parsed.hallways[frozenset(("2", "3"))]]
    assert write_hallways(kept, parsed.dialect) == b"A,B,Length,Width\n1,2,12.5,2\n2,3,,1.5\n"


def test_hallways_file_needs_its_header() -> None:
    problems = read_hallways("1,2,3,4\n", "h.csv").problems
    assert str(problems[0]) == "h.csv:1: error: header must be A,B,Length,Width"


def test_non_utf8_file_is_reported_not_raised() -> None:
    problems = read_junctions(b"1,none,none,none,none,none,none,none,\xff\n", "m.csv").problems
    assert problems[0].message.startswith("not UTF-8 text")


# ---------------------------------------------------------------- the lineage's own files


def test_lineage_2021_headerless_map_reads_all_twenty_rows_and_writes_back_identically() -> None:
    path = lineage_file("2021-22/map.csv")
    data = path.read_bytes()
    parsed = read_junctions(data, str(path))
    assert list(parsed.junctions) == [str(i) for i in range(1, 21)]
    assert parsed.junctions["1"].exit(Side.N) == Exit("1", "27")
    assert parsed.problems == []
    assert write_junctions(parsed.junctions.values(), parsed.dialect, parsed.extended) == data


def test_lineage_2022_files_write_back_identically() -> None:
    for relative in ("2022-23/development_map.csv", "2022-23/map.csv"):
        data = lineage_file(relative).read_bytes()
        parsed = read_junctions(data, relative)
        assert parsed.dialect.header
        assert write_junctions(parsed.junctions.values(), parsed.dialect, parsed.extended) == data


def test_lineage_2022_beacon_list_keeps_beacon_one_and_lower_cases_its_mac() -> None:
    parsed = read_beacons(lineage_file("2022-23/beaconList.csv").read_bytes(), "beaconList.csv")
    assert parsed.beacons == {"1": "d0:6a:d2:02:42:eb", "2": "ee:16:86:9a:c2:a8", "3": "fc:e2:2e:62:9b:3d"}


def test_lineage_2023_named_beacons() -> None:
    path = lineage_file("2023-24/beacons.csv")
    parsed = read_beacons(path.read_bytes(), str(path))
    assert len(parsed.beacons) == 8
    assert parsed.beacons["Nicol"] == "d0:6a:d2:02:42:eb"
    assert write_beacons(parsed.beacons, parsed.dialect) == path.read_bytes()


# ---------------------------------------------------------------- found by tests/fuzz


EXTRA = ",Name,X,Y,Bearing,Station,Dock"


def _one_junction(x: str = "0", y: str = "0", bearing: str = "") -> str:
    return HEADER + EXTRA + f"\nA,none,none,none,none,none,none,none,none,,{x},{y},{bearing},no,no\n"


@pytest.mark.parametrize("text", ["1_000", "١٢", "0x10", "nan", "Infinity", "1e400", "1,5", "1+1"])
def test_a_number_python_reads_but_a_map_file_does_not_mean_is_an_error(text: str) -> None:
    """float() took '1_000' as 1000 and '١٢' as 12: a typo for 1.000 became a kilometre."""
    problems = read_junctions(_one_junction(y=f'"{text}"'), "m.csv").problems
    assert [str(p) for p in problems] == [f"m.csv:2: error: bad number {text!r} for Y"]


@pytest.mark.parametrize("text", ["0", "-0", "+2.5", ".5", "5.", "1e3", "-1E-3", "10000000", "5e-324"])
def test_plain_decimal_numbers_still_read(text: str) -> None:
    parsed = read_junctions(_one_junction(x=text), "m.csv")
    assert parsed.problems == []
    assert parsed.junctions["A"].position == (float(text), 0.0)


def test_numbers_out_of_range_are_errors_naming_file_and_line() -> None:
    """X = ±1e308 validated, then `show` failed with an internal error (the span overflowed to
    inf, inf × 0 is nan); a bearing of 1e308 made every side point the same way."""
    assert [str(p) for p in read_junctions(_one_junction(x="1e308", bearing="361"), "m.csv").problems] == [
        "m.csv:2: error: X 1e308 is out of range: it must lie between -10000000 and 10000000",
        "m.csv:2: error: Bearing 361 is out of range: it must lie between -360 and 360",
    ]
    problems = read_hallways("A,B,Length,Width\nA,B,1e308,-2e7\n", "h.csv").problems
    assert [str(p) for p in problems] == [
        "h.csv:2: error: Length 1e308 is out of range: it must lie between -10000000 and 10000000",
        "h.csv:2: error: Width -2e7 is out of range: it must lie between -10000000 and 10000000",
    ]


@pytest.mark.parametrize(("first", "second"), [("A", "a"), ("Azrieli Tory", "azrieli  tory"), ("A", "Ａ")])
def test_junction_ids_differing_only_in_case_or_spacing_are_an_error(first: str, second: str) -> None:
    """They read as two junctions, which a person (and a lookup by name) takes for one."""
    text = (
        f"{first},none,none,none,none,none,none,none,none\n{second},none,none,none,none,none,none,none,none\n"
    )
    parsed = read_junctions(text, "m.csv")
    assert list(parsed.junctions) == [first]
    assert [str(p) for p in parsed.problems] == [
        f"m.csv:2: error: junction id {second!r} differs from {first!r} (line 1) only in case or spacing"
    ]


def test_beacon_ids_differing_only_in_case_are_an_error() -> None:
    parsed = read_beacons("UC,d0:6a:d2:02:42:eb\nuc,ee:16:86:9a:c2:a8\n", "b.csv")
    assert parsed.beacons == {"UC": "d0:6a:d2:02:42:eb"}
    assert [str(p) for p in parsed.problems] == [
        "b.csv:2: error: beacon id 'uc' differs from 'UC' (line 1) only in case or spacing"
    ]


def test_the_empty_cell_token_is_not_an_id() -> None:
    """A junction called 'none' was accepted, though every side naming it reads as empty."""
    parsed = read_junctions("None,none,none,none,none,none,none,none,none\n", "m.csv")
    assert parsed.junctions == {}
    assert [str(p) for p in parsed.problems] == [
        "m.csv:1: error: junction id 'None' reads as an empty cell, so no side could name it"
    ]
    problems = read_beacons("none,d0:6a:d2:02:42:eb\n", "b.csv").problems
    assert [p.code for p in problems] == ["reserved-id"]


def test_control_characters_in_hallway_and_beacon_cells_are_errors_never_printed_raw() -> None:
    """The hallway messages printed ids unquoted: a quoted newline split a message in two and an
    escape sequence reached the terminal; the beacon list took such ids silently."""
    hallways = read_hallways('A,B,Length,Width\n"A\x1b[2J",B,-1,2\n"A\nB",C,1,1\n', "h.csv")
    assert hallways.hallways == {}
    assert [str(p) for p in hallways.problems] == [
        "h.csv:2: error: a cell holds a control character: 'A\\x1b[2J'",
        "h.csv:3: error: a cell holds a control character: 'A\\nB'",
    ]
    beacons = read_beacons('"x\x07",d0:6a:d2:02:42:eb\n', "b.csv")
    assert beacons.beacons == {}
    assert [str(p) for p in beacons.problems] == [
        "b.csv:1: error: a cell holds a control character: 'x\\x07'"
    ]


@pytest.mark.parametrize("cell", ["=1+2", "=cmd|' /C calc'!A0", "+1+2", "-2+3", "@SUM(A1)", " =1", "+-1"])
def test_a_cell_a_spreadsheet_would_run_as_a_formula_is_an_error(cell: str) -> None:
    """People open these files in spreadsheets; a name like =HYPERLINK(…) ran as a formula there."""
    junctions = read_junctions(_one_junction().replace(",,0,0,", f',"{cell}",0,0,'), "m.csv")
    assert junctions.junctions == {}
    why = "so a spreadsheet would run it as a formula"
    assert [str(p) for p in junctions.problems] == [
        f"m.csv:2: error: a cell begins with {cell.lstrip()[0]!r}, {why}: {cell.strip()!r}"
    ]
    assert [p.code for p in read_beacons(f'"{cell}",d0:6a:d2:02:42:eb\n', "b.csv").problems] == [
        "formula-cell"
    ]
    hallways = read_hallways(f'A,B,Length,Width\n"{cell}",B,1,1\n', "h.csv")
    assert hallways.hallways == {} and [p.code for p in hallways.problems] == ["formula-cell"]


@pytest.mark.parametrize("cell", ["-", "-3.5", "+2", "a=b", "Loeb-East", "e@mail"])
def test_numbers_a_lone_dash_and_signs_inside_a_name_are_not_formulas(cell: str) -> None:
    parsed = read_junctions(_one_junction().replace(",,0,0,", f",{cell},0,0,"), "m.csv")
    assert parsed.problems == [] and parsed.junctions["A"].name == cell


def test_a_non_utf8_byte_is_located_by_line() -> None:
    data = b"1,none,none,none,none,none,none,none,none\r\n2,none,none,none,none,none,none,none,none\r3,\xff\n"
    (problem, *_) = read_junctions(data, "m.csv").problems
    assert str(problem) == "m.csv:3: error: not UTF-8 text (byte 87)"


def test_a_duplicate_mac_does_not_break_the_rows_after_it() -> None:
    """The duplicate-MAC branch once reused the name of the id index, and the next row crashed."""
    text = "A,d0:6a:d2:02:42:eb\nB,d0:6a:d2:02:42:eb\nC,ee:16:86:9a:c2:a8\n"
    parsed = read_beacons(text, "b.csv")
    assert parsed.beacons == {"A": "d0:6a:d2:02:42:eb", "C": "ee:16:86:9a:c2:a8"}
    assert [p.code for p in parsed.problems] == ["duplicate-mac"]
