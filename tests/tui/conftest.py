"""The dashboard tests' shared ground: clock texts in UTC, and waiting for the app to draw."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
from textual.pilot import Pilot

from tui.app import REDRAW_EVERY_S, TELEMETRY_EVERY_S, DashApp


@pytest.fixture(autouse=True)
def utc(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """Clock texts (``tui.panels.clock_text``) in UTC: T0 is 18:00:00."""
    monkeypatch.setenv("TZ", "UTC")
    time.tzset()
    yield
    monkeypatch.undo()
    time.tzset()


async def settle(pilot: Pilot[None]) -> None:
    """Until the app's ``Arrived`` handler has filed what was published and the panels are redrawn
    (the map and sensors at most every TELEMETRY_EVERY_S): ``DashApp.settled``."""
    app = pilot.app
    assert isinstance(app, DashApp)
    await pilot.pause()
    for _ in range(int(3 * (REDRAW_EVERY_S + TELEMETRY_EVERY_S) / 0.02)):
        if app.settled:
            break
        await pilot.pause(0.02)
    await pilot.pause()
