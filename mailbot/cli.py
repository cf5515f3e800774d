"""``mailbot``: the robot's command line (simulation, probes, service and dashboard as they land).

``mailbot map …`` is ``mailbot-map …``, so one entry point reaches the map tools too.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from mailbot import __version__


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mailbot", description="The mailbot mail-delivery robot.")
    parser.add_argument("--version", action="version", version=f"mailbot {__version__}")
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    verbs.add_parser("map", help="the map tools (same as mailbot-map)", add_help=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["map"]:
        from mapping.cli import main as map_main

        return map_main(argv[1:])
    build_parser().parse_args(argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
