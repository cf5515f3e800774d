"""``mailbot dash``: the operator's terminal dashboard (``tui/``), on one of three sources.

- on a broker (the default): every robot it hears on ``mailbot/v1/+/…``, as the config's
  ``[broker]`` and ``--broker`` say, logged in as the login name unless ``[broker] username`` says;
- ``--sim``: the service with a simulated robot, in this process, no broker;
- ``--replay FILE``: a ``mailbot sim --record`` file, played back.

It needs a terminal (``ssh -t``). Bad arguments or files stop it with one line before the screen
is taken over. See docs/dashboard.md.
"""

from __future__ import annotations

import argparse
import getpass
import logging
import sys
from pathlib import Path

from mailbot.commands.args import positive_number, seed
from mailbot.commands.run import add_service_options, broker_access, load_config
from mailbot.errors import MailbotError

#: ``--speed``: how many times faster than real time a simulated robot runs.
MAX_SIM_SPEED = 50.0


def register(verbs: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    dash = verbs.add_parser(
        "dash",
        help="the operator's terminal dashboard",
        description="Watch and command robots from a terminal: on the broker (default), a simulated "
        "robot (--sim) or a recorded run (--replay). Keys are listed at the bottom of the screen.",
    )
    add_service_options(dash)
    source = dash.add_mutually_exclusive_group()
    source.add_argument("--broker", metavar="HOST[:PORT]", help="the MQTT broker (default: the config's)")
    source.add_argument("--sim", action="store_true", help="a simulated robot in this process; no broker")
    source.add_argument("--replay", metavar="FILE", help="play a `mailbot sim --record` file")
    dash.add_argument("--robot", metavar="ID", help="the robot shown first (default: the first heard)")
    dash.add_argument("--map", metavar="MAP", help="the map drawn (default: the config's [service] map)")
    dash.add_argument("--at", metavar="STATION", help="with --sim: where the robot starts (default: home)")
    dash.add_argument("--seed", type=seed, default=0, help="with --sim: the simulation's seed")
    dash.add_argument(
        "--speed",
        type=positive_number(MAX_SIM_SPEED),
        default=None,
        metavar="X",
        help="with --sim or --replay: X times real time",
    )
    dash.add_argument("--trace", metavar="FILE", help="append when each state was published and shown")
    dash.set_defaults(handler=_dash)


def _dash(args: argparse.Namespace) -> int:
    from mapping import store
    from tui.app import DashApp, open_trace
    from tui.sources import Source

    if args.speed is not None and not (args.sim or args.replay):
        raise MailbotError("--speed needs --sim or --replay: live robots run in real time")
    if (args.at or args.seed) and not args.sim:
        raise MailbotError("--at and --seed need --sim")
    cfg = load_config(args)
    tmap = store.load(args.map or cfg.service.map).require_valid()
    source: Source
    if args.replay:
        from tui.replay import ReplaySource, load

        path = Path(args.replay)
        source = ReplaySource(path, load(path), speed=args.speed or 1.0)
    elif args.sim:
        from mailbot.commands.run import station_of
        from tui.sim_source import SimSource

        at = station_of(tmap, args.at, cfg)
        source = SimSource(tmap, cfg, at=at, seed=args.seed, speed=args.speed or 1.0)
    else:
        from tui.sources import MqttSource

        user = getpass.getuser()
        source = MqttSource(broker_access(args, cfg, user), user=user)
    # Checked last: a bad file or argument is reported the same way with or without a terminal.
    if not (sys.stdin.isatty() and sys.stdout.isatty()):
        raise MailbotError("mailbot dash needs a terminal: run it in one (over SSH, `ssh -t`)")
    # Log lines would tear the screen: a simulated service's go nowhere.
    logging.getLogger().handlers.clear()
    logging.getLogger().addHandler(logging.NullHandler())
    trace = open_trace(args.trace)
    try:
        DashApp(source, tmap, robot=args.robot, trace=trace).run()
    finally:
        if trace is not None:
            trace.close()
    return 0
