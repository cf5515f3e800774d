"""The shipped broker config (deploy/mosquitto/) on a real Mosquitto, against the service's link:
who may connect, who may command whom, and that nobody can take over a robot's session."""

from __future__ import annotations

import json
import logging
import os
import signal
import ssl
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import paho.mqtt.client as mqtt
import pytest
from paho.mqtt.enums import CallbackAPIVersion, MQTTProtocolVersion

from mailbot.errors import MailbotError
from mailbot.fleet import vda5050
from mailbot.fleet.orders import order_from_route
from mailbot.service.credentials import BrokerAccess, tls_context
from mailbot.service.mqtt import MqttLink
from mailbot.service.schema import Deliver, Topics
from mapping import store
from mapping.planner import plan
from tests.service.broker import Mosquitto
from tests.service.secure_broker import PASSWORDS, Pki, make_pki, secure_broker, tools_missing
from tests.service.test_mqtt import commands_within, deliver, wait_until

R1, R2 = Topics("robot-1"), Topics("robot-2")
#: The robots' VDA 5050 topics (the dispatcher's side).
V1, V2 = (
    {name: vda5050.topic(vda5050.MANUFACTURER, robot, name) for name in vda5050.TOPIC_NAMES}
    for robot in ("robot-1", "robot-2")
)


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Pki:
    missing = tools_missing()
    if missing:
        pytest.skip(missing)
    return make_pki(tmp_path_factory.mktemp("pki"))


@pytest.fixture
def secure(tmp_path: Path, mosquitto_path: str, pki: Pki) -> Iterator[Mosquitto]:
    server = secure_broker(tmp_path / "secure", mosquitto_path, pki)
    server.start()
    yield server
    server.stop()


def access(
    broker: Mosquitto, pki: Pki, user: str | None, password: str | None = None, **tls: Any
) -> BrokerAccess:
    context = tls_context(tls.get("ca", pki.ca), tls.get("cert"), tls.get("key"))
    if user is not None and password is None:
        password = PASSWORDS[user]
    return BrokerAccess(broker.host, broker.port, user, password, context)


class Client:
    """A plain paho client (an operator, an intruder): its CONNACK, SUBACK and PUBACK reason codes
    and every message it receives."""

    def __init__(self, server: Mosquitto, who: BrokerAccess, client_id: str = "") -> None:
        self.connack: Any = None
        self.disconnected = threading.Event()
        self.messages: list[tuple[str, Any]] = []
        self.suback: list[Any] = []
        self._connected = threading.Event()
        self._subscribed = threading.Event()
        self.client = mqtt.Client(
            CallbackAPIVersion.VERSION2, client_id=client_id, protocol=MQTTProtocolVersion.MQTTv5
        )
        if who.username is not None:
            self.client.username_pw_set(who.username, who.password)
        if who.tls is not None:
            self.client.tls_set_context(who.tls)
        self.client.on_connect = self._on_connect
        self.client.on_disconnect = lambda *args: self.disconnected.set()
        self.client.on_subscribe = self._on_subscribe
        self.client.on_message = lambda c, u, m: self.messages.append((m.topic, json.loads(m.payload)))
        self.client.connect(who.host, who.port)
        self.client.loop_start()
        assert self._connected.wait(5), "no CONNACK"

    def _on_connect(self, client: mqtt.Client, userdata: Any, flags: Any, reason: Any, props: Any) -> None:
        self.connack = reason
        self._connected.set()

    def _on_subscribe(self, client: mqtt.Client, userdata: Any, mid: int, reasons: Any, props: Any) -> None:
        self.suback = list(reasons)
        self._subscribed.set()

    def subscribe(self, topic: str) -> list[Any]:
        self._subscribed.clear()
        self.client.subscribe(topic, qos=1)
        assert self._subscribed.wait(5), "no SUBACK"
        return self.suback

    def publish(self, topic: str, payload: str) -> None:
        info = self.client.publish(topic, payload, qos=1)
        info.wait_for_publish(5)

    def on(self, topic: str) -> list[Any]:
        return [data for t, data in self.messages if t == topic]

    def close(self) -> None:
        self.client.disconnect()
        self.client.loop_stop()


@pytest.fixture
def clients() -> Iterator[list[Any]]:
    """Links and clients made in a test, closed after it."""
    made: list[Any] = []
    yield made
    for thing in reversed(made):
        thing.close()


def robot_link(
    secure: Mosquitto, pki: Pki, clients: list[Any], robot: str = "robot-1", **who: Any
) -> MqttLink:
    credentials = who.pop("credentials", None) or access(secure, pki, robot, **who)
    link = MqttLink(robot, credentials)
    clients.append(link)
    link.start()
    return link


