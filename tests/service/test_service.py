"""The service's loop in-process: a SimRobot on a simulated clock, a real SQLite job file, the
real tree and runner. Commands go in through ``execute`` (the broker's path) or the job file."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from mailbot.clock import SimClock
from mailbot.config import Config
from mailbot.errors import MailbotError
from mailbot.messages import OiMode
from mailbot.service import schema
from mailbot.service.jobs import JobState, JobStore
from mailbot.service.memory import Place, remembered_estop, remembered_place
from mailbot.service.schema import Activity
from mailbot.service.service import Service
from mailbot.sim.crowd import Standing
from mailbot.sim.robot import SensorNoise, SimRobot
from mailbot.sim.station import robot_at_station
from mapping import store
from mapping.geometry import dock_start
from mapping.model import TunnelMap


class RecordingLink:
    """The broker link's interface, keeping what the service published (the real link and a real
    broker are tested in test_mqtt.py and test_run_cli.py)."""

    online = True

    def __init__(self) -> None:
        self.queued: list[schema.Command] = []
        self.states: list[dict[str, object]] = []
        self.telemetry: list[dict[str, object]] = []
        self.events: list[dict[str, object]] = []
        self.trees: list[dict[str, object]] = []
        self.tree_statuses: list[dict[str, object]] = []
        self.fleet_in: list[tuple[str, bytes]] = []  # the dispatcher's messages, to be taken
        self.fleet_out: list[tuple[str, dict[str, Any]]] = []  # VDA 5050 state and factsheet

    def commands(self) -> list[schema.Command]:
        taken, self.queued = self.queued, []
        return taken

    def publish_state(self, payload: bytes) -> None:
        self.states.append(json.loads(payload))

    def publish_telemetry(self, payload: bytes) -> None:
        self.telemetry.append(json.loads(payload))

    def publish_event(self, payload: bytes) -> None:
        self.events.append(json.loads(payload))

    def publish_tree(self, payload: bytes) -> None:
        self.trees.append(json.loads(payload))

    def publish_tree_status(self, payload: bytes) -> None:
        self.tree_statuses.append(json.loads(payload))

    def fleet_messages(self) -> list[tuple[str, bytes]]:
        taken, self.fleet_in = self.fleet_in, []
        return taken

    def publish_fleet(self, name: str, payload: bytes) -> None:
        self.fleet_out.append((name, json.loads(payload)))


@pytest.fixture(scope="module")
def tmap() -> TunnelMap:
    return store.load("carleton").require_valid()


@pytest.fixture
def jobs(tmp_path: Path) -> Iterator[JobStore]:
    with JobStore.open(tmp_path / "jobs.sqlite") as store_:
        yield store_


def make_service(
    tmap: TunnelMap, jobs: JobStore, at: str = "CTTC"
) -> tuple[Service, SimRobot, RecordingLink, SimClock]:
    clock = SimClock()
    sim = robot_at_station(tmap, at, seed=4, clock=clock, noise=SensorNoise.NOMINAL)
    link = RecordingLink()
    service = Service(sim, clock, Config(), tmap, jobs, at=Place(station=at), link=link)
    return service, sim, link, clock


def test_a_job_waiting_at_start_begins_on_the_dock_the_robot_stands_on(
    tmap: TunnelMap, jobs: JobStore
) -> None:
    """A start with a job already queued (a restart, a job added while it was down) places the robot
    where it is: on the dock's contacts. Taken before the first reading, it was placed in the
    lane instead, and the robot, lost from its first metre, searched for a wall until it timed out."""
    service, _, _, _ = make_service(tmap, jobs, at="UC")
    jobs.add("Canal")
    for _ in range(3):
        service.step()
    assert service.run is not None
    ctx = service.stack.ctx
    dock = dock_start(ctx.map, ctx.geometry, "UC")
    assert dock is not None
    pose = service.localiser.pose
    assert math.hypot(pose.x - dock.x, pose.y - dock.y) < 0.05


def run_until(service: Service, condition: object, limit_s: float) -> None:
    end = service.clock.now() + limit_s
    while service.clock.now() < end:
        service.step()
        if callable(condition) and condition():
            return
    raise AssertionError(f"not reached within {limit_s} simulated seconds")


@pytest.mark.slow
def test_a_queued_job_is_driven_to_its_destination_and_the_robot_left_passive(
    tmap: TunnelMap, jobs: JobStore
) -> None:
    service, sim, link, _ = make_service(tmap, jobs)
    job = jobs.add("Robertson")
    service.step()  # the first tick only reads the robot
    assert jobs.get(job.id).state is JobState.QUEUED
    service.step()
    assert jobs.get(job.id).state is JobState.RUNNING  # picked up from the job file on the second tick
    assert service.activity is Activity.DELIVERING
    run_until(service, lambda: jobs.get(job.id).state is not JobState.RUNNING, 400)
    done = jobs.get(job.id)
    assert done.state is JobState.DELIVERED, done.reason
    assert service.place == Place(station="Robertson")
    service.step()
    assert sim.mode is OiMode.PASSIVE  # idle on the dock: charging
    assert [h[1] for h in jobs.history(job.id)] == ["queued", "running", "delivered"]
    assert sim.collisions == 0
    kinds = [e["kind"] for e in link.events]
    assert kinds[0] == "job" and kinds[-1] == "job"
    assert link.states[-1]["activity"] in ("idle", "charging")
    assert link.states[-1]["job"] is None
    assert any(t["speed_mps"] > 0.2 for t in link.telemetry)


def test_deliver_command_adds_one_job_even_when_redelivered(tmap: TunnelMap, jobs: JobStore) -> None:
    service, _, link, _ = make_service(tmap, jobs)
    command = schema.Deliver(to="robertson", request_id="r-1")  # a station by name, any case
    service.step()  # the first tick reads the robot: commands are taken from the second on
    link.queued = [command, command]  # QoS 1 may deliver a command twice
    service.step()
    assert [j.destination for j in jobs.jobs()] == ["Robertson"]
    answers = [e for e in link.events if e["kind"] in ("accepted", "rejected")]
    assert [e["kind"] for e in answers] == ["accepted", "accepted"]
    assert {e["detail"]["job"]["id"] for e in answers} == {jobs.jobs()[0].id}
    with pytest.raises(MailbotError, match="unknown station 'Atlantis'"):
        service.execute(schema.Deliver(to="Atlantis"))


def test_a_refused_command_from_the_broker_becomes_a_rejected_event(tmap: TunnelMap, jobs: JobStore) -> None:
    service, _, link, _ = make_service(tmap, jobs)
    service.step()  # the first tick reads the robot: commands are taken from the second on
    link.queued = [schema.Resume(request_id="r-9")]
    service.step()
    rejected = [e for e in link.events if e["kind"] == "rejected"]
    assert len(rejected) == 1
    assert rejected[0]["detail"]["id"] == "r-9" and rejected[0]["detail"]["command"] == "resume"
    assert "no paused job" in rejected[0]["detail"]["reason"]


@pytest.mark.slow
def test_every_command_in_a_burst_is_answered_exactly_once(tmap: TunnelMap, jobs: JobStore) -> None:
    """Each command gets one accepted or one rejected event naming its id; the e-stop's used to be
    a "fault" event when engaged and a "job" event when released."""
    service, _, link, _ = make_service(tmap, jobs)
    burst: list[schema.Command] = [
        schema.Deliver(to="Robertson", request_id="a"),
        schema.Deliver(to="Atlantis", request_id="b"),  # no such station
        schema.Pause(request_id="c"),  # nothing under way yet
        schema.Estop(engaged=True, request_id="d"),
        schema.Resume(request_id="e"),  # nothing paused
        schema.Estop(engaged=False, request_id="f"),
        schema.Dock(station="CTTC", request_id="g"),  # CTTC has no dock
        schema.Cancel(job=1, request_id="h"),
        schema.Cancel(job=1, request_id="i"),  # cancelled already
    ]
    service.step()  # the first tick reads the robot: commands are taken from the second on
    link.queued = list(burst)
    service.step()
    answers = [e for e in link.events if e["kind"] in ("accepted", "rejected")]
    assert [(e["detail"]["id"], e["kind"]) for e in answers] == [
        ("a", "accepted"),
        ("b", "rejected"),
        ("c", "rejected"),
        ("d", "accepted"),
        ("e", "rejected"),
        ("f", "accepted"),
        ("g", "rejected"),
        ("h", "accepted"),
        ("i", "rejected"),
    ]
    assert [e["detail"]["command"] for e in answers] == [schema.command_name(c) for c in burst]
    assert answers[3]["detail"]["estop"] is True and answers[5]["detail"]["estop"] is False
    assert answers[7]["detail"]["job"] == 1
    assert all(e["detail"]["reason"] for e in answers if e["kind"] == "rejected")
    assert not [e for e in link.events if e["kind"] == "fault"]


def test_command_names_are_the_schemas() -> None:
    assert {
        schema.command_name(c)
        for c in (
            schema.Deliver(to="x"),
            schema.Cancel(),
            schema.Pause(),
            schema.Resume(),
            schema.Estop(),
            schema.Dock(),
        )
    } == set(schema.COMMAND_KEYS)


def test_pause_holds_the_robot_still_and_resume_drives_on(tmap: TunnelMap, jobs: JobStore) -> None:
    service, sim, _, _ = make_service(tmap, jobs)
    job = jobs.add("Robertson")
    run_until(
        service,
        lambda: (
            sim.truth.x
            != robot_at_station(tmap, "CTTC", seed=4, clock=SimClock(), noise=SensorNoise.NONE).truth.x
        ),
        30,
    )
    run_until(service, lambda: service.clock.now() >= 20, 30)
    service.execute(schema.Pause())
    assert jobs.get(job.id).state is JobState.PAUSED
    assert service.activity is Activity.PAUSED
    for _ in range(40):  # the wheels ramp down from cruise within 0.6 s
        service.step()
        assert sim._command.linear_mps == 0.0 and sim._command.angular_radps == 0.0
    held = sim.truth
    for _ in range(160):  # and then it stands
        service.step()
        assert sim._command.linear_mps == 0.0 and sim._command.angular_radps == 0.0
    assert abs(sim.truth.x - held.x) + abs(sim.truth.y - held.y) < 0.001
    service.execute(schema.Resume())
    assert jobs.get(job.id).state is JobState.RUNNING
    run_until(service, lambda: jobs.get(job.id).state is not JobState.RUNNING, 400)
    assert jobs.get(job.id).state is JobState.DELIVERED


@pytest.mark.slow
def test_estop_zeroes_motion_in_the_same_tick_and_release_continues(tmap: TunnelMap, jobs: JobStore) -> None:
    service, sim, link, _ = make_service(tmap, jobs)
    jobs.add("Robertson")
    run_until(service, lambda: service.clock.now() > 20, 30)
    assert sim._command.linear_mps > 0
    link.queued = [schema.Estop(engaged=True)]
    service.step()
    assert sim._command.linear_mps == 0.0 and sim._command.angular_radps == 0.0
    assert service.activity is Activity.ESTOP
    for _ in range(100):
        service.step()
        assert sim._command.linear_mps == 0.0 and sim._command.angular_radps == 0.0
    service.execute(schema.Pause())
    with pytest.raises(MailbotError, match="e-stop is engaged"):
        service.execute(schema.Resume())
    link.queued = [schema.Estop(engaged=False)]
    service.step()
    service.execute(schema.Resume())
    run_until(service, lambda: sim._command.linear_mps > 0, 5)


@pytest.mark.slow
def test_cancel_stops_the_run_and_the_next_job_starts_from_the_hallway(
    tmap: TunnelMap, jobs: JobStore
) -> None:
    service, sim, _, _ = make_service(tmap, jobs)
    first = jobs.add("Robertson")
    run_until(service, lambda: service.clock.now() > 40, 50)
    service.execute(schema.Cancel())
    assert jobs.get(first.id).state is JobState.CANCELLED
    assert service.run is None
    assert service.place == Place(behind="CTTC", ahead="Robertson")
    assert remembered_place(jobs, tmap) == service.place  # a restart would know where it is
    back = jobs.add("CTTC")
    run_until(service, lambda: jobs.get(back.id).state not in (JobState.QUEUED, JobState.RUNNING), 400)
    assert jobs.get(back.id).state is JobState.DELIVERED, jobs.get(back.id).reason
    assert sim.collisions == 0


def test_a_job_left_running_by_a_killed_service_is_paused_with_its_progress(
    tmap: TunnelMap, jobs: JobStore
) -> None:
    job = jobs.add("Frontenac")
    jobs.transition(job.id, JobState.RUNNING)
    jobs.progress(job.id, 1, "Nicol")
    service, _, _, _ = make_service(tmap, jobs, at="CTTC")
    paused = jobs.get(job.id)
    assert paused.state is JobState.PAUSED
    assert (paused.leg, paused.last_junction) == (1, "Nicol")
    assert "service restarted mid-delivery (leg 1 after Nicol)" in (paused.reason or "")
    for _ in range(100):
        service.step()
    assert jobs.get(job.id).state is JobState.PAUSED  # waits for a resume; nothing else starts
    service.execute(schema.Resume())
    assert jobs.get(job.id).state is JobState.RUNNING


def test_a_restart_with_a_paused_job_and_a_queued_one_comes_up_and_waits_for_an_operator(
    tmap: TunnelMap, jobs: JobStore
) -> None:
    """Stopped mid-delivery with a second job queued: every restart used to exit ("job 2 cannot
    start: job 1 is paused"), a crash loop under systemd."""
    service, _, _, _ = make_service(tmap, jobs)
    first, second = jobs.add("Robertson"), jobs.add("Canal")
    run_until(service, lambda: jobs.get(first.id).leg >= 0 and service.run is not None, 5)
    service.stop("SIGTERM")
    assert jobs.get(first.id).state is JobState.PAUSED
    assert remembered_place(jobs, tmap) == Place(behind="CTTC", ahead="Robertson")  # not CTTC itself
    for _ in range(2):  # and again: a second restart finds the same
        again, _, link, _ = make_service(tmap, jobs)
        for _ in range(100):  # 1.5 s: three polls of the job file
            again.step()
        assert jobs.get(first.id).state is JobState.PAUSED
        assert jobs.get(second.id).state is JobState.QUEUED  # the paused job holds the queue
        assert again.run is None and again.activity is Activity.PAUSED
        assert link.states[-1]["activity"] == "paused"
    # `mailbot jobs resume` (another process) moves it to running in the file: the service drives it.
    jobs.transition(first.id, JobState.RUNNING, reason="resumed by operator (mailbot jobs)")
    run_until(again, lambda: again.run is not None, 2)
    assert again.run is not None and again.run.job == first.id
    # `mailbot jobs cancel`: the service stops driving it and takes the next job.
    jobs.transition(first.id, JobState.CANCELLED, reason="cancelled by operator (mailbot jobs)")
    run_until(again, lambda: again.run is not None and again.run.job == second.id, 2)
    assert jobs.get(second.id).state is JobState.RUNNING


def test_the_estop_survives_a_restart_and_holds_the_queue(tmap: TunnelMap, jobs: JobStore) -> None:
    service, _, _, _ = make_service(tmap, jobs)
    service.execute(schema.Estop(engaged=True))
    assert remembered_estop(jobs)
    job = jobs.add("Robertson")
    restarted, _, link, _ = make_service(tmap, jobs)
    assert restarted.estop and restarted.runner.estop
    for _ in range(100):
        restarted.step()
    assert jobs.get(job.id).state is JobState.QUEUED  # it used to drive off
    assert link.states[-1]["activity"] == "estop"
    restarted.execute(schema.Estop(engaged=False))
    assert not remembered_estop(jobs)
    run_until(restarted, lambda: jobs.get(job.id).state is JobState.RUNNING, 2)


def test_a_remembered_place_is_checked_against_the_map(tmap: TunnelMap, jobs: JobStore) -> None:
    assert remembered_place(jobs, tmap) is None  # nothing recorded yet
    for saved, found in (
        ({"station": "Canal"}, Place(station="Canal")),
        ({"station": None, "behind": "CTTC", "ahead": "Robertson"}, Place(behind="CTTC", ahead="Robertson")),
        ({"station": "Atlantis"}, None),  # not on this map
        ({"behind": "CTTC", "ahead": "Canal"}, None),  # no hallway between them
        ([1, 2], None),
    ):
        jobs.save_service_state("place", saved)
        assert remembered_place(jobs, tmap) == found, saved


@pytest.mark.slow
def test_a_job_with_an_origin_collects_there_first(tmap: TunnelMap, jobs: JobStore) -> None:
    service, sim, link, _ = make_service(tmap, jobs, at="CTTC")
    job = jobs.add("CTTC", origin="Robertson")  # fetch from Robertson, bring it back here
    run_until(service, lambda: jobs.get(job.id).state not in (JobState.QUEUED, JobState.RUNNING), 800)
    assert jobs.get(job.id).state is JobState.DELIVERED, jobs.get(job.id).reason
    picked = [e for e in link.events if e["kind"] == "job" and e["detail"].get("picked_up")]
    assert [e["detail"]["picked_up"] for e in picked] == ["Robertson"]
    assert service.place == Place(station="CTTC")
    assert sim.collisions == 0


def test_dock_drives_to_the_nearest_dock_and_cancel_stops_it(tmap: TunnelMap, jobs: JobStore) -> None:
    service, sim, _, _ = make_service(tmap, jobs, at="CTTC")
    with pytest.raises(MailbotError, match="station 'CTTC' has no dock"):
        service.execute(schema.Dock(station="CTTC"))
    service.execute(schema.Dock())
    assert service.run is not None
    assert tmap.junctions[service.run.route.destination].dock
    assert service.activity is Activity.DOCKING
    run_until(service, lambda: sim._command.linear_mps > 0.2, 30)
    service.execute(schema.Cancel())
    assert service.run is None and service.activity is not Activity.DOCKING
    for _ in range(60):
        service.step()
    assert sim._command.linear_mps == 0.0


def test_the_wire_matches_the_documented_examples(tmap: TunnelMap, jobs: JobStore) -> None:
    """Every state, telemetry and event the service publishes has the keys docs/mqtt.md's examples
    show (plus sim_t for a simulated service), its job the keys of the documented job, and t is
    Unix time, not the service's clock."""
    doc = (Path(__file__).resolve().parents[2] / "docs" / "mqtt.md").read_text()
    examples = [json.loads(line) for line in doc.splitlines() if line.startswith('{"')]
    documented_state = next(e for e in examples if "activity" in e)
    documented_telemetry = next(e for e in examples if "x_m" in e)
    documented_event = next(e for e in examples if e.get("kind") == "accepted")
    documented_fault = next(e for e in examples if e.get("kind") == "fault")["detail"]
    documented_tree = next(e for e in examples if "nodes" in e)
    documented_status = next(e for e in examples if "status" in e)
    service, sim, link, clock = make_service(tmap, jobs)
    link.queued = [schema.Deliver(to="Robertson", request_id="w1"), schema.Pause(request_id="w2")]
    before = time.time()
    run_until(service, lambda: clock.now() > 2.0, 3)
    link.queued = [schema.Resume(request_id="w3")]
    run_until(service, lambda: clock.now() > 4.0, 5)
    sim.set_hazard(cliff=True)  # lifted over a drop: a fault, in the state and as an event
    run_until(service, lambda: clock.now() > 4.5, 5)
    assert link.states and link.telemetry and link.events and link.trees and link.tree_statuses
    faults = [e["detail"] for e in link.events if e["kind"] == "fault"]
    assert [f["fault"] for f in faults] == ["cliff"] and set(faults[0]) == set(documented_fault)
    assert link.states[-1]["faults"] == [{k: v for k, v in faults[0].items() if k != "active"}]
    shape = link.trees[-1]["nodes"]
    assert all(len(s["status"]) == len(shape) for s in link.tree_statuses)
    assert {s["tip"] for s in link.tree_statuses} >= {"FollowWall"}
    for published, documented in (
        *((s, documented_state) for s in link.states),
        *((t, documented_telemetry) for t in link.telemetry),
        *((e, documented_event) for e in link.events),
        *((t, documented_tree) for t in link.trees),
        *((s, documented_status) for s in link.tree_statuses),
    ):
        assert set(published) == set(documented) | {"sim_t"}
        assert before - 1 <= published["t"] <= time.time() + 1  # Unix seconds
        assert published["sim_t"] <= clock.now()
    jobs_published = [s["job"] for s in link.states if s["job"]] + [
        e["detail"]["job"] for e in link.events if isinstance(e["detail"].get("job"), dict)
    ]
    assert jobs_published and all(set(j) == set(documented_state["job"]) for j in jobs_published)
    assert {s["mode"] for s in link.states} <= {"off", "passive", "safe", "full", "unknown"}


def test_a_fault_that_stops_the_robot_is_a_fatal_error_in_its_vda5050_state_at_once(
    tmap: TunnelMap, jobs: JobStore
) -> None:
    """The dispatcher reads the robot's VDA 5050 state, not the dashboard's: a wheel dropped shows
    there as a FATAL error (so no order comes meanwhile) from the next state, and goes when the
    robot is set down."""
    service, sim, link, clock = make_service(tmap, jobs)
    run_until(service, lambda: clock.now() > 1.0, 2)
    assert all(e["errorLevel"] != "FATAL" for _, m in link.fleet_out if _ == "state" for e in m["errors"])
    sim.set_hazard(wheel_drop=True)
    sent = len(link.fleet_out)
    run_until(service, lambda: len(link.fleet_out) > sent, 0.1)  # not waiting for the next periodic one
    name, message = link.fleet_out[-1]
    assert name == "state"
    assert [(e["errorType"], e["errorLevel"]) for e in message["errors"]] == [("wheel_drop", "FATAL")]
    sim.set_hazard(wheel_drop=False)
    sent = len(link.fleet_out)
    run_until(service, lambda: len(link.fleet_out) > sent, 0.1)
    assert link.fleet_out[-1][1]["errors"] == []


def test_a_person_in_the_way_shows_as_blocked_until_they_leave(tmap: TunnelMap, jobs: JobStore) -> None:
    service, sim, link, _ = make_service(tmap, jobs)
    jobs.add("Robertson")
    run_until(service, lambda: service.clock.now() >= 20, 30)
    assert service.activity is Activity.DELIVERING
    p = sim.truth
    ahead = 0.17 + 0.25 + 0.25  # a person's centre, 0.25 m beyond the bumper, dead ahead
    sim.world.populate(Standing([(p.x + ahead * math.cos(p.heading), p.y + ahead * math.sin(p.heading))]))
    stopped_at = service.clock.now()
    run_until(service, lambda: service.activity is Activity.BLOCKED, 10)
    assert service.clock.now() - stopped_at >= Config().clearance.song_after_s
    assert link.states[-1]["activity"] == "blocked"
    assert len(sim.songs) == 1
    assert sim.person_contacts == 0
    sim.world.populate(Standing([]))
    run_until(service, lambda: service.activity is Activity.DELIVERING, 5)
    assert link.states[-1]["activity"] == "delivering"


def test_a_place_facing_a_hallway_survives_a_restart_and_a_stale_one_is_dropped(
    tmap: TunnelMap, jobs: JobStore
) -> None:
    from mailbot.service.memory import remember_place, remembered_place

    remember_place(jobs, Place(station="Nicol", facing="Mackenzie/Minto"))
    assert remembered_place(jobs, tmap) == Place(station="Nicol", facing="Mackenzie/Minto")
    remember_place(jobs, Place(station="Nicol", facing="Loeb"))  # not a neighbour: not trusted
    assert remembered_place(jobs, tmap) == Place(station="Nicol")
    assert Place(station="Nicol").to_json() == {"station": "Nicol", "behind": None, "ahead": None}


@pytest.mark.slow
def test_a_robot_standing_down_another_hallway_of_its_station_still_delivers(
    tmap: TunnelMap, jobs: JobStore
) -> None:
    """At Nicol (three hallways, no dock) the simulated robot stands down the first, towards
    Mackenzie/Minto; its first job leaves towards Canal. Told which way it faces, the service
    places its pose there, and the run turns out to the right lane (before, it took the robot to
    be in Canal's lane and the run failed: could not dock)."""
    from mailbot.sim.station import station_facing

    assert station_facing(tmap, "Nicol") == "Mackenzie/Minto"
    clock = SimClock()
    sim = robot_at_station(tmap, "Nicol", seed=2, clock=clock, noise=SensorNoise.NOMINAL)
    at = Place(station="Nicol", facing=station_facing(tmap, "Nicol"))
    service = Service(sim, clock, Config(), tmap, jobs, at=at, link=RecordingLink())
    job = jobs.add("Canal")
    run_until(service, lambda: jobs.get(job.id).state in (JobState.DELIVERED, JobState.FAILED), 600)
    assert jobs.get(job.id).state is JobState.DELIVERED
    assert sim.collisions == 0
