"""Read and write the lineage's map files exactly as the lineage wrote them.

Three files make a map:

* junction CSV: the nine lineage columns (``Junction ID``, then beacon and junction for North,
  East, South, West), ``none`` for an empty cell, header optional. This project may append the
  columns ``Name, X, Y, Bearing, Station, Dock``; a file that has them needs the header.
* beacon list: ``id,MAC`` with no header (the 2023–24 files write ``MAC,name``; both orders are
  read and written back as found). MACs are compared case-insensitively and stored lower-case.
* hallways CSV (this project's): ``A,B,Length,Width`` in metres, blank where unknown.

Each reader returns what it could read plus every problem found, located by line, and the file's
:class:`Dialect` (BOM, line ending, header, final newline, empty-cell token) so that the writer
gives back the same bytes for an unchanged map.
"""

from __future__ import annotations

import csv
import io
import math
import re
import unicodedata
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, replace

from mapping.cells import NUMBER_PATTERN
from mapping.errors import Problem, Severity
from mapping.model import SIDES, Exit, Hallway, Junction, hallway_key

BOM = "\ufeff"
LINEAGE_COLUMNS: tuple[str, ...] = (
    "Junction ID",
    *(f"{side.word} {what} ID" for side in SIDES for what in ("Beacon", "Junction")),
)
EXTRA_COLUMNS: tuple[str, ...] = ("Name", "X", "Y", "Bearing", "Station", "Dock")
HALLWAY_COLUMNS: tuple[str, ...] = ("A", "B", "Length", "Width")
NONE_TOKEN = "none"
MAC_PATTERN = re.compile(r"^[0-9a-f]{2}(:[0-9a-f]{2}){5}$")
TRUE_WORDS = frozenset({"yes", "y", "true", "1"})
FALSE_WORDS = frozenset({"no", "n", "false", "0", ""})
#: Largest distance from the origin, and largest length or width, in metres: 10,000 km, room for
#: UTM coordinates. Past it a value is a typo, and differences of such values overflow.
MAX_METRES = 1e7
#: Largest bearing magnitude, degrees: past a turn either way a bearing is a typo (and past about
#: 1e16 adding a side's 90° to it changes nothing, so every side would point the same way).
MAX_BEARING_DEG = 360.0


@dataclass(frozen=True, slots=True)
class Dialect:
    bom: bool = False
    newline: str = "\n"
    final_newline: bool = True
    header: bool = True
    empty: str = NONE_TOKEN
    mac_first: bool = False  # beacon lists only: ``MAC,id`` rather than ``id,MAC``


@dataclass(slots=True)
class Rows:
    """A decoded file split into CSV rows with their physical line numbers."""

    file: str
    dialect: Dialect
    rows: list[tuple[int, list[str]]]
    problems: list[Problem] = field(default_factory=list)


def _problem(file: str, line: int | None, code: str, message: str, *subject: str) -> Problem:
    return Problem(Severity.ERROR, file, line, code, message, subject)


def decode(data: bytes | str, file: str, header_test: Iterable[str] = ()) -> Rows:
    """Decode a file and split it into rows, noting the dialect for writing back."""
    problems: list[Problem] = []
    if isinstance(data, bytes):
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            line = _line_of(data, exc.start)
            problems.append(_problem(file, line, "encoding", f"not UTF-8 text (byte {exc.start})"))
            text = data.decode("utf-8", errors="replace")
    else:
        text = data
    bom = text.startswith(BOM)
    if bom:
        text = text[1:]
    newline = "\r\n" if "\r\n" in text else "\n"
    rows: list[tuple[int, list[str]]] = []
    reader = csv.reader(io.StringIO(text, newline=""))
    start = 1
    try:
        for cells in reader:
            line = start
            start = reader.line_num + 1
            stripped = [c.strip() for c in cells]
            if any(stripped):
                rows.append((line, stripped))
    except csv.Error as exc:
        problems.append(_problem(file, reader.line_num, "csv", f"unreadable CSV: {exc}"))
    first = rows[0][1][0].casefold() if rows and rows[0][1] else ""
    header = first in {h.casefold() for h in header_test}
    dialect = Dialect(bom=bom, newline=newline, final_newline=text.endswith(("\n", "\r")), header=header)
    return Rows(file, dialect, rows, problems)