def online_robot_link(secure: Mosquitto, pki: Pki, clients: list[Any]) -> MqttLink:
    """robot-1's link with its own account, once it is online."""
    link = robot_link(secure, pki, clients)
    wait_until(lambda: link.online, 5, "robot-1 online")
    return link


def client(secure: Mosquitto, pki: Pki, clients: list[Any], user: str | None, **kwargs: Any) -> Client:
    made = Client(secure, access(secure, pki, user, kwargs.pop("password", None)), **kwargs)
    clients.append(made)
    return made


def test_a_robot_and_an_operator_with_their_accounts_talk_over_tls(
    secure: Mosquitto, pki: Pki, clients: list[Any]
) -> None:
    link = online_robot_link(secure, pki, clients)
    operator = client(secure, pki, clients, "operator")
    assert not operator.connack.is_failure
    operator.subscribe(V1["connection"])
    wait_until(lambda: operator.on(V1["connection"]), 5, "robot-1's connection message")
    assert operator.on(V1["connection"])[-1]["connectionState"] == "ONLINE"
    operator.publish(R1.command, deliver("op-1", to="Canal"))
    [command] = commands_within(link)
    assert isinstance(command, Deliver) and command.request_id == "op-1"


def test_an_anonymous_client_is_refused(secure: Mosquitto, pki: Pki, clients: list[Any]) -> None:
    anonymous = client(secure, pki, clients, None)
    assert anonymous.connack.is_failure
    assert str(anonymous.connack) == "Not authorized"


def test_a_wrong_password_is_refused_and_the_link_says_what_to_fix(
    secure: Mosquitto, pki: Pki, clients: list[Any], caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="mailbot.mqtt")
    intruder = client(secure, pki, clients, "robot-1", password="guess")
    assert intruder.connack.is_failure
    link = robot_link(secure, pki, clients, password="r1-old-secret")
    wait_until(lambda: any(r.levelno == logging.ERROR for r in caplog.records), 5, "the link's error")
    assert not link.online
    [line] = [r.getMessage() for r in caplog.records if r.name == "mailbot.mqtt"]
    assert "refused as robot-1" in line and "password_file" in line and "retrying every 60 s" in line


def test_a_robot_cannot_command_or_read_another_robot(
    secure: Mosquitto, pki: Pki, clients: list[Any]
) -> None:
    link = online_robot_link(secure, pki, clients)
    operator = client(secure, pki, clients, "operator")
    operator.subscribe("mailbot/v1/+/state")
    robot2 = client(secure, pki, clients, "robot-2")
    assert not robot2.connack.is_failure
    # robot-2 may subscribe to robot-1's commands (Mosquitto checks reads as it delivers), but it
    # gets none of them: see the end.
    robot2.subscribe(R1.command)
    # Nor send robot-1 a command, nor pass itself off as robot-1.
    robot2.publish(R1.command, deliver("from-robot-2"))
    robot2.publish(R1.state, json.dumps({"robot": "robot-1", "activity": "idle"}))
    # The operator's command, sent after, arrives first and alone: robot-2's was dropped.
    operator.publish(R1.command, deliver("from-operator"))
    [command] = commands_within(link)
    assert command.request_id == "from-operator"
    time.sleep(0.3)
    assert link.commands() == []
    assert robot2.on(R1.command) == []
    assert operator.on(R1.state) == []


def test_an_operator_cannot_pass_itself_off_as_a_robot(
    secure: Mosquitto, pki: Pki, clients: list[Any]
) -> None:
    watcher = client(secure, pki, clients, "operator")
    watcher.subscribe("uagv/v2/mailbot/+/connection")
    fake = client(secure, pki, clients, "operator")  # a second operator session, to publish
    fake.publish(V2["connection"], json.dumps({"connectionState": "ONLINE"}))
    time.sleep(0.3)
    assert watcher.on(V2["connection"]) == []


@pytest.mark.parametrize("user", ["robot-2", "operator"])
@pytest.mark.parametrize("client_id", ["robot-1", "mailbot-robot-1"])
def test_no_other_account_can_take_over_a_robots_session(
    secure: Mosquitto, pki: Pki, clients: list[Any], user: str, client_id: str
) -> None:
    link = online_robot_link(secure, pki, clients)
    intruder = client(secure, pki, clients, user, client_id=client_id)
    assert not intruder.connack.is_failure  # it connects, as itself
    operator = client(secure, pki, clients, "operator", client_id="dash")
    operator.publish(R1.command, deliver("after-the-intruder"))
    [command] = commands_within(link)
    assert command.request_id == "after-the-intruder"
    assert link.online
    assert intruder.messages == []


