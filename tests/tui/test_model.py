"""What the dashboard knows of each robot (tui/model.py), message by message: ``Fleet.apply`` files
each ``Incoming`` into its robot's ``RobotView``, and a payload without the documented shape
(docs/mqtt.md) is counted and dropped, never raised."""

from __future__ import annotations

from typing import Any

import pytest
from py_trees.common import Status

from trees import snapshot
from tui.model import HISTORY, LOG_LINES, Fleet, Incoming, LogLine, RobotView

ROBOT = "robot-1"
SHAPE = [[0, "selector", "Root"], [1, "behaviour", "A"], [1, "behaviour", "B"]]
JOB = {"id": 3, "origin": None, "destination": "Canal", "state": "running", "reason": "driving to Canal"}


def apply(fleet: Fleet, topic: str, payload: dict[str, Any], at: float = 0.0) -> RobotView | None:
    return fleet.apply(Incoming(ROBOT, topic, payload, 1000.0 + at))


def state(activity: str = "idle", **more: Any) -> dict[str, Any]:
    return {"robot": ROBOT, "t": 1.0, "activity": activity, "job": None, "queued": 0, "faults": [], **more}


def telemetry(**more: Any) -> dict[str, Any]:
    return {"t": 1.0, "x_m": 1.0, "y_m": 2.0, "ir_m": [0.17, 0.15], "wall_m": 0.15, "beacons": {}, **more}


def event(kind: str, **detail: Any) -> dict[str, Any]:
    return {"t": 1.0, "kind": kind, "detail": detail}


def texts(view: RobotView) -> list[str]:
    return [line.text for line in view.log]


# -- connection and state ---------------------------------------------------------------------------


def test_first_connection_sets_online_without_a_log_line() -> None:
    fleet = Fleet()
    view = apply(fleet, "connection", {"serialNumber": ROBOT, "connectionState": "ONLINE"})
    assert view is fleet.robots[ROBOT]
    assert view.online is True
    assert list(view.log) == [] and view.logged == 0
    assert view.last_heard == 1000.0


def test_connection_change_logs_offline_then_online() -> None:
    fleet = Fleet()
    apply(fleet, "connection", {"connectionState": "ONLINE"})
    view = apply(fleet, "connection", {"connectionState": "OFFLINE"}, at=5)
    assert view is not None and view.online is False
    assert list(view.log) == [LogLine(1005.0, "connection", "offline", "error")]
    apply(fleet, "connection", {"connectionState": "ONLINE"}, at=9)
    assert (view.online, view.log[-1]) == (True, LogLine(1009.0, "connection", "online", "good"))
    assert view.logged == 2


def test_a_broken_connection_the_robots_last_will_logs_that_it_was_lost() -> None:
    fleet = Fleet()
    apply(fleet, "connection", {"connectionState": "ONLINE"})
    view = apply(fleet, "connection", {"connectionState": "CONNECTIONBROKEN"}, at=5)
    assert view is not None and view.online is False
    assert list(view.log) == [LogLine(1005.0, "connection", "offline (connection lost)", "error")]


def test_repeated_connection_without_change_logs_nothing() -> None:
    fleet = Fleet()
    for at in range(3):
        view = apply(fleet, "connection", {"connectionState": "OFFLINE"}, at=at)
    assert view is not None and view.online is False
    assert list(view.log) == []


def test_state_sets_activity_job_and_faults_and_records_the_job() -> None:
    fleet = Fleet()
    fault = {"fault": "cliff", "what": "a cliff sensor sees a drop", "do": "move it back"}
    view = apply(fleet, "state", state("delivering", job=JOB, faults=[fault, "not a fault"]))
    assert view is not None
    assert view.activity == "delivering"
    assert view.job == JOB
    assert view.faults == [fault]  # a fault that is not an object is not shown
    assert view.jobs == {3: JOB}
    assert list(view.log) == []  # the first state is no change


