"""The dashboard driven by Textual's pilot: every control and what it sends, every panel and what a
message changes in it, and the layout at the two terminal sizes an operator has (80×24, 120×40).

Messages come from ``FakeSource`` (tests/tui/fake.py) at fixed times; the scenes are in
tests/tui/scenes.py. There is no pytest-asyncio: each test is a sync function running its scenario
with ``asyncio.run``.
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import pytest
from textual.geometry import Region
from textual.pilot import Pilot
from textual.screen import Screen
from textual.widget import Widget
from textual.widgets import DataTable, Static

from tests.tui import scenes
from tests.tui.conftest import settle
from tests.tui.fake import T0, FakeSource
from tests.tui.scenes import OTHER, ROBOT
from tui.app import DashApp
from tui.panels import BARS, Banner, EventLog, JobsPanel, MapPanel, RobotBar, SensorsPanel, TreePanel
from tui.replay import ReplaySource
from tui.screens import ConfirmScreen, DeliverScreen
from tui.sources import Source

Scenario = Callable[[DashApp, FakeSource, Pilot[None]], Awaitable[None]]


def play(
    scenario: Scenario,
    *,
    size: tuple[int, int] = (80, 24),
    source: Source | None = None,
    notifications: bool = False,
) -> DashApp:
    """Run ``scenario`` on a dashboard over carleton; the app, for what it kept afterwards."""
    fake = FakeSource()
    app = DashApp(source if source is not None else fake, scenes.carleton())

    async def main() -> None:
        async with app.run_test(size=size, notifications=notifications) as pilot:
            await pilot.pause()
            try:
                await scenario(app, fake, pilot)
            finally:
                # As quitting does. run_test's own shutdown does not, and the app's 1 s redraw,
                # ticking while the screen is taken down, would find no panels (NoMatches).
                app.exit()

    asyncio.run(main())
    return app


def plain(widget: Static) -> str:
    """What was last given to the widget's ``update``, as plain text."""
    return str(widget.content)


def shown(widget: Widget) -> list[str]:
    """The widget's lines as they are on the screen (border included), as plain text."""
    width, height = widget.outer_size
    return [strip.text for strip in widget.render_lines(Region(0, 0, width, height))]


def dialog(app: DashApp) -> Screen[Any] | None:
    """The dialog over the dashboard, if one is open."""
    return app.screen if len(app.screen_stack) > 1 else None


def visible(widget: Widget) -> bool:
    return widget.display


def log_lines(app: DashApp) -> list[str]:
    return [strip.text.rstrip() for strip in app.query_one(EventLog).lines]


def toasts(app: DashApp) -> list[tuple[str, str, str]]:
    """(title, message, severity) of every notification not yet timed out."""
    return [(n.title, n.message, n.severity) for n in app._notifications]


def sent(source: FakeSource) -> list[dict[str, Any]]:
    return [command for _, command, _ in source.sent]


# ---------------------------------------------------------------------------------------- controls


def test_d_opens_the_deliver_dialog() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        scenes.deliver_scene(source)
        await settle(pilot)
        await pilot.press("d")
        await pilot.pause()
        assert isinstance(app.screen, DeliverScreen)
        assert source.sent == []

    play(scenario)


def test_deliver_from_where_it_is_sends_to_and_no_from() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        scenes.deliver_scene(source)
        await settle(pilot)
        await pilot.press("d")
        await pilot.pause()
        await pilot.press("enter")  # "(where it is)", the first choice of FROM
        await pilot.pause()
        # TO lists the stations by name: Azrieli Theatre / Tory, Canal Building, …
        await pilot.press("down", "enter")
        await settle(pilot)
        assert dialog(app) is None
        assert source.sent == [(ROBOT, {"command": "deliver", "to": "Canal"}, "fake-1")]
        assert app.pending == {"fake-1": "deliver to Canal"}
        assert log_lines(app)[-1].endswith("sent deliver to Canal")

    play(scenario)


def test_deliver_from_a_station_adds_from() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        scenes.deliver_scene(source)
        await settle(pilot)
        await pilot.press("d")
        await pilot.pause()
        await pilot.press("down", "enter")  # FROM: the first station, Azrieli Theatre / Tory
        await pilot.pause()
        await pilot.press("down", "enter")  # TO: the second, Canal Building
        await settle(pilot)
        assert sent(source) == [{"command": "deliver", "to": "Canal", "from": "Azrieli/Tory"}]

    play(scenario)


