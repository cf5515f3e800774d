"""Fuzzing the map files: decode and the three readers, their number and MAC cells, a whole map
directory loaded and validated, and the writers' round trip.

The property throughout: a file gives a valid parse or problems, each one printable line that
names the file and a line of it; a map directory gives a map with problems, or a ``UserError``
of such lines; never another exception. A parse with no problems is valid: its values are in
range and it writes back and reads back equal; a valid map is drawn and listed as ``show`` does.

Three properties, each feeding several parsers: Hypothesis costs a millisecond or more an example
on this project's machines, and several times that for a strategy of many draws, so each draws
one or two byte strings and decodes its input from them (token soups, a seeded valid map with
hostile edits, a seeded map to write), which Hypothesis still mutates and shrinks as bytes.
"""

from __future__ import annotations

import csv
import io
import itertools
import math
import random
import re
import struct
import unicodedata
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mapping import store
from mapping.errors import MapError, Problem, UserError
from mapping.formats import (
    LINEAGE_COLUMNS,
    MAC_PATTERN,
    MAX_BEARING_DEG,
    MAX_METRES,
    NONE_TOKEN,
    Dialect,
    decode,
    format_number,
    formula_cell,
    id_key,
    normalise_mac,
    parse_number,
    read_beacons,
    read_hallways,
    read_junctions,
    write_beacons,
    write_hallways,
    write_junctions,
)
from mapping.model import SIDES, Exit, Hallway, Junction
from mapping.terminal import describe, draw
from tests.fuzz.conftest import FUZZ

FILES = (store.JUNCTIONS_FILE, store.BEACONS_FILE, store.HALLWAYS_FILE)
EXTRA_HEADER = ",Name,X,Y,Bearing,Station,Dock"
JUNCTION_HEADER = ",".join(LINEAGE_COLUMNS)
HALLWAY_HEADER = "A,B,Length,Width"
#: Problems about a whole file, which have no line to name.
WHOLE_FILE = frozenset({"empty-file"})
_NEWLINES = re.compile(rb"\r\n|\r|\n")
#: The number cells the README means: plain decimals, ASCII digits, an optional exponent. This
#: and :func:`person_key` are the test's own statements, not the code's, so a change to the
#: code's version cannot quietly weaken the check.
PLAIN_DECIMAL = re.compile(r"[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?")


def person_key(ident: str) -> str:
    """Two ids a person reads as one: the same but for case, runs of spaces, or Unicode
    compatibility forms (fullwidth letters)."""
    return " ".join(unicodedata.normalize("NFKC", ident).split()).casefold()


# ------------------------------------------------------------------------- checks


def physical_lines(data: bytes) -> int:
    """Lines as the CSV reader counts them (CR LF, CR and LF each end one)."""
    return len(_NEWLINES.findall(data)) + 1


def check_problems(problems: Sequence[Problem], files: dict[str, bytes]) -> None:
    """Each problem is one printable line naming one of ``files`` and a line within it."""
    lines = {name: physical_lines(data) for name, data in files.items()} if problems else {}
    for problem in problems:
        text = str(problem)
        assert text.isprintable(), text  # no newline, no escape sequence reaches a terminal
        assert problem.file in files, (problem.file, text)
        if problem.line is None:
            assert problem.code in WHOLE_FILE, text
            assert text.startswith(f"{problem.file}: "), text
        else:
            assert 1 <= problem.line <= lines[problem.file], text
            assert text.startswith(f"{problem.file}:{problem.line}: "), text


def check_user_error(error: UserError, files: dict[str, bytes]) -> None:
    for line in error.lines:
        assert line.isprintable() and line, line
        assert any(line.startswith(name) for name in files), line


def check_id(ident: str) -> None:
    assert ident and ident == ident.strip() and ident.isprintable(), ident
    assert ident.casefold() != NONE_TOKEN


def check_cell(value: str | None) -> None:
    if value is not None:
        check_id(value)


def check_metres(value: float | None) -> None:
    assert value is None or (math.isfinite(value) and abs(value) <= MAX_METRES), value


