"""The service driving a dispatcher's VDA 5050 orders (mailbot/service/service.py with
fleet_agent.py) over the simulated robot: stop by stop, the dwell at each, a local job held until
the order is done, a cancel mid-run; every message it publishes checked against the official
schemas."""

from __future__ import annotations

from typing import Any

import pytest

from mailbot.fleet.orders import order_from_route
from mailbot.fleet.vda5050 import Headers, encode
from mailbot.service.jobs import JobState, JobStore
from mapping.model import TunnelMap
from mapping.planner import plan, route_along
from tests.fleet.test_vda5050 import NOW, assert_valid
from tests.service.test_service import RecordingLink, jobs, make_service, run_until, tmap

__all__ = ["jobs", "tmap"]  # the fixtures, shared with test_service


def pickup_order(
    tmap: TunnelMap, start: str, origin: str, destination: str, order_id: str = "req-1"
) -> bytes:
    to_pickup = list(plan(tmap, start, origin).path) if start != origin else [origin]
    path = [*to_pickup, *plan(tmap, origin, destination).path[1:]]
    message = order_from_route(
        route_along(tmap, path),
        tmap,
        order_id=order_id,
        order_update_id=0,
        headers=Headers("dispatcher"),
        now=NOW,
        wait_at_steps=(len(to_pickup) - 1, len(path) - 1),
    )
    return encode(message)


def states(link: RecordingLink) -> list[dict[str, Any]]:
    found = [m for name, m in link.fleet_out if name == "state"]
    for message in found:
        assert_valid("state", message)
    return found


def action_statuses(state: dict[str, Any]) -> list[str]:
    return [a["actionStatus"] for a in state["actionStates"]]


@pytest.mark.slow
def test_an_order_is_driven_stop_by_stop_and_reported(tmap: TunnelMap, jobs: JobStore) -> None:
    service, sim, link, clock = make_service(tmap, jobs, at="CTTC")
    service.step()
    assert [name for name, _ in link.fleet_out] == ["factsheet", "state"]
    assert_valid("factsheet", link.fleet_out[0][1])
    assert states(link)[-1]["lastNodeId"] == "CTTC" and states(link)[-1]["orderId"] == ""

    link.fleet_in.append(("order", pickup_order(tmap, "CTTC", "Robertson", "CTTC")))
    service.step()
    assert service.run is not None and service.run.stop is not None
    assert service.run.route.path == ("CTTC", "Robertson")
    latest = states(link)[-1]
    assert latest["orderId"] == "req-1" and latest["driving"] is True
    assert action_statuses(latest) == ["WAITING", "WAITING"]

    run_until(service, lambda: service.run is None, 300)
    at_pickup = clock.now()
    latest = states(link)[-1]
    assert latest["lastNodeId"] == "Robertson" and latest["driving"] is False
    assert action_statuses(latest) == ["RUNNING", "WAITING"]  # the sender loads the mail

    run_until(service, lambda: service.run is not None, 60)
    assert clock.now() - at_pickup == pytest.approx(service.config.service.station_dwell_s, abs=0.1)
    assert action_statuses(states(link)[-1])[0] == "FINISHED"
    assert service.run.route.path == ("Robertson", "CTTC")

    run_until(service, lambda: service.run is None, 300)
    run_until(service, lambda: not service.fleet.busy, 60)
    service.step()
    final = states(link)[-1]
    assert final["nodeStates"] == [] and final["edgeStates"] == []
    assert final["lastNodeId"] == "CTTC"
    assert action_statuses(final) == ["FINISHED", "FINISHED"]
    assert final["errors"] == []
    assert sim.collisions == 0
    # headerIds count up per topic
    ids = [m["headerId"] for m in states(link)]
    assert ids == list(range(len(ids)))


def test_a_local_job_waits_while_an_order_is_under_way(tmap: TunnelMap, jobs: JobStore) -> None:
    service, _, link, _ = make_service(tmap, jobs, at="CTTC")
    service.step()
    link.fleet_in.append(("order", pickup_order(tmap, "CTTC", "Robertson", "CTTC")))
    service.step()
    job = jobs.add("Nicol")
    for _ in range(100):
        service.step()
    assert service.run is not None and service.run.stop is not None
    assert jobs.get(job.id).state is JobState.QUEUED


def test_an_order_while_a_job_runs_is_rejected(tmap: TunnelMap, jobs: JobStore) -> None:
    service, _, link, _ = make_service(tmap, jobs, at="CTTC")
    jobs.add("Robertson")
    for _ in range(40):
        service.step()
    assert service.run is not None and service.run.job is not None
    link.fleet_in.append(("order", pickup_order(tmap, "CTTC", "Robertson", "CTTC")))
    service.step()
    latest = states(link)[-1]
    assert latest["orderId"] == "" and latest["errors"][-1]["errorType"] == "orderError"
    assert service.run is not None and service.run.stop is None


def test_cancel_order_stops_the_run_where_it_is(tmap: TunnelMap, jobs: JobStore) -> None:
    service, sim, link, _ = make_service(tmap, jobs, at="CTTC")
    service.step()
    link.fleet_in.append(("order", pickup_order(tmap, "CTTC", "Robertson", "CTTC")))
    for _ in range(200):
        service.step()
    assert service.run is not None
    cancel = {
        **Headers("dispatcher").next("order", NOW),
        "actions": [{"actionType": "cancelOrder", "actionId": "stop-1", "blockingType": "HARD"}],
    }
    link.fleet_in.append(("instantActions", encode(cancel)))
    service.step()
    assert service.run is None
    for _ in range(20):
        service.step()
    latest = states(link)[-1]
    assert latest["nodeStates"] == [] and latest["driving"] is False
    assert {a["actionId"]: a["actionStatus"] for a in latest["actionStates"]}["stop-1"] == "FINISHED"
    before = sim.truth
    for _ in range(100):
        service.step()
    assert (sim.truth.x, sim.truth.y) == pytest.approx((before.x, before.y), abs=0.02)
