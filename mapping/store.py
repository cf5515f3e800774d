"""Where a map lives on disk: resolving a MAP argument, loading it, and saving edits safely.

A MAP argument is a map directory (``junctions.csv``, optional ``beacons.csv`` and
``hallways.csv``), a bare junction CSV, or the name of a map bundled in ``maps/``.

Saving serialises the edited map, parses those bytes again and validates the result, so the
problems an edit would cause are reported with the line numbers of the file that would be
written. An edit that adds an error writes nothing.

How an edit reaches the disk:

* **One edit at a time.** :func:`editing` takes an exclusive ``flock`` on a lock file beside the
  map (``DIR/.mailbot-map.lock``, or ``.FILE.lock`` beside a bare CSV) *before* it reads the map,
  and holds it until the edit is saved, so concurrent edits serialise and none is lost. It waits
  up to :data:`LOCK_TIMEOUT_S`, then refuses in one line. The lock file is removed on release
  (while still locked; a waiter that then locks the removed file notices and locks afresh).
  Plain reads take no lock.
* **Wholly or not at all.** Each changed file is written to a temporary sibling and fsynced.
  A one-file edit is then a single rename. A multi-file edit first records its ``temp → target``
  pairs in a journal (``DIR/.mailbot-map.journal``, written atomically and fsynced), then renames,
  then removes the journal. A journal found later (by :func:`load`, which then takes the lock, or
  by :func:`editing`) means a crash between renames: every temporary file it names that still
  exists is renamed into place (roll forward) and the journal removed, so the map has the whole
  edit. A failure before the journal is in place removes the temporary files and leaves every
  file as it was; temporary files orphaned by a hard crash are removed by the next edit.
* **Permissions.** A file, or the directory holding it, that is not writable, or has no write
  bit for anyone (which even root honours here), is refused in one line before anything is
  written. A symlinked file is edited through: its target is replaced, keeping its mode (and
  owner where permitted), and the link stays a link.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import maps
from mapping import commit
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
#: How long an edit waits for another process's edit of the same map to finish.
LOCK_TIMEOUT_S = 10.0
LOCK, JOURNAL = "lock", "journal"  # the kinds of MapSource.sidecar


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
    locked: bool = False  # True inside editing(): only then may save() write

    def display(self, path: Path) -> str:
        if self.bundled:
            return f"{self.name}/{path.name}"
        with contextlib.suppress(ValueError):
            return str(path.resolve().relative_to(Path.cwd()))
        return str(path)

    def sidecar(self, kind: str) -> Path:
        """The map's lock or journal file: one per directory map (a bare ``junctions.csv``
        shares it), one per other bare CSV."""
        stem = "mailbot-map" if self.junctions.name == JUNCTIONS_FILE else self.junctions.name
        return self.junctions.parent / f".{stem}.{kind}"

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
    """Read a map. Takes no lock, unless an edit was interrupted mid-commit: then it waits for
    the lock and finishes that edit first."""
    source = resolve(ref)
    if source.sidecar(JOURNAL).exists():
        with commit.locked(source.sidecar(LOCK), source.name, LOCK_TIMEOUT_S):
            _recover(source)
    return _read_map(source)


@contextlib.contextmanager
def editing(ref: str | Path, timeout: float | None = None) -> Iterator[LoadedMap]:
    """Lock the map, finish any interrupted edit, load it and yield it for :func:`save`.

    The lock is held from before the read until the save is on disk, so an edit never works
    on a map another process is about to replace."""
    source = resolve(ref)
    if source.bundled:
        raise MapError(
            f"{source.name} is a bundled map and read-only; copy its directory "
            f"({source.junctions.parent}) and edit the copy"
        )
    commit.refuse_read_only(source.sidecar(LOCK).parent)
    with commit.locked(source.sidecar(LOCK), source.name, LOCK_TIMEOUT_S if timeout is None else timeout):
        _recover(source)
        loaded = _read_map(source)
        source.locked = True
        try:
            yield loaded
        finally:
            source.locked = False


def _read_map(source: MapSource) -> LoadedMap:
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
    beacon_lines: dict[str, int] = {}
    if source.beacons is not None and source.beacons in data:
        beacon_file = read_beacons(data[source.beacons], source.display(source.beacons))
        problems += beacon_file.problems
        tmap.beacons = beacon_file.beacons
        beacon_lines = beacon_file.lines
        source.beacon_dialect = beacon_file.dialect
        source.has_beacon_file = True
    if source.hallways is not None and source.hallways in data:
        hallway_file = read_hallways(data[source.hallways], source.display(source.hallways))
        problems += hallway_file.problems
        tmap.hallways = hallway_file.hallways
        source.hallway_dialect = hallway_file.dialect
        source.has_hallway_file = True
        source.extended = True
    problems += validate(tmap, source.files, beacon_lines)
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
    """Write an edited map unless the edit adds an error; returns the saved map's problems.

    Only inside :func:`editing`, whose lock makes the read, the change and this write one step."""
    source = edited.source
    if not source.locked:
        raise RuntimeError("store.save() outside store.editing(): the edit would not hold the map's lock")
    data = serialise(edited)
    check = parse(MapSource(source.name, source.junctions, source.beacons, source.hallways), data)
    known = {p.key for p in errors_in(before)}
    new = [p for p in check.errors if p.key not in known]
    if new:
        raise MapError([str(p) for p in new] + [f"{source.name}: not saved; the files are unchanged"])
    changed = {path: blob for path, blob in data.items() if not path.is_file() or path.read_bytes() != blob}
    for path in changed:
        commit.refuse_read_only(path, source.display(path))
        commit.refuse_read_only(commit.target_of(path).parent)
    commit.write_atomically(changed, source.sidecar(JOURNAL))
    return check.problems


def _recover(source: MapSource) -> None:
    files = [p for p in (source.junctions, source.beacons, source.hallways) if p is not None]
    commit.recover(source.sidecar(JOURNAL), files)


def create(directory: Path) -> None:
    """A new, empty map directory in this project's extended format."""
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise MapError(f"{directory}: cannot create: {exc.strerror}") from None
    source = resolve(directory)
    commit.refuse_read_only(directory)
    with commit.locked(source.sidecar(LOCK), source.name, LOCK_TIMEOUT_S):
        if source.junctions.exists():
            raise MapError(f"{directory}: already holds a map")
        commit.write_atomically(
            {
                source.junctions: write_junctions([], Dialect(), extended=True),
                directory / BEACONS_FILE: b"",
            },
            source.sidecar(JOURNAL),
        )