def test_state_keeps_every_job_heard_of() -> None:
    fleet = Fleet()
    apply(fleet, "state", state("delivering", job=JOB))
    second = {**JOB, "id": 4, "destination": "UC"}
    view = apply(fleet, "state", state("delivering", job=second))
    assert view is not None and view.jobs == {3: JOB, 4: second}
    apply(fleet, "state", state("idle", job=None))
    assert view.job is None and set(view.jobs) == {3, 4}


def test_activity_change_logs_from_and_to() -> None:
    fleet = Fleet()
    apply(fleet, "state", state("idle"))
    view = apply(fleet, "state", state("delivering"), at=2)
    assert view is not None
    assert list(view.log) == [LogLine(1002.0, "state", "idle → delivering")]
    apply(fleet, "state", state("delivering", queued=2), at=3)  # same activity: no line
    assert texts(view) == ["idle → delivering"]


def test_state_before_connection_marks_the_robot_online() -> None:
    fleet = Fleet()
    view = apply(fleet, "state", state("idle"))
    assert view is not None and view.online is True
    apply(fleet, "connection", {"connectionState": "ONLINE"})  # the late connection message is no change
    assert list(view.log) == []


def test_state_does_not_override_a_known_offline() -> None:
    fleet = Fleet()
    apply(fleet, "connection", {"connectionState": "OFFLINE"})
    view = apply(fleet, "state", state("idle"))  # the retained state of an offline robot
    assert view is not None and view.online is False


# -- telemetry --------------------------------------------------------------------------------------


def test_telemetry_appends_ir_and_wall_with_none_as_zero() -> None:
    fleet = Fleet()
    apply(fleet, "telemetry", telemetry(ir_m=[0.17, 0.15], wall_m=0.151))
    apply(fleet, "telemetry", telemetry(ir_m=[None, 0.2], wall_m=None))
    view = apply(fleet, "telemetry", telemetry(ir_m=None, wall_m=0.3))
    assert view is not None
    assert list(view.ir_front) == [0.17, 0.0, 0.0]
    assert list(view.ir_rear) == [0.15, 0.2, 0.0]
    assert list(view.wall) == [0.151, 0.0, 0.3]
    assert view.telemetry["wall_m"] == 0.3  # the latest payload, whole


def test_telemetry_keeps_a_history_per_beacon_and_floors_the_unheard() -> None:
    fleet = Fleet()
    apply(fleet, "telemetry", telemetry(beacons={"CTTC": -60.0}))
    apply(fleet, "telemetry", telemetry(beacons={"CTTC": -61.5, "Nicol": -70}))
    view = apply(fleet, "telemetry", telemetry(beacons={"Nicol": -71.0}))
    assert view is not None
    assert {name: list(series) for name, series in view.beacons.items()} == {
        "CTTC": [-60.0, -61.5, -100.0],
        "Nicol": [-70.0, -71.0],
    }


def test_history_is_capped_at_history_samples() -> None:
    fleet = Fleet()
    for i in range(HISTORY + 10):
        view = apply(fleet, "telemetry", telemetry(ir_m=[float(i), 0.1], wall_m=float(i), beacons={"A": -i}))
    assert view is not None
    for series in (view.ir_front, view.wall):
        assert len(series) == HISTORY
        assert series[0] == 10.0 and series[-1] == float(HISTORY + 9)  # the oldest went first
    assert len(view.ir_rear) == HISTORY
    assert len(view.beacons["A"]) == HISTORY and view.beacons["A"][-1] == -(HISTORY + 9)


# -- events -----------------------------------------------------------------------------------------


def test_accepted_is_a_good_line_and_the_answer_to_its_request() -> None:
    fleet = Fleet()
    view = apply(fleet, "events", event("accepted", id="req-41", command="deliver", job=JOB))
    assert view is not None
    line = LogLine(1000.0, "accepted", "deliver accepted: job 3 to Canal", "good")
    assert list(view.log) == [line]
    assert view.answers == {"req-41": line}
    assert view.jobs == {3: JOB}