def _line_of(data: bytes, offset: int) -> int:
    """The physical line holding byte ``offset``, counting lines as the CSV reader does (a line
    ends at CR LF, CR or LF)."""
    head = data[:offset]
    return head.count(b"\n") + head.count(b"\r") - head.count(b"\r\n") + 1


def encode(rows: Iterable[Iterable[str]], dialect: Dialect) -> bytes:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator=dialect.newline)
    writer.writerows(rows)
    text = buffer.getvalue()
    if not dialect.final_newline and text.endswith(dialect.newline):
        text = text[: -len(dialect.newline)]
    return ((BOM if dialect.bom else "") + text).encode("utf-8")


def format_number(value: float) -> str:
    return str(int(value)) if value.is_integer() and abs(value) < 1e15 else repr(value)


def parse_number(
    text: str, file: str, line: int, what: str, problems: list[Problem], *, limit: float = MAX_METRES
) -> float | None:
    """A number cell: None when blank; None and a problem when it is not a plain decimal number
    (:data:`NUMBER_PATTERN`), not finite, or larger in magnitude than ``limit``."""
    if text == "":
        return None
    value = float(text) if NUMBER_PATTERN.fullmatch(text) else math.nan
    if not math.isfinite(value):
        problems.append(_problem(file, line, "bad-number", f"bad number {text!r} for {what}", what))
        return None
    if abs(value) > limit:
        problems.append(
            _problem(
                file,
                line,
                "bad-number",
                f"{what} {text} is out of range: it must lie between -{format_number(limit)} "
                f"and {format_number(limit)}",
                what,
            )
        )
        return None
    return value


def normalise_mac(text: str) -> str | None:
    """Lower-case ``aa:bb:…`` form of a MAC address, or None when it is not one."""
    mac = text.strip().lower().replace("-", ":")
    return mac if MAC_PATTERN.fullmatch(mac) else None


def id_key(text: str) -> str:
    """What two ids must differ in to be told apart by a person: not case, not spacing, not
    Unicode compatibility forms (``Ａ`` is ``A``). Junction lookups by name fold case too."""
    return " ".join(unicodedata.normalize("NFKC", text).split()).casefold()


#: What a spreadsheet takes a cell to be a formula by, when it begins with one (OWASP's "CSV
#: injection"; tab and carriage return are control characters, refused anyway).
FORMULA_STARTS = ("=", "+", "-", "@")


def _unsafe_cell(file: str, line: int, cells: list[str]) -> Problem | None:
    """A cell holding a control character would reach a terminal raw (show, validate, route); a
    cell that a spreadsheet would run as a formula would run when someone opens the map's file in
    one (the files are meant to be edited by hand). A number (``-3.5``) and a lone ``-`` are not
    formulas."""
    unprintable = next((c for c in cells if not c.isprintable()), None)
    if unprintable is not None:
        return _problem(
            file, line, "control-character", f"a cell holds a control character: {unprintable!r}", str(line)
        )
    formula = next((c for c in cells if formula_cell(c)), None)
    if formula is not None:
        return _problem(
            file,
            line,
            "formula-cell",
            f"a cell begins with {formula[0]!r}, so a spreadsheet would run it as a formula: {formula!r}",
            str(line),
        )
    return None


def formula_cell(cell: str) -> bool:
    """Whether a spreadsheet would take ``cell`` for a formula (:data:`FORMULA_STARTS`)."""
    text = cell.lstrip()
    return text.startswith(FORMULA_STARTS) and text != "-" and not NUMBER_PATTERN.fullmatch(text)


def _id_problem(
    file: str, line: int, kind: str, ident: str, seen: dict[str, tuple[str, int]], *, first_on: str
) -> Problem | None:
    """An id that no side could name (the empty-cell token), or that repeats an earlier one."""
    if ident.casefold() == NONE_TOKEN:
        return _problem(
            file,
            line,
            "reserved-id",
            f"{kind} id {ident!r} reads as an empty cell, so no side could name it",
            ident,
        )
    earlier = seen.get(id_key(ident))
    if earlier is None:
        return None
    other, other_line = earlier
    if other == ident:
        return _problem(
            file,
            line,
            f"duplicate-{kind}",
            f"duplicate {kind} id {ident!r} ({first_on} {other_line})",
            ident,
        )
    return _problem(
        file,
        line,
        f"duplicate-{kind}",
        f"{kind} id {ident!r} differs from {other!r} (line {other_line}) only in case or spacing",
        ident,
    )


