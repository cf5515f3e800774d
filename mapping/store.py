"""Where a map lives on disk: resolving a MAP argument, loading it, and saving edits safely.

A MAP argument is a map directory (``junctions.csv``, optional ``beacons.csv`` and
``hallways.csv``), a bare junction CSV, or the name of a map bundled in ``maps/``.

Saving serialises the edited map, parses those bytes again and validates the result, so the
problems an edit would cause are reported with the line numbers of the file that would be
written. An edit that adds an error writes nothing; otherwise every changed file is written to a
temporary file first and only then renamed into place.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import maps
from mapping.errors import MapError, Problem, errors_in
from mapping.formats import (
    Dialect,
    read_beacons,
    read_hallways,
    read_junctions,
    write_beacons,
    write_hallways,
    write_junctions,
)
from mapping.model import TunnelMap
from mapping.validate import MapFiles, validate

JUNCTIONS_FILE = "junctions.csv"
BEACONS_FILE = "beacons.csv"
HALLWAYS_FILE = "hallways.csv"
BUNDLED_DIR = Path(maps.__file__).parent


def bundled_maps() -> list[str]:
    return sorted(p.name for p in BUNDLED_DIR.iterdir() if (p / JUNCTIONS_FILE).is_file())


@dataclass(slots=True)
class MapSource:
    """The files behind a map and how each was written, so saving gives back the same format."""

    name: str
    junctions: Path
    beacons: Path | None
    hallways: Path | None
    bundled: bool = False
    junction_dialect: Dialect = field(default_factory=Dialect)
    beacon_dialect: Dialect = field(default_factory=lambda: Dialect(header=False))
    hallway_dialect: Dialect = field(default_factory=Dialect)
    extended: bool = False
    has_beacon_file: bool = False
    has_hallway_file: bool = False

    def display(self, path: Path) -> str:
        if self.bundled:
            return f"{self.name}/{path.name}"
        with contextlib.suppress(ValueError):
            return str(path.resolve().relative_to(Path.cwd()))
        return str(path)

    @property
    def files(self) -> MapFiles:
        return MapFiles(
            junctions=self.display(self.junctions),
            beacons=self.display(self.beacons) if self.beacons and self.has_beacon_file else None,
            hallways=self.display(self.hallways) if self.hallways else None,
            lineage=not self.extended,
        )


@dataclass(slots=True)
class LoadedMap:
    map: TunnelMap
    source: MapSource
    problems: list[Problem]

    @property
    def errors(self) -> list[Problem]:
        return errors_in(self.problems)

    @property
    def warnings(self) -> list[Problem]:
        return [p for p in self.problems if not p.is_error]

    def require_valid(self) -> TunnelMap:
        """The map, or a MapError listing its errors: routes on an invalid map would mislead."""
        if self.errors:
            raise MapError([str(p) for p in self.errors])
        return self.map


def resolve(ref: str | Path) -> MapSource:
    path = Path(ref)
    if path.is_dir():
        return MapSource(str(ref), path / JUNCTIONS_FILE, path / BEACONS_FILE, path / HALLWAYS_FILE)
    if path.is_file():
        return MapSource(str(ref), path, None, None)
    bundled = BUNDLED_DIR / str(ref)
    if str(ref) in bundled_maps():
        return MapSource(
            str(ref), bundled / JUNCTIONS_FILE, bundled / BEACONS_FILE, bundled / HALLWAYS_FILE, True
        )
    raise MapError(
        f"{ref}: no such map (not a directory, a junction CSV or a bundled map; bundled: "
        f"{', '.join(bundled_maps())})"
    )


def _read(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise MapError(f"{path}: cannot read: {exc.strerror}") from None


def load(ref: str | Path) -> LoadedMap:
    source = resolve(ref)
    if not source.junctions.is_file():
        raise MapError(f"{source.display(source.junctions)}: no junction file in map {source.name}")
    data = {source.junctions: _read(source.junctions)}
    for path in (source.beacons, source.hallways):
        if path is not None and path.is_file():
            data[path] = _read(path)
    return parse(source, data)


def parse(source: MapSource, data: dict[Path, bytes]) -> LoadedMap:
    """Build a map from its files' bytes, with every parse and validation problem."""
    junction_file = read_junctions(data[source.junctions], source.display(source.junctions))
    problems = list(junction_file.problems)
    source.junction_dialect = junction_file.dialect
    source.extended = junction_file.extended
    tmap = TunnelMap(junctions=junction_file.junctions)
    if source.beacons is not None and source.beacons in data:
        beacon_file = read_beacons(data[source.beacons], source.display(source.beacons))
        problems += beacon_file.problems
        tmap.beacons = beacon_file.beacons
        source.beacon_dialect = beacon_file.dialect
        source.has_beacon_file = True
    if source.hallways is not None and source.hallways in data:
        hallway_file = read_hallways(data[source.hallways], source.display(source.hallways))
        problems += hallway_file.problems
        tmap.hallways = hallway_file.hallways
        source.hallway_dialect = hallway_file.dialect
        source.has_hallway_file = True
        source.extended = True
    problems += validate(tmap, source.files)
    return LoadedMap(tmap, source, problems)