def test_a_plain_connection_to_the_tls_listener_fails(
    secure: Mosquitto, pki: Pki, clients: list[Any], caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="mailbot.mqtt")
    plain = BrokerAccess(secure.host, secure.port, "robot-1", PASSWORDS["robot-1"], None)
    link = robot_link(secure, pki, clients, credentials=plain)
    wait_until(lambda: any("offline" in r.getMessage() for r in caplog.records), 5, "the offline line")
    time.sleep(0.5)
    assert not link.online


def test_a_broker_whose_certificate_the_ca_did_not_sign_is_not_trusted(
    secure: Mosquitto, pki: Pki, clients: list[Any], caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="mailbot.mqtt")
    link = robot_link(secure, pki, clients, ca=pki.other_ca)
    wait_until(lambda: any("offline" in r.getMessage() for r in caplog.records), 5, "the offline line")
    assert not link.online
    [line] = [r.getMessage() for r in caplog.records if "offline" in r.getMessage()]
    assert "certificate verify failed" in line


def test_a_broker_that_asks_for_client_certificates_takes_the_robots(
    tmp_path: Path, mosquitto_path: str, pki: Pki, clients: list[Any]
) -> None:
    server = secure_broker(tmp_path / "mtls", mosquitto_path, pki, require_certificate=True)
    server.start()
    try:
        with_cert = robot_link(server, pki, clients, cert=pki.client_cert, key=pki.client_key)
        wait_until(lambda: with_cert.online, 5, "the link with a certificate online")
        without = robot_link(server, pki, clients, "robot-2")
        time.sleep(1.0)
        assert not without.online
    finally:
        for link in clients:
            link.close()
        server.stop()


def test_the_context_checks_the_host_name(pki: Pki) -> None:
    context = tls_context(pki.ca, None, None)
    assert context.check_hostname and context.verify_mode == ssl.CERT_REQUIRED


def test_a_client_key_that_is_not_the_certificates_is_one_line(pki: Pki) -> None:
    with pytest.raises(
        MailbotError,
        match=r"^\[broker\] cert_file .*client.crt, key_file .*broker.key: "
        r"not a certificate and its key \(key values mismatch\)$",
    ):
        tls_context(pki.ca, pki.client_cert, pki.broker_key)


@pytest.mark.slow
def test_the_service_with_its_config_takes_an_operators_command_over_tls(
    tmp_path: Path, secure: Mosquitto, pki: Pki, clients: list[Any]
) -> None:
    """`mailbot run` as deployed: [broker] with a password file and the CA, against the shipped
    broker config; an operator's delivery is accepted, and the log names the account, not the password."""
    password = tmp_path / "broker-password"
    password.write_text(PASSWORDS["robot-1"] + "\n")
    password.chmod(0o640)
    config = tmp_path / "mailbot.toml"
    config.write_text(
        '[service]\nrobot_id = "robot-1"\n'
        f'[broker]\nhost = "127.0.0.1"\nport = {secure.port}\n'
        f'password_file = "{password}"\nca_file = "{pki.ca}"\n'
    )
    operator = client(secure, pki, clients, "operator")
    operator.subscribe(R1.events)
    operator.subscribe(V1["connection"])
    log = tmp_path / "run.log"
    with log.open("wb") as out:
        service = subprocess.Popen(
            [sys.executable, "-m", "mailbot.cli", "run", "--sim", "--fast", "--at", "CTTC",
             "--config", str(config), "--jobs", str(tmp_path / "jobs.sqlite")],
            stdout=out, stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )  # fmt: skip
    try:
        wait_until(
            lambda: any(m["connectionState"] == "ONLINE" for m in operator.on(V1["connection"])),
            30,
            "the service online",
        )
        operator.publish(R1.command, json.dumps({"command": "deliver", "id": "op-9", "to": "Robertson"}))
        accepted = wait_until(
            lambda: [e for e in operator.on(R1.events) if e.get("kind") == "accepted"], 30, "accepted"
        )
        assert accepted[0]["detail"]["id"] == "op-9"
    finally:
        service.send_signal(signal.SIGTERM)
        assert service.wait(30) == 0
    text = log.read_text()
    assert f"broker 127.0.0.1:{secure.port} as robot-1, TLS" in text
    assert PASSWORDS["robot-1"] not in text