# --------------------------------------------------------------------------- junctions


@dataclass(slots=True)
class JunctionFile:
    junctions: dict[str, Junction]
    dialect: Dialect
    extended: bool
    problems: list[Problem]


def _cell(text: str) -> str | None:
    return None if text == "" or text.casefold() == NONE_TOKEN else text


def read_junctions(data: bytes | str, file: str) -> JunctionFile:
    decoded = decode(data, file, header_test=(LINEAGE_COLUMNS[0],))
    problems = decoded.problems
    rows = decoded.rows
    if not rows and not problems:
        # Not even a header: a truncated or never-written file, not a map (`new` writes a header).
        problems.append(_problem(file, None, "empty-file", "empty file: no header and no junctions"))
    columns: list[str] = list(LINEAGE_COLUMNS)
    if decoded.dialect.header:
        _, header = rows.pop(0)
        columns = _junction_columns(header, file, problems)
    extras = columns[len(LINEAGE_COLUMNS) :]
    blank_cells = none_cells = 0
    junctions: dict[str, Junction] = {}
    seen: dict[str, tuple[str, int]] = {}  # id_key → (id, line)
    for line, cells in rows:
        if len(cells) != len(columns):
            hint = " (extra columns need a header naming them)" if not decoded.dialect.header else ""
            problems.append(
                _problem(
                    file,
                    line,
                    "columns",
                    f"expected {len(columns)} columns, found {len(cells)}{hint}",
                    str(line),
                )
            )
            continue
        junction_id = cells[0]
        if not junction_id:
            problems.append(_problem(file, line, "empty-id", "empty junction id", str(line)))
            continue
        bad = _unsafe_cell(file, line, cells) or _id_problem(
            file, line, "junction", junction_id, seen, first_on="first defined on line"
        )
        if bad is not None:
            problems.append(bad)
            continue
        lineage = cells[1 : len(LINEAGE_COLUMNS)]
        blank_cells += sum(1 for c in lineage if c == "")
        none_cells += sum(1 for c in lineage if c.casefold() == NONE_TOKEN)
        e = [Exit(_cell(lineage[2 * i]), _cell(lineage[2 * i + 1])) for i in range(4)]
        values = dict(zip(extras, cells[len(LINEAGE_COLUMNS) :], strict=True))
        seen[id_key(junction_id)] = (junction_id, line)
        junctions[junction_id] = _junction_extras(
            Junction(junction_id, exits=(e[0], e[1], e[2], e[3]), line=line), values, file, line, problems
        )
    empty = "" if blank_cells > none_cells else NONE_TOKEN
    dialect = Dialect(
        bom=decoded.dialect.bom,
        newline=decoded.dialect.newline,
        final_newline=decoded.dialect.final_newline or not rows,
        header=decoded.dialect.header,
        empty=empty,
    )
    return JunctionFile(junctions, dialect, bool(extras), problems)


def _junction_columns(header: list[str], file: str, problems: list[Problem]) -> list[str]:
    known = {c.casefold(): c for c in (*LINEAGE_COLUMNS, *EXTRA_COLUMNS)}
    columns = [known.get(h.casefold(), h) for h in header]
    if [c.casefold() for c in columns[: len(LINEAGE_COLUMNS)]] != [c.casefold() for c in LINEAGE_COLUMNS]:
        problems.append(
            _problem(
                file,
                1,
                "header",
                f"header must start with the nine lineage columns: {', '.join(LINEAGE_COLUMNS)}",
            )
        )
        return list(LINEAGE_COLUMNS) + [c for c in columns[len(LINEAGE_COLUMNS) :] if c in EXTRA_COLUMNS]
    for name in columns[len(LINEAGE_COLUMNS) :]:
        if name not in EXTRA_COLUMNS:
            problems.append(
                _problem(
                    file,
                    1,
                    "header",
                    f"unknown column {name!r}; extra columns are {', '.join(EXTRA_COLUMNS)}",
                )
            )
    if len(set(columns)) != len(columns):
        problems.append(_problem(file, 1, "header", "a column is named twice in the header"))
    return columns