@pytest.mark.parametrize("keys", [("escape",), ("enter", "escape")], ids=["at-from", "at-to"])
def test_escape_cancels_the_deliver_dialog_and_sends_nothing(keys: tuple[str, ...]) -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        scenes.deliver_scene(source)
        await settle(pilot)
        await pilot.press("d")
        await pilot.pause()
        await pilot.press(*keys)
        await settle(pilot)
        assert dialog(app) is None
        assert source.sent == []
        assert app.pending == {}

    play(scenario)


@pytest.mark.parametrize(
    ("key", "command"),
    [
        ("c", {"command": "cancel"}),
        ("p", {"command": "pause"}),
        ("r", {"command": "resume"}),
        ("k", {"command": "dock"}),
        ("e", {"command": "estop", "engaged": True}),
    ],
)
def test_a_control_key_sends_its_command_to_the_robot_shown(key: str, command: dict[str, Any]) -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        scenes.deliver_scene(source)
        source.publish(OTHER, "connection", {"serialNumber": OTHER, "connectionState": "ONLINE"})
        await settle(pilot)
        await pilot.press(key)
        await settle(pilot)
        assert dialog(app) is None  # no dialog: e stops at once
        assert source.sent == [(ROBOT, command, "fake-1")]

    play(scenario)


def test_e_stops_even_with_the_deliver_dialog_open() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        scenes.deliver_scene(source)
        await settle(pilot)
        await pilot.press("d")
        await pilot.pause()
        await pilot.press("e")
        await settle(pilot)
        assert sent(source) == [{"command": "estop", "engaged": True}]

    play(scenario)


def test_shift_e_asks_before_releasing_the_estop() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        scenes.estop_scene(source)
        await settle(pilot)
        await pilot.press("E")
        await pilot.pause()
        assert isinstance(app.screen, ConfirmScreen)
        assert ROBOT in app.screen.question
        assert source.sent == []
        await pilot.press("y")
        await settle(pilot)
        assert dialog(app) is None
        assert source.sent == [(ROBOT, {"command": "estop", "engaged": False}, "fake-1")]
        assert app.pending == {"fake-1": "release"}

    play(scenario)


@pytest.mark.parametrize("key", ["n", "escape"])
def test_saying_no_to_the_release_sends_nothing(key: str) -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        scenes.estop_scene(source)
        await settle(pilot)
        await pilot.press("E")
        await pilot.pause()
        await pilot.press(key)
        await settle(pilot)
        assert dialog(app) is None
        assert source.sent == []

    play(scenario)


#: Each control: the keys, what the dashboard calls it, and what the robot's acceptance adds.
CONTROLS = [
    pytest.param(("d", "enter", "down", "enter"), "deliver to Canal", {"job": scenes.job("queued", id=4)}),
    pytest.param(("c",), "cancel", {"job": 3}),
    pytest.param(("p",), "pause", {"job": 3}),
    pytest.param(("r",), "resume", {"job": 3}),
    pytest.param(("k",), "dock", {"dock": "UC"}),
    pytest.param(("e",), "e-stop", {"estop": True}),
    pytest.param(("E", "y"), "release", {"estop": False}),
]
ACCEPTED_TEXT = {
    "deliver to Canal": "deliver accepted: job 4 to Canal",
    "cancel": "cancel accepted: job 3",
    "pause": "pause accepted: job 3",
    "resume": "resume accepted: job 3",
    "dock": "dock accepted: driving to the dock at UC",
    "e-stop": "estop accepted: e-stop engaged",
    "release": "estop accepted: e-stop released",
}


@pytest.mark.parametrize(("keys", "asked", "detail"), CONTROLS)
def test_a_controls_acceptance_is_shown(keys: tuple[str, ...], asked: str, detail: dict[str, Any]) -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        scenes.deliver_scene(source)
        await settle(pilot)
        for key in keys:
            await pilot.press(key)
            await pilot.pause()
        await settle(pilot)
        assert app.pending == {"fake-1": asked}
        assert app.answers == []
        source.answer(ROBOT, "fake-1", accepted=True, **detail)
        await settle(pilot)
        text = ACCEPTED_TEXT[asked]
        assert app.answers == [f"{asked}: {text}"]
        assert app.pending == {}
        assert (ROBOT, text, "information") in toasts(app)
        assert log_lines(app)[-2].endswith(f" sent {asked}")  # at the dashboard's own time
        assert log_lines(app)[-1] == f"18:00:00 {text}"

    play(scenario)


