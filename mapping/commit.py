"""Writing files so that an edit reaches the disk wholly or not at all, one writer at a time.

Used by the map store (``mapping.store``, whose docstring says how an edit is committed) and by
the robot's config writes: an exclusive ``flock`` on a lock file, temporary siblings fsynced
before anything is renamed, a journal of the renames when there is more than one (rolled forward
by :func:`recover` after a crash), and the old file's mode, owner and symlink kept.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from mapping.errors import MapError

LOCK_POLL_S = 0.02


def refuse_read_only(path: Path, shown: str | None = None) -> None:
    """Refuse, before anything is written, a file or directory we may not write or that has no
    write bit for anyone: root may write anything, but a 0444 file still means "leave me"."""
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        return
    directory = path.is_dir()
    if mode & 0o222 == 0 or not os.access(path, os.W_OK | os.X_OK if directory else os.W_OK):
        raise MapError(
            f"{path}: is a read-only directory; not editing the map in it"
            if directory
            else f"{shown or path}: is read-only; not editing it"
        )


def target_of(path: Path) -> Path:
    """The file a write to ``path`` replaces: a symlink's target, so the link stays a link."""
    return Path(os.path.realpath(path))


@contextlib.contextmanager
def locked(path: Path, name: str, timeout: float) -> Iterator[None]:
    """Hold an exclusive ``flock`` on the lock file ``path`` (waiting up to ``timeout``)."""
    fd = _acquire(path, name, timeout)
    try:
        yield
    finally:
        # Removed while still held: a waiter that then gets the lock sees the file is gone
        # (see _acquire) and locks a new one, so no two processes ever hold "the" lock.
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
        os.close(fd)


def _acquire(path: Path, name: str, timeout: float) -> int:
    deadline = time.monotonic() + timeout
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW, 0o666)
        except OSError as exc:
            raise MapError(f"{path}: cannot lock the map: {exc.strerror}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            if time.monotonic() >= deadline:
                raise MapError(
                    f"{name}: is being edited by another process (waited {timeout:g} s); try again"
                ) from None
            time.sleep(LOCK_POLL_S)
            continue
        with contextlib.suppress(FileNotFoundError):
            if path.stat().st_ino == os.fstat(fd).st_ino:
                return fd
        os.close(fd)  # the previous holder removed this file as it let go: lock the new one


def write_atomically(files: dict[Path, bytes], journal: Path | None = None) -> None:
    """Write every file to a temporary sibling of its target, then rename them all into place,
    through ``journal`` when there is more than one (see the module docstring)."""
    through = journal if len(files) > 1 else None  # one file is one rename: no journal
    if len(files) > 1 and through is None:
        raise ValueError("writing several files atomically needs a journal")
    staged: list[tuple[Path, Path]] = []
    writing = journal
    try:
        for path, blob in files.items():
            writing = target_of(path)
            fd, tmp = tempfile.mkstemp(dir=writing.parent, prefix=f".{writing.name}.", suffix=".tmp")
            staged.append((Path(tmp), writing))
            with os.fdopen(fd, "wb") as handle:
                handle.write(blob)
                handle.flush()
                _keep_mode_and_owner(handle.fileno(), writing)
                os.fsync(handle.fileno())
        writing = through
        if through is not None:
            _write_journal(through, staged)
    except BaseException as exc:
        for tmp_path, _ in staged:
            tmp_path.unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise MapError(f"cannot write {writing}: {exc.strerror}; no file was changed") from None
        raise
    try:
        _commit(staged, through)
    except KeyboardInterrupt:
        _commit(staged, through)  # what is left to rename is known: finish it before stopping
        raise
    except OSError as exc:
        if through is None:
            staged[0][0].unlink(missing_ok=True)
            raise MapError(f"cannot write {staged[0][1]}: {exc.strerror}; no file was changed") from None
        raise MapError(
            f"{through}: an edit was cut short while renaming ({exc.strerror}); "
            "the next load or edit of the map finishes it"
        ) from None


def _keep_mode_and_owner(fd: int, target: Path) -> None:
    try:
        st = target.stat()
    except FileNotFoundError:
        os.fchmod(fd, _new_file_mode())
        return
    mine = os.fstat(fd)
    if (st.st_uid, st.st_gid) != (mine.st_uid, mine.st_gid):
        with contextlib.suppress(OSError):  # only root (or a member of the group) may
            os.fchown(fd, st.st_uid, st.st_gid)
    os.fchmod(fd, st.st_mode & 0o7777)


def _write_journal(journal: Path, staged: list[tuple[Path, Path]]) -> None:
    base = journal.parent.resolve()
    renames = [[os.path.relpath(tmp, base), os.path.relpath(target, base)] for tmp, target in staged]
    fd, tmp = tempfile.mkstemp(dir=journal.parent, prefix=f"{journal.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            json.dump({"renames": renames}, handle)
            handle.flush()
            os.fsync(handle.fileno())
        Path(tmp).replace(journal)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_dir(journal.parent)


def _commit(staged: list[tuple[Path, Path]], journal: Path | None) -> None:
    """Rename each temporary file that is still there into place, then drop the journal: for a
    fresh edit and for one a crash cut short alike."""
    for tmp, target in staged:
        if tmp.exists():
            tmp.replace(target)
    for directory in {target.parent for _, target in staged}:
        _fsync_dir(directory)
    if journal is not None:
        journal.unlink(missing_ok=True)
        _fsync_dir(journal.parent)


def recover(journal: Path, targets: list[Path]) -> None:
    """Under the lock: finish an edit a crash left in ``journal``, and remove temporary files a
    crash left before its journal was written (``targets``: the files the journal may name)."""
    targets = [target_of(p) for p in targets]
    if journal.exists():
        staged = _read_journal(journal, targets)
        try:
            _commit(staged, journal)
        except OSError as exc:
            raise MapError(f"{journal}: cannot finish an interrupted edit: {exc.strerror}") from None
    prefixes = [(journal.parent, f"{journal.name}.")] + [(t.parent, f".{t.name}.") for t in targets]
    for directory, prefix in prefixes:
        with contextlib.suppress(OSError):
            for orphan in directory.iterdir():
                if orphan.name.startswith(prefix) and orphan.name.endswith(".tmp"):
                    orphan.unlink()


def _read_journal(journal: Path, targets: list[Path]) -> list[tuple[Path, Path]]:
    """The journal's renames, each checked to be one this map's commit would make (a temporary
    file beside one of its files, onto that file): a journal is input, and a planted one must
    not move other files about."""
    base = journal.parent.resolve()
    try:
        renames = json.loads(journal.read_text(encoding="utf-8"))["renames"]
        staged = [(Path(os.path.normpath(base / tmp)), target_of(base / target)) for tmp, target in renames]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise MapError(f"{journal}: cannot read this interrupted edit's journal: {exc}") from None
    for tmp, target in staged:
        if not (
            target in targets
            and tmp.parent == target.parent
            and tmp.name.startswith(f".{target.name}.")
            and tmp.name.endswith(".tmp")
        ):
            raise MapError(f"{journal}: names {tmp} → {target}, not a rename of this map's; not following it")
    return staged


def _fsync_dir(directory: Path) -> None:
    with contextlib.suppress(OSError):  # not every file system can
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _new_file_mode() -> int:
    umask = os.umask(0o022)
    os.umask(umask)
    return 0o666 & ~umask