def _junction_extras(
    junction: Junction, values: dict[str, str], file: str, line: int, problems: list[Problem]
) -> Junction:
    x_text, y_text = values.get("X", ""), values.get("Y", "")
    if (x_text == "") != (y_text == ""):
        problems.append(
            _problem(file, line, "position", f"junction {junction.id!r} has only one of X and Y", junction.id)
        )
    x = parse_number(x_text, file, line, "X", problems)
    y = parse_number(y_text, file, line, "Y", problems)
    bearing = parse_number(values.get("Bearing", ""), file, line, "Bearing", problems, limit=MAX_BEARING_DEG)
    flags = {}
    for name in ("Station", "Dock"):
        word = values.get(name, "").casefold()
        if word in TRUE_WORDS:
            flags[name] = True
        elif word in FALSE_WORDS:
            flags[name] = False
        else:
            problems.append(
                _problem(
                    file, line, "bad-flag", f"bad {name} value {values[name]!r}: use yes or no", junction.id
                )
            )
            flags[name] = False
    return replace(
        junction,
        name=values.get("Name") or None,
        position=(x, y) if x is not None and y is not None else None,
        bearing_deg=bearing if bearing is not None else 0.0,
        station=flags["Station"],
        dock=flags["Dock"],
    )


def has_extras(junction: Junction) -> bool:
    return bool(
        junction.name or junction.position or junction.bearing_deg or junction.station or junction.dock
    )


def write_junctions(junctions: Iterable[Junction], dialect: Dialect, extended: bool) -> bytes:
    """Serialise junctions; extra columns (and so a header) appear when any junction needs them."""
    junctions = list(junctions)
    extended = extended or any(has_extras(j) for j in junctions)
    header = dialect.header or extended
    rows: list[list[str]] = []
    if header:
        rows.append(list(LINEAGE_COLUMNS) + (list(EXTRA_COLUMNS) if extended else []))
    empty = dialect.empty
    for j in junctions:
        row = [j.id]
        for exit_ in j.exits:
            row += [exit_.beacon or empty, exit_.neighbour or empty]
        if extended:
            x, y = (format_number(v) for v in j.position) if j.position else ("", "")
            row += [
                j.name or "",
                x,
                y,
                format_number(j.bearing_deg) if j.bearing_deg else "",
                "yes" if j.station else "no",
                "yes" if j.dock else "no",
            ]
        rows.append(row)
    return encode(rows, Dialect(dialect.bom, dialect.newline, dialect.final_newline, header, empty))


# --------------------------------------------------------------------------- beacons


@dataclass(slots=True)
class BeaconFile:
    beacons: dict[str, str]
    dialect: Dialect
    problems: list[Problem]
    lines: dict[str, int] = field(default_factory=dict)  # beacon id → its line, for messages


def read_beacons(data: bytes | str, file: str) -> BeaconFile:
    decoded = decode(data, file)
    problems = decoded.problems
    rows = decoded.rows
    mac_first = False
    header = False
    if rows:
        cells = rows[0][1]
        if len(cells) == 2 and normalise_mac(cells[0]) and not normalise_mac(cells[1]):
            mac_first = True
        elif len(cells) == 2 and not normalise_mac(cells[0]) and not normalise_mac(cells[1]):
            header = any(c.casefold() in ("mac", "mac address") for c in cells)
            mac_first = cells[0].casefold().startswith("mac")
        if header:
            rows = rows[1:]
    beacons: dict[str, str] = {}
    id_line: dict[str, int] = {}
    seen: dict[str, tuple[str, int]] = {}  # id_key → (id, line)
    mac_line: dict[str, tuple[int, str]] = {}
    for line, cells in rows:
        if len(cells) != 2:
            problems.append(
                _problem(file, line, "columns", f"expected 2 columns (id,MAC), found {len(cells)}")
            )
            continue
        beacon_id, raw_mac = (cells[1], cells[0]) if mac_first else (cells[0], cells[1])
        mac = normalise_mac(raw_mac)
        if not beacon_id:
            problems.append(_problem(file, line, "empty-id", "empty beacon id", str(line)))
            continue
        unsafe = _unsafe_cell(file, line, cells)
        if unsafe is not None:
            problems.append(unsafe)
            continue
        if mac is None:
            problems.append(
                _problem(
                    file, line, "bad-mac", f"malformed MAC {raw_mac!r} for beacon {beacon_id!r}", beacon_id
                )
            )
            continue
        bad = _id_problem(file, line, "beacon", beacon_id, seen, first_on="first on line")
        if bad is not None:
            problems.append(bad)
            continue
        if mac in mac_line:
            first, owner = mac_line[mac]
            problems.append(
                _problem(
                    file,
                    line,
                    "duplicate-mac",
                    f"MAC {mac} of beacon {beacon_id!r} is already beacon {owner!r}'s (line {first})",
                    mac,
                )
            )
            continue
        beacons[beacon_id] = mac
        id_line[beacon_id] = line
        seen[id_key(beacon_id)] = (beacon_id, line)
        mac_line[mac] = (line, beacon_id)
    dialect = Dialect(
        bom=decoded.dialect.bom,
        newline=decoded.dialect.newline,
        final_newline=decoded.dialect.final_newline or not rows,
        header=header,
        mac_first=mac_first,
    )
    return BeaconFile(beacons, dialect, problems, id_line)


