"""The service's loop: jobs one after another, each a run of the runner, with the broker alongside.

``Service.step()`` is one 15 ms tick. While a run is under way it is the runner's tick (read,
perceive, tree, safety, drive); between runs the robot is read (so the driver's watchdogs run)
and stands still, in Passive so that it charges on a dock. Each tick also takes the commands that
arrived (MQTT, or jobs another process put in the job file), and publishes state and telemetry
at their rates. Everything the service knows about a job is written to the job file as it
changes, so a killed service finds its jobs on restart: a job that was running is paused, with
its leg and last junction, until a ``resume`` (docs/service.md).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from mailbot.clock import Clock, SimClock
from mailbot.config import Config, give_way_rank
from mailbot.errors import MailbotError
from mailbot.fleet.factsheet import factsheet_message
from mailbot.fleet.messages import Node
from mailbot.fleet.vda5050 import Headers, encode
from mailbot.ir import IrProfile
from mailbot.messages import STOP, OiMode, PerceptionState, SensorFrame
from mailbot.runner import PERIOD_S, Recorder, Robot
from mailbot.service import schema
from mailbot.service.faults import FaultWatch
from mailbot.service.fleet_agent import STATE_EVERY_S, FleetAgent
from mailbot.service.jobs import Job, JobState, JobStore, station_id
from mailbot.service.memory import Place, remember_estop, remember_place, remembered_estop
from mailbot.service.reporting import Link, Reporter
from mailbot.service.schema import Activity
from mailbot.stack import build_stack, time_limit_s, tree_context
from mapping.errors import UserError
from mapping.geometry import dock_start
from mapping.model import TunnelMap
from mapping.planner import Route, plan, plan_from_hallway
from trees import snapshot
from trees.keys import OutcomeReason

log = logging.getLogger("mailbot.service")

#: The job file is polled for jobs other processes added this often (seconds).
JOB_POLL_S = 0.5


@dataclass(slots=True)
class _Run:
    """One drive of the runner: to a job's destination, or to a dock."""

    route: Route
    job: int | None
    deadline_t: float
    leg: int = 0
    #: The stop of the dispatcher's order this run drives to (None: a job's run, or a dock's).
    stop: Node | None = None


def _from(command: schema.Command) -> str:
    return f" (id {command.request_id})" if command.request_id else ""


def _said(done: dict[str, Any]) -> str:
    """What a command did, for the log: ``job 3 to Canal``, ``estop True``."""
    parts = []
    for key, value in done.items():
        said = f"{value.get('id')} to {value.get('destination')}" if isinstance(value, dict) else value
        parts.append(f"{key} {said}")
    return ", ".join(parts) or "done"


