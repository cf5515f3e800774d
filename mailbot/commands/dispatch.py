"""``mailbot dispatch``: the fleet's dispatcher — requests from its database and from operators
over MQTT, assigned to robots as VDA 5050 orders and followed to delivery, until SIGTERM
(docs/dispatch.md). Logs go to stdout for journald.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import time
from types import FrameType

from mailbot.commands.args import DEFAULT_MAP
from mailbot.commands.request import add_database_option
from mailbot.commands.run import broker_access, load_config

log = logging.getLogger("mailbot.dispatch")

#: How often the dispatcher assigns, cancels and sends again (seconds); messages are taken at once.
STEP_S = 0.5
#: The loop's wait for messages when there is nothing to do.
IDLE_S = 0.02


def register(verbs: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    dispatch = verbs.add_parser(
        "dispatch",
        help="the fleet's dispatcher: requests to robots, until SIGTERM",
        description="Assign delivery requests to robots as VDA 5050 orders and follow them to "
        "delivery (docs/dispatch.md). Requests come from `mailbot request add` (the same database) "
        "and from operators over MQTT.",
    )
    dispatch.add_argument("--config", metavar="FILE", help="a TOML config whose [broker] is the dispatcher's")
    add_database_option(dispatch)
    dispatch.add_argument("--map", default=DEFAULT_MAP, help=f"the tunnels' map (default {DEFAULT_MAP})")
    dispatch.add_argument("--broker", metavar="HOST[:PORT]", help="the MQTT broker (default: the config's)")
    dispatch.add_argument("-v", "--verbose", action="store_true", help="log debug messages too")
    dispatch.set_defaults(handler=_dispatch)


def _dispatch(args: argparse.Namespace) -> int:
    from mailbot.dispatch.database import default_url, open_database
    from mailbot.dispatch.dispatcher import Dispatcher
    from mailbot.dispatch.link import DispatcherLink
    from mapping import store

    logging.basicConfig(
        stream=sys.stdout,
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
        force=True,
    )
    cfg = load_config(args)
    # Checked before anything opens: a bad password file stops it with nothing started.
    access = broker_access(args, cfg, "dispatcher")
    tmap = store.load(args.map).require_valid()
    db = open_database(args.db or default_url())
    link = DispatcherLink(access)
    received: list[int] = []

    def stop(signum: int, frame: FrameType | None) -> None:
        if not received:
            log.info("%s: stopping", signal.Signals(signum).name)
        received.append(signum)

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        dispatcher = Dispatcher(db, tmap, link.send)
        link.start()
        log.info("dispatcher: requests in %s; broker %s", db.url, access.describe())
        next_step = 0.0
        while not received:
            messages = link.received()
            for message in messages:
                if message.kind == "state":
                    dispatcher.on_state(message.who, message.payload)
                elif message.kind == "connection":
                    dispatcher.on_connection(message.who, message.payload)
                else:
                    link.answer(message.who, dispatcher.on_request(message.who, message.payload))
            now = time.monotonic()
            if now >= next_step:
                dispatcher.step()
                next_step = now + STEP_S
            elif not messages:
                time.sleep(IDLE_S)
    finally:
        link.close()
        db.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0