@pytest.mark.parametrize(("keys", "asked", "detail"), CONTROLS)
def test_a_controls_rejection_shows_its_reason(
    keys: tuple[str, ...], asked: str, detail: dict[str, Any]
) -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        scenes.deliver_scene(source)
        await settle(pilot)
        for key in keys:
            await pilot.press(key)
            await pilot.pause()
        await settle(pilot)
        source.answer(ROBOT, "fake-1", accepted=False, reason="the robot is charging")
        await settle(pilot)
        command = sent(source)[0]["command"]
        text = f"{command} rejected: the robot is charging"
        assert app.answers == [f"{asked}: {text}"]
        assert app.pending == {}
        assert (ROBOT, text, "error") in toasts(app)
        assert log_lines(app)[-1] == f"18:00:00 {text}"

    play(scenario)


def test_an_answer_to_someone_elses_request_is_logged_not_notified() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        scenes.deliver_scene(source)  # its "accepted" answers req-41, another dashboard's
        await settle(pilot)
        assert app.answers == []
        assert toasts(app) == []
        assert "17:59:00 deliver accepted: job 3 to Canal" in log_lines(app)

    play(scenario)


@pytest.mark.parametrize("keys", [("c",), ("p",), ("r",), ("k",), ("e",), ("d", "enter", "enter")])
def test_a_control_before_any_robot_is_heard_sends_nothing_and_warns(keys: tuple[str, ...]) -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        for key in keys:
            await pilot.press(key)
            await pilot.pause()
        await settle(pilot)
        assert source.sent == []
        assert app.pending == {}
        assert ("", "no robot heard yet", "warning") in toasts(app)

    play(scenario)


def test_release_before_any_robot_is_heard_warns_without_asking() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        await pilot.press("E")
        await settle(pilot)
        assert dialog(app) is None
        assert source.sent == []
        assert ("", "no robot heard yet", "warning") in toasts(app)

    play(scenario)


# ------------------------------------------------------------------------------- robots and sources


def two_robots(source: FakeSource) -> None:
    scenes.deliver_scene(source)
    source.publish(OTHER, "connection", {"serialNumber": OTHER, "connectionState": "ONLINE"}, at=1)
    source.publish(OTHER, "state", {**scenes.state("charging", job=None, queued=0), "robot": OTHER}, at=1)
    source.publish(OTHER, "events", scenes.event("junction", {"passed": "UC", "leg": 0}), at=2)
    source.publish(OTHER, "connection", {"serialNumber": OTHER, "connectionState": "OFFLINE"}, at=3)


def test_the_robot_bar_shows_every_robot_online_or_not() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        bar = app.query_one(RobotBar)
        assert "no robots heard yet" in plain(bar)
        two_robots(source)
        await settle(pilot)
        assert app.selected == ROBOT  # the first heard is shown
        text = plain(bar)
        assert text.startswith(f" ● {ROBOT} delivering")  # the robot shown first, with its activity
        assert f"○ {OTHER}" in text
        assert "1/2 online" in text
        assert text.endswith("fake broker")
        app.action_next_robot()
        await settle(pilot)
        assert plain(bar).startswith(f" ○ {OTHER} charging")
        assert f"● {ROBOT}" in plain(bar)

    play(scenario)


def test_switching_robots_redraws_every_panel_for_the_other() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        two_robots(source)
        await settle(pilot)
        app.action_next_robot()  # what tab is bound to
        await settle(pilot)
        assert app.selected == OTHER
        assert log_lines(app) == ["18:00:02 passed UC (leg 0)", "18:00:03 offline"]
        assert app.query_one(JobsPanel).row_count == 0
        assert f"{OTHER} is OFFLINE since 18:00:03" in plain(app.query_one(Banner))
        app.action_next_robot()
        await settle(pilot)
        assert app.selected == ROBOT
        assert app.query_one(JobsPanel).row_count == 1
        assert not visible(app.query_one(Banner))

    play(scenario)


def test_tab_switches_the_robot_shown() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        two_robots(source)
        await settle(pilot)
        await pilot.press("tab")
        await settle(pilot)
        assert app.selected == OTHER
        await pilot.press("tab")
        await settle(pilot)
        assert app.selected == ROBOT

    play(scenario)