class Service:
    def __init__(
        self,
        robot: Robot,
        clock: Clock,
        config: Config,
        tmap: TunnelMap,
        jobs: JobStore,
        *,
        at: Place,
        link: Link | None = None,
        ir_profile: IrProfile | None = None,
        recorder: Recorder | None = None,
        wall: Callable[[], float] = time.time,
        namespace: str = "",
    ) -> None:
        """``ir_profile`` is the sensor model the robot's readings follow (default the config's);
        ``recorder`` writes the runs' ticks (``mailbot run --record``, replayed by ``mailbot dash``);
        ``wall`` gives the Unix time the messages are stamped with; ``namespace`` keeps this
        robot's blackboard apart from other services' in the process (``build_stack``)."""
        self.robot = robot
        self.clock = clock
        self.config = config
        self.tmap = tmap
        self.jobs = jobs
        self.link = link
        self.place = at
        remember_place(jobs, at)
        self.stack = build_stack(
            robot,
            clock,
            tree_context(tmap, config, give_way_rank=give_way_rank(config.service.robot_id)),
            config,
            ir_profile=ir_profile,
            recorder=recorder,
            namespace=namespace,
        )
        self.runner = self.stack.runner
        self.perception = self.stack.perception
        self.localiser = self.stack.localiser
        self.run: _Run | None = None
        self.paused = False
        self.estop = remembered_estop(jobs)
        self.runner.estop = self.estop
        self.frame: SensorFrame | None = None
        self.sensed: PerceptionState | None = None
        self.faults = FaultWatch()
        self._idle_mode: OiMode | None = None
        self._next_job_poll_t = -math.inf
        self.reporter = Reporter(
            link,
            config.service.robot_id,
            config.service.telemetry_hz,
            simulated=isinstance(clock, SimClock),
        )
        self._pose_known = False
        self._wall = wall
        #: The dispatcher's orders (VDA 5050), taken while no local job is under way.
        self.fleet = FleetAgent(
            tmap,
            Headers(config.service.robot_id),
            dwell_s=config.service.station_dwell_s,
            last_node_id=at.station or "",
        )
        self._next_fleet_state_t = -math.inf
        self._fleet_driving = False
        self._recover()
        self._tree_shown: object = None
        self._status_of: tuple[object, int] = (None, -1)  # the tree and tick the statuses are of
        self._status: tuple[str, str | None] = ("", None)

    # ------------------------------------------------------------------ the tick

    def step(self) -> None:
        now = self.clock.now()
        if self.frame is not None:  # not before the first reading: a job must know if it starts on a dock
            self._take_commands(now)
            self._take_orders(now)
        run = self.run
        if run is not None and not self.paused and not self.estop and not (run.stop and self.fleet.paused):
            self.frame = self.runner.tick()
            self.sensed = self.runner.perception_state
            self._follow(run)
        else:
            self.frame = self.robot.read()
            self.sensed = self.perception.update(self.frame)
            if run is not None:
                self.robot.drive(STOP)  # paused or e-stopped mid-run: hold still, in Full
            elif self._idle_mode is not OiMode.PASSIVE:
                self.robot.set_mode(OiMode.PASSIVE)
                self._idle_mode = OiMode.PASSIVE
            self.clock.sleep_until(self.frame.t + PERIOD_S)
        self._watch(self.frame)
        self._publish(self.clock.now())

    def _watch(self, frame: SensorFrame) -> None:
        began, ended = self.faults.update(frame)
        for fault in began:
            log.warning("fault %s: %s; %s", fault.code, fault.what, fault.do)
            self._event("fault", {**fault.as_dict(), "active": True})
        for fault in ended:
            log.info("fault %s cleared", fault.code)
            self._event("fault", {**fault.as_dict(), "active": False})
        if any(f.stops for f in (*began, *ended)):
            self.fleet.changed = True  # the dispatcher hears of it at once (FATAL errors)

    # ------------------------------------------------------------------ commands and jobs

    def _take_commands(self, now: float) -> None:
        if self.link is not None:
            for command in self.link.commands():
                # Every command is answered once: accepted (with what it did) or rejected (why).
                answer = {"id": command.request_id, "command": schema.command_name(command)}
                try:
                    done = self.execute(command)
                except UserError as exc:  # the robot's own refusals, and the planner's (no route)
                    log.warning("command %s refused: %s", answer["command"], exc)
                    self._event("rejected", {**answer, "reason": str(exc)})
                else:
                    log.info("command %s accepted%s: %s", answer["command"], _from(command), _said(done))
                    self._event("accepted", {**answer, **done})
        if now >= self._next_job_poll_t:
            self._next_job_poll_t = now + JOB_POLL_S
            self._follow_job_file()
            if (
                self.run is None
                and not self.paused
                and not self.estop
                and self.jobs.current() is None
                and not self.fleet.busy
            ):
                # A paused job (a restart's, an operator's) holds the queue until it is resumed
                # or cancelled: a person decides whether the mail on board goes on.
                job = self.jobs.next_queued()
                if job is not None:
                    self._start_job(job)

    def _take_orders(self, now: float) -> None:
        """The dispatcher's messages (VDA 5050), and the next stop of its order when one is due."""
        for name, payload in self.link.fleet_messages() if self.link is not None else ():
            if name == "order":
                job = self.jobs.current()
                busy = f"job {job.id}" if job is not None else None
                verdict = self.fleet.take_order(payload, now, busy_with=busy)
                if verdict is not None:
                    log.info("order: %s: %s", verdict.outcome, verdict.reason)
            else:
                self.fleet.take_instant_actions(payload)
        if self.fleet.cancelled:
            self.fleet.cancelled = False
            if self.run is not None and self.run.stop is not None:
                log.info("order %s cancelled: stopping", self.fleet.tracker.order_id)
                self._end_run()
        self.fleet.tick(now)
        if self.run is None and not self.paused and not self.estop:
            stop = self.fleet.next_stop()  # (cheap; the job file is asked only when a stop is due)
            if stop is not None and self.jobs.current() is None:
                log.info(
                    "order %s: to %s via %s", self.fleet.tracker.order_id, stop.node.node_id, stop.route.path
                )
                self._start_run(stop.route, job=None, stop=stop.node, dock_at_end=stop.dock)

    def _follow_job_file(self) -> None:
        """Take what another process (``mailbot jobs cancel|resume``) did to the current job."""
        run = self.run
        if run is not None and run.job is not None:
            job = self.jobs.get(run.job)
            if job is not None and job.state is JobState.CANCELLED:
                log.info("job %d cancelled from the job file", job.id)
                self._end_run()
                self._event("job", {"job": job.as_dict()})
            elif job is not None and job.state is JobState.RUNNING and self.paused:
                log.info("job %d resumed from the job file", job.id)
                self.paused = False
                self._event("job", {"job": job.as_dict()})
        elif run is None and not self.estop:
            job = self.jobs.current()
            if job is not None and job.state is JobState.RUNNING:  # resumed after a restart
                log.info("job %d resumed from the job file", job.id)
                self._start_job(job)

    def execute(self, command: schema.Command) -> dict[str, Any]:
        """Carry out one command, and say what it did (the ``accepted`` event's detail); a
        command that cannot be carried out raises ``UserError`` saying why."""
        if isinstance(command, schema.Deliver):
            destination = station_id(self.tmap, command.to)
            origin = station_id(self.tmap, command.from_) if command.from_ else None
            job = self.jobs.add(
                destination,
                origin=origin,
                request_id=command.request_id,
                sender=command.sender,
                recipient=command.recipient,
            )
            return {"job": job.as_dict()}
        if isinstance(command, schema.Cancel):
            return {"job": self._cancel(command.job)}
        if isinstance(command, schema.Pause):
            return {"job": self._pause()}
        if isinstance(command, schema.Resume):
            return {"job": self._resume()}
        if isinstance(command, schema.Estop):
            remember_estop(self.jobs, command.engaged)  # kept before it acts: a restart honours it
            self.estop = command.engaged
            self.runner.estop = command.engaged
            log.warning("e-stop %s", "engaged" if command.engaged else "released")
            return {"estop": command.engaged}
        return {"dock": self._dock(command.station)}

    def _cancel(self, job_id: int | None) -> int | None:
        """The job cancelled (None: a drive to a dock, for no job)."""
        current = self.jobs.current()
        target = job_id if job_id is not None else (current.id if current is not None else None)
        if target is None and self.run is not None and self.run.job is None:
            log.info("drive to %s cancelled", self.run.route.destination)
            self._end_run()
            return None
        if target is None:
            raise MailbotError("no job to cancel")
        job = self.jobs.transition(target, JobState.CANCELLED, reason="cancelled by command")
        log.info("job %d cancelled", job.id)
        self._event("job", {"job": job.as_dict()})
        if self.run is not None and self.run.job == target:
            self._end_run()
        return job.id

    def _pause(self) -> int:
        job = self.jobs.current()
        if job is None or self.run is None:
            raise MailbotError("nothing to pause: no delivery under way")
        if job.state is JobState.RUNNING:
            job = self.jobs.transition(job.id, JobState.PAUSED, reason="paused by command")
        self.paused = True
        self.robot.drive(STOP)
        self._event("job", {"job": job.as_dict()})
        return job.id

    def _resume(self) -> int:
        job = self.jobs.current()
        if job is None or job.state is not JobState.PAUSED:
            raise MailbotError("nothing to resume: no paused job")
        if self.estop:
            raise MailbotError("the e-stop is engaged: release it first")
        self.paused = False
        if self.run is None or self.run.job != job.id:  # paused by a restart: drive on from where it is
            self._start_job(job)
        else:
            job = self.jobs.transition(job.id, JobState.RUNNING, reason="resumed by command")
            self._event("job", {"job": job.as_dict()})
        return job.id

    def _dock(self, station: str | None) -> str:
        """The dock driven to (or already on)."""
        if self.run is not None:
            raise MailbotError(f"busy with job {self.run.job}: cancel it before docking")
        docks = {j for j in self.tmap.junctions if self.tmap.junctions[j].dock}
        if station is not None:
            target = station_id(self.tmap, station)
            if target not in docks:
                raise MailbotError(f"station {target!r} has no dock")
        else:
            if not docks:
                raise MailbotError("the map has no docks")
            target = min(docks, key=lambda d: self._route_to(d).length_m or math.inf)
        if self.place.station == target and self.frame is not None and self.frame.base.home_base:
            return target
        self._start_run(self._route_to(target), job=None)
        return target

    def _route_to(self, destination: str) -> Route:
        place = self.place
        if place.station is not None:
            return plan(self.tmap, place.station, destination)
        assert place.behind is not None and place.ahead is not None
        return plan_from_hallway(self.tmap, place.behind, place.ahead, destination)

    def _start_job(self, job: Job) -> None:
        stops = [s for s in (job.origin, job.destination) if s is not None]
        if self.place.station == stops[0] and len(stops) > 1:
            stops = stops[1:]
        if self.place.station == stops[-1] and len(stops) == 1:
            if job.state is not JobState.RUNNING:
                job = self.jobs.transition(job.id, JobState.RUNNING, reason="started")
            self._finish(job, delivered=True, reason="already at the destination")
            return
        # A pickup at ``origin`` comes first; the job's destination is the last stop.
        route = self._route_to(stops[0])
        if job.state is not JobState.RUNNING:
            job = self.jobs.transition(job.id, JobState.RUNNING, reason=f"driving to {route.destination}")
        log.info("job %d: %s → %s via %s", job.id, self.place.describe(), job.destination, route.path)
        self._event("job", {"job": job.as_dict(), "path": list(route.path)})
        self._start_run(route, job=job.id)

    def _start_run(
        self, route: Route, job: int | None, stop: Node | None = None, *, dock_at_end: bool = True
    ) -> None:
        if not self._pose_known:
            self._place_pose(route)
        self.stack.start(route, self.config.service.max_speed_mps, dock_at_end=dock_at_end)
        if len(route.path) > 1:  # the robot leaves its station: a restart would find it in this hallway
            remember_place(self.jobs, Place(behind=route.path[0], ahead=route.path[1]))
        self.runner.estop = self.estop
        deadline = self.clock.now() + time_limit_s(route, self.stack.ctx.geometry)  # as simulate() allows
        self.run = _Run(route, job, deadline, stop=stop)
        self.faults.run_started()
        self._idle_mode = None

    def _place_pose(self, route: Route) -> None:
        """The map pose at the start of the first run: on the station's dock when the robot is on
        its contacts, else in the lane of the hallway it was said to face (``Place.facing``), else
        of the route's first hallway."""
        ctx = self.stack.ctx
        docked = self.frame is not None and self.frame.base.home_base
        place = self.place
        ahead = place.facing if place.station == route.path[0] and place.facing else route.path[1]
        pose = (dock_start(ctx.map, ctx.geometry, route.path[0]) if docked else None) or (
            ctx.geometry.station_start(route.path[0], ahead, ctx.lane_offset_m)
        )
        self.stack.place(pose)
        self._pose_known = True

    # ------------------------------------------------------------------ a run under way

    def _follow(self, run: _Run) -> None:
        leg = self.runner.leg
        if (run.job is not None or run.stop is not None) and leg is not None and leg != run.leg:
            run.leg = leg
            step = self.runner.current_leg
            passed = step.previous if step is not None else None
            if step is not None:  # should the service die now, the next start knows the hallway
                remember_place(self.jobs, Place(behind=step.previous, ahead=step.junction))
            if run.job is not None:
                self.jobs.progress(run.job, leg, passed)
                self._event("junction", {"job": run.job, "leg": leg, "passed": passed})
            elif passed is not None:
                self.fleet.passed(passed)
        outcome = self.runner.outcome
        if outcome is None and self.clock.now() > run.deadline_t:
            self._end_run()
            self._close_job(run, delivered=False, reason="timeout")
            if run.stop is not None:
                self.fleet.failed(f"the run to {run.stop.node_id} timed out")
            return
        if outcome is not None:
            self._end_run(arrived=outcome.delivered)
            self._close_job(run, delivered=outcome.delivered, reason=outcome.text)
            if run.stop is not None:
                if outcome.delivered:
                    docked = outcome.reason is OutcomeReason.DOCKED
                    self.fleet.arrived(run.stop, self.clock.now(), docked=docked)
                else:
                    self.fleet.failed(f"the run to {run.stop.node_id} failed: {outcome.text}")

    def _end_run(self, *, arrived: bool = False) -> None:
        run, self.run = self.run, None
        if run is None:
            return
        self.robot.drive(STOP)
        route = self.runner.route or run.route
        if arrived:
            self.place = Place(station=route.destination)
        else:
            pose = self.localiser.pose
            if pose.hallway is not None:
                self.place = Place(behind=pose.hallway[0], ahead=pose.hallway[1])
        remember_place(self.jobs, self.place)
        self.paused = False

    def _close_job(self, run: _Run, *, delivered: bool, reason: str) -> None:
        if run.job is None:
            return
        job = self.jobs.get(run.job)
        if job is None or job.state not in (JobState.RUNNING, JobState.PAUSED):
            return
        if delivered and job.origin is not None and self.place.station == job.origin != job.destination:
            # The pickup is done; the delivery itself follows.
            self._event("job", {"job": job.as_dict(), "picked_up": job.origin})
            self._start_run(self._route_to(job.destination), job=job.id)
            return
        self._finish(job, delivered=delivered, reason=reason)

    def _finish(self, job: Job, *, delivered: bool, reason: str) -> None:
        state = JobState.DELIVERED if delivered else JobState.FAILED
        job = self.jobs.transition(job.id, state, reason=reason)
        self.faults.job_ended(job.id, delivered, reason)
        (log.info if delivered else log.warning)("job %d %s: %s", job.id, state, reason)
        self._event("job", {"job": job.as_dict()})

    def _recover(self) -> None:
        """Say what this start found. A job left running by a killed service is paused, with its
        progress, until an operator resumes or cancels it; an e-stop engaged before the restart
        stays engaged until released."""
        job = self.jobs.current()
        if job is not None and job.state is JobState.RUNNING:
            where = f" after {job.last_junction}" if job.last_junction else ""
            job = self.jobs.transition(
                job.id, JobState.PAUSED, reason=f"service restarted mid-delivery (leg {job.leg}{where})"
            )
            log.warning("job %d was running when the service stopped: paused; resume to continue", job.id)
        elif job is not None:
            log.warning("job %d is paused (%s): resume or cancel it to go on", job.id, job.reason)
        if self.estop:
            log.warning("the e-stop was engaged when the service stopped: still engaged; release it to drive")
        queued = len(self.jobs.jobs([JobState.QUEUED]))
        if queued:
            log.info("%d job(s) queued%s", queued, " behind the paused one" if job is not None else "")

    def stop(self, reason: str) -> None:
        """The service is stopping: stop the wheels, and pause a job under way with its progress
        (it waits for ``resume`` at the next start, as after a crash)."""
        self.robot.drive(STOP)
        job = self.jobs.current()
        if job is not None and job.state is JobState.RUNNING:
            job = self.jobs.transition(job.id, JobState.PAUSED, reason=f"service stopped ({reason})")
            self._event("job", {"job": job.as_dict()})
        self._end_run()  # and where the robot stopped is remembered for the next start
        self._publish(self.clock.now())

    # ------------------------------------------------------------------ what the world sees

    @property
    def activity(self) -> Activity:
        return self._activity(self.jobs.current())

    def _activity(self, current: Job | None) -> Activity:
        if self.estop:
            return Activity.ESTOP
        if current is not None and current.state is JobState.PAUSED:
            return Activity.PAUSED
        if self.run is not None:
            if self.runner.blocked:
                return Activity.BLOCKED
            return Activity.DELIVERING if self.run.job is not None else Activity.DOCKING
        if self.frame is not None and self.frame.base.charging_state.charging:
            return Activity.CHARGING
        return Activity.IDLE

    def state(self) -> dict[str, Any]:
        current = self.jobs.current()
        base = self.frame.base if self.frame is not None else None
        return {
            "activity": str(self._activity(current)),
            "mode": base.mode.name.lower() if base is not None else "unknown",
            "battery_fraction": round(base.battery_fraction, 2) if base is not None else None,
            "charging": base.charging_state.name.lower() if base is not None else "unknown",
            "docked": bool(base is not None and base.home_base),
            "job": current.as_dict() if current is not None else None,
            "queued": len(self.jobs.jobs([JobState.QUEUED])),
            "faults": [f.as_dict() for f in self.faults.active.values()],
        }

    def _publish(self, now: float) -> None:
        self.reporter.state(now, self.state())
        self._publish_fleet(now)
        root = self.runner.tree.root
        if root is not self._tree_shown:  # each run has a tree of its own
            self._tree_shown = root
            self.reporter.tree(now, snapshot.shape(root))
        if root is not self._status_of[0] or self.runner.ticks != self._status_of[1]:
            # Statuses change only when the tree ticks: between runs it stands still, and walking
            # it every 15 ms for the same string was a quarter of an idle robot's time.
            self._status_of = (root, self.runner.ticks)
            self._status = (snapshot.statuses(root), snapshot.tip_name(root))
        self.reporter.tree_status(now, *self._status)
        if not self.reporter.telemetry_due(now):
            return
        pose = self.localiser.pose
        sensed = self.sensed
        wall = sensed.wall if sensed is not None and sensed.wall.visible else None
        base = self.frame.base if self.frame is not None else None
        self.reporter.telemetry(
            now,
            {
                "x_m": pose.x,
                "y_m": pose.y,
                "heading_rad": pose.heading,
                "speed_mps": self.perception.last_motion[0] / PERIOD_S if self.run is not None else 0.0,
                "wall_m": wall.distance_m if wall is not None else None,
                "wall_angle_rad": wall.angle_rad if wall is not None else None,
                "ir_m": sensed.ir_m if sensed is not None else (None, None),
                "beacons": {b.beacon: b.rssi_dbm for b in sensed.beacons} if sensed is not None else {},
                "battery_v": base.battery_voltage_v if base is not None else None,
                "battery_a": base.battery_current_a if base is not None else None,
                "hallway": pose.hallway,
                "leg": self.run.leg if self.run is not None else None,
            },
        )

    def _publish_fleet(self, now: float) -> None:
        """VDA 5050 ``state`` on every change and every STATE_EVERY_S, ``factsheet`` when asked."""
        link = self.link
        if link is None or self.frame is None:
            return
        fleet = self.fleet
        if fleet.factsheet_due:
            fleet.factsheet_due = False
            link.publish_fleet(
                "factsheet",
                encode(factsheet_message(fleet.headers, self._wall(), geometry=self.config.robot)),
            )
        driving = self.run is not None and not self.paused and not self.estop and not fleet.paused
        if not (fleet.changed or now >= self._next_fleet_state_t or driving != self._fleet_driving):
            return
        self._fleet_driving = driving
        self._next_fleet_state_t = now + STATE_EVERY_S
        base = self.frame.base
        message = fleet.state(
            self._wall(),
            battery_percent=100.0 * base.battery_fraction,
            charging=base.charging_state.charging,
            driving=driving,
            estop=self.estop,
            faults=[(f.code, f.what) for f in self.faults.active.values() if f.stops],
        )
        link.publish_fleet("state", encode(message))

    def _event(self, kind: str, detail: dict[str, Any]) -> None:
        self.reporter.event(self.clock.now(), kind, detail)
