"""``mailbot request``: the dispatcher's request book from the command line — ask for a delivery,
list the requests, cancel one. Each change is audited as ``cli:<login name>`` (docs/dispatch.md).
"""

from __future__ import annotations

import argparse
import datetime as dt
import getpass
import json
import os
from typing import TYPE_CHECKING

from mailbot.commands.args import DEFAULT_MAP, positive_int

if TYPE_CHECKING:
    from mailbot.dispatch.database import Database
    from mailbot.dispatch.models import Request, RequestState


def register(verbs: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    request = verbs.add_parser(
        "request",
        help="add, list and cancel the dispatcher's delivery requests",
        description="The dispatcher's delivery requests, in its database (docs/dispatch.md).",
    )
    actions = request.add_subparsers(dest="action", required=True, metavar="ACTION")
    add = actions.add_parser("add", help="ask for a delivery", description="Ask for a delivery.")
    add.add_argument("--from", dest="origin", required=True, metavar="STATION", help="where the mail is")
    add.add_argument("--to", dest="destination", required=True, metavar="STATION", help="where it goes")
    add.add_argument("--sender", required=True, help="who sends it (1–100 printable characters)")
    add.add_argument("--recipient", required=True, help="who receives it (1–100 printable characters)")
    add.add_argument("--map", default=DEFAULT_MAP, help=f"the stations' map (default {DEFAULT_MAP})")
    add_database_option(add)
    add.add_argument("--json", action="store_true", help="the request as one JSON object")
    add.set_defaults(handler=_add)
    listing = actions.add_parser("list", help="the requests, oldest first", description="The requests.")
    listing.add_argument(
        "--state",
        type=_state,
        metavar="STATE",
        help="only those queued, assigned, underway, delivered, failed or cancelled",
    )
    add_database_option(listing)
    listing.add_argument("--json", action="store_true", help="one JSON object per line")
    listing.set_defaults(handler=_list)
    cancel = actions.add_parser(
        "cancel",
        help="cancel a queued or assigned request",
        description="Cancel a queued or assigned request.",
    )
    cancel.add_argument("request", type=positive_int, metavar="N", help="the request's number")
    cancel.add_argument("--reason", metavar="TEXT", help="why (kept with the request)")
    add_database_option(cancel)
    cancel.set_defaults(handler=_cancel)


def add_database_option(parser: argparse.ArgumentParser) -> None:
    """``--db URL``: the dispatcher's database (``mailbot request`` and ``mailbot dispatch``)."""
    parser.add_argument(
        "--db",
        metavar="URL",
        help="sqlite:///FILE or postgresql://USER:PASSWORD@HOST/DATABASE (default: $MAILBOT_DISPATCH_DB, "
        "else ~/.local/share/mailbot/dispatch.sqlite3)",
    )


def _state(text: str) -> RequestState:
    from mailbot.dispatch.models import RequestState

    try:
        return RequestState(text)
    except ValueError:
        states = ", ".join(state.value for state in RequestState)
        raise argparse.ArgumentTypeError(f"not a request state: {text!r} (one of {states})") from None


def _open(args: argparse.Namespace) -> Database:
    from mailbot.dispatch.database import default_url, open_database

    return open_database(args.db or default_url())


def _actor() -> str:
    """``cli:`` and the login name (the user id where the system has no name for it)."""
    try:
        return f"cli:{getpass.getuser()}"
    except (OSError, KeyError):
        return f"cli:uid-{os.getuid()}"


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


def _line(request: Request) -> str:
    return f"request {request.id}: {request.origin} → {request.destination}, {request.state}"


def _add(args: argparse.Namespace) -> int:
    from mailbot.dispatch.models import RequestSource
    from mailbot.dispatch.requests import add_request, checked_request
    from mapping import store

    tmap = store.load(args.map).require_valid()
    # A request that would be refused is refused before the database is opened (or made).
    checked_request(tmap, args.origin, args.destination, sender=args.sender, recipient=args.recipient)
    with _open(args) as db, db.transaction() as session:
        request = add_request(
            session,
            tmap,
            args.origin,
            args.destination,
            sender=args.sender,
            recipient=args.recipient,
            actor=_actor(),
            source=RequestSource.CLI,
            now=_now(),
        )
    if args.json:
        print(json.dumps(request.as_dict()))
    else:
        print(f"{_line(request)} (from {request.sender} to {request.recipient})")
    return 0


def _list(args: argparse.Namespace) -> int:
    from rich.table import Table

    from mailbot.commands.output import data_console
    from mailbot.dispatch.requests import list_requests

    with _open(args) as db, db.transaction() as session:
        found = list_requests(session, state=args.state)
    if args.json:
        for request in found:
            print(json.dumps(request.as_dict()))
        return 0
    which = f"{args.state} requests" if args.state else "requests"
    if not found:
        print(f"no {which}")
        return 0
    table = Table(title=f"{len(found)} {which}")
    for column in ("id", "state", "from", "to", "sender", "recipient", "updated", "reason"):
        table.add_column(
            column,
            justify="right" if column == "id" else "left",
            no_wrap=column in ("id", "state", "updated"),
        )
    for request in found:
        table.add_row(
            str(request.id),
            request.state.value,
            request.origin,
            request.destination,
            request.sender,
            request.recipient,
            request.updated_t.astimezone().strftime("%Y-%m-%d %H:%M"),
            request.reason or "",
        )
    data_console().print(table)
    return 0


def _cancel(args: argparse.Namespace) -> int:
    from mailbot.dispatch.requests import cancel_request

    with _open(args) as db, db.transaction() as session:
        request = cancel_request(session, args.request, actor=_actor(), reason=args.reason, now=_now())
    print(_line(request))
    return 0