def test_rejected_is_an_error_line_with_the_reason_and_the_answer() -> None:
    fleet = Fleet()
    view = apply(fleet, "events", event("rejected", id="r9", command="deliver", reason="no station Mars"))
    assert view is not None
    line = LogLine(1000.0, "rejected", "deliver rejected: no station Mars", "error")
    assert list(view.log) == [line]
    assert view.answers == {"r9": line}


def test_an_answer_without_a_string_id_is_logged_but_answers_nothing() -> None:
    fleet = Fleet()
    view = apply(fleet, "events", event("rejected", id=7, reason="command: not valid JSON"))
    assert view is not None
    assert texts(view) == ["command rejected: command: not valid JSON"]
    assert view.answers == {}


def test_answers_are_capped_at_log_lines_dropping_the_oldest() -> None:
    fleet = Fleet()
    for i in range(LOG_LINES + 5):
        view = apply(fleet, "events", event("accepted", id=f"r{i}", command="pause"))
    assert view is not None
    assert len(view.answers) == LOG_LINES
    assert next(iter(view.answers)) == "r5"
    assert "r4" not in view.answers and f"r{LOG_LINES + 4}" in view.answers


def test_job_event_with_a_path_sets_the_route_and_the_job() -> None:
    fleet = Fleet()
    view = apply(fleet, "events", event("job", job=JOB, path=["UC", "Robertson", "Canal"]))
    assert view is not None
    assert view.path == ["UC", "Robertson", "Canal"]
    assert view.jobs == {3: JOB}
    assert list(view.log) == [LogLine(1000.0, "job", "job 3 running (driving to Canal)", "info")]
    apply(fleet, "events", event("job", job={**JOB, "state": "delivered", "reason": None}))
    assert view.path == ["UC", "Robertson", "Canal"]  # a job event without a path keeps the route
    assert view.log[-1] == LogLine(1000.0, "job", "job 3 delivered", "good")


@pytest.mark.parametrize(
    ("job_state", "level"), [("failed", "error"), ("paused", "warning"), ("queued", "info")]
)
def test_job_event_level_follows_the_jobs_state(job_state: str, level: str) -> None:
    fleet = Fleet()
    view = apply(fleet, "events", event("job", job={**JOB, "state": job_state, "reason": None}))
    assert view is not None and view.log[-1].level == level
    assert view.log[-1].text == f"job 3 {job_state}"


def test_fault_events_log_active_and_cleared() -> None:
    fleet = Fleet()
    apply(fleet, "events", event("fault", fault="cliff", what="a drop", do="move it back", active=True))
    view = apply(
        fleet, "events", event("fault", fault="cliff", what="a drop", do="move it back", active=False)
    )
    assert view is not None
    assert [(line.text, line.level) for line in view.log] == [
        ("FAULT a drop — move it back", "error"),
        ("cleared: cliff", "good"),
    ]


def test_junction_event_names_the_junction_and_leg() -> None:
    fleet = Fleet()
    view = apply(fleet, "events", event("junction", passed="Robertson", leg=2))
    assert view is not None
    assert list(view.log) == [LogLine(1000.0, "junction", "passed Robertson (leg 2)", "info")]


def test_unknown_event_kind_is_still_logged() -> None:
    fleet = Fleet()
    view = apply(fleet, "events", event("party", where="CTTC", size=3))
    assert view is not None
    assert list(view.log) == [LogLine(1000.0, "party", "party: where=CTTC, size=3", "info")]
    assert fleet.dropped == 0


def test_logged_counts_every_line_past_the_logs_length() -> None:
    fleet = Fleet()
    for i in range(LOG_LINES + 7):
        view = apply(fleet, "events", event("junction", passed=f"J{i}", leg=i))
    assert view is not None
    assert view.logged == LOG_LINES + 7
    assert len(view.log) == LOG_LINES
    assert view.log[0].text == "passed J7 (leg 7)"


# -- tree and tree_status ---------------------------------------------------------------------------


def test_tree_and_status_rebuild_the_tree() -> None:
    fleet = Fleet()
    apply(fleet, "tree", {"t": 1.0, "nodes": SHAPE})
    view = apply(fleet, "tree_status", {"t": 1.1, "status": "RFR", "tip": "B"})
    assert view is not None
    assert view.tip == "B"
    tree = view.tree()
    assert tree is not None
    assert snapshot.shape(tree) == [tuple(node) for node in SHAPE]
    assert snapshot.statuses(tree) == "RFR"
    assert tree.tip().name == "B"


