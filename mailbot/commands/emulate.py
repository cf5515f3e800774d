"""``mailbot emulate``: a simulated Create 2 on a pseudo-terminal, for a driver to talk to.

It prints the device path (one line) and then runs in real time until SIGINT or SIGTERM, when it
exits 0. See docs/emulator.md.
"""

from __future__ import annotations

import argparse
import signal
import threading
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

from mailbot.commands.args import DEFAULT_MAP, add_noise_option, noise_of, seed
from mailbot.errors import MailbotError

if TYPE_CHECKING:
    from mailbot.sim.emulator import Faults


def register(verbs: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    emulate = verbs.add_parser(
        "emulate",
        help="a simulated Create 2 speaking the Open Interface on a pty",
        description="Run a simulated Create 2 that speaks the Open Interface on a pseudo-terminal. "
        "Prints the device to open (115200 baud) and runs until interrupted (docs/emulator.md).",
    )
    emulate.add_argument(
        "--map", default=DEFAULT_MAP, metavar="MAP", help="map directory, CSV or bundled name"
    )
    emulate.add_argument(
        "--at", metavar="STATION", help="junction to start at (id or name; default the first station)"
    )
    emulate.add_argument("--seed", type=seed, default=0)
    add_noise_option(emulate)
    emulate.add_argument(
        "--fault",
        default="",
        metavar="SPEC",
        help="stream line faults, e.g. corrupt=0.01,drop=0.001,insert=0.001 (per-byte probabilities)",
    )
    emulate.add_argument("--link", metavar="PATH", help="also make PATH a symlink to the device")
    emulate.add_argument(
        "--sensors",
        metavar="PATH",
        help="serve the IR voltages and beacon sightings on this Unix socket (for mailbot run --port)",
    )
    emulate.set_defaults(handler=_emulate)


def parse_faults(text: str) -> Faults:
    from mailbot.sim.emulator import Faults

    try:
        return Faults.parse(text)
    except ValueError as exc:
        raise MailbotError(f"--fault: {exc}") from None


def _emulate(args: argparse.Namespace) -> int:
    import numpy as np

    from mailbot import config
    from mailbot.clock import MonotonicClock
    from mailbot.robot.sensor_link import SensorLinkServer
    from mailbot.sim.emulator import OiEmulator
    from mailbot.sim.station import robot_at_station
    from mapping import store

    faults = parse_faults(args.fault)
    tmap = store.load(args.map).require_valid()
    robot = robot_at_station(
        tmap, args.at, seed=args.seed, clock=MonotonicClock(), noise=noise_of(args), config=config.load()
    )
    link = Path(args.link) if args.link else None
    if link is not None and link.exists() and not link.is_symlink():
        raise MailbotError(f"{link}: exists and is not a symlink; not replacing it")
    done = threading.Event()

    def finish(signum: int, frame: FrameType | None) -> None:
        done.set()

    previous = {sig: signal.signal(sig, finish) for sig in (signal.SIGINT, signal.SIGTERM)}
    sensors = SensorLinkServer(Path(args.sensors)) if args.sensors else None
    emulator = OiEmulator(
        robot, faults=faults, rng=np.random.default_rng(args.seed + 30_000), link=link, sensor_link=sensors
    )
    try:
        with emulator:
            print(emulator.device, flush=True)
            while not done.wait(0.2):
                if emulator.error is not None:
                    raise emulator.error
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0
