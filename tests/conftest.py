"""Shared test fixtures: where the lineage's real data files are, when they are present, and a real
Mosquitto broker per test (tests/service/broker.py) for the service's and the dashboard's tests."""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.service.broker import Mosquitto, mosquitto_binary

REPO = Path(__file__).resolve().parents[1]
LINEAGE = Path(os.environ.get("MAILBOT_LINEAGE_DIR", REPO.parent / "shared" / "data" / "lineage"))


@pytest.fixture(autouse=True)
def root_logger_restored() -> Iterator[None]:
    """Puts the root logger back after each test. A command run in-process (``mailbot run``,
    ``mailbot dispatch``) calls ``logging.basicConfig(stream=sys.stdout)``, which under capsys is the
    test's capture; a later test in the same worker then logged into that closed stream and found
    "--- Logging error ---" in its stderr (CI at 015dc86: 14 tests of test_request_cli.py)."""
    root = logging.getLogger()
    handlers, level = root.handlers[:], root.level
    yield
    for handler in root.handlers[:]:
        if handler not in handlers:
            root.removeHandler(handler)
            handler.close()
    for handler in handlers:
        if handler not in root.handlers:
            root.addHandler(handler)
    root.setLevel(level)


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
