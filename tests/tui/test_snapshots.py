"""The dashboard's screens as SVG snapshots (pytest-textual-snapshot), two scenes at the two terminal
sizes an operator has. The scenes are in tests/tui/scenes.py; every message has a fixed time and the
clock is UTC, so a screen is the same on every run. No command is sent: its toast would time out.

After a deliberate change to the screen: ``pytest tests/tui/test_snapshots.py --snapshot-update``,
then look at the SVGs in tests/tui/__snapshots__/ (or the HTML report a failure writes) before
committing them.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from typing import Any

import pytest
from textual.pilot import Pilot

from tests.tui import scenes
from tests.tui.conftest import settle
from tests.tui.fake import FakeSource
from tui.app import REDRAW_EVERY_S, DashApp

SIZES = [pytest.param((80, 24), id="80x24"), pytest.param((120, 40), id="120x40")]


def staged(
    scene: Callable[[FakeSource], None],
) -> tuple[DashApp, Callable[[Pilot[None]], Awaitable[None]]]:
    """A dashboard over carleton, and what to run before the screenshot: ``scene``'s messages."""
    source = FakeSource()
    app = DashApp(source, scenes.carleton())

    async def run_before(pilot: Pilot[None]) -> None:
        await pilot.pause()
        scene(source)
        await settle(pilot)  # the app files them and redraws the panels
        await pilot.pause(REDRAW_EVERY_S)
        await pilot.pause()  # and again to their size, if a banner came

    return app, run_before


@pytest.mark.parametrize("size", SIZES)
def test_delivering(snap_compare: Any, size: tuple[int, int]) -> None:
    """robot-1 delivering job 3 from Loeb to Canal, half way from Southam to the tunnel junction: the
    map with the route ahead (#) and the robot (@), the tree following the wall, the sensors, the job
    and the log (accepted, job running, idle → delivering, passed Southam); no banner."""
    app, run_before = staged(scenes.deliver_scene)
    assert snap_compare(app, terminal_size=size, run_before=run_before)


@pytest.mark.parametrize("size", SIZES)
def test_estopped_with_a_fault_and_a_robot_offline(snap_compare: Any, size: tuple[int, int]) -> None:
    """The same robot e-stopped after a cliff fault: the banner's FAULT and E-STOP lines, the log's
    fault, estop accepted and delivering → estop; robot-2 in the robot bar, offline (○)."""
    app, run_before = staged(scenes.estop_scene)
    assert snap_compare(app, terminal_size=size, run_before=run_before)
