"""A working day: ``robots`` robots in one simulated world under the dispatcher, requests arriving
at random over the stations, people in the tunnels (``mailbot bench shift``).

Every part is the one that runs for real. Each robot is the service ``mailbot run`` runs
(``Service``, with its stack from the composition root and its VDA 5050 order logic), over a
``SimRobot`` in the shared world, on a ``LockstepClock``. The dispatcher is ``Dispatcher`` on an
SQLite file. Only the broker is left out: their VDA 5050 messages go from one to the other in
the process, as bytes, exactly as they would go through it.

Each tick (15 ms of simulated time) the world steps everything to the tick's time, every
service steps, and the dispatcher takes what the robots reported; it assigns twice a second.
Requests arrive as a Poisson process of ``requests_per_hour`` over the shift, from one station to
another drawn uniformly, all from the seed. After the shift's hours the day runs on until every
request has ended, or ``GRACE_S`` more.
"""

from __future__ import annotations

import datetime as dt
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import select

from mailbot.clock import LockstepClock, SimClock
from mailbot.config import Config
from mailbot.dispatch.database import open_database
from mailbot.dispatch.dispatcher import Dispatcher
from mailbot.dispatch.models import Assignment, AuditEvent, Request, RequestSource, RequestState
from mailbot.dispatch.requests import add_request
from mailbot.fleet_simulation import robot_rng
from mailbot.messages import ChargingState
from mailbot.runner import PERIOD_S
from mailbot.service import schema
from mailbot.service.jobs import JobStore
from mailbot.service.memory import Place
from mailbot.service.service import Service
from mailbot.sim.robot import SensorNoise, SimRobot
from mailbot.sim.station import station_start
from mailbot.simulation import simulated_world
from mapping.model import TunnelMap

#: The day's clock starts here (Unix seconds): the messages' timestamps need a date.
EPOCH = 1_790_000_000.0
#: How often the dispatcher assigns (simulated seconds), as ``mailbot dispatch`` does.
DISPATCH_EVERY_S = 0.5
#: After the shift, the day runs on this long at most for the requests still open.
GRACE_S = 2 * 3600.0
#: A robot below this charge off a dock at the end of the day is stranded.
STRANDED_BELOW = 0.05


@dataclass(frozen=True, slots=True)
class ShiftPlan:
    robots: int
    hours: float
    requests_per_hour: float
    pedestrians: int = 0
    crowd: str = "calm"
    seed: int = 0
    noise: SensorNoise = SensorNoise.NOMINAL
    dwell_s: float = 20.0
    #: Each robot's charge at the start of the day (a share of a full battery).
    charge_fraction: float = 1.0


class _Link:
    """A service's broker link inside the day: its VDA 5050 state to the dispatcher, the
    dispatcher's orders to it; the dashboard's topics go nowhere (nobody watches)."""

    online = True

    def __init__(self, serial: str, deliver: Callable[[str, bytes], None]) -> None:
        self.serial = serial
        self.inbox: list[tuple[str, bytes]] = []
        self._deliver = deliver

    def commands(self) -> list[schema.Command]:
        return []

    def fleet_messages(self) -> list[tuple[str, bytes]]:
        taken, self.inbox = self.inbox, []
        return taken

    def publish_fleet(self, name: str, payload: bytes) -> None:
        if name == "state":
            self._deliver(self.serial, payload)

    def publish_state(self, payload: bytes) -> None:
        pass

    def publish_telemetry(self, payload: bytes) -> None:
        pass

    def publish_event(self, payload: bytes) -> None:
        pass

    def publish_tree(self, payload: bytes) -> None:
        pass

    def publish_tree_status(self, payload: bytes) -> None:
        pass


@dataclass(slots=True)
class _Member:
    serial: str
    robot: SimRobot
    service: Service
    link: _Link
    charging_s: float = 0.0
    busy_s: float = 0.0
    #: (start, end, what) spans for the timeline: "order", "charging".
    spans: list[tuple[float, float, str]] = field(default_factory=list)
    _open: dict[str, float] = field(default_factory=dict)

    def mark(self, what: str, on: bool, t: float) -> None:
        if on and what not in self._open:
            self._open[what] = t
        elif not on and what in self._open:
            self.spans.append((self._open.pop(what), t, what))

    def close(self, t: float) -> None:
        for what in list(self._open):
            self.mark(what, False, t)


def start_places(tmap: TunnelMap) -> list[str]:
    """Where a shift's robots start, robot i at the i-th: on the docks, then at the other
    stations (in the lane, facing down their first hallway), one robot to a place."""
    docks = sorted(j.id for j in tmap.junctions.values() if j.dock)
    return docks + sorted(j.id for j in tmap.junctions.values() if j.station and not j.dock)


