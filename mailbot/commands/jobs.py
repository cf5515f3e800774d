"""``mailbot jobs``: the service's job file from the command line — add a delivery, list, show,
cancel one, resume a paused one.

A job added, cancelled or resumed here is taken up by a running ``mailbot run`` within half a
second, broker or no broker: the job file is the queue (docs/service.md).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
from typing import TYPE_CHECKING

from mailbot.commands.args import count, job_id
from mailbot.commands.run import add_service_options, jobs_path, load_config
from mailbot.errors import MailbotError

if TYPE_CHECKING:
    from mailbot.config import Config
    from mailbot.service.jobs import Job, JobStore


def register(verbs: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    jobs = verbs.add_parser(
        "jobs",
        help="add, list and show the service's delivery jobs",
        description="The service's jobs, in its SQLite job file.",
    )
    actions = jobs.add_subparsers(dest="action", required=True, metavar="ACTION")
    add = actions.add_parser("add", help="queue a delivery", description="Queue a delivery.")
    add_service_options(add)
    add.add_argument("--to", required=True, metavar="STATION", help="where the mail goes")
    add.add_argument("--from", dest="origin", metavar="STATION", help="collect it here first")
    add.add_argument("--sender")
    add.add_argument("--recipient")
    add.add_argument("--json", action="store_true")
    add.set_defaults(handler=_add)
    listing = actions.add_parser("list", help="the newest jobs", description="The newest jobs.")
    add_service_options(listing)
    listing.add_argument("--limit", type=count(1, 10_000), default=20)
    listing.add_argument("--json", action="store_true", help="one JSON object per line")
    listing.set_defaults(handler=_list)
    show = actions.add_parser("show", help="one job and its history", description="One job and its history.")
    add_service_options(show)
    show.add_argument("job", type=job_id)
    show.add_argument("--json", action="store_true")
    show.set_defaults(handler=_show)
    for name, handler, what in (
        ("cancel", _cancel, "cancel a queued, running or paused job"),
        ("resume", _resume, "resume a paused job (one a restart or a pause left waiting)"),
    ):
        verb = actions.add_parser(name, help=what, description=what[0].upper() + what[1:] + ".")
        add_service_options(verb)
        verb.add_argument("job", type=job_id)
        verb.add_argument("--json", action="store_true")
        verb.set_defaults(handler=handler)


def _store(args: argparse.Namespace, cfg: Config | None = None) -> JobStore:
    from mailbot.service.jobs import JobStore

    return JobStore.open(jobs_path(args, cfg or load_config(args)))


def _when(t: float) -> str:
    return dt.datetime.fromtimestamp(t).strftime("%Y-%m-%d %H:%M:%S")


def _add(args: argparse.Namespace) -> int:
    from mailbot.service.jobs import station_id
    from mapping import store

    cfg = load_config(args)
    tmap = store.load(cfg.service.map).require_valid()
    destination = station_id(tmap, args.to)
    origin = station_id(tmap, args.origin) if args.origin else None
    with _store(args, cfg) as jobs:
        job = jobs.add(destination, origin=origin, sender=args.sender, recipient=args.recipient)
    if args.json:
        print(json.dumps(job.as_dict()))
    else:
        print(f"job {job.id}: {job.origin or 'here'} → {job.destination}, {job.state}")
    return 0


def _list(args: argparse.Namespace) -> int:
    with _store(args) as jobs:
        found = jobs.jobs(limit=args.limit)
    for job in found:
        if args.json:
            print(json.dumps(job.as_dict()))
        else:
            where = f" leg {job.leg}" + (f" after {job.last_junction}" if job.last_junction else "")
            reason = f" ({job.reason})" if job.reason else ""
            print(
                f"{job.id:>4}  {job.state:<9}  {job.origin or 'here'} → {job.destination}"
                f"{where if job.state in ('running', 'paused') else ''}{reason}  {_when(job.updated_t)}"
            )
    return 0


def _show(args: argparse.Namespace) -> int:
    with _store(args) as jobs:
        job = jobs.get(args.job)
        if job is None:
            raise MailbotError(f"job {args.job}: no such job in {jobs.path}")
        history = jobs.history(job.id)
    if args.json:
        print(json.dumps({**job.as_dict(), "history": [list(h) for h in history]}))
        return 0
    print(f"job {job.id}: {job.origin or 'here'} → {job.destination}, {job.state}, leg {job.leg}")
    for t, state, reason in history:
        print(f"  {_when(t)}  {state:<9}  {reason or ''}")
    return 0


def _cancel(args: argparse.Namespace) -> int:
    from mailbot.service.jobs import JobState

    with _store(args) as jobs:
        job = jobs.transition(args.job, JobState.CANCELLED, reason="cancelled by operator (mailbot jobs)")
    return _report(args, job)


def _resume(args: argparse.Namespace) -> int:
    from mailbot.service.jobs import JobState
    from mailbot.service.memory import remembered_estop

    with _store(args) as jobs:
        if remembered_estop(jobs):
            raise MailbotError("the e-stop is engaged: release it before resuming a job")
        job = jobs.transition(args.job, JobState.RUNNING, reason="resumed by operator (mailbot jobs)")
    return _report(args, job)


def _report(args: argparse.Namespace, job: Job) -> int:
    if args.json:
        print(json.dumps(job.as_dict()))
    else:
        print(f"job {job.id}: {job.origin or 'here'} → {job.destination}, {job.state}")
    return 0
