"""A burst of commands at a real broker: the service answers every one, exactly once."""

from __future__ import annotations

import json
import logging
import shutil
import tempfile
import time
from collections import Counter
from pathlib import Path

import pytest

from mailbot.clock import SimClock
from mailbot.config import Config
from mailbot.service.credentials import BrokerAccess
from mailbot.service.jobs import JobStore
from mailbot.service.memory import Place
from mailbot.service.mqtt import HOLD_ACKS_AT, MAX_PENDING_COMMANDS, MAX_QUEUED_MESSAGES, MqttLink
from mailbot.service.service import Service
from mailbot.sim.robot import SensorNoise
from mailbot.sim.station import robot_at_station
from mapping import store
from tests.service.broker import Mosquitto
from tests.service.test_mqtt import ROBOT, TOPICS, Watcher, wait_until

DEPLOYED_BROKER = Path(__file__).parents[2] / "deploy" / "mosquitto" / "mailbot.conf"


def broker_queue() -> int:
    """The shipped broker's ``max_queued_messages``: what it keeps for one client past those in
    flight. It drops the rest of a burst, and the sender is not told."""
    for line in DEPLOYED_BROKER.read_text().splitlines():
        if line.startswith("max_queued_messages "):
            return int(line.split()[1])
    raise AssertionError(f"{DEPLOYED_BROKER} no longer sets max_queued_messages")


#: More commands than the link holds answers for offline, or parses ahead of the control loop;
#: fewer than the broker queues for the robot.
BURST = MAX_QUEUED_MESSAGES + MAX_PENDING_COMMANDS


def payload(i: int) -> str:
    """A mix: deliveries (the first fill the queue, the rest are refused), pauses (taken once a
    delivery is under way), unknown commands and bytes that are not JSON (no id to answer with)."""
    return [
        json.dumps({"command": "deliver", "to": "Robertson", "id": f"c{i}"}),
        json.dumps({"command": "pause", "id": f"c{i}"}),
        json.dumps({"command": "fly", "id": f"c{i}"}),
        "{not json",
    ][i % 4]


@pytest.mark.slow
def test_every_command_of_a_burst_gets_exactly_one_answer(
    tmp_path: Path, broker: Mosquitto, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.WARNING, logger="mailbot.mqtt")
    assert broker_queue() > BURST > MAX_QUEUED_MESSAGES > HOLD_ACKS_AT
    broker.restart_with(f"max_queued_messages {broker_queue()}\n")
    tmap = store.load("carleton").require_valid()
    clock = SimClock()
    sim = robot_at_station(tmap, "CTTC", seed=4, clock=clock, noise=SensorNoise.NOMINAL)
    link = MqttLink(ROBOT, BrokerAccess(broker.host, broker.port))
    link.start()
    # The job file on tmpfs where there is one: each accepted delivery is an fsync, and on a loaded
    # disk a hundred of them took most of the time limit. What is tested here is the broker's path.
    shm = Path("/dev/shm")
    jobs_dir = Path(tempfile.mkdtemp(dir=shm)) if shm.is_dir() else tmp_path
    jobs = JobStore.open(jobs_dir / "jobs.sqlite")
    watcher = Watcher(broker, [TOPICS.events])
    try:
        wait_until(lambda: link.online, 5, "the link online")
        service = Service(sim, clock, Config(), tmap, jobs, at=Place(station="CTTC"), link=link)
        sender = Watcher(broker, [])
        for i in range(BURST):  # as fast as paho sends: the whole burst is at the broker at once
            sender.client.publish(TOPICS.command, payload(i), qos=1)

        def answers() -> list[dict[str, object]]:
            found = [m.json() for m in watcher.on(TOPICS.events)]
            return [e for e in found if e["kind"] in ("accepted", "rejected")]

        def answered() -> bool:
            for _ in range(20):  # the control loop runs on; the answers are counted now and then
                service.step()
            kinds = (b'"kind":"accepted"', b'"kind":"rejected"')
            return sum(any(k in m.payload for k in kinds) for m in watcher.on(TOPICS.events)) >= BURST

        wait_until(answered, 300, f"{BURST} answers")
        for _ in range(30):  # and no more than one each
            service.step()
            time.sleep(0.01)
        got = answers()
        sender.close()
    finally:
        watcher.close()
        link.close()
        jobs.close()
        if jobs_dir != tmp_path:
            shutil.rmtree(jobs_dir)
    assert len(got) == BURST
    ids = Counter(e["detail"].get("id") for e in got)  # type: ignore[union-attr]
    assert ids.pop(None) == BURST // 4  # the bytes that were not JSON
    assert set(ids.values()) == {1}
    assert set(ids) == {f"c{i}" for i in range(BURST) if i % 4 != 3}
    deliveries = [e for e in got if e["detail"].get("command") == "deliver"]  # type: ignore[union-attr]
    taken = [e for e in deliveries if e["kind"] == "accepted"]
    assert 100 <= len(taken) <= 101  # the job queue's cap (and the one under way)
    refused = Counter(str(e["detail"]["reason"]) for e in deliveries if e["kind"] == "rejected")  # type: ignore[index]
    assert sum(refused.values()) == BURST // 4 - len(taken)
    # Refused because the job queue is full, or (a flood faster than the control loop) the queue of
    # commands waiting for it: an overflow is answered, with the reason.
    assert set(refused) <= {
        "the queue is full: 100 jobs are waiting; cancel some first",
        f"command: {MAX_PENDING_COMMANDS} commands waiting already",
    }
    assert all(e["detail"]["reason"] for e in got if e["kind"] == "rejected")  # type: ignore[index]
    assert not [r for r in caplog.records if "dropping" in r.getMessage()]