def arrivals(plan: ShiftPlan, stations: list[str]) -> list[tuple[float, str, str]]:
    """The day's requests: (time, origin, destination), a Poisson process from the seed."""
    rng = np.random.default_rng(plan.seed + 30_000)
    out: list[tuple[float, str, str]] = []
    t, end = 0.0, plan.hours * 3600.0
    while plan.requests_per_hour > 0:
        t += float(rng.exponential(3600.0 / plan.requests_per_hour))
        if t >= end:
            break
        a, b = rng.choice(len(stations), size=2, replace=False)
        out.append((t, stations[int(a)], stations[int(b)]))
    return out


def run_shift(
    tmap: TunnelMap,
    plan: ShiftPlan,
    *,
    config: Config | None = None,
    progress: Callable[[float, float, int, int], None] | None = None,
    requests: list[tuple[float, str, str]] | None = None,
) -> dict[str, Any]:
    """The day, and its report (:func:`_report`). ``progress(sim_s, total_s, ended, requests)``
    is called every simulated minute. ``requests`` replaces the day's random ones with these
    (time, origin, destination), for a scenario of one's own."""
    config = config or Config()
    stations = sorted(j.id for j in tmap.junctions.values() if j.station)
    if plan.robots < 1:
        raise ValueError("a shift needs at least one robot")
    if not any(j.dock for j in tmap.junctions.values()):
        raise ValueError("the map has no docks for the robots to start on")
    places = start_places(tmap)
    if plan.robots > len(places):
        raise ValueError(f"{plan.robots} robots, but the map has only {len(places)} places to start them at")
    world = simulated_world(
        tmap, config, seed=plan.seed, noise=plan.noise, pedestrians=plan.pedestrians, crowd=plan.crowd
    )
    clock = SimClock()

    def wall() -> float:
        return EPOCH + clock.now()

    wall0, cpu0 = time.perf_counter(), time.process_time()
    with tempfile.TemporaryDirectory(prefix="mailbot-shift-") as tmp:
        db = open_database(f"sqlite:///{Path(tmp) / 'dispatch.sqlite3'}")
        members: dict[str, _Member] = {}
        dispatcher = Dispatcher(
            db,
            tmap,
            lambda serial, name, payload: members[serial].link.inbox.append((name, payload)),
            now=wall,
        )
        stores: list[JobStore] = []
        try:
            for i in range(plan.robots):
                serial = f"mb-{i + 1}"
                at = places[i]
                start, facing = station_start(tmap, world.geometry, at, config)
                cfg = replace(
                    config,
                    service=replace(
                        config.service, robot_id=serial, station_dwell_s=plan.dwell_s, fleet=True
                    ),
                )
                robot_clock = LockstepClock(clock)
                robot = SimRobot(
                    world,
                    robot_clock,
                    robot_rng(plan.seed, i),
                    start=start,
                    config=cfg,
                    noise=plan.noise,
                    charge_fraction=plan.charge_fraction,
                )
                jobs = JobStore.open(Path(tmp) / f"{serial}.sqlite", now=wall)
                stores.append(jobs)
                link = _Link(serial, dispatcher.on_state)
                service = Service(
                    robot,
                    robot_clock,
                    cfg,
                    tmap,
                    jobs,
                    at=Place(station=at, facing=facing),
                    link=link,
                    ir_profile=robot.ir_profile,
                    wall=wall,
                    namespace=f"/{serial}",
                )
                members[serial] = _Member(serial, robot, service, link)
            due = sorted(requests) if requests is not None else arrivals(plan, stations)
            total_s = plan.hours * 3600.0
            next_request, next_dispatch, next_progress = 0, 0.0, 0.0
            open_requests = 0
            while True:
                now = clock.now()
                while next_request < len(due) and due[next_request][0] <= now:
                    _, origin, destination = due[next_request]
                    with db.transaction() as session:
                        add_request(
                            session,
                            tmap,
                            origin,
                            destination,
                            sender="shift",
                            recipient="shift",
                            actor="bench",
                            source=RequestSource.CLI,
                            now=dt.datetime.fromtimestamp(wall(), dt.UTC),
                        )
                    next_request += 1
                world.advance_to(now)
                for member in members.values():
                    member.service.step()
                    frame = member.service.frame
                    # Charging: taking charge on a dock (a full battery's trickle is standing by).
                    charging = frame is not None and frame.base.charging_state is ChargingState.FULL_CHARGING
                    order = member.service.fleet.busy
                    member.charging_s += PERIOD_S if charging else 0.0
                    member.busy_s += PERIOD_S if order else 0.0
                    member.mark("charging", charging, now)
                    member.mark("order", order, now)
                if now >= next_dispatch:
                    dispatcher.step()
                    next_dispatch = now + DISPATCH_EVERY_S
                if now >= next_progress:
                    next_progress = now + 60.0
                    open_requests = _open(db)
                    if progress is not None:
                        progress(now, total_s, next_request - open_requests, len(due))
                    if now >= total_s and next_request >= len(due) and open_requests == 0:
                        break
                    if now >= total_s + GRACE_S:
                        break
                clock.advance(PERIOD_S)
            for member in members.values():
                member.close(clock.now())
            report = _report(db, plan, members, world, day_s=clock.now())
            report["wall_s"] = round(time.perf_counter() - wall0, 1)
            # The figure to compare between runs: other work on the cores stretches it far less
            # than the wall time (docs/fleet.md).
            report["cpu_s"] = round(time.process_time() - cpu0, 1)
        finally:
            for jobs in stores:
                jobs.close()
            db.close()
    return report


