"""``mailbot run``: the headless service — the robot, its jobs and the broker, until SIGTERM.

On the Pi it drives the Create 2 on the configured serial port with the IR ADC on I²C and BlueZ;
``--port DEVICE --sensors PATH`` drives the OI emulator's pty instead, its IR and beacons over the
emulator's sensor link; ``--sim`` drives the simulator in-process. SIGTERM or SIGINT ends the loop,
which stops the wheels and leaves the robot in Passive, so that it charges. Logs go to stdout for
journald. See docs/service.md.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

from mailbot.commands.args import add_noise_option, add_record_options, noise_of, record_path, seed
from mailbot.errors import MailbotError

if TYPE_CHECKING:
    from mailbot.config import Config
    from mailbot.service.credentials import BrokerAccess
    from mapping.model import TunnelMap

log = logging.getLogger("mailbot.service")


def register(verbs: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    run = verbs.add_parser(
        "run",
        help="the headless service: jobs, the robot and the broker",
        description="Run the robot's service until SIGTERM or SIGINT (docs/service.md). Without "
        "--sim or --port it drives the real robot.",
    )
    add_service_options(run)
    where = run.add_mutually_exclusive_group()
    where.add_argument("--sim", action="store_true", help="drive the simulator instead of a robot")
    where.add_argument(
        "--port", metavar="DEVICE", help="the Create 2's serial device (default: the config's)"
    )
    run.add_argument(
        "--sensors",
        metavar="PATH",
        help="with --port: read IR and beacons from `mailbot emulate --sensors PATH`",
    )
    run.add_argument("--at", metavar="STATION", help="where the robot is now (default [service] home)")
    broker = run.add_mutually_exclusive_group()
    broker.add_argument("--broker", metavar="HOST[:PORT]", help="the MQTT broker (default: the config's)")
    broker.add_argument("--offline", action="store_true", help="no broker: jobs come from the job file only")
    run.add_argument("--seed", type=seed, default=0, help="with --sim: the simulation's seed")
    add_noise_option(run)
    run.add_argument(
        "--fast", action="store_true", help="with --sim: simulated time, as fast as the CPU allows"
    )
    add_record_options(run)
    run.add_argument("-v", "--verbose", action="store_true", help="log debug messages too")
    run.set_defaults(handler=_run)


def add_service_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE", help="the robot's TOML config (default: see docs)")
    parser.add_argument("--jobs", metavar="FILE", help="the SQLite job file (default: [service] jobs_db)")


def load_config(args: argparse.Namespace, *, named_must_exist: bool = False) -> Config:
    """``--config``, else the default file (``config.default_path``). With ``named_must_exist``
    (the service), a ``$MAILBOT_CONFIG`` that names no file is an error, not the defaults: a robot
    must not drive on defaults because of a typo in its unit file."""
    from mailbot import config

    if args.config and not Path(args.config).is_file():
        raise MailbotError(f"{args.config}: no such config file")
    named = os.environ.get(config.CONFIG_ENV)
    if named_must_exist and not args.config and named and not Path(named).is_file():
        raise MailbotError(f"{named}: no such config file (named by ${config.CONFIG_ENV})")
    return config.load(Path(args.config) if args.config else None)


def jobs_path(args: argparse.Namespace, cfg: Config) -> Path:
    """``--jobs``, else the config's, else systemd's ``$STATE_DIRECTORY``, else the user's state dir."""
    if args.jobs:
        return Path(args.jobs)
    if cfg.service.jobs_db:
        return Path(cfg.service.jobs_db)
    if os.environ.get("STATE_DIRECTORY"):
        return Path(os.environ["STATE_DIRECTORY"].split(":")[0]) / "jobs.sqlite"
    base = Path(os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state")
    return base / "mailbot" / "jobs.sqlite"


def broker_access(args: argparse.Namespace, cfg: Config, default_username: str) -> BrokerAccess:
    """The config's ``[broker]``, at ``--broker`` where given, its files read and checked."""
    from mailbot.service import credentials

    host, port = (None, None) if args.broker is None else parse_broker(args.broker, cfg.broker.port)
    return credentials.broker_access(cfg.broker, default_username, host, port)


def parse_broker(text: str, default_port: int) -> tuple[str, int]:
    """``HOST``, ``HOST:PORT``, ``[IPV6]:PORT`` or a bare IPv6 address (``::1``)."""
    host, port = text, ""
    if text.startswith("["):
        host, bracket, rest = text[1:].partition("]")
        if not bracket or (rest and not rest.startswith(":")):
            raise MailbotError(f"--broker: {text!r} is not [ADDRESS] or [ADDRESS]:PORT")
        port = rest[1:]
    elif text.count(":") == 1:
        host, _, port = text.partition(":")
    if not host:
        raise MailbotError(f"--broker: no host in {text!r}")
    if not host.isprintable() or any(c.isspace() for c in host):
        raise MailbotError(f"--broker: {host!r} is not a host name or address")
    if not port:
        return host, default_port
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise MailbotError(f"--broker: port must be 1–65535, not {port!r}")
    return host, int(port)


def station_of(tmap: TunnelMap, name: str | None, cfg: Config) -> str:
    name = name or cfg.service.home or None
    if name is None:
        first = next((j.id for j in tmap.junctions.values() if j.station), None)
        if first is None:
            raise MailbotError("the map has no stations: give --at")
        return first
    try:
        return tmap.junction(name).id
    except Exception as exc:
        raise MailbotError(f"--at: {exc}") from None


def _run(args: argparse.Namespace) -> int:
    from mailbot.clock import MonotonicClock, SimClock
    from mailbot.messages import STOP, OiMode
    from mailbot.runner import Robot
    from mailbot.service.jobs import JobStore
    from mailbot.service.memory import Place, remembered_place
    from mailbot.service.mqtt import MqttLink
    from mailbot.service.service import Service
    from mailbot.sim.station import robot_at_station
    from mapping import store

    logging.basicConfig(
        stream=sys.stdout,
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
        force=True,
    )
    if args.sensors and not args.port:
        raise MailbotError("--sensors needs --port (the emulator's device)")
    if args.fast and not args.sim:
        raise MailbotError("--fast needs --sim: a real robot runs in real time")
    record = record_path(args)
    cfg = load_config(args, named_must_exist=True)
    # Checked before anything opens: a bad password file must stop the service with nothing started.
    access = None if args.offline else broker_access(args, cfg, cfg.service.robot_id)
    tmap = store.load(cfg.service.map).require_valid()
    home = station_of(tmap, args.at, cfg)
    jobs = JobStore.open(jobs_path(args, cfg))
    # Where the robot is: --at when given, else where it was when the service last stopped.
    remembered = None if args.at else remembered_place(jobs, tmap)
    if args.sim and remembered is not None and remembered.station is None:
        remembered = Place(station=remembered.behind)  # a simulated robot starts at a station
    place = remembered or Place(station=home)
    if args.sim and place.station is not None and not tmap.junctions[place.station].dock:
        # The simulated robot stands down the station's first hallway: the service must know which.
        from mailbot.sim.station import station_facing

        place = Place(station=place.station, facing=station_facing(tmap, place.station))
    clock = SimClock() if args.fast else MonotonicClock()
    robot: Robot
    closers = []
    ir_profile = None
    if args.sim:
        sim = robot_at_station(
            tmap, place.station, seed=args.seed, clock=clock, noise=noise_of(args), config=cfg
        )
        robot, ir_profile = sim, sim.ir_profile

        def close_sim() -> None:
            sim.drive(STOP)
            sim.set_mode(OiMode.PASSIVE)

        closers.append(close_sim)
    else:
        from mailbot.robot.create2_robot import open_robot

        sensors = Path(args.sensors) if args.sensors else None
        hardware = open_robot(cfg, tmap.beacon_macs(), clock, port=args.port, sensors=sensors)
        robot = hardware
        closers.append(hardware.close)
    link = None
    if access is not None:
        link = MqttLink(cfg.service.robot_id, access)
        link.start()
        closers.append(link.close)
    closers.append(jobs.close)
    recorder = None
    if record is not None:
        from mailbot.runner import Recorder

        recorder = Recorder.to_file(record, args.record_every or 1)
        closers.append(recorder.close)
    received: list[int] = []  # the signals that asked the loop to end

    def stop(signum: int, frame: FrameType | None) -> None:
        if not received:  # a second signal (a process group's, a repeated Ctrl-C) changes nothing
            log.info("%s: stopping", signal.Signals(signum).name)
        received.append(signum)

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        service = Service(
            robot, clock, cfg, tmap, jobs, at=place, link=link, ir_profile=ir_profile, recorder=recorder
        )
        log.info(
            "robot %s at %s%s; jobs in %s; %s",
            cfg.service.robot_id,
            place.describe(),
            " (where it was when the service last stopped)" if remembered is not None else "",
            jobs.path,
            "offline (no broker)" if access is None else f"broker {access.describe()}",
        )
        while not received:
            service.step()
        service.stop(signal.Signals(received[0]).name)
    finally:
        for close in closers:
            try:
                close()
            except Exception as exc:  # closing must reach every part, the robot's Passive first
                log.error("while stopping: %s", exc)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    log.info("stopped; the robot is in Passive")
    return 0
