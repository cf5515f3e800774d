"""The dashboard's panels. Each shows one part of a ``RobotView`` and redraws only when what it
shows changed (or its own size did): the model replaces a robot's state and telemetry whole on
each message, so a panel compares what it drew last with what it would draw now."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

from rich.text import Text
from textual.widgets import DataTable, RichLog, Static

from mapping import terminal
from mapping.model import TunnelMap
from mapping.planner import Route
from trees import snapshot
from tui.model import Fleet, LogLine, RobotView

LEVEL_STYLES = {"info": "", "good": "green", "warning": "yellow", "error": "bold red"}
ACTIVITY_STYLES = {
    "delivering": "bold green",
    "blocked": "bold yellow",
    "docking": "green",
    "charging": "cyan",
    "idle": "reverse bold",
    "paused": "bold yellow",
    "estop": "bold white on red",
}


def clock_text(t: float) -> str:
    return time.strftime("%H:%M:%S", time.localtime(t)) if math.isfinite(t) else "--:--:--"


class RobotBar(Static):
    """One line: the robot shown, with its activity, in reverse; then every other robot heard, by
    name; ● online, ○ offline; then what the dashboard is attached to, where there is room."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._shown: Text | None = None

    def show(self, fleet: Fleet, selected: str | None, attached: str) -> None:
        text = Text(no_wrap=True, overflow="ellipsis")
        view = fleet.robots.get(selected) if selected is not None else None
        if view is not None:
            text.append(*_mark(view))
            text.append(f"{view.robot} ", style="reverse bold")
            text.append(view.activity, style=ACTIVITY_STYLES.get(view.activity) or "reverse bold")
        others = sorted(r for r in fleet.robots if r != selected)
        for robot in others:
            text.append(*_mark(fleet.robots[robot]))
            text.append(robot)
        if not fleet.robots:
            text.append(" no robots heard yet", style="dim")
        online = sum(bool(v.online) for v in fleet.robots.values())
        if len(fleet.robots) > 1:
            text.append(f"  {online}/{len(fleet.robots)} online", style="dim")
        text.append(f"  · {attached}", style="dim")
        if text != self._shown:
            self._shown = text
            self.update(text, layout=False)


def _mark(view: RobotView) -> tuple[str, str]:
    """● online, ○ offline, ? not known (heard, but not its connection topic)."""
    if view.online is None:
        return (" ? ", "yellow")
    return (" ● ", "green") if view.online else (" ○ ", "red")