def write_beacons(beacons: dict[str, str], dialect: Dialect) -> bytes:
    rows: list[list[str]] = []
    if dialect.header:
        rows.append(["MAC", "id"] if dialect.mac_first else ["id", "MAC"])
    for beacon_id, mac in beacons.items():
        rows.append([mac, beacon_id] if dialect.mac_first else [beacon_id, mac])
    return encode(rows, dialect)


# --------------------------------------------------------------------------- hallways


@dataclass(slots=True)
class HallwayFile:
    hallways: dict[frozenset[str], Hallway]
    dialect: Dialect
    problems: list[Problem]


def read_hallways(data: bytes | str, file: str) -> HallwayFile:
    decoded = decode(data, file, header_test=(HALLWAY_COLUMNS[0],))
    problems = decoded.problems
    rows = decoded.rows
    if rows and decoded.dialect.header:
        line, header = rows.pop(0)
        if [h.casefold() for h in header] != [h.casefold() for h in HALLWAY_COLUMNS]:
            problems.append(_problem(file, line, "header", f"header must be {','.join(HALLWAY_COLUMNS)}"))
    elif rows:
        problems.append(_problem(file, rows[0][0], "header", f"header must be {','.join(HALLWAY_COLUMNS)}"))
    hallways: dict[frozenset[str], Hallway] = {}
    for line, cells in rows:
        if len(cells) != len(HALLWAY_COLUMNS):
            problems.append(
                _problem(
                    file, line, "columns", f"expected {len(HALLWAY_COLUMNS)} columns, found {len(cells)}"
                )
            )
            continue
        unsafe = _unsafe_cell(file, line, cells)
        if unsafe is not None:
            problems.append(unsafe)
            continue
        a, b = cells[0], cells[1]
        length = parse_number(cells[2], file, line, "Length", problems)
        width = parse_number(cells[3], file, line, "Width", problems)
        for what, value in (("length", length), ("width", width)):
            if value is not None and value <= 0:
                problems.append(
                    _problem(
                        file, line, "bad-number", f"hallway {a}–{b} {what} must be positive, not {value:g}"
                    )
                )
        key = hallway_key(a, b)
        if key in hallways:
            problems.append(
                _problem(
                    file,
                    line,
                    "duplicate-hallway",
                    f"hallway {a}–{b} is listed twice (first on line {hallways[key].line})",
                    *sorted(key),
                )
            )
            continue
        hallways[key] = Hallway(a, b, length, width, line=line)
    return HallwayFile(hallways, decoded.dialect, problems)


def write_hallways(hallways: Iterable[Hallway], dialect: Dialect) -> bytes:
    def cell(value: float | None) -> str:
        return "" if value is None else format_number(value)

    rows: Iterator[list[str]] = (
        [h.a, h.b, cell(h.length_m), cell(h.width_m)]
        for h in hallways
        if h.length_m is not None or h.width_m is not None
    )
    return encode([list(HALLWAY_COLUMNS), *rows], Dialect(dialect.bom, dialect.newline, True, True))