PLAYER_KEYS = ("space", "full_stop", "left", "right", "plus", "minus")


def test_the_players_keys_do_nothing_with_a_live_source() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        scenes.deliver_scene(source)
        await settle(pilot)
        for action in ("play", "step", "seek", "faster"):
            assert app.check_action(action, ()) is False
        for key in PLAYER_KEYS:
            await pilot.press(key)  # the action would assert its source is a replay
            await pilot.pause()
        await settle(pilot)
        assert source.sent == []
        assert dialog(app) is None
        assert app.selected == ROBOT

    play(scenario)


RECORDS: list[dict[str, Any]] = [
    {"t": 0, "tree": [[0, "behaviour", "Idle"]], "tree_status": "R", "blackboard": {}},
    {"t": 1, "tree_status": "R", "blackboard": {}},
    {"t": 5, "tree_status": "R", "blackboard": {}},
    {"t": 12, "tree_status": "R", "blackboard": {}},
]


def test_the_controls_do_nothing_with_a_replay() -> None:
    replay = ReplaySource(Path("tiny.jsonl"), RECORDS)

    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        await pilot.press("space")  # pause it, so nothing moves meanwhile
        await settle(pilot)
        assert app.selected == "replay"
        for action in ("estop", "release", "deliver", "cancel", "pause", "resume", "dock"):
            assert app.check_action(action, ()) is False
        for key in ("e", "E", "d", "c", "p", "r", "k"):
            await pilot.press(key)  # ReplaySource.send would raise
            await pilot.pause()
        await settle(pilot)
        assert dialog(app) is None  # neither dialog
        assert app.pending == {}
        assert not any("sent" in line for line in log_lines(app))

    play(scenario, source=replay)


def test_the_players_keys_drive_a_replay() -> None:
    replay = ReplaySource(Path("tiny.jsonl"), RECORDS)

    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        await settle(pilot)
        await pilot.press("space")
        await settle(pilot)
        assert replay.playing is False
        # Back to the first record: on a loaded machine the replay may have played on past it
        # (1 s in) before the pause took, and the steps below count from there.
        await pilot.press("left")
        await pilot.pause()
        assert replay.index == 0
        at = replay.index
        await pilot.press("full_stop")
        await pilot.pause()
        assert replay.index == at + 1
        await pilot.press("right")  # +10 s
        await pilot.pause()
        assert replay.records[replay.index]["t"] > replay.records[at + 1]["t"]
        await pilot.press("left")  # -10 s
        await pilot.pause()
        assert replay.index == 0
        await pilot.press("plus")
        await pilot.pause()
        assert replay.speed == 2.0
        await pilot.press("minus", "minus")
        await pilot.pause()
        assert replay.speed == 0.5
        await settle(pilot)
        assert "⏸" in plain(app.query_one(RobotBar))

    play(scenario, source=replay)


# ---------------------------------------------------------------------------------------- panels


def test_the_map_shows_the_robot_between_two_junctions() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        panel = app.query_one(MapPanel)
        assert "@" not in plain(panel)
        assert plain(panel).endswith("no route")
        source.publish(ROBOT, "telemetry", scenes.telemetry())
        await settle(pilot)
        assert plain(panel).count("@") == 1
        assert "#" not in plain(panel)  # no job: no route
        assert plain(panel).endswith("no route")

    play(scenario)


@pytest.mark.parametrize("size", [(80, 24), (120, 40)], ids=["80x24", "120x40"])
def test_the_map_shows_the_route_ahead(size: tuple[int, int]) -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        panel = app.query_one(MapPanel)
        source.publish(ROBOT, "telemetry", scenes.telemetry())
        source.publish(ROBOT, "events", scenes.event("job", {"job": scenes.job(), "path": scenes.PATH}))
        source.publish(ROBOT, "state", scenes.state())
        await settle(pilot)
        text = plain(panel)
        assert "#" in text
        assert "@" in text
        # From the hallway the robot is in on: Loeb, behind it, is left out.
        route = text.splitlines()[-1]
        assert route.startswith("Southam → TunnelJunction → Azri")
        assert route.endswith(scenes.PATH[-1])  # cut in the middle where narrow: the destination stays
        assert "Loeb →" not in text
        assert any("→" in line for line in shown(panel))

    play(scenario, size=size)