@pytest.mark.slow
@pytest.mark.parametrize(
    ("setup", "message"),
    [
        ("world-readable", "readable by everyone"),
        ("missing", "no such file"),
        ("bad-ca", "not a PEM CA certificate"),
    ],
)
def test_the_service_refuses_bad_credential_files_in_one_line(
    tmp_path: Path, setup: str, message: str
) -> None:
    password = tmp_path / "broker-password"
    password.write_text("pw\n")
    password.chmod(0o644 if setup == "world-readable" else 0o600)
    ca = tmp_path / "ca.crt"
    ca.write_text("-----BEGIN CERTIFICATE-----\nnot really\n-----END CERTIFICATE-----\n")
    config = tmp_path / "mailbot.toml"
    named = tmp_path / "nowhere" if setup == "missing" else password
    config.write_text(
        f'[broker]\npassword_file = "{named}"\n' + (f'ca_file = "{ca}"\n' if setup == "bad-ca" else "")
    )
    db = tmp_path / "jobs.sqlite"
    result = subprocess.run(
        [sys.executable, "-m", "mailbot.cli", "run", "--sim", "--fast",
         "--config", str(config), "--jobs", str(db)],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert result.returncode == 1
    [line] = result.stderr.strip().splitlines()
    assert line.startswith("[broker] ") and message in line, result.stderr
    assert not db.exists()  # refused before anything was opened


# -- the dispatcher's role (VDA 5050) -------------------------------------------------------------


def _order(robot: str, order_id: str) -> str:
    tmap = store.load("carleton").require_valid()
    message = order_from_route(
        plan(tmap, "CTTC", "Robertson"),
        tmap,
        order_id=order_id,
        order_update_id=0,
        headers=vda5050.Headers(robot),
        now=1_700_000_000.0,
    )
    return json.dumps(message)


def fleet_within(link: MqttLink, timeout_s: float = 5.0) -> list[tuple[str, Any]]:
    deadline = time.monotonic() + timeout_s
    got: list[tuple[str, Any]] = []
    while time.monotonic() < deadline and not got:
        got = [(name, json.loads(payload)) for name, payload in link.fleet_messages()]
        time.sleep(0.02)
    return got


def test_the_dispatcher_orders_any_robot_and_reads_every_state(
    secure: Mosquitto, pki: Pki, clients: list[Any]
) -> None:
    robot1 = online_robot_link(secure, pki, clients)
    robot2 = robot_link(secure, pki, clients, "robot-2")
    wait_until(lambda: robot2.online, 5, "robot-2 online")
    dispatcher = client(secure, pki, clients, "dispatcher")
    assert not dispatcher.connack.is_failure
    dispatcher.subscribe("uagv/v2/mailbot/+/state")
    dispatcher.subscribe("uagv/v2/mailbot/+/connection")
    dispatcher.publish(V1["order"], _order("robot-1", "for-1"))
    dispatcher.publish(V2["order"], _order("robot-2", "for-2"))
    assert [(n, m["orderId"]) for n, m in fleet_within(robot1)] == [("order", "for-1")]
    assert [(n, m["orderId"]) for n, m in fleet_within(robot2)] == [("order", "for-2")]
    for link, robot in ((robot1, "robot-1"), (robot2, "robot-2")):
        link.publish_fleet("state", json.dumps({"serialNumber": robot, "orderId": ""}).encode())
    wait_until(lambda: dispatcher.on(V1["state"]) and dispatcher.on(V2["state"]), 5, "both states")
    online = {m["serialNumber"] for t, m in dispatcher.messages if t.endswith("/connection")}
    assert online == {"robot-1", "robot-2"}


def test_a_robot_cannot_order_another_nor_pass_itself_off_as_the_dispatcher(
    secure: Mosquitto, pki: Pki, clients: list[Any]
) -> None:
    robot1 = online_robot_link(secure, pki, clients)
    dispatcher = client(secure, pki, clients, "dispatcher")
    dispatcher.subscribe("uagv/v2/mailbot/+/state")
    # robot-2's account cannot log in as the dispatcher with its own password ...
    impostor = client(secure, pki, clients, "dispatcher", password=PASSWORDS["robot-2"])
    assert impostor.connack.is_failure
    # ... and with its own account it may write no order, no instant action, and no other state.
    robot2 = client(secure, pki, clients, "robot-2")
    robot2.subscribe(V1["order"])  # nor read robot-1's orders (nothing is delivered: see the end)
    robot2.publish(V1["order"], _order("robot-1", "from-robot-2"))
    robot2.publish(V1["instantActions"], json.dumps({"actions": []}))
    robot2.publish(V2["order"], _order("robot-2", "to-itself"))
    robot2.publish(V1["state"], json.dumps({"serialNumber": "robot-1", "orderId": "fake"}))
    # The dispatcher's order, sent after, arrives first and alone: robot-2's were dropped.
    dispatcher.publish(V1["order"], _order("robot-1", "from-dispatcher"))
    got = fleet_within(robot1)
    assert [(n, m["orderId"]) for n, m in got] == [("order", "from-dispatcher")]
    time.sleep(0.3)
    assert robot1.fleet_messages() == []
    assert robot2.on(V1["order"]) == []
    assert dispatcher.on(V1["state"]) == []
    # The dispatcher cannot use the dashboard's command topic either.
    dispatcher.publish(R1.command, deliver("from-dispatcher"))
    time.sleep(0.3)
    assert robot1.commands() == []