def test_no_tree_before_the_tree_topic() -> None:
    fleet = Fleet()
    view = apply(fleet, "tree_status", {"status": "RFR", "tip": None})
    assert view is not None and view.tree() is None


def test_status_of_the_wrong_length_gives_a_tree_without_statuses() -> None:
    fleet = Fleet()
    apply(fleet, "tree", {"nodes": SHAPE})
    view = apply(fleet, "tree_status", {"status": "RF", "tip": 7})  # from a tree not yet received
    assert view is not None
    assert view.tip is None  # a tip that is not a string is no tip
    tree = view.tree()
    assert tree is not None
    assert snapshot.shape(tree) == [tuple(node) for node in SHAPE]
    assert snapshot.statuses(tree) == "---"


def test_a_new_tree_forgets_the_old_status() -> None:
    fleet = Fleet()
    apply(fleet, "tree", {"nodes": SHAPE})
    apply(fleet, "tree_status", {"status": "RFR", "tip": "B"})
    view = apply(fleet, "tree", {"nodes": [[0, "behaviour", "Only"]]})
    assert view is not None
    assert view.tree_status is None and view.tip is None
    tree = view.tree()
    assert tree is not None and tree.name == "Only" and tree.status is Status.INVALID


@pytest.mark.parametrize(
    "nodes",
    [
        [[0, "selector", "Root"], [2, "behaviour", "A"]],  # depth jumps
        [[1, "behaviour", "A"]],  # the root is not at depth 0
        [[0, "selector", "Root"], [0, "behaviour", "A"]],  # two roots
        [[0, "tree", "Root"]],  # an unknown kind
        [[0, "selector"]],  # no name
        [],
    ],
)
def test_bad_tree_shape_is_dropped_and_the_old_tree_kept(nodes: list[Any]) -> None:
    fleet = Fleet()
    apply(fleet, "tree", {"nodes": SHAPE})
    apply(fleet, "tree_status", {"status": "RFR", "tip": "B"})
    assert apply(fleet, "tree", {"nodes": nodes}) is None
    assert fleet.dropped == 1
    view = fleet.robots[ROBOT]
    assert view.tree_nodes == SHAPE and view.tree_status == "RFR" and view.tip == "B"
    tree = view.tree()
    assert tree is not None and tree.status is Status.RUNNING


# -- hostile payloads -------------------------------------------------------------------------------


def _busy_fleet() -> Fleet:
    """A robot that has published one good message on every topic."""
    fleet = Fleet()
    apply(fleet, "connection", {"connectionState": "ONLINE"})
    apply(fleet, "state", state("delivering", job=JOB))
    apply(fleet, "telemetry", telemetry(beacons={"CTTC": -60.0}))
    apply(fleet, "events", event("accepted", id="r1", command="deliver", job=JOB))
    apply(fleet, "events", event("job", job=JOB, path=["UC", "Canal"]))
    apply(fleet, "tree", {"nodes": SHAPE})
    apply(fleet, "tree_status", {"status": "RFR", "tip": "B"})
    return fleet


def _everything(view: RobotView) -> dict[str, Any]:
    return {
        "online": view.online,
        "last_heard": view.last_heard,
        "state": dict(view.state),
        "telemetry": dict(view.telemetry),
        "tree_nodes": list(view.tree_nodes),
        "tree_status": view.tree_status,
        "tip": view.tip,
        "path": list(view.path),
        "ir_front": list(view.ir_front),
        "ir_rear": list(view.ir_rear),
        "wall": list(view.wall),
        "beacons": {name: list(series) for name, series in view.beacons.items()},
        "log": list(view.log),
        "answers": dict(view.answers),
        "jobs": dict(view.jobs),
        "logged": view.logged,
    }


