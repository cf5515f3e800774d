"""Shared test fixtures: where the lineage's real data files are, when they are present."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LINEAGE = Path(os.environ.get("MAILBOT_LINEAGE_DIR", REPO.parent / "shared" / "data" / "lineage"))


def lineage_file(relative: str) -> Path:
    """A lineage data file by path, or skip: the files are read in place, never copied in."""
    path = LINEAGE / relative
    if not path.is_file():
        pytest.skip(f"lineage file {path} is not present")
    return path