def test_the_tree_panel_shows_the_running_branch_and_its_tip() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        panel = app.query_one(TreePanel)
        source.publish(ROBOT, "telemetry", scenes.telemetry())
        await settle(pilot)
        assert plain(panel) == "no tree yet"
        assert panel.border_title == "tree"
        source.publish(ROBOT, "tree", {"t": T0, "nodes": scenes.tree_nodes()})
        await settle(pilot)
        assert plain(panel).startswith("[o] Mailbot")  # the shape, with nothing ticked yet
        assert "[*]" not in plain(panel)
        assert panel.border_title == "tree"
        source.publish(ROBOT, "tree_status", {"t": T0, "status": scenes.following_status(), "tip": None})
        await settle(pilot)
        assert "FollowWall [*]" in plain(panel)
        assert "WallFollow [*]" in plain(panel)
        assert panel.border_title is not None
        assert "FollowWall" in panel.border_title  # the tip, found from the statuses
        assert any("FollowWall [*]" in line for line in shown(panel))

    play(scenario, size=(120, 40))


def test_the_tree_panel_says_there_is_no_tree_before_any_robot_is_heard() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        assert plain(app.query_one(TreePanel)) == "no tree yet"

    play(scenario)


def test_a_status_of_the_wrong_length_is_not_shown() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        source.publish(ROBOT, "tree", {"t": T0, "nodes": scenes.tree_nodes()})
        source.publish(ROBOT, "tree_status", {"t": T0, "status": "RRF", "tip": "Idle"})
        await settle(pilot)
        assert plain(app.query_one(TreePanel)).startswith("[o] Mailbot")
        assert "[*]" not in plain(app.query_one(TreePanel))

    play(scenario)


def test_the_tip_of_a_status_of_the_wrong_length_is_not_shown() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        source.publish(ROBOT, "tree", {"t": T0, "nodes": scenes.tree_nodes()})
        source.publish(ROBOT, "tree_status", {"t": T0, "status": "RRF", "tip": "Idle"})
        await settle(pilot)
        assert app.query_one(TreePanel).border_title == "tree"  # not "tree · Idle"

    play(scenario)


def test_a_tree_line_too_long_for_the_panel_is_cut_not_wrapped() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        scenes.deliver_scene(source)
        await settle(pilot)
        inside = [line[1:-1].rstrip() for line in shown(app.query_one(TreePanel))[1:-1]]
        # "            --> IsWallVisible? [✓]" is 34 wide in a panel 30 wide at 80×24.
        assert [line for line in inside if line.startswith("[")] == []
        assert any("IsWallVisible" in line and ("[✓]" in line or line.endswith("…")) for line in inside)

    play(scenario)


def test_the_sensors_panel_shows_ranges_beacons_and_the_battery() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        panel = app.query_one(SensorsPanel)
        source.publish(ROBOT, "telemetry", scenes.telemetry())
        source.publish(ROBOT, "state", scenes.state())
        await settle(pilot)
        ir_front, ir_rear, wall, beacon0, beacon1, battery = panel.lines()
        assert ir_front.startswith("IR front  0.172m ")
        assert ir_rear.startswith("IR rear   0.155m ")
        assert wall.startswith("wall      0.151m ")
        assert beacon0.split()[:2] == ["UC", "-88dB"]
        assert beacon1.split()[:2] == ["Canal", "-93dB"]
        assert set(ir_front[18:]) <= set(BARS) and ir_front[18:]  # the sparkline after the reading
        assert battery.startswith("battery 81% 16.8V")
        assert "charging" not in battery
        source.publish(ROBOT, "telemetry", scenes.telemetry(ir_m=[None, 0.2], wall_m=None))
        source.publish(ROBOT, "state", scenes.state("charging", docked=True, charging="full_charging"))
        await settle(pilot)
        ir_front, ir_rear, wall, *_, battery = panel.lines()
        assert ir_front.startswith("IR front      – ")
        assert ir_rear.startswith("IR rear   0.200m ")
        assert wall.startswith("wall          – ")
        assert battery == "battery 81% 16.8V docked, charging"

    play(scenario)


def test_the_beacon_rssi_is_on_screen() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        source.publish(ROBOT, "telemetry", scenes.telemetry())
        await settle(pilot)
        lines = shown(app.query_one(SensorsPanel))
        row = next((line for line in lines if "UC" in line), f"no UC in {lines}")
        assert row.strip("│ ").split()[:2] == ["UC", "-88dB"]

    play(scenario, size=(120, 40))