HOSTILE = [
    ("connection", {"connectionState": "yes"}),
    ("connection", {"connectionState": 1}),
    ("connection", {"connectionState": ["ONLINE"]}),
    ("connection", {"online": True}),
    ("connection", {}),
    ("state", {"activity": 3}),
    ("state", {"activity": None, "job": {"id": 9}}),
    ("state", {}),
    ("telemetry", {"ir_m": "x"}),
    ("telemetry", {"ir_m": 5}),
    ("telemetry", {"ir_m": [0.2, 0.2], "beacons": ["CTTC"]}),
    ("events", {"kind": "job", "detail": "x"}),
    ("events", {"kind": "accepted", "detail": [1, 2]}),
    ("events", {"detail": {}}),
    ("tree", {"nodes": 5}),
    ("tree", {"nodes": "abc"}),
    ("tree", {"nodes": {"0": "selector"}}),
    ("tree", {"nodes": [5, 6]}),
    ("tree", {}),
    ("tree_status", {"status": 5}),
    ("tree_status", {"status": None, "tip": "A"}),
    ("tree_status", {}),
    ("command", {"command": "pause"}),  # a topic the dashboard does not read
    ("nonsense", {}),
]


@pytest.mark.parametrize(("topic", "payload"), HOSTILE)
def test_hostile_payload_is_dropped_and_changes_nothing(topic: str, payload: dict[str, Any]) -> None:
    fleet = _busy_fleet()
    before = _everything(fleet.robots[ROBOT])
    assert fleet.dropped == 0
    assert apply(fleet, topic, payload, at=50) is None
    assert fleet.dropped == 1
    assert _everything(fleet.robots[ROBOT]) == before
    # The view still answers the panels' questions with the earlier data.
    view = fleet.robots[ROBOT]
    assert view.activity == "delivering" and view.job == JOB and view.faults == []
    assert view.tree() is not None


def test_state_with_faults_not_a_list_shows_no_faults() -> None:
    fleet = Fleet()
    apply(fleet, "state", state("idle"))
    apply(fleet, "state", state("idle", faults=5))
    assert fleet.robots[ROBOT].faults == []


def test_dropped_message_from_an_unknown_robot_adds_no_robot() -> None:
    fleet = Fleet()
    assert fleet.apply(Incoming("ghost", "connection", {"connectionState": "yes"}, 1.0)) is None
    assert fleet.apply(Incoming("ghost", "command", {"command": "pause"}, 1.0)) is None
    assert fleet.dropped == 2
    assert fleet.robots == {}


# -- the source's own news --------------------------------------------------------------------------


def test_link_message_sets_the_links_state_and_no_robot() -> None:
    assert Fleet().link_online is None  # unknown until the source tells
    fleet = Fleet()
    news = {"online": True, "detail": "online: 127.0.0.1:1883"}
    assert fleet.apply(Incoming(None, "link", news, 1.0)) is None
    assert (fleet.link_online, fleet.link_detail) == (True, "online: 127.0.0.1:1883")
    fleet.apply(Incoming(None, "link", {"online": False, "detail": "lost"}, 2.0))
    assert (fleet.link_online, fleet.link_detail) == (False, "lost")
    assert fleet.robots == {} and fleet.dropped == 0


def test_reset_forgets_every_robot() -> None:
    fleet = _busy_fleet()
    fleet.apply(Incoming("robot-2", "state", state("idle"), 1.0))
    assert list(fleet.robots) == [ROBOT, "robot-2"]
    assert fleet.apply(Incoming(None, "reset", {}, 2.0)) is None
    assert fleet.robots == {}
    view = apply(fleet, "state", state("idle"))  # heard again: a fresh view
    assert view is not None and view.jobs == {} and list(view.log) == []


def test_robots_are_kept_in_the_order_first_heard() -> None:
    fleet = Fleet()
    for robot in ("mb-3", "mb-1", "mb-2", "mb-1"):
        fleet.apply(Incoming(robot, "connection", {"connectionState": "ONLINE"}, 1.0))
    assert list(fleet.robots) == ["mb-3", "mb-1", "mb-2"]
