"""``mailbot``: the robot's command line.

Verbs live in ``mailbot.commands`` (one module each). ``mailbot map …`` is ``mailbot-map …``, so
one entry point reaches the map tools too. User errors print one line each and exit 1; usage
errors exit 2; nothing prints a traceback unless MAILBOT_DEBUG is set.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from mailbot import __version__
from mailbot.commands import bench, calibrate, dash, dispatch, emulate, jobs, probe, request, run, sim, tune
from mapping.errors import run_verb


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mailbot", description="The mailbot mail-delivery robot.")
    parser.add_argument("--version", action="version", version=f"mailbot {__version__}")
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    verbs.add_parser("map", help="the map tools (same as mailbot-map)", add_help=False)
    probe.register(verbs)
    sim.register(verbs)
    bench.register(verbs)
    calibrate.register(verbs)
    tune.register(verbs)
    emulate.register(verbs)
    run.register(verbs)
    jobs.register(verbs)
    request.register(verbs)
    dispatch.register(verbs)
    dash.register(verbs)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["map"]:
        from mapping.cli import main as map_main

        return map_main(argv[1:])
    args = build_parser().parse_args(argv)
    return run_verb("mailbot", lambda: int(args.handler(args)))


if __name__ == "__main__":
    sys.exit(main())