def test_the_jobs_table_lists_every_job_newest_first() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        table: DataTable[Any] = app.query_one(JobsPanel)
        assert table.row_count == 0
        source.publish(ROBOT, "state", scenes.state())
        await settle(pilot)
        assert table.row_count == 1
        assert [str(cell) for cell in table.get_row_at(0)] == ["3", "Canal", "running", "driving to Canal"]
        done = scenes.job("delivered", id=2, destination="UC", reason=None)
        source.publish(ROBOT, "events", scenes.event("job", {"job": done}))
        await settle(pilot)
        assert table.row_count == 2
        assert [str(cell) for cell in table.get_row_at(1)] == ["2", "UC", "delivered", ""]
        failed = scenes.job("failed", reason="lost the wall")
        source.publish(ROBOT, "events", scenes.event("job", {"job": failed}))
        await settle(pilot)
        assert [str(cell) for cell in table.get_row_at(0)] == ["3", "Canal", "failed", "lost the wall"]

    play(scenario, size=(120, 40))


def test_the_event_log_tells_what_happened_in_words() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        scenes.deliver_scene(source)
        source.publish(ROBOT, "events", scenes.event("fault", {**scenes.CLIFF, "active": True}), at=1)
        source.publish(ROBOT, "events", scenes.event("fault", {"fault": "cliff", "active": False}), at=2)
        source.publish(ROBOT, "events", scenes.event("rejected", {"id": "x", "command": "dock"}), at=3)
        source.publish(ROBOT, "events", scenes.event("newkind", {"a": 1}), at=4)
        await settle(pilot)
        assert log_lines(app) == [
            "17:59:00 deliver accepted: job 3 to Canal",
            "17:59:02 job 3 running (driving to Canal)",
            "17:59:02 idle → delivering",
            "17:59:30 passed Southam (leg 1)",
            f"18:00:01 FAULT {scenes.CLIFF['what']} — {scenes.CLIFF['do']}",
            "18:00:02 cleared: cliff",
            "18:00:03 dock rejected: ?",
            "18:00:04 newkind: a=1",
        ]

    play(scenario, size=(120, 40))


def test_the_banner_is_hidden_when_nothing_is_wrong() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        banner = app.query_one(Banner)
        assert not visible(banner)
        scenes.deliver_scene(source)
        await settle(pilot)
        assert not visible(banner)
        assert banner.size.height == 0

    play(scenario)


def test_the_banner_says_the_robot_is_offline_and_what_to_do() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        banner = app.query_one(Banner)
        scenes.deliver_scene(source)
        source.publish(ROBOT, "connection", {"serialNumber": ROBOT, "connectionState": "OFFLINE"}, at=5)
        await settle(pilot)
        assert visible(banner)
        text = plain(banner)
        assert f"{ROBOT} is OFFLINE since 18:00:05" in text
        assert "Check it is powered and in range" in text
        assert "○" in plain(app.query_one(RobotBar))
        assert log_lines(app)[-1] == "18:00:05 offline"
        source.publish(ROBOT, "connection", {"serialNumber": ROBOT, "connectionState": "ONLINE"}, at=9)
        await settle(pilot)
        assert not visible(banner)
        assert log_lines(app)[-1] == "18:00:09 online"

    play(scenario)


def test_the_banner_shows_a_fault_and_what_to_do() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        banner = app.query_one(Banner)
        scenes.deliver_scene(source)
        source.publish(ROBOT, "state", scenes.state("paused", faults=[scenes.CLIFF]), at=1)
        await settle(pilot)
        assert plain(banner) == f"FAULT {scenes.CLIFF['what']} — {scenes.CLIFF['do']}"
        assert banner.size.height == 2  # wrapped at 80 columns, all of it shown
        source.publish(ROBOT, "state", scenes.state(), at=2)
        await settle(pilot)
        assert not visible(banner)

    play(scenario)


def test_the_banner_shows_the_estop() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        scenes.deliver_scene(source)
        source.publish(ROBOT, "state", scenes.state("estop"), at=1)
        await settle(pilot)
        banner = app.query_one(Banner)
        assert plain(banner) == "E-STOP engaged: the robot will not move. Shift+E releases it."
        assert f"{ROBOT} estop" in plain(app.query_one(RobotBar))

    play(scenario)


