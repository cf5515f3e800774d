"""Shared test fixtures: where the lineage's real data files are, when they are present, and a real
Mosquitto broker per test (tests/service/broker.py) for the service's and the dashboard's tests."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.service.broker import Mosquitto, mosquitto_binary

REPO = Path(__file__).resolve().parents[1]
LINEAGE = Path(os.environ.get("MAILBOT_LINEAGE_DIR", REPO.parent / "shared" / "data" / "lineage"))


def lineage_file(relative: str) -> Path:
    """A lineage data file by path, or skip: the files are read in place, never copied in."""
    path = LINEAGE / relative
    if not path.is_file():
        pytest.skip(f"lineage file {path} is not present")
    return path


@pytest.fixture
def mosquitto_path() -> str:
    """The broker binary, or skip."""
    path = mosquitto_binary()
    if path is None:
        pytest.skip("mosquitto not installed: apt-get install mosquitto")
    return path


@pytest.fixture
def broker(tmp_path: Path, mosquitto_path: str) -> Iterator[Mosquitto]:
    """A running broker on a free loopback port, with persistence under tmp_path; stopped after."""
    server = Mosquitto(tmp_path / "broker", mosquitto_path)
    server.start()
    try:
        yield server
    finally:
        server.stop()
