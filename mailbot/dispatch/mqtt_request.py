"""A delivery request that arrives by MQTT: its payload checked field by field, the request
added to the queue, and the one-line answer (docs/dispatch.md)."""

from __future__ import annotations

import datetime as dt
import json
import logging

from mailbot.dispatch.database import Database
from mailbot.dispatch.models import RequestSource
from mailbot.dispatch.requests import add_request, checked_request
from mailbot.errors import MailbotError
from mapping.model import TunnelMap

log = logging.getLogger("mailbot.dispatch")

#: A request's fields (True: required): each a string of printable text, at most this long.
REQUEST_FIELDS = {"id": False, "from": True, "to": True, "sender": True, "recipient": True}
MAX_FIELD_CHARS = 200
MAX_REQUEST_BYTES = 4096


def take_request(db: Database, tmap: TunnelMap, who: str, payload: bytes, now: dt.datetime) -> bytes:
    """A delivery request from account ``who``: ``{"id", "from", "to", "sender", "recipient"}``.
    Added as a queued request, audited as ``mqtt:<who>``; the answer says which request it
    became, or why it was refused, in one line."""
    request_id: str | None = None
    try:
        fields = request_fields(payload)
        request_id = fields.get("id")
        ask = checked_request(
            tmap, fields["from"], fields["to"], sender=fields["sender"], recipient=fields["recipient"]
        )
        with db.transaction() as session:
            request = add_request(
                session,
                tmap,
                ask.origin,
                ask.destination,
                sender=ask.sender,
                recipient=ask.recipient,
                actor=f"mqtt:{who}",
                source=RequestSource.MQTT,
                now=now,
            )
            answer: dict[str, object] = {"id": request_id, "accepted": True, "request": request.as_dict()}
    except MailbotError as err:
        log.warning("request from %s refused: %s", who, err)
        answer = {"id": request_id, "accepted": False, "reason": str(err)}
    return json.dumps(answer, separators=(",", ":")).encode("utf-8")


def request_fields(payload: bytes) -> dict[str, str]:
    """A request's fields, or MailbotError in one line: a JSON object of at most 4 KiB whose
    members are the known fields, each printable text."""
    if len(payload) > MAX_REQUEST_BYTES:
        raise MailbotError(f"request: {len(payload)} bytes is over the {MAX_REQUEST_BYTES}-byte limit")
    try:
        obj = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        raise MailbotError("request: not a JSON object in UTF-8") from None
    if not isinstance(obj, dict):
        raise MailbotError("request: not a JSON object")
    unknown = sorted(set(obj) - set(REQUEST_FIELDS))
    if unknown:
        raise MailbotError(f"request: unknown field {unknown[0][:40]!r}")
    fields: dict[str, str] = {}
    for name, required in REQUEST_FIELDS.items():
        value = obj.get(name)
        if value is None:
            if required:
                raise MailbotError(f"request: {name!r} is missing")
            continue
        if not (isinstance(value, str) and 0 < len(value) <= MAX_FIELD_CHARS and value.isprintable()):
            raise MailbotError(f"request: {name!r} must be 1–{MAX_FIELD_CHARS} printable characters")
        fields[name] = value
    return fields