def test_the_banner_shows_the_broker_offline() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        banner = app.query_one(Banner)
        detail = "broker localhost:1883 unreachable; retrying"
        source.publish(None, "link", {"online": False, "detail": detail})
        await settle(pilot)
        assert visible(banner)
        assert plain(banner) == f"OFFLINE — {detail}. What you see is the last news."
        assert app.fleet.robots == {}  # the link's news is no robot's
        source.publish(None, "link", {"online": True, "detail": "online: localhost:1883"})
        await settle(pilot)
        assert not visible(banner)

    play(scenario)


def test_a_payload_without_the_documented_shape_is_dropped() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        scenes.deliver_scene(source)
        await settle(pilot)
        before = log_lines(app)
        source.publish(ROBOT, "state", {"activity": 3})
        source.publish(ROBOT, "events", {"detail": {}})
        source.publish(ROBOT, "tree", {"nodes": [[1, "behaviour", "Orphan"]]})
        await settle(pilot)
        assert app.fleet.dropped == 3
        assert log_lines(app) == before
        assert "FollowWall [*]" in plain(app.query_one(TreePanel))

    play(scenario)


#: A robot's text, that the dashboard shows; square brackets are Textual's and Rich's markup.
BRACKETS = "wall [/b] [lost]"


def test_a_reason_in_square_brackets_is_notified_as_written() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        scenes.deliver_scene(source)
        await settle(pilot)
        await pilot.press("c")
        await settle(pilot)
        source.answer(ROBOT, "fake-1", accepted=False, reason=BRACKETS)
        await settle(pilot)
        await pilot.pause(0.1)  # the toast is drawn
        assert app.is_running
        toast = app.screen.query_one("Toast")
        assert BRACKETS in str(toast.render())

    play(scenario, notifications=True)


def test_a_job_reason_in_square_brackets_is_listed_as_written() -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        source.publish(ROBOT, "state", scenes.state(job=scenes.job("failed", reason=BRACKETS)))
        await settle(pilot)
        assert app.is_running
        assert any(BRACKETS in line for line in shown(app.query_one(JobsPanel)))

    play(scenario, size=(120, 40))


# ---------------------------------------------------------------------------------------- layout

PANELS = (MapPanel, TreePanel, SensorsPanel, JobsPanel, EventLog)


@pytest.mark.parametrize("scene", ["deliver_scene", "estop_scene"])
@pytest.mark.parametrize("size", [(80, 24), (120, 40)], ids=["80x24", "120x40"])
def test_every_panel_has_room(size: tuple[int, int], scene: str) -> None:
    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        for panel in PANELS:  # before any robot is heard
            widget = app.query_one(panel)
            assert widget.size.width > 0, panel.__name__
            assert widget.size.height > 0, panel.__name__
        getattr(scenes, scene)(source)
        await settle(pilot)
        for panel in PANELS:
            widget = app.query_one(panel)
            assert widget.size.width > 0, panel.__name__
            assert widget.size.height > 0, panel.__name__
            assert widget.region.right <= size[0]
            assert widget.region.bottom <= size[1] - 1  # the footer's line below
        assert app.query_one(RobotBar).size.height == 1
        assert app.query_one(MapPanel).content_size.width >= 10  # what it needs to draw at all

    play(scenario, size=size)


def test_the_banner_lies_over_the_panels_and_moves_none_of_them() -> None:
    """An alarm covers the panels' top rows rather than pushing them down: its coming and going
    lays nothing out again, and the panels keep their drawing (it was most of the drawing time)."""

    async def scenario(app: DashApp, source: FakeSource, pilot: Pilot[None]) -> None:
        scenes.deliver_scene(source)
        await settle(pilot)
        before = {kind: app.query_one(kind).region for kind in (MapPanel, TreePanel, EventLog)}
        source.publish(ROBOT, "state", scenes.state("estop", faults=[scenes.CLIFF]), at=2)
        await settle(pilot)
        banner = app.query_one(Banner)
        assert visible(banner) and banner.region.y == 1 and banner.size.height == 3
        assert {kind: app.query_one(kind).region for kind in before} == before
        map_lines = shown(app.query_one(MapPanel))
        assert map_lines[-2].startswith("│Southam → TunnelJunction")  # the route, above the border

    play(scenario)