def serialise(loaded: LoadedMap) -> dict[Path, bytes]:
    tmap, source = loaded.map, loaded.source
    out = {
        source.junctions: write_junctions(tmap.junctions.values(), source.junction_dialect, source.extended)
    }
    if tmap.beacons or source.has_beacon_file:
        if source.beacons is None:
            raise MapError(
                f"{source.name} is a bare junction file: beacons need a map directory (mailbot-map new)"
            )
        out[source.beacons] = write_beacons(tmap.beacons, source.beacon_dialect)
    if any(h.length_m is not None or h.width_m is not None for h in tmap.hallways.values()) or (
        source.has_hallway_file
    ):
        if source.hallways is None:
            raise MapError(
                f"{source.name} is a bare junction file: hallway lengths and widths need a map directory"
            )
        out[source.hallways] = write_hallways(tmap.hallways.values(), source.hallway_dialect)
    return out


def save(edited: LoadedMap, before: list[Problem]) -> list[Problem]:
    """Write an edited map unless the edit adds an error; returns the saved map's problems."""
    if edited.source.bundled:
        raise MapError(
            f"{edited.source.name} is a bundled map and read-only; copy its directory "
            f"({edited.source.junctions.parent}) and edit the copy"
        )
    data = serialise(edited)
    check = parse(
        MapSource(edited.source.name, edited.source.junctions, edited.source.beacons, edited.source.hallways),
        data,
    )
    known = {p.key for p in errors_in(before)}
    new = [p for p in check.errors if p.key not in known]
    if new:
        raise MapError([str(p) for p in new] + [f"{edited.source.name}: not saved; the files are unchanged"])
    changed = {path: blob for path, blob in data.items() if not path.is_file() or path.read_bytes() != blob}
    write_atomically(changed)
    return check.problems


def write_atomically(files: dict[Path, bytes]) -> None:
    """Write every file to a temporary sibling, then rename them all into place."""
    staged: list[tuple[Path, Path]] = []
    try:
        for path, blob in files.items():
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
            staged.append((Path(tmp), path))
            with os.fdopen(fd, "wb") as handle:
                handle.write(blob)
                handle.flush()
                os.fsync(handle.fileno())
            Path(tmp).chmod(path.stat().st_mode & 0o7777 if path.exists() else _new_file_mode())
        for tmp_path, path in staged:
            tmp_path.replace(path)
    except OSError as exc:
        for tmp_path, _ in staged:
            tmp_path.unlink(missing_ok=True)
        raise MapError(f"cannot write {exc.filename or 'map'}: {exc.strerror}") from None


def _new_file_mode() -> int:
    umask = os.umask(0o022)
    os.umask(umask)
    return 0o666 & ~umask


def create(directory: Path) -> None:
    """A new, empty map directory in this project's extended format."""
    if (directory / JUNCTIONS_FILE).exists():
        raise MapError(f"{directory}: already holds a map")
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise MapError(f"{directory}: cannot create: {exc.strerror}") from None
    write_atomically(
        {
            directory / JUNCTIONS_FILE: write_junctions([], Dialect(), extended=True),
            directory / BEACONS_FILE: b"",
        }
    )
