"""Edits under contention and crashes: concurrent edits serialise, a multi-file edit lands
wholly or not at all, and read-only files and symlinks are respected. Real files throughout;
real processes where the point is what another process sees."""

from __future__ import annotations

import errno
import fcntl
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from mapping import store
from tests.conftest import REPO
from tests.mapping.test_cli import run, snapshot

MAP_FILES = (store.JUNCTIONS_FILE, store.BEACONS_FILE, store.HALLWAYS_FILE)
# Removing Library changes junctions.csv and hallways.csv, renamed in that order.
TWO_FILE_EDIT = ("remove", "{map}", "Library")


def copy_of_carleton(directory: Path) -> Path:
    shutil.copytree(store.BUNDLED_DIR / "carleton", directory, copy_function=shutil.copyfile)
    return directory


@pytest.fixture
def carleton(tmp_path: Path) -> Path:
    return copy_of_carleton(tmp_path / "carleton")


@pytest.fixture
def edited(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> dict[str, bytes]:
    """The files of a copy of carleton after TWO_FILE_EDIT, done with nothing in the way."""
    reference = copy_of_carleton(tmp_path / "reference")
    code, _, err = run(capsys, *(a.format(map=reference) for a in TWO_FILE_EDIT))
    assert code == 0, err
    return snapshot(reference)


def assert_nothing_left_over(directory: Path) -> None:
    assert sorted(p.name for p in directory.iterdir() if p.name.startswith(".")) == []


def failing_on_second_map_rename(fail: Callable[[], None]) -> Callable[[str, str], None]:
    """``os.replace`` that lets the first rename onto a map file through, then calls ``fail``."""
    real, renamed = os.replace, list[str]()

    def replace(src: str, dst: str) -> None:
        if Path(dst).name in MAP_FILES:
            if renamed:
                fail()
            renamed.append(dst)
        real(src, dst)

    return replace


# ------------------------------------------------------------------ concurrency

EDITOR = """
import sys
from mapping.cli import main
map_dir, junction, rounds = sys.argv[1], sys.argv[2], int(sys.argv[3])
codes = [main(["set", map_dir, junction, "--name", f"{junction} edit {i}"]) for i in range(rounds)]
sys.exit(max(codes))
"""


@pytest.mark.slow
def test_parallel_edits_of_different_junctions_all_land(carleton: Path) -> None:
    junctions = list(store.load(carleton).map.junctions)[:6]
    rounds = 8
    editors = [
        subprocess.Popen(
            [sys.executable, "-c", EDITOR, str(carleton), jid, str(rounds)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for jid in junctions
    ]
    for editor in editors:
        _, err = editor.communicate(timeout=120)
        assert editor.returncode == 0, err
        assert err == ""
    tmap = store.load(carleton).map
    assert {jid: tmap.junctions[jid].name for jid in junctions} == {
        jid: f"{jid} edit {rounds - 1}" for jid in junctions
    }
    assert not store.load(carleton).errors
    assert_nothing_left_over(carleton)


def test_an_edit_waits_for_the_lock_then_gives_up_in_one_line(
    carleton: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(store, "LOCK_TIMEOUT_S", 0.2)
    before = snapshot(carleton)
    with (carleton / ".mailbot-map.lock").open("w") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        code, _, err = run(capsys, "set", str(carleton), "UC", "--name", "Centre")
        assert (code, err) == (
            1,
            f"{carleton}: is being edited by another process (waited 0.2 s); try again\n",
        )
        # Reads take no lock.
        assert run(capsys, "validate", str(carleton))[0] == 0
        (carleton / ".mailbot-map.lock").unlink()
        assert snapshot(carleton) == before
    code, _, err = run(capsys, "set", str(carleton), "UC", "--name", "Centre")
    assert code == 0, err
    assert store.load(carleton).map.junctions["UC"].name == "Centre"
    assert_nothing_left_over(carleton)


def test_save_outside_an_edit_is_refused(carleton: Path) -> None:
    with pytest.raises(RuntimeError, match=r"outside store\.editing\(\)"):
        store.save(store.load(carleton), [])


# ------------------------------------------------------------------ all or nothing


@pytest.mark.slow
def test_a_crash_between_renames_is_rolled_forward_by_the_next_load(
    carleton: Path, edited: dict[str, bytes]
) -> None:
    before = snapshot(carleton)
    crash = (
        "import os, sys\n"
        "from tests.mapping.test_concurrent_edits import failing_on_second_map_rename\n"
        "from mapping.cli import main\n"
        "os.replace = failing_on_second_map_rename(lambda: os._exit(9))\n"
        "main(sys.argv[1:])\n"
    )
    argv = [a.format(map=carleton) for a in TWO_FILE_EDIT]
    done = subprocess.run([sys.executable, "-c", crash, *argv], capture_output=True, text=True, cwd=REPO)
    assert done.returncode == 9, done.stderr
    # Killed half-way: junctions.csv is new, hallways.csv old, and the journal says what is left.
    assert (carleton / "junctions.csv").read_bytes() == edited["junctions.csv"]
    assert (carleton / "hallways.csv").read_bytes() == before["hallways.csv"]
    assert (carleton / ".mailbot-map.journal").is_file()
    done = subprocess.run(
        [sys.executable, "-m", "mapping.cli", "validate", str(carleton)], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    assert snapshot(carleton) == edited
    assert_nothing_left_over(carleton)


def test_an_io_error_between_renames_is_finished_by_the_next_edit(
    carleton: Path,
    edited: dict[str, bytes],
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def fail() -> None:
        raise OSError(errno.EIO, "Input/output error")

    monkeypatch.setattr(os, "replace", failing_on_second_map_rename(fail))
    code, _, err = run(capsys, *(a.format(map=carleton) for a in TWO_FILE_EDIT))
    monkeypatch.undo()
    assert code == 1
    assert err == (
        f"{carleton / '.mailbot-map.journal'}: an edit was cut short while renaming (Input/output error); "
        "the next load or edit of the map finishes it\n"
    )
    assert (carleton / ".mailbot-map.journal").is_file()
    code, _, err = run(capsys, "set", str(carleton), "UC", "--name", "Centre")
    assert code == 0, err
    tmap = store.load(carleton).map
    assert "Library" not in tmap.junctions  # the interrupted edit, finished
    assert tmap.junctions["UC"].name == "Centre"  # and the new one on top
    assert (carleton / "hallways.csv").read_bytes() == edited["hallways.csv"]
    assert_nothing_left_over(carleton)


def test_a_journal_naming_other_files_is_not_followed(
    carleton: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    (carleton / ".victim.txt.1.tmp").write_text("planted")
    journal = carleton / ".mailbot-map.journal"
    journal.write_text(json.dumps({"renames": [[".victim.txt.1.tmp", "../victim.txt"]]}))
    code, _, err = run(capsys, "validate", str(carleton))
    assert code == 1
    assert err == (
        f"{journal}: names {carleton.resolve() / '.victim.txt.1.tmp'} → {victim.resolve()}, "
        "not a rename of this map's; not following it\n"
    )
    assert victim.read_text() == "keep me"


def test_a_failed_temporary_write_changes_nothing(
    carleton: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    before = snapshot(carleton)
    real, synced = os.fsync, list[int]()

    def fsync(fd: int) -> None:
        if synced:  # the second temporary file: hallways.csv
            raise OSError(errno.ENOSPC, "No space left on device")
        synced.append(fd)
        real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    code, _, err = run(capsys, *(a.format(map=carleton) for a in TWO_FILE_EDIT))
    assert code == 1
    assert err == f"cannot write {carleton / 'hallways.csv'}: No space left on device; no file was changed\n"
    assert snapshot(carleton) == before
    assert_nothing_left_over(carleton)


def test_temporary_files_a_hard_crash_left_are_removed_by_the_next_edit(
    carleton: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    orphan = carleton / ".junctions.csv.k3x9_1a.tmp"
    orphan.write_bytes(b"half a file")
    assert run(capsys, "validate", str(carleton))[0] == 0  # a read leaves it alone
    assert orphan.exists()
    assert run(capsys, "set", str(carleton), "UC", "--name", "Centre")[0] == 0
    assert_nothing_left_over(carleton)


# ------------------------------------------------------------------ permissions and links


def test_a_read_only_file_is_refused_in_one_line(carleton: Path, capsys: pytest.CaptureFixture[str]) -> None:
    junctions = carleton / "junctions.csv"
    junctions.chmod(0o444)
    before = snapshot(carleton)
    code, _, err = run(capsys, "set", str(carleton), "UC", "--name", "Centre")
    assert (code, err) == (1, f"{junctions}: is read-only; not editing it\n")
    assert snapshot(carleton) == before
    assert junctions.stat().st_mode & 0o777 == 0o444
    assert_nothing_left_over(carleton)


def test_a_read_only_directory_is_refused_in_one_line(
    carleton: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    before = snapshot(carleton)
    carleton.chmod(0o555)
    try:
        code, _, err = run(capsys, "set", str(carleton), "UC", "--name", "Centre")
    finally:
        carleton.chmod(0o755)
    assert (code, err) == (1, f"{carleton}: is a read-only directory; not editing the map in it\n")
    assert snapshot(carleton) == before


def test_an_edit_through_a_symlink_writes_its_target(
    carleton: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    target = elsewhere / "carleton-junctions.csv"
    (carleton / "junctions.csv").rename(target)
    target.chmod(0o640)
    link = carleton / "junctions.csv"
    link.symlink_to(target)
    code, _, err = run(capsys, "set", str(carleton), "UC", "--name", "Centre")
    assert code == 0, err
    assert link.is_symlink() and link.readlink() == target
    assert target.stat().st_mode & 0o777 == 0o640
    assert store.load(carleton).map.junctions["UC"].name == "Centre"
    assert_nothing_left_over(carleton)
    assert sorted(p.name for p in elsewhere.iterdir()) == [target.name]
