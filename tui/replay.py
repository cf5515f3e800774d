"""``mailbot dash --replay FILE.jsonl``: a ``mailbot sim --record`` file played back on the dashboard.

Each record line becomes the messages a live robot would have published at that tick (telemetry,
the tree's statuses, state and events; docs/mqtt.md), from what the line holds: the blackboard,
the tree's shape and statuses (``trees.snapshot``) and the battery. The player runs on a thread of
its own at ``speed`` times the recorded pace; pause, step, seek and speed are asked of it from the
app. Seeking back starts the views afresh and replays up to the tick sought, at once.
"""

from __future__ import annotations

import bisect
import json
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from mailbot.errors import MailbotError
from tui.model import Incoming
from tui.sources import Inbox

ROBOT = "replay"
SPEEDS = (0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0)


def load(path: Path) -> list[dict[str, Any]]:
    """The record's lines, each checked for what a replay needs; a bad line is one error naming it."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise MailbotError(f"{path}: cannot read the record: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise MailbotError(f"{path}: not a record: not UTF-8 text ({exc.reason})") from None
    records: list[dict[str, Any]] = []
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except (ValueError, RecursionError):
            raise MailbotError(
                f"{path}:{number}: not a JSON object (is this a `mailbot sim --record` file?)"
            ) from None
        problem = _problem(record, first=not records)
        if problem:
            raise MailbotError(f"{path}:{number}: {problem}")
        if records and record["t"] < records[-1]["t"]:
            raise MailbotError(f"{path}:{number}: t {record['t']} goes back from {records[-1]['t']}")
        records.append(record)
    if not records:
        raise MailbotError(f"{path}: the record is empty")
    return records


def _problem(record: object, *, first: bool) -> str | None:
    if not isinstance(record, dict):
        return "not a JSON object"
    t = record.get("t")
    if not isinstance(t, int | float) or isinstance(t, bool) or not abs(t) <= 1e9:
        return "no time t in seconds"
    if first and not isinstance(record.get("tree"), list):
        return "the first line has no tree shape (recorded before mailbot 0.1's dashboard?)"
    if not isinstance(record.get("tree_status"), str):
        return "no tree_status"
    if not isinstance(record.get("blackboard"), dict):
        return "no blackboard"
    return None


def _get(mapping: Any, *path: str) -> Any:
    for key in path:
        if not isinstance(mapping, Mapping):
            return None
        mapping = mapping.get(key)
    return mapping


def _outcome_text(outcome: Any) -> str | None:
    """A recorded ``keys.Outcome`` (its fields) as the run reports it: ``stuck: 7 collisions``."""
    if not isinstance(outcome, Mapping):
        return None
    reason, detail = outcome.get("reason"), outcome.get("detail")
    return f"{reason}: {detail}" if reason and detail else (str(reason) if reason else None)


class RecordPlayer:
    """The messages of each record, in order, with what changed since the last one."""

    def __init__(self, records: list[dict[str, Any]]) -> None:
        self.records = records
        self.start_over()

    def start_over(self) -> None:
        self._junctions = 0
        self._outcome: Any = None
        self._route: Any = None
        self._run = 0  # a service's record holds one run per job (and drive to a dock)

    def messages(self, index: int, received: float) -> list[Incoming]:
        record = self.records[index]
        board = record["blackboard"]
        t = float(record["t"])
        out: list[Incoming] = []

        def put(topic: str, payload: dict[str, Any]) -> None:
            out.append(Incoming(ROBOT, topic, {"t": t, "sim_t": t, **payload}, received))

        route = board.get("/route/plan") or {}
        if index == 0:
            put("connection", {"serialNumber": ROBOT, "connectionState": "ONLINE"})
        if "tree" in record:
            put("tree", {"nodes": record["tree"]})
        put("tree_status", {"status": record["tree_status"], "tip": None})
        pose = board.get("/perception/pose") or {}
        perception = board.get("/perception/state") or {}
        wall = perception.get("wall") or {}
        visible = bool(wall.get("visible"))
        put(
            "telemetry",
            {
                "x_m": pose.get("x"),
                "y_m": pose.get("y"),
                "heading_rad": pose.get("heading"),
                "speed_mps": _get(record, "command", "linear_mps"),
                "wall_m": wall.get("distance_m") if visible else None,
                "wall_angle_rad": wall.get("angle_rad") if visible else None,
                "ir_m": perception.get("ir_m") or [None, None],
                "beacons": {
                    str(b.get("beacon")): b.get("rssi_dbm")
                    for b in perception.get("beacons") or []
                    if isinstance(b, Mapping)
                },
                "hallway": pose.get("hallway"),
                "leg": board.get("/route/leg"),
            },
        )
        new_run = index == 0 or "tree" in record  # each run has its own tree (a service's record)
        if new_run:
            self._junctions = 0
            self._outcome = None
            self._run += 1
        junctions = board.get("/route/junctions") or []
        for report in junctions[self._junctions :]:
            if isinstance(report, Mapping):
                put("events", {"kind": "junction", "detail": {"passed": report.get("junction"), **report}})
        self._junctions = len(junctions)
        outcome = board.get("/mission/outcome")
        delivered = _get(outcome, "delivered")
        job = {
            "id": self._run,
            "origin": route.get("origin"),
            "destination": route.get("destination"),
            "state": "running" if outcome is None else ("delivered" if delivered else "failed"),
            "reason": _outcome_text(outcome),
            "leg": board.get("/route/leg"),
            "last_junction": None,
        }
        if new_run or route.get("path") != self._route:  # a run's start, or a replan
            self._route = route.get("path")
            put("events", {"kind": "job", "detail": {"job": job, "path": route.get("path") or []}})
        if outcome != self._outcome and outcome is not None:
            put("events", {"kind": "job", "detail": {"job": job}})
        self._outcome = outcome
        battery = record.get("battery") or {}
        put(
            "state",
            {
                "robot": ROBOT,
                "activity": "delivering" if outcome is None else "idle",
                "mode": "full",
                "battery_fraction": battery.get("fraction"),
                "charging": battery.get("charging", "unknown"),
                "docked": bool(battery.get("docked")),
                "job": job,
                "queued": 0,
                "faults": [],
            },
        )
        return out


class ReplaySource:
    """Plays ``records`` into the inbox; ``commands`` is False: a replay takes none."""

    commands = False

    def __init__(self, path: Path, records: list[dict[str, Any]], *, speed: float = 1.0) -> None:
        self.path = path
        self.player = RecordPlayer(records)
        self.records = records
        self.speed = speed
        self.playing = True
        self.index = -1  # the last record played
        self._inbox: Inbox | None = None
        self._lock = threading.Condition()
        self._closed = False
        self._moved = False  # a step or a seek: the pace starts again from the record shown
        self._thread: threading.Thread | None = None

    @property
    def description(self) -> str:
        t = self.records[max(self.index, 0)]["t"]
        state = "▶" if self.playing else "⏸"
        return f"replay {self.path.name} {state} {t:.1f}/{self.records[-1]['t']:.1f} s ×{self.speed:g}"

    def start(self, inbox: Inbox) -> None:
        self._inbox = inbox
        self._thread = threading.Thread(target=self._run, name="mailbot-replay", daemon=True)
        self._thread.start()

    def send(self, robot: str, command: dict[str, Any]) -> str:
        raise MailbotError("a replay takes no commands")

    def close(self) -> None:
        with self._lock:
            self._closed = True
            self._lock.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=2)

    # -- the app's controls ---------------------------------------------------------------------

    def toggle(self) -> None:
        with self._lock:
            self.playing = not self.playing
            self._lock.notify_all()

    def step(self) -> None:
        """One record on, paused."""
        with self._lock:
            self.playing = False
            if self.index + 1 < len(self.records):
                self._emit(self.index + 1)
            self._moved = True
            self._lock.notify_all()

    def seek(self, seconds: float) -> None:
        """``seconds`` on (back when negative) from the record shown."""
        with self._lock:
            target_t = self.records[max(self.index, 0)]["t"] + seconds
            target = max(0, min(len(self.records) - 1, self._index_at(target_t)))
            if target < self.index:
                self.player.start_over()
                self._put(Incoming(None, "reset", {}, time.time()))
                self.index = -1
            while self.index < target:
                self._emit(self.index + 1)
            self._moved = True
            self._lock.notify_all()

    def faster(self, steps: int = 1) -> None:
        with self._lock:
            at = min(range(len(SPEEDS)), key=lambda i: abs(SPEEDS[i] - self.speed))
            self.speed = SPEEDS[max(0, min(len(SPEEDS) - 1, at + steps))]
            self._lock.notify_all()

    # -- the player's thread --------------------------------------------------------------------

    def _index_at(self, t: float) -> int:
        return bisect.bisect_right([r["t"] for r in self.records], t) - 1

    def _emit(self, index: int) -> None:
        for message in self.player.messages(index, time.time()):
            self._put(message)
        self.index = index

    def _put(self, message: Incoming) -> None:
        if self._inbox is not None:
            self._inbox.put(message)

    def _run(self) -> None:
        with self._lock:
            self._emit(0)
            anchor_wall, anchor_t = time.monotonic(), self.records[0]["t"]
            speed = self.speed
            while not self._closed:
                if not self.playing or self.index + 1 >= len(self.records):
                    self._lock.wait(0.5)
                    anchor_wall, anchor_t, speed = time.monotonic(), self.records[self.index]["t"], self.speed
                    continue
                if speed != self.speed or self._moved:
                    self._moved = False
                    anchor_wall, anchor_t, speed = time.monotonic(), self.records[self.index]["t"], self.speed
                due = anchor_wall + (self.records[self.index + 1]["t"] - anchor_t) / speed
                wait = due - time.monotonic()
                if wait > 0:
                    self._lock.wait(min(wait, 0.5))
                    continue
                self._emit(self.index + 1)
