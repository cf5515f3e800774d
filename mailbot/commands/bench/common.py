"""What the benches' commands share: the pool and results-file options, a recorded run over
the jobs a results file lacks, and a rate as a percentage."""

from __future__ import annotations

import argparse
import hashlib
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mailbot import config as robot_config
from mailbot.commands.args import positive_int

if TYPE_CHECKING:
    from rich.console import Console


def workers_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--workers",
        type=positive_int,
        default=os.cpu_count() or 1,
        metavar="W",
        help="processes to run in (default: one per CPU)",
    )


def results_option(parser: argparse.ArgumentParser, jobs: str) -> None:
    parser.add_argument(
        "--results",
        type=Path,
        metavar="FILE",
        help=f"append each run to FILE as a JSON line as it ends; when FILE holds part of the same "
        f"measurement (same code, options and {jobs}), run only the {jobs} it lacks",
    )


def run_recorded(
    args: argparse.Namespace,
    header: dict[str, Any],
    *,
    config: robot_config.Config,
    work: Callable[[Any], dict[str, Any]],
    jobs: Sequence[Any],
    check: Callable[[dict[str, Any]], str | None],
    console: Console,
    noun: str,
) -> list[dict[str, Any]]:
    """``work`` over the ``jobs`` that ``--results`` does not hold yet, each run written there as
    it ends; every job's run, in order. ``header`` gains the hash of ``config`` (the one the
    jobs drive with) and the code's."""
    from mailbot.bench.pool import run_all
    from mailbot.bench.results import ResultsFile, code_identity

    header = {**header, "config": hashlib.sha256(repr(config).encode()).hexdigest()[:16], **code_identity()}
    with ResultsFile(args.results, header, check) as results:
        todo = results.pending()
        run_all(
            work,
            [jobs[i] for i in todo],
            args.workers,
            console=None if args.json else console,
            description=f"{len(todo)} of {len(jobs)} {noun}",
            on_result=lambda k, run: results.add(todo[k], run),
        )
        return results.runs()


def rate(k: int, n: int) -> str:
    return f"{100 * k / n:.1f} %" if n else "–"
