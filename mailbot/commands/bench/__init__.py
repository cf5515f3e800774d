"""``mailbot bench``: success rates over many simulated runs (the machinery is ``mailbot.bench``),
one module a bench: ``intersections``, ``delivery``, ``stack``, ``lineage`` and ``shift``.

Runs go to a process pool (``--workers``); every trial's numbers come from the seed and the
trial's index alone, so the results do not depend on the number of workers or their timing.
They drive with the robot's config (``mailbot.config.load()``: its IR profile, radio fit, tuned
gains and loop); without a config file, the defaults, which is what docs/autonomy.md measured.
"""

from __future__ import annotations

import argparse

from mailbot.commands.bench import delivery, intersections, lineage, shift, stack


def register(verbs: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    bench = verbs.add_parser(
        "bench",
        help="success rates over many simulated runs",
        description="Success rates over many simulated runs.",
    )
    kinds = bench.add_subparsers(dest="bench", required=True, metavar="BENCH")
    for command in (intersections, delivery, stack, lineage, shift):
        command.register(kinds)
