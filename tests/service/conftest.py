"""Fixtures for the service's tests: a real Mosquitto broker per test (tests/service/broker.py)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.service.broker import Mosquitto, mosquitto_binary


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