def _open(db: Any) -> int:
    with db.transaction() as session:
        return len(
            session.scalars(
                select(Request.id).where(
                    Request.state.in_([RequestState.QUEUED, RequestState.ASSIGNED, RequestState.UNDERWAY])
                )
            ).all()
        )


def _percentiles(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"p50": None, "p95": None, "max": None}
    p50, p95 = np.percentile(values, [50, 95])
    return {"p50": round(float(p50), 1), "p95": round(float(p95), 1), "max": round(max(values), 1)}


def _report(
    db: Any, plan: ShiftPlan, members: dict[str, _Member], world: Any, *, day_s: float
) -> dict[str, Any]:
    with db.transaction() as session:
        requests = session.scalars(select(Request).order_by(Request.id)).all()
        events = session.scalars(select(AuditEvent).order_by(AuditEvent.id)).all()
        assignments = session.scalars(select(Assignment)).all()
        picked = {e.request_id: e.t for e in events if e.action == "request.pickup"}
        delivered_t = {e.request_id: e.t for e in events if e.action == "request.delivered"}
        waits = [(picked[r.id] - r.created_t).total_seconds() for r in requests if r.id in picked]
        times = [(delivered_t[r.id] - r.created_t).total_seconds() for r in requests if r.id in delivered_t]
        states: dict[str, int] = {}
        for r in requests:
            states[r.state.value] = states.get(r.state.value, 0) + 1
        by_robot: dict[str, int] = {}
        for a in assignments:
            if a.state.value == "done":
                by_robot[a.robot_serial] = by_robot.get(a.robot_serial, 0) + 1
        per_request = _per_request(requests, events, assignments)
    robots = []
    for serial, m in members.items():
        frame = m.service.frame
        charge = frame.base.battery_fraction if frame is not None else None
        on_dock = frame is not None and frame.base.home_base
        stranded = m.service.fleet.stuck or (charge is not None and charge < STRANDED_BELOW and not on_dock)
        robots.append(
            {
                "robot": serial,
                "delivered": by_robot.get(serial, 0),
                "utilisation": round(m.busy_s / day_s, 3) if day_s > 0 else None,
                "charging_s": round(m.charging_s, 1),
                "battery_fraction": round(charge, 3) if charge is not None else None,
                "on_dock": bool(on_dock),
                "stranded": bool(stranded),
                "collisions": m.robot.collisions,
                "person_contacts": m.robot.person_contacts,
                "spans": [(round(a, 1), round(b, 1), what) for a, b, what in m.spans],
            }
        )
    return {
        "robots": plan.robots,
        "hours": plan.hours,
        "requests_per_hour": plan.requests_per_hour,
        "pedestrians": plan.pedestrians,
        "crowd": plan.crowd,
        "seed": plan.seed,
        "requests": len(requests),
        "states": states,
        "delivered": states.get("delivered", 0),
        "wait_s": _percentiles(waits),
        "delivery_s": _percentiles(times),
        "robots_stranded": sum(r["stranded"] for r in robots),
        "robot_contacts": world.robot_contacts,
        "person_contacts": sum(r["person_contacts"] for r in robots),
        "collisions": sum(r["collisions"] for r in robots),
        "day_s": round(day_s, 1),
        "per_robot": robots,
        "per_request": per_request,
    }


def _per_request(requests: Any, events: Any, assignments: Any) -> list[dict[str, Any]]:
    """Each request's day, to trace a figure back to the requests behind it: where from and to,
    the robots its assignments went to (in order; more than one after a requeue), its end state
    and why it failed (``reason``, None otherwise), and when it was made, assigned, picked up and
    delivered, in seconds of the day."""

    def day_s(t: dt.datetime | None) -> float | None:
        return round(t.timestamp() - EPOCH, 1) if t is not None else None

    first: dict[tuple[int, str], dt.datetime] = {}
    for e in events:
        if e.request_id is not None:
            first.setdefault((e.request_id, e.action), e.t)
    robots: dict[int, list[str]] = {}
    for a in sorted(assignments, key=lambda a: a.id):
        robots.setdefault(a.request_id, []).append(a.robot_serial)
    return [
        {
            "request": r.id,
            "from": r.origin,
            "to": r.destination,
            "robots": robots.get(r.id, []),
            "state": r.state.value,
            "reason": r.reason,
            "requested_s": day_s(r.created_t),
            "assigned_s": day_s(first.get((r.id, "request.assign"))),
            "picked_up_s": day_s(first.get((r.id, "request.pickup"))),
            "delivered_s": day_s(first.get((r.id, "request.delivered"))),
        }
        for r in requests
    ]