def check_junctions(junctions: dict[str, Junction], data: bytes) -> None:
    """What a junction reader may give, problems or not: ids as a person reads them, distinct;
    cells that are not the empty token; numbers in range; each junction's line in the file."""
    for jid, junction in junctions.items():
        assert junction.id == jid
        check_id(jid)
        assert junction.line is not None and 1 <= junction.line <= physical_lines(data)
        for exit_ in junction.exits:
            check_cell(exit_.beacon)
            check_cell(exit_.neighbour)
        if junction.position is not None:
            for value in junction.position:
                check_metres(value)
        assert math.isfinite(junction.bearing_deg) and abs(junction.bearing_deg) <= MAX_BEARING_DEG
        assert junction.name is None or (
            junction.name.isprintable() and junction.name == junction.name.strip()
        )
    assert len({person_key(j) for j in junctions}) == len(junctions)  # none a person reads as another


def check_beacons(beacons: dict[str, str]) -> None:
    for beacon, mac in beacons.items():
        check_id(beacon)
        assert MAC_PATTERN.fullmatch(mac), mac
    assert len({person_key(b) for b in beacons}) == len(beacons)
    assert len(set(beacons.values())) == len(beacons)


def check_hallways(hallways: dict[frozenset[str], Hallway], problems: Sequence[Problem]) -> None:
    for key, hallway in hallways.items():
        assert key == frozenset((hallway.a, hallway.b))
        assert hallway.a.isprintable() and hallway.b.isprintable()
        for value in (hallway.length_m, hallway.width_m):
            check_metres(value)
            # A length the file gives as 0 or less is kept with its error, so an edit writes it
            # back as found; a file without problems has only positive ones.
            assert value is None or value > 0 or problems


def check_junction_parse(data: bytes, file: str) -> None:
    """Problems as :func:`check_problems` wants them; a file without any reads back equal."""
    parsed = read_junctions(data, file)
    check_problems(parsed.problems, {file: data})
    check_junctions(parsed.junctions, data)
    if not parsed.problems:
        again = read_junctions(
            write_junctions(parsed.junctions.values(), parsed.dialect, parsed.extended), file
        )
        assert again.problems == []
        assert list(again.junctions.values()) == list(parsed.junctions.values())


def check_beacon_parse(data: bytes, file: str) -> None:
    parsed = read_beacons(data, file)
    check_problems(parsed.problems, {file: data})
    check_beacons(parsed.beacons)
    assert set(parsed.lines) == set(parsed.beacons)
    if not parsed.problems:
        again = read_beacons(write_beacons(parsed.beacons, parsed.dialect), file)
        assert again.problems == [] and again.beacons == parsed.beacons


def check_hallway_parse(data: bytes, file: str) -> None:
    parsed = read_hallways(data, file)
    check_problems(parsed.problems, {file: data})
    check_hallways(parsed.hallways, parsed.problems)
    if not parsed.problems:
        again = read_hallways(write_hallways(parsed.hallways.values(), parsed.dialect), file)
        assert again.problems == []
        kept = {k: h for k, h in parsed.hallways.items() if h.length_m is not None or h.width_m is not None}
        assert again.hallways == kept


class MemorySource(store.MapSource):
    """A map directory whose files are held in memory: named ``DIR/FILE``, never resolved on disk."""

    def display(self, path: Path) -> str:
        return f"{self.name}/{path.name}"


def check_directory(contents: dict[str, bytes | None]) -> None:
    """Load a map directory's files (None: the file is absent) and check what loading says; a
    valid map is then used too.

    :func:`store.parse` is what :func:`store.load` runs on the files' bytes once it has read
    them; the files stay in memory because a file system round trip costs more than the rest
    of an example here."""
    directory = Path("fuzz-map")
    source = MemorySource(str(directory), *(directory / name for name in FILES))
    data = {directory / name: blob for name, blob in contents.items() if blob is not None}
    displayed = {source.display(path): blob for path, blob in data.items()}
    try:
        loaded = store.parse(source, data)
    except UserError as exc:
        check_user_error(exc, displayed)
        return
    check_problems(loaded.problems, displayed)
    check_junctions(loaded.map.junctions, contents[store.JUNCTIONS_FILE] or b"")
    check_beacons(loaded.map.beacons)
    check_hallways(loaded.map.hallways, loaded.problems)
    if loaded.errors:
        with pytest.raises(MapError):
            loaded.require_valid()
        return
    check_valid_map(loaded)


