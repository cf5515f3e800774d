"""``mailbot dispatch`` refuses what it cannot run with, in one line, before it opens anything."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(
    ("arguments", "said"),
    [
        (["--map", "nosuch"], "nosuch: no such map"),
        (["--config", "/nonexistent/dispatcher.toml"], "/nonexistent/dispatcher.toml: no such config file"),
        (["--db", "mysql://x/y"], "mysql://x/y: not an SQLite or PostgreSQL URL"),
        (["--broker", ":1883"], "--broker: no host in ':1883'"),
    ],
    ids=["map", "config", "database", "broker"],
)
def test_bad_arguments_are_one_line_and_nothing_is_written(
    tmp_path: Path, arguments: list[str], said: str
) -> None:
    db = tmp_path / "dispatch.sqlite3"
    done = subprocess.run(
        [sys.executable, "-m", "mailbot.cli", "dispatch", "--db", f"sqlite:///{db}", *arguments],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
        env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)},
    )
    assert done.returncode == 1
    lines = (done.stdout + done.stderr).strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(said), lines
    assert not db.exists() or arguments[0] == "--db"
