"""``mailbot dash``: the operator's dashboard (Textual), one app whatever the source.

The source's threads fill an ``Inbox``; the first message into an empty inbox posts ``Arrived``,
and its handler files everything waiting into the ``Fleet`` and redraws the panels of the robot
shown. No handler waits on I/O: a command is handed to the source, and the robot's answer
(``accepted`` or ``rejected``) comes back as an event, shown in the log and as a notification.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import signal
import threading
import time
from pathlib import Path
from typing import IO, Any, ClassVar, TypeVar

from textual.app import App, ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.message import Message
from textual.widget import Widget
from textual.widgets import Footer

from mapping.model import TunnelMap
from tui.model import Fleet, LogLine, RobotView
from tui.panels import Banner, EventLog, JobsPanel, MapPanel, RobotBar, SensorsPanel, TreePanel
from tui.replay import ReplaySource
from tui.screens import ConfirmScreen, DeliverScreen
from tui.sources import Inbox, Source

#: The commands a replay cannot send.
COMMANDS = frozenset({"deliver", "cancel", "pause", "resume", "dock", "estop", "release"})
#: What only a replay does.
PLAYER = frozenset({"play", "step", "seek", "faster"})


PanelT = TypeVar("PanelT", bound=Widget)
#: The panels are redrawn at most this often (seconds); a quiet robot's news is drawn at once.
REDRAW_EVERY_S = 0.1
#: The map and the sensors are drawn at most this often (seconds).
TELEMETRY_EVERY_S = 0.5
#: After a hang-up, the process ends within this many seconds whatever Textual is doing.
HANG_UP_EXIT_S = 5.0


class Arrived(Message):
    """Messages wait in the inbox."""


class DashApp(App[None]):
    TITLE = "mailbot dash"
    ENABLE_COMMAND_PALETTE = False  # its key would take footer room from the robot's controls
    CSS = """
    Screen { layout: vertical; layers: base alarm; }
    RobotBar { height: 1; background: $panel; }
    /* Over the panels, not between them: its coming and going lays nothing out again (an e-stop
       banner that pushed the panels down was most of the dashboard's drawing time). */
    Banner { height: auto; max-height: 4; layer: alarm; position: absolute; offset: 0 1; width: 100%; }
    #main { height: 1fr; }
    #left { width: 3fr; }
    #right { width: 2fr; min-width: 30; }
    MapPanel { height: 3fr; min-height: 6; border: round $primary; border-title-align: left; }
    EventLog { height: 2fr; min-height: 4; border: round $primary; }
    TreePanel { height: 2fr; min-height: 5; border: round $primary; }
    SensorsPanel { border: round $primary; }
    JobsPanel { height: 1fr; min-height: 4; border: round $primary; }
    """
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("e", "estop", "STOP", priority=True),
        Binding("E", "release", "release"),
        Binding("d", "deliver", "deliver"),
        Binding("c", "cancel", "cancel"),
        Binding("p", "pause", "pause"),
        Binding("r", "resume", "resume"),
        Binding("k", "dock", "dock"),
        Binding("tab", "next_robot", "next", priority=True),  # before the screen's focus_next
        Binding("space", "play", "play/pause"),
        Binding("full_stop", "step", "step"),
        Binding("left", "seek(-10)", "-10s"),
        Binding("right", "seek(10)", "+10s"),
        Binding("plus", "faster(1)", "faster"),
        Binding("minus", "faster(-1)", "slower"),
        Binding("q", "quit", "quit"),
    ]

    def __init__(
        self, source: Source, tmap: TunnelMap, *, robot: str | None = None, trace: IO[str] | None = None
    ) -> None:
        super().__init__()
        self.source = source
        self.tmap = tmap
        self.fleet = Fleet()
        self.selected: str | None = robot
        self.inbox = Inbox(self._wake)
        self.pending: dict[str, str] = {}  # request id → what was asked, until answered
        self.answers: list[str] = []  # every answer shown, in order (tests and the trace read it)
        self._trace = trace
        self._traced: list[tuple[float, float]] = []  # states shown: (published, received)
        self._last_redraw = -math.inf
        self._redraw_due = False
        self._mounted = False
        self._telemetry_due = False
        self._next_telemetry_draw = -math.inf
        self._telemetry_view: RobotView | None = None
        self._stations = sorted(
            (
                (j.id, j.name if j.name and j.name != j.id else j.id)
                for j in tmap.junctions.values()
                if j.station
            ),
            key=lambda s: s[1].lower(),
        )

    # ------------------------------------------------------------------ layout

    def compose(self) -> ComposeResult:
        yield RobotBar(id="robots")
        yield Banner(id="banner")
        with Horizontal(id="main"):
            with Vertical(id="left"):
                yield MapPanel(self.tmap, id="map")
                yield EventLog(id="log")
            with Vertical(id="right"):
                yield TreePanel(id="tree")
                yield SensorsPanel(id="sensors")
                yield JobsPanel(id="jobs")
        yield Footer(compact=True)

    def on_mount(self) -> None:
        self.query_one(MapPanel).border_title = "map"
        self.query_one(EventLog).border_title = "events"
        self.query_one(TreePanel).border_title = "tree"
        self.query_one(SensorsPanel).border_title = "sensors"
        self.query_one(JobsPanel).border_title = "jobs"
        self._signal_loop = asyncio.get_running_loop()
        with contextlib.suppress(ValueError):  # not the main thread (a test's app): no handler
            signal.signal(signal.SIGHUP, self._hang_up)
        self.set_interval(1.0, self._every_second)
        self._mounted = True
        self.source.start(self.inbox)
        self._redraw()

    def _hang_up(self, signum: int, frame: object) -> None:
        """The terminal went away (SIGHUP: the SSH session or the tmux pane closed): end, and let
        the robots carry on. A hang-up brings SIGCONT along, on which Textual's driver would take
        the terminal back, fail to write to it, and then wait for ever to stop its writer: so it is
        told not to, first. Should the end still stall, the process leaves after a few seconds."""
        driver = self._driver
        if driver is not None and hasattr(driver, "_auto_restart"):
            driver._auto_restart = False
        self._signal_loop.call_soon_threadsafe(self.exit)
        last_resort = threading.Timer(HANG_UP_EXIT_S, os._exit, (0,))
        last_resort.daemon = True  # it must not itself hold the process up
        last_resort.start()

    def on_unmount(self) -> None:
        self.source.close()

    def on_resize(self) -> None:
        self.call_after_refresh(self._redraw)

    # ------------------------------------------------------------------ messages in

    def _wake(self) -> None:
        self.post_message(Arrived())

    def on_arrived(self, message: Arrived) -> None:
        self.take(self.inbox.drain())

    def _every_second(self) -> None:
        """A safety net and a clock: the inbox is drained (were a wake-up ever lost, nothing would
        wake the app for that inbox again), and the panels redrawn ("offline since")."""
        self.take(self.inbox.drain())
        self._redraw()

    def take(self, messages: list[Any]) -> None:
        """File ``messages`` (``Incoming``) and redraw what they changed: at once, unless the last
        redraw was under REDRAW_EVERY_S ago, and then when that has passed (ten robots' telemetry
        must not cost a redraw each)."""
        changed = others = False
        received = time.time()
        for incoming in messages:
            view = self.fleet.apply(incoming)
            if view is None:
                changed = True  # the link's news: the banner's
                continue
            if self.selected is None:
                self.selected = view.robot
            if view.robot != self.selected:
                others = True  # only the robot bar shows them: no redraw of the panels
            else:
                changed = True
            if view.robot == self.selected and incoming.topic == "state" and self._trace is not None:
                published = incoming.payload.get("t")
                if isinstance(published, int | float):
                    self._traced.append((float(published), received))
            self._answered(view)
        if others and not changed and self._mounted:
            self._panel(RobotBar).show(self.fleet, self.selected, self.source.description)
        if changed and not self._redraw_due:
            wait = self._last_redraw + REDRAW_EVERY_S - time.monotonic()
            if wait <= 0:
                self._redraw()
            else:
                self._redraw_due = True
                self.set_timer(wait, self._redraw)

    def _painted(self, traced: list[tuple[float, float]]) -> None:
        """The trace (``--trace FILE``): when each state shown was published, taken and on screen."""
        assert self._trace is not None
        painted = time.time()
        for published, received in traced:
            self._trace.write(f"{published:.3f} {received:.3f} {painted:.3f}\n")
        self._trace.flush()

    def _answered(self, view: RobotView) -> None:
        for request in [r for r in self.pending if r in view.answers]:
            asked = self.pending.pop(request)
            line = view.answers[request]
            self.answers.append(f"{asked}: {line.text}")
            self.notify(
                line.text,
                title=view.robot,
                severity="error" if line.level == "error" else "information",
                markup=False,  # the robot's words: "[/b]" in a reason is text, not markup
            )

    def _panel(self, kind: type[PanelT]) -> PanelT:
        """A panel of the main screen, whichever screen is on top (a dialog may be)."""
        return self.screen_stack[0].query_one(kind)

    def _redraw(self) -> None:
        if not self._mounted:
            return  # a message before the panels are there: drawn once they are
        self._redraw_due = False
        self._last_redraw = time.monotonic()
        if self._traced:
            self.call_after_refresh(self._painted, self._traced)
            self._traced = []
        view = self.fleet.robots.get(self.selected) if self.selected else None
        self._panel(RobotBar).show(self.fleet, self.selected, self.source.description)
        self._panel(Banner).show(self.fleet, view)
        tree = self._panel(TreePanel)
        tree.show(view)
        title = f"tree · {tree.tip}" if tree.tip else "tree"
        if tree.border_title != title:  # setting it repaints the panel, even to the same title
            tree.border_title = title
        self._panel(JobsPanel).show(view)
        self._panel(EventLog).show(view)
        wait = self._next_telemetry_draw - time.monotonic()
        if wait <= 0 or view is not self._telemetry_view:
            self._draw_telemetry()
        elif not self._telemetry_due:
            self._telemetry_due = True
            self.set_timer(wait, self._draw_telemetry)

    def _draw_telemetry(self) -> None:
        """The map and the sensors, which telemetry moves four times a second: drawn at most every
        TELEMETRY_EVERY_S (the robot's news, state and events, is drawn at once)."""
        self._telemetry_due = False
        self._next_telemetry_draw = time.monotonic() + TELEMETRY_EVERY_S
        view = self._telemetry_view = self.fleet.robots.get(self.selected) if self.selected else None
        self._panel(MapPanel).show(view)
        self._panel(SensorsPanel).show(view)

    @property
    def settled(self) -> bool:
        """Nothing waits to be drawn (the tests wait for this)."""
        return not (self._redraw_due or self._telemetry_due or self.inbox.waiting)

    # ------------------------------------------------------------------ controls

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        replay = isinstance(self.source, ReplaySource)
        if action in COMMANDS and replay:
            return False  # a replay: nothing to command (and the footer leaves them out)
        return not (action in PLAYER and not replay)

    # A replay's controls.

    def action_play(self) -> None:
        assert isinstance(self.source, ReplaySource)
        self.source.toggle()
        self._redraw()

    def action_step(self) -> None:
        assert isinstance(self.source, ReplaySource)
        self.source.step()

    def action_seek(self, seconds: float) -> None:
        assert isinstance(self.source, ReplaySource)
        self.source.seek(seconds)

    def action_faster(self, steps: int) -> None:
        assert isinstance(self.source, ReplaySource)
        self.source.faster(steps)
        self._redraw()

    def _send(self, asked: str, command: dict[str, Any]) -> None:
        if self.selected is None:
            self.notify("no robot heard yet", severity="warning")
            return
        request = self.source.send(self.selected, command)
        self.pending[request] = asked
        self.fleet.view(self.selected).note(LogLine(time.time(), "sent", f"sent {asked}", "info"))
        self._redraw()

    def action_estop(self) -> None:
        self._send("e-stop", {"command": "estop", "engaged": True})

    def action_release(self) -> None:
        robot = self.selected
        if robot is None:
            self.notify("no robot heard yet", severity="warning")
            return

        def answer(yes: bool | None) -> None:
            if yes and robot is not None:
                self._send("release", {"command": "estop", "engaged": False})

        self.push_screen(ConfirmScreen(f"Release the e-stop of {robot}? It may drive off at once."), answer)

    def action_deliver(self) -> None:
        if self.selected is None:
            self.notify("no robot heard yet", severity="warning")
            return

        def chosen(picked: tuple[str | None, str] | None) -> None:
            if picked is not None:
                origin, destination = picked
                command: dict[str, Any] = {"command": "deliver", "to": destination}
                if origin is not None:
                    command["from"] = origin
                self._send(f"deliver to {destination}", command)

        self.push_screen(DeliverScreen(self._stations), chosen)

    def action_cancel(self) -> None:
        self._send("cancel", {"command": "cancel"})

    def action_pause(self) -> None:
        self._send("pause", {"command": "pause"})

    def action_resume(self) -> None:
        self._send("resume", {"command": "resume"})

    def action_dock(self) -> None:
        self._send("dock", {"command": "dock"})

    def action_next_robot(self) -> None:
        robots = list(self.fleet.robots)
        if robots:
            at = robots.index(self.selected) if self.selected in robots else -1
            self.selected = robots[(at + 1) % len(robots)]
            self._redraw()


def open_trace(path: str | None) -> IO[str] | None:
    return Path(path).open("a", encoding="utf-8") if path else None