def check_valid_map(loaded: store.LoadedMap) -> None:
    """What a valid map must allow: ``show`` (its drawing and listing, printable, every line),
    and writing back unchanged (``store.serialise`` and a fresh parse, as every edit does)."""
    tmap = loaded.require_valid()
    for text in (draw(tmap), describe(tmap)):
        assert all(line.isprintable() for line in text.splitlines())
    again = store.parse(loaded.source, store.serialise(loaded))
    assert again.errors == []
    assert list(again.map.junctions.values()) == list(tmap.junctions.values())
    assert again.map.beacons == tmap.beacons
    kept = {k: h for k, h in tmap.hallways.items() if h.length_m is not None or h.width_m is not None}
    assert again.map.hallways == kept


# ---------------------------------------------------------------- hostile material

#: Cells a map file should survive: empties and the empty token, ids that differ only in case or
#: spacing, numbers Python reads but a map file does not mean (or that overflow), flags, MACs,
#: control and format characters, BOMs, quotes, delimiters, newlines, and one cell past the CSV
#: module's field limit.
HOSTILE_CELLS = (
    "",
    " ",
    "none",
    "NONE",
    " None ",
    "A",
    "a",
    " A ",
    "A  B",
    "A B",
    "Ａ",
    "é",
    "e\u0301",
    "Junction ID",
    "0",
    "-0",
    "+0",
    "-0.0",
    "1",
    "2",
    "-1",
    "1.5",
    ".5",
    "5.",
    "1e3",
    "1E-3",
    "1e400",
    "-1e400",
    "1e308",
    "-1e308",
    "1e7",
    "-1e7",
    "10000000.000001",
    "361",
    "-360",
    "5e-324",
    "1e-320",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "Infinity",
    "1_000",
    "١٢",
    "0x10",
    "1,5",
    "9" * 400,
    "yes",
    "no",
    "YES",
    "y",
    "maybe",
    "true",
    "d0:6a:d2:02:42:eb",
    "D0-6A-D2-02-42-EB",
    "d0:6a:d2:02:42:eb ",
    "d0:6a:d2:02:42",
    "mac",
    "MAC",
    "\ufeff",
    "\ufeffA",
    "\x00",
    "\x1b[31m",
    "\x7f",
    "\u202e",
    "\u200b",
    "\u2028",
    '"',
    'a"b',
    '""',
    "a;b",
    "a\tb",
    "a\nb",
    "a\rb",
    "a\r\nb",
    "🙂",
    "<past the field limit>",
)
#: Stands in for a cell longer than the CSV module's field limit (131072), so that a failing
#: example's report stays short.
HUGE_CELL = "x" * 140_000


def _expand(cell: str) -> str:
    return HUGE_CELL if cell == "<past the field limit>" else cell


hostile_cells = st.sampled_from(HOSTILE_CELLS).map(_expand)

#: Ids a valid map may use: ordinary, and ones that need quoting or are not ASCII.
ID_POOL = (
    "A",
    "B",
    "C",
    "1",
    "2",
    "27",
    "Loeb",
    "Azrieli/Tory",
    "Mackenzie Minto",
    "a,b",
    'q"t',
    "x;y",
    "Ünï",
    "東",
    "🙂",
    "no",
)

#: Pieces that byte soups are made of, so random bytes often look like a CSV file.
TOKENS = (
    ",",
    "\n",
    "\r\n",
    "\r",
    '"',
    ";",
    "\t",
    " ",
    "none",
    "A",
    "B",
    "1",
    "-2.5",
    "yes",
    "1e400",
    "\ufeff",
    JUNCTION_HEADER,
    EXTRA_HEADER,
    HALLWAY_HEADER,
    "d0:6a:d2:02:42:eb",
    "\x00",
    "é",
)