class Banner(Static):
    """What needs a person now: the link down, the robot offline, a fault, the e-stop."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._shown: list[tuple[str, str]] | None = None

    def show(self, fleet: Fleet, view: RobotView | None) -> None:
        # The most urgent first: the banner holds four lines.
        lines: list[tuple[str, str]] = []
        if view is not None and view.activity == "estop":
            lines.append(
                ("E-STOP engaged: the robot will not move. Shift+E releases it.", "bold white on red")
            )
        if view is not None:
            for fault in view.faults:
                lines.append((f"FAULT {fault.get('what')} — {fault.get('do')}", "bold white on dark_red"))
            if view.online is False:
                lines.append(
                    (
                        f"{view.robot} is OFFLINE since {clock_text(view.last_heard)}: its service stopped "
                        "or its wifi dropped. Check it is powered and in range; commands wait for it.",
                        "bold white on red",
                    )
                )
        if fleet.link_online is False:
            lines.append(
                (f"OFFLINE — {fleet.link_detail}. What you see is the last news.", "bold white on red")
            )
        if lines == self._shown:
            return
        self._shown = lines
        self.display = bool(lines)
        self.update(Text("\n").join(Text(line, style=style) for line, style in lines))


class MapPanel(Static):
    """The tunnel map (``mapping.terminal``), the route ahead in ``#``, the robot as ``@``."""

    def __init__(self, tmap: TunnelMap, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.tmap = tmap
        keys = terminal.junction_keys(tmap)  # the map does not change: its keys are listed once
        self._legend = [f"{keys[j.id]} {j.id}{' (dock)' if j.dock else ''}" for j in tmap.junctions.values()]
        self._shown: tuple[Any, ...] | None = None
        self._drawn: str | None = None
        self._view: RobotView | None = None

    def on_resize(self) -> None:
        self.show(self._view)  # the banner came or went, or the terminal changed: drawn to the new size

    def show(self, view: RobotView | None) -> None:
        self._view = view
        width, height = self.content_size.width, self.content_size.height
        if width < 10 or height < 3:
            return
        robot = route = None
        if view is not None:
            t = view.telemetry
            x, y = t.get("x_m"), t.get("y_m")
            if isinstance(x, int | float) and isinstance(y, int | float) and (x, y) != (0, 0):
                robot = (float(x), float(y))
            route = self._ahead(view)
        key = (width, height, robot and (round(robot[0], 1), round(robot[1], 1)), route and route.path)
        if key == self._shown:
            return
        self._shown = key
        legend = self._legend
        keys_width = max((len(line) for line in legend), default=0)
        grid_width = width if width - keys_width < 30 else width - min(keys_width, 24) - 1
        grid = terminal.draw(self.tmap, route, grid_width, height - 1, robot=robot, grid_only=True).split(
            "\n"
        )
        if grid_width < width:  # the keys beside the drawing
            side = [line[: width - grid_width - 1] for line in legend]
            rows = max(len(grid), min(len(side), height - 1))
            grid += [""] * (rows - len(grid))
            side += [""] * (rows - len(side))
            grid = [f"{grid[i]:<{grid_width}} {side[i]}".rstrip() for i in range(rows)]
        text = Text("\n".join(grid))
        text.highlight_regex(r"#+", "bold yellow")
        text.highlight_regex(r"@", "bold white on blue")
        ahead = " → ".join(route.path) if route is not None else "no route"
        if len(ahead) > width - 1 and route is not None:  # the destination matters most: kept
            ahead = f"{ahead[: width - 4 - len(route.path[-1])]}… {route.path[-1]}"
        text.append("\n" + ahead[: width - 1], style="dim")
        if text.plain != self._drawn:  # the robot moved a whole cell, or the route changed
            self._drawn = text.plain
            self.update(text, layout=False)

    def _ahead(self, view: RobotView) -> Route | None:
        """The job's route from the hallway the robot is in (or its last junction) on."""
        job = view.job
        path = [j for j in view.path if j in self.tmap.junctions]
        if job is None or len(path) < 2:
            return None
        hallway = view.telemetry.get("hallway")
        start = hallway[0] if isinstance(hallway, list) and hallway else job.get("last_junction")
        ahead = path[path.index(start) :] if start in path else path
        return Route(ahead[0], ahead[-1], tuple(ahead), (), None, None)


class TreePanel(Static):
    """py_trees' unicode view of the robot's tree, only the branches ticked, running lines lit."""

    DEFAULT_CSS = "TreePanel { text-wrap: nowrap; text-overflow: ellipsis; }"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._shown: tuple[Any, ...] | None = ()  # not None: "no robot" is drawn on the first show
        self.tip: str | None = None
        self._view: RobotView | None = None

    def on_resize(self) -> None:
        self.show(self._view)

    def show(self, view: RobotView | None) -> None:
        self._view = view
        key = None if view is None else (id(view.tree_nodes), view.tree_status, self.content_size.height)
        if key == self._shown:
            return
        self._shown = key
        tree = view.tree() if view is not None else None
        if tree is None:
            self.tip = None
            self.update(Text("no tree yet", style="dim"))
            return
        self.tip = (view.tip if view is not None else None) or snapshot.tip_name(tree)
        lines = [_half_indent(line) for line in Text.from_ansi(snapshot.view(tree)).split()]
        # Taller than the panel: the part down to the tip, which is what the robot is doing.
        running = [i for i, line in enumerate(lines) if "[*]" in line.plain]
        height = max(self.content_size.height, 3)
        if len(lines) > height and running:
            start = max(0, min(running[-1] + 2 - height, len(lines) - height)) + 1
            lines = [Text(f"… {start} lines above", style="dim"), *lines[start : start + height - 1]]
        text = Text()
        for line in lines:
            if "[*]" in line.plain:
                line.stylize("bold green")
            elif "[✕]" in line.plain:
                line.stylize("red")
            text.append_text(line)
            text.append("\n")
        text.rstrip()
        text.no_wrap = True
        text.overflow = "ellipsis"
        self.update(text, layout=False)


def _half_indent(line: Text) -> Text:
    """py_trees indents four spaces a level; two fit a deep tree in a narrow panel."""
    indent = len(line.plain) - len(line.plain.lstrip(" "))
    return line[indent - indent // 2 :]


#: How the state's ``charging`` reads in the battery line.
CHARGING_WORDS = {
    "not_charging": "",
    "reconditioning": "reconditioning",
    "full_charging": "charging",
    "trickle_charging": "trickle charge",
    "waiting": "waiting to charge",
    "fault": "CHARGING FAULT",
}


#: A sparkline's eight levels, low to high.
BARS = "▁▂▃▄▅▆▇█"
#: The samples a sparkline spans (telemetry comes 4 a second: the last 15 s).
SPARK_SAMPLES = 60


def sparkline(series: Sequence[float], width: int) -> str:
    """The last SPARK_SAMPLES of ``series`` in ``width`` columns, each the mean of its samples,
    scaled between the lowest and highest shown (Textual's Sparkline, drawn as one line of text)."""
    values = list(series)[-SPARK_SAMPLES:]
    if not values or width <= 0:
        return ""
    columns = min(width, len(values))
    means = [
        sum(chunk) / len(chunk)
        for i in range(columns)
        if (chunk := values[i * len(values) // columns : (i + 1) * len(values) // columns])
    ]
    low, high = min(means), max(means)
    if high - low <= 0:
        return BARS[0] * len(means)
    return "".join(BARS[min(len(BARS) - 1, int((m - low) / (high - low) * len(BARS)))] for m in means)


class SensorsPanel(Static):
    """IR ranges, the wall estimate and the strongest beacons, each its latest value and a
    sparkline; the battery in words. One widget, redrawn whole when telemetry or state comes:
    a row of widgets each was most of the dashboard's drawing time."""

    DEFAULT_CSS = "SensorsPanel { height: 8; text-wrap: nowrap; }"  # six rows and the border
    BEACONS = 2
    LABEL = 18  # "IR front  0.172m" and a space

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._shown: tuple[Any, ...] | None = None
        self._view: RobotView | None = None

    def on_resize(self) -> None:
        self._shown = None
        self.show(self._view)

    def show(self, view: RobotView | None) -> None:
        # The model replaces telemetry and state whole on each message: same objects, same news.
        width = self.content_size.width
        key = None if view is None else (view.robot, id(view.telemetry), id(view.state), width)
        if view is None or key == self._shown:
            return
        self._shown, self._view = key, view
        t = view.telemetry
        ir = t.get("ir_m") or [None, None]
        rows = [
            self._row("IR front", ir[0] if ir else None, view.ir_front, "m", width),
            self._row("IR rear", ir[1] if len(ir) > 1 else None, view.ir_rear, "m", width),
            self._row("wall", t.get("wall_m"), view.wall, "m", width),
        ]
        heard = t.get("beacons") or {}
        strongest = sorted(heard, key=lambda b: -heard[b])[: self.BEACONS]
        for i in range(self.BEACONS):
            name = strongest[i] if i < len(strongest) else None
            series: Sequence[float] = view.beacons.get(name, []) if name else []
            rows.append(
                self._row((name or "beacon")[:8], heard.get(name) if name else None, series, "dB", width)
            )
        state = view.state
        fraction = state.get("battery_fraction")
        charging = CHARGING_WORDS.get(str(state.get("charging")), "")
        volts = t.get("battery_v")
        battery = f"battery {fraction:.0%}" if isinstance(fraction, int | float) else "battery ?"
        if isinstance(volts, int | float):
            battery += f" {volts:.1f}V"
        battery += " docked," if state.get("docked") else ""
        battery += f" {charging}"
        text = Text("\n").join([*rows, Text(battery.rstrip(" ,"))])
        self.update(text, layout=False)

    def _row(self, label: str, value: Any, series: Sequence[float], unit: str, width: int) -> Text:
        reading = f"{value:.3f}" if unit == "m" and isinstance(value, int | float) else None
        if unit == "dB" and isinstance(value, int | float):
            reading = f"{value:.0f}"
        row = Text(f"{label:<9}{reading or '–':>6}{unit if reading else ''}".ljust(self.LABEL))
        row.append(sparkline(series, width - self.LABEL), style="green")
        return row

    def lines(self) -> list[str]:
        """What the panel shows, line by line (the tests read it)."""
        return str(self.content).split("\n")


#: How each job state is shown in the jobs table.
JOB_STYLES = {"failed": "red", "delivered": "green", "paused": "yellow", "running": "bold"}


class JobsPanel(DataTable[str | Text]):
    """Every job heard of, newest first (the last 50). A job whose state changed has its cells
    updated in place; the table is rebuilt only when jobs come or go (a rebuild lays the screen out
    again)."""

    def on_mount(self) -> None:
        self.cursor_type = "none"
        for column in ("job", "to", "state", "why"):
            self.add_column(column, key=column)
        self._shown: Any = None
        self._ids: list[int] = []

    def show(self, view: RobotView | None) -> None:
        jobs = view.jobs if view is not None else {}
        key = tuple((i, j.get("state"), j.get("reason")) for i, j in jobs.items())
        if key == self._shown:
            return
        self._shown = key
        ids = sorted(jobs, reverse=True)[:50]
        if ids == self._ids:
            for job_id in ids:
                _, _, state, why = self._cells(jobs[job_id], job_id)
                self.update_cell(str(job_id), "state", state)
                self.update_cell(str(job_id), "why", why)
            return
        self._ids = ids
        self.clear()
        for job_id in ids:
            self.add_row(*self._cells(jobs[job_id], job_id), key=str(job_id))

    @staticmethod
    def _cells(job: Any, job_id: int) -> tuple[Text, Text, Text, Text]:
        # Text, not str: a str cell is read as markup, and these are the robot's words.
        state = str(job.get("state"))
        return (
            Text(str(job_id)),
            Text(str(job.get("destination"))),
            Text(state, style=JOB_STYLES.get(state, "")),
            Text(str(job.get("reason") or "")),
        )


class EventLog(RichLog):
    """The robot's events and faults in words, as they come."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(max_lines=500, wrap=False, markup=False, **kwargs)
        self._robot: str | None = None
        self._count = 0

    def show(self, view: RobotView | None) -> None:
        if view is None:
            return
        if view.robot != self._robot:
            self.clear()
            self._robot, self._count = view.robot, 0
        new = min(view.logged - self._count, len(view.log))
        if new > 0:
            for line in list(view.log)[-new:]:
                self.write(self._text(line))
        self._count = view.logged

    @staticmethod
    def _text(line: LogLine) -> Text:
        text = Text(f"{clock_text(line.t)} ", style="dim")
        text.append(line.text, style=LEVEL_STYLES.get(line.level, ""))
        return text