def token_soup(data: bytes) -> bytes:
    """Each byte picks a token (a byte past the tokens' count stands for itself): a CSV-like file."""
    return b"".join(TOKENS[byte].encode() if byte < len(TOKENS) else bytes([byte]) for byte in data)


def arbitrary_file(data: bytes) -> bytes:
    """The bytes as they are, or (when the first byte is odd) as a token soup."""
    return token_soup(data[1:]) if data and data[0] % 2 else data


_NUMBER_ALPHABET = "0123456789+-.eE_ inf"
_MAC_ALPHABET = "0123456789abcdefABCDEF:-"
_MAC_SEPARATORS = (":", "-", "", " ", ":-")
_MAC_PADDING = ("", " ", "\n", "\t", "\x00", "\u00a0")


def _soup(alphabet: str, data: bytes) -> str:
    return "".join(alphabet[b % len(alphabet)] for b in data)


def number_text(cell: bytes) -> str:
    """A number-like cell: a hostile cell, any double's repr (nan, inf, subnormals) or what
    format_number writes for it, a soup of number characters, or any text."""
    mode, rest = (cell[0] % 5, cell[1:]) if cell else (0, b"")
    value = struct.unpack("<d", rest[:8].ljust(8, b"\0"))[0]
    if mode == 0:
        return _expand(HOSTILE_CELLS[rest[0] % len(HOSTILE_CELLS)]) if rest else ""
    if mode == 1:
        return repr(value)
    if mode == 2:
        return format_number(value) if math.isfinite(value) else repr(value)
    if mode == 3:
        return _soup(_NUMBER_ALPHABET, rest)
    return rest.decode("utf-8", errors="replace")


def mac_text(cell: bytes) -> str:
    """A MAC-like cell: a hostile cell, five to seven octets with a separator, case and padding,
    or a soup of hex digits and separators."""
    mode, rest = (cell[0] // 5 % 3, cell[1:]) if cell else (0, b"")
    if mode == 0:
        return _expand(HOSTILE_CELLS[rest[-1] % len(HOSTILE_CELLS)]) if rest else ""
    if mode == 1:
        style = rest[0] if rest else 0
        octets = rest[1 : 6 + style % 3]
        digits = (f"{b:02X}" if style // 3 % 2 else f"{b:02x}" for b in octets)
        pad = _MAC_PADDING[style // 6 % 6]
        return pad + _MAC_SEPARATORS[style // 36 % 5].join(digits) + pad
    return _soup(_MAC_ALPHABET, rest)


# --------------------------------------------------------------------- arbitrary input

_VALID_FILES: dict[str, bytes] = {
    store.JUNCTIONS_FILE: (
        f"{JUNCTION_HEADER}{EXTRA_HEADER}\n"
        "A,none,B,none,none,none,none,none,none,,0,0,,yes,no\n"
        "B,none,none,none,none,A,A,none,none,,0,10,,no,no\n"
    ).encode(),
    store.BEACONS_FILE: b"A,d0:6a:d2:02:42:eb\n",
    store.HALLWAYS_FILE: b"A,B,Length,Width\nA,B,10,2\n",
}


# One byte string: Hypothesis costs a millisecond and more an example for a strategy of many
# draws and a fraction of that for one wide draw, so structure is decoded from bytes here.
@FUZZ
@given(raw=st.binary(max_size=132))
def test_arbitrary_input_gives_problems_or_a_valid_parse(raw: bytes) -> None:
    """Arbitrary bytes through decode and each reader alone, then as one file of a map directory
    whose other files are valid; arbitrary number and MAC cells (made from the last 12 bytes)
    through their parsers.

    parse_number gives a finite number in range, or None and one problem naming the file and
    line, and what format_number writes for it reads back exactly; normalise_mac gives the
    canonical form or None, and is idempotent."""
    data, cell = arbitrary_file(raw), raw[-12:]
    decoded = decode(data, "f.csv")
    check_problems(decoded.problems, {"f.csv": data})
    assert all(cells and all(c == c.strip() for c in cells) for _, cells in decoded.rows)
    assert [line for line, _ in decoded.rows] == sorted({line for line, _ in decoded.rows})
    check_junction_parse(data, "j.csv")
    check_beacon_parse(data, "b.csv")
    check_hallway_parse(data, "h.csv")
    target = FILES[(cell[0] if cell else 0) // 15 % 3]
    check_directory({**_VALID_FILES, target: data})

    number = number_text(cell)
    limit = MAX_BEARING_DEG if len(cell) % 2 else MAX_METRES
    problems: list[Problem] = []
    value = parse_number(number, "n.csv", 3, "X", problems, limit=limit)
    if value is None:
        assert len(problems) == (0 if number == "" else 1)
    else:
        assert problems == []
        assert math.isfinite(value) and abs(value) <= limit
        assert PLAIN_DECIMAL.fullmatch(number), number
        assert value == float(number)
        assert parse_number(format_number(value), "n.csv", 3, "X", problems, limit=limit) == value
        assert problems == []
    check_problems(problems, {"n.csv": b"\n\n"})

    canonical = normalise_mac(mac_text(cell))
    if canonical is not None:
        assert MAC_PATTERN.fullmatch(canonical)
        assert normalise_mac(canonical) == canonical
        assert normalise_mac(canonical.upper().replace(":", "-")) == canonical


# ------------------------------------------------------------------ near-valid maps

_STEPS = ((0, 1), (1, 0), (0, -1), (-1, 0))  # N E S W as (dx, dy) with bearing 0


def _mac(index: int) -> str:
    return ":".join(f"{b:02x}" for b in (0xD0, 0x6A, *index.to_bytes(4, "big")))


def base_map(seed: int) -> tuple[list[list[str]], list[list[str]], list[list[str]], bool]:
    """A valid map as rows of cells: junctions on a self-avoiding walk, sides matching positions,
    every junction with a beacon, hallways as long as the walk's steps (``seed`` picks it all)."""
    rng = random.Random(seed)
    ids = rng.sample(ID_POOL, rng.randint(1, 5))
    extended = rng.random() < 0.75
    spacing = rng.choice([1.0, 2.5, 10.0, 40.0, 1e6])
    cells: dict[tuple[int, int], str] = {(0, 0): ids[0]}
    where = {ids[0]: (0, 0)}
    exits: dict[str, list[list[str]]] = {j: [["none", "none"] for _ in SIDES] for j in ids}
    hallways: list[list[str]] = []
    for previous, here in itertools.pairwise(ids):
        x, y = where[previous]
        free = [s for s, (dx, dy) in enumerate(_STEPS) if (x + dx, y + dy) not in cells]
        if not free:
            break
        side = rng.choice(free)
        dx, dy = _STEPS[side]
        where[here] = (x + dx, y + dy)
        cells[where[here]] = here
        exits[previous][side] = [f"b{here}", here]
        exits[here][(side + 2) % 4] = [f"b{previous}", previous]
        length = format_number(spacing * rng.choice([1.0, 1.5]))
        hallways.append([previous, here, length, rng.choice(["", "2", "3.5"])])
    placed = [j for j in ids if j in where]
    junction_rows = [] if not extended and rng.random() < 0.3 else [list(LINEAGE_COLUMNS)]
    if extended:
        junction_rows[0] += ["Name", "X", "Y", "Bearing", "Station", "Dock"]
    for index, jid in enumerate(placed):
        row = [jid, *(cell for pair in exits[jid] for cell in pair)]
        if extended:
            x, y = where[jid]
            free_side = any(pair[1] == "none" for pair in exits[jid])
            row += [
                rng.choice(["", f"Hall {index}", "Mail, room"]),
                format_number(x * spacing),
                format_number(y * spacing),
                rng.choice(["", "0", "360", "-360"]),
                rng.choice(["yes", "no", ""]),
                "yes" if free_side and rng.random() < 0.3 else "no",
            ]
        junction_rows.append(row)
    beacon_rows = [[f"b{jid}", _mac(i)] for i, jid in enumerate(placed)]
    if rng.random() < 0.3:
        beacon_rows = [[mac, beacon] for beacon, mac in beacon_rows]
    return junction_rows, beacon_rows, [["A", "B", "Length", "Width"], *hallways], extended


def _encode(rows: list[list[str]], style: int, rng: random.Random) -> bytes:
    """Rows as a file, in one of many dialects: delimiter, quoting, newlines, BOM, final newline."""
    delimiter = ",;\t"[style % 3] if style % 5 == 0 else ","
    newline = ("\n", "\r\n", "\r", "mixed")[style // 5 % 4]
    lines = []
    for row in rows:
        if style // 20 % 3 == 2:
            lines.append(delimiter.join(row))  # no quoting at all: hostile cells break the row
        else:
            buffer = io.StringIO()
            quoting = csv.QUOTE_ALL if style // 20 % 3 == 1 else csv.QUOTE_MINIMAL
            csv.writer(buffer, delimiter=delimiter, quoting=quoting, lineterminator="").writerow(row)
            lines.append(buffer.getvalue())
    ends = [rng.choice(("\n", "\r\n", "\r")) if newline == "mixed" else newline for _ in lines]
    text = "".join(line + end for line, end in zip(lines, ends, strict=True))
    if style // 60 % 2 and text:
        text = text[: -len(ends[-1])]  # no final newline
    if style // 120 % 4 == 1:
        text = "\ufeff" + text
    return text.encode("utf-8", errors="surrogatepass")


_MUTATIONS = ("cell", "cell", "cell", "case", "duplicate", "twin", "drop", "swap", "extra", "short")
#: How a "twin" row's first cell differs from the original's: only in what a person overlooks.
_TWINS = (
    str.swapcase,
    str.upper,
    str.lower,
    lambda s: s.replace(" ", "  ") if " " in s else f"{s[:1]} {s[1:]}",
    lambda s: "".join(chr(ord(c) + 0xFEE0) if "!" <= c <= "~" else c for c in s),  # fullwidth
)


def _mutate(
    files: list[list[list[str]]], kind: str, where: tuple[int, int, int], value: str, rng: random.Random
) -> None:
    rows = files[where[0] % len(files)]
    if not rows:
        return
    r = where[1] % len(rows)
    row = rows[r]
    c = where[2] % max(len(row), 1)
    if kind == "cell" and row:
        row[c] = value
    elif kind == "case" and row:
        row[c] = rng.choice((str.upper, str.lower, str.swapcase, lambda s: f" {s}  "))(row[c])
    elif kind == "duplicate":
        rows.insert(r, list(row))
    elif kind == "twin" and row:
        rows.insert(r + 1, [rng.choice(_TWINS)(row[0]), *row[1:]])
    elif kind == "drop":
        del rows[r]
    elif kind == "swap":
        rows[r], rows[-1] = rows[-1], rows[r]
    elif kind == "extra":
        row.append(value)
    elif kind == "short" and row:
        row.pop()


def near_valid_map(seed: int, edits: bytes, styles: int) -> dict[str, bytes | None]:
    """A valid map's files (:func:`base_map`) with hostile edits: each five bytes of ``edits``
    replace a cell (by a hostile cell or another id), change its case or spacing, or duplicate
    a row (as it is, or with its id changed only in case, spacing or width), drop, move,
    lengthen or shorten one; each file is then written in its own dialect
    (``styles``), and the beacon or hallway file may be left out. No edits leave a valid map."""
    junctions, beacons, hallways, extended = base_map(seed)
    ids = [row[0] for row in junctions[1:]] or ["A"]
    files = [junctions, beacons, hallways]
    rng = random.Random(seed)
    for start in range(0, len(edits) - 4, 5):
        kind, file, row, col, value = edits[start : start + 5]
        cell = _expand(HOSTILE_CELLS[value % len(HOSTILE_CELLS)]) if value < 200 else ids[value % len(ids)]
        _mutate(files, _MUTATIONS[kind % len(_MUTATIONS)], (file, row, col), cell, rng)
    contents: dict[str, bytes | None] = {}
    for name, rows in zip(FILES, files, strict=True):
        contents[name] = _encode(rows, styles % 480, rng)
        styles //= 480
    present = styles % 4
    if present == 1:
        contents[store.BEACONS_FILE] = None
    if present == 2 or not extended:
        contents[store.HALLWAYS_FILE] = None
    return contents


def near_valid_from(data: bytes) -> dict[str, bytes | None]:
    """:func:`near_valid_map` from one byte string: 4 bytes of seed, 5 of styles, then a byte
    that leaves the map unedited one time in eight (Hypothesis favours short strings, which
    would leave most maps unedited), then the edits."""
    edits = data[10:] if data[9] >= 32 else b""
    return near_valid_map(int.from_bytes(data[:4], "big"), edits, int.from_bytes(data[4:9], "big"))


@FUZZ
@given(data=st.binary(min_size=15, max_size=35))
def test_near_valid_map_directory(data: bytes) -> None:
    """The directory loaded and validated (each file through its reader, then the map): problems
    of one line naming the file and line, or a valid map that draws, lists and writes back
    equal."""
    check_directory(near_valid_from(data))


# ------------------------------------------------------------------------ round trip

#: What valid ids and names are made of: letters, digits, inner spaces, CSV's quote and
#: delimiters, other punctuation and symbols, non-ASCII letters, combining marks, emoji.
ID_ALPHABET = "AZaz09 ,;\"'/-_.:()&#|Üß東é\u0301🙂"
#: Numbers at the edges: zero both ways, the smallest subnormal, the range's ends and the
#: largest double below them, fractions that need every digit.
EDGE_METRES = (0.0, -0.0, 5e-324, -5e-324, 0.1, 1 / 3, MAX_METRES, -MAX_METRES, 9999999.999999998, 2.5e-7)
EDGE_BEARINGS = (0.0, -0.0, 90.0, -360.0, MAX_BEARING_DEG, 359.99999999999994, 1e-300)


def _valid_ids(rng: random.Random, count: int) -> tuple[tuple[str, str], ...]:
    """Ids the readers must take as they are, with their keys: printable, not blank, not the
    empty token, not a MAC (a beacon list tells its columns apart by which holds MACs), not the
    header's first cell, not what a spreadsheet would run as a formula."""
    found: dict[str, str] = {}
    while len(found) < count:
        text = (
            rng.choice(ID_POOL)
            if rng.random() < 0.05
            else "".join(rng.choices(ID_ALPHABET, k=rng.randint(1, 8))).strip()
        )
        ok = text and id_key(text) not in (NONE_TOKEN, "junction id") and normalise_mac(text) is None
        if ok and not formula_cell(text):
            found[text] = id_key(text)
    return tuple(found.items())


#: Drawn once, so an example picks ids rather than making and checking them.
VALID_IDS = _valid_ids(random.Random(0), 3000)


def random_id(rng: random.Random) -> str:
    return rng.choice(VALID_IDS)[0]


def random_ids(rng: random.Random, most: int) -> list[str]:
    """Up to ``most`` ids, no two a person would read as one."""
    chosen: dict[str, str] = {}
    for text, key in rng.choices(VALID_IDS, k=rng.randint(0, most)):
        chosen.setdefault(key, text)
    return list(chosen.values())


def random_number(rng: random.Random, edges: Sequence[float], limit: float) -> float:
    return rng.choice(edges) if rng.random() < 0.3 else rng.uniform(-limit, limit) * rng.choice((1, 1e-6))


def random_junctions(rng: random.Random) -> tuple[list[Junction], bool]:
    extended = rng.random() < 0.6
    junction_ids = random_ids(rng, 6)

    def reference() -> str | None:
        roll = rng.random()
        return None if roll < 0.4 else rng.choice(junction_ids) if roll < 0.8 else random_id(rng)

    junctions = []
    for jid in junction_ids:
        exits = tuple(Exit(random_id(rng) if rng.random() < 0.4 else None, reference()) for _ in SIDES)
        junction = Junction(jid, exits=exits)  # type: ignore[arg-type]
        if extended:
            name = "".join(rng.choices(ID_ALPHABET, k=rng.randint(0, 10))).strip()
            name = name.lstrip("- ")  # a name that begins with "-" is a formula (formats.FORMULA_STARTS)
            position = None
            if rng.random() < 0.8:
                position = (
                    random_number(rng, EDGE_METRES, MAX_METRES),
                    random_number(rng, EDGE_METRES, MAX_METRES),
                )
            junction = replace(
                junction,
                name=name or None,
                position=position,
                bearing_deg=random_number(rng, EDGE_BEARINGS, MAX_BEARING_DEG) if rng.random() < 0.5 else 0.0,
                station=rng.random() < 0.5,
                dock=rng.random() < 0.3,
            )
        junctions.append(junction)
    return junctions, extended


def random_beacons(rng: random.Random) -> dict[str, str]:
    return {beacon: _mac(rng.randrange(2**16) * 8 + i) for i, beacon in enumerate(random_ids(rng, 6))}


def random_hallways(rng: random.Random) -> list[Hallway]:
    def size() -> float:
        return abs(random_number(rng, EDGE_METRES, MAX_METRES)) or 5e-324

    hallways: dict[frozenset[str], Hallway] = {}
    for _ in range(rng.randint(0, 6)):
        a, b = random_id(rng), random_id(rng)
        length = size() if rng.random() < 0.8 else None
        width = size() if rng.random() < 0.6 or length is None else None
        hallways.setdefault(frozenset((a, b)), Hallway(a, b, length, width))
    return list(hallways.values())


DIALECTS = tuple(
    Dialect(bom, newline, final, header, empty, mac_first)
    for bom in (False, True)
    for newline in ("\n", "\r\n")
    for final in (True, False)
    for header in (False, True)
    for empty in (NONE_TOKEN, "")
    for mac_first in (False, True)
)


@FUZZ
@given(data=st.binary(min_size=11, max_size=11))
def test_written_map_reads_back_equal(data: bytes) -> None:
    """What the writers write, the readers read back equal, with no problem, and writing that
    again gives the same bytes: ids with quotes, commas, semicolons, non-ASCII letters and
    combining marks, every dialect, numbers from the smallest subnormal to the range's ends.

    The map comes from a seed (8 bytes) and each file's dialect from a byte of its own."""
    seed, styles = int.from_bytes(data[:8], "big"), data[8:]
    junction_dialect, beacon_dialect, hallway_dialect = (DIALECTS[b % len(DIALECTS)] for b in styles)
    rng = random.Random(seed)
    junctions, extended = random_junctions(rng)
    if not junctions:  # a map with no junctions is a header (``new`` writes one) and a newline
        junction_dialect = replace(junction_dialect, header=True, final_newline=True)
    data = write_junctions(junctions, junction_dialect, extended)
    parsed = read_junctions(data, "j.csv")
    assert parsed.problems == []
    assert list(parsed.junctions.values()) == junctions
    assert write_junctions(parsed.junctions.values(), parsed.dialect, parsed.extended) == data

    beacons = random_beacons(rng)
    if not beacons:  # an empty list has no style to keep: a first beacon gets a whole line
        beacon_dialect = replace(beacon_dialect, final_newline=True)
    data = write_beacons(beacons, beacon_dialect)
    beacon_file = read_beacons(data, "b.csv")
    assert beacon_file.problems == []
    assert beacon_file.beacons == beacons
    assert write_beacons(beacon_file.beacons, beacon_file.dialect) == data

    hallways = random_hallways(rng)
    data = write_hallways(hallways, hallway_dialect)
    hallway_file = read_hallways(data, "h.csv")
    assert hallway_file.problems == []
    assert list(hallway_file.hallways.values()) == hallways
    assert write_hallways(hallway_file.hallways.values(), hallway_file.dialect) == data
