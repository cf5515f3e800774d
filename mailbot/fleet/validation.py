"""Checking a VDA 5050 message, once parsed from JSON, against the official JSON Schema of its topic
and then against :data:`LIMITS`, the project's tightening of it.

The official schemas are ``json_schemas/`` of VDA5050/VDA5050, release/2.1.0, vendored unmodified in
``schemas/vda5050-2.1.0/`` and checked with jsonschema (draft 2020-12, ``date-time`` checked by
rfc3339-validator). A message that fails is one :class:`MessageError` line,
``<topic>: <path>: <problem>``, such as ``order: nodes[1].released: must be a boolean, not "yes"``:
the path as Python would index the message (none for the top level) and the value cut short.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from functools import cache
from importlib.resources import files
from typing import Any

from jsonschema import Draft202012Validator, FormatChecker
from jsonschema.exceptions import ValidationError, best_match

from mailbot.errors import MailbotError

#: The official schemas, one ``<topic>.schema`` each.
VDA5050_SCHEMAS = files("mailbot.fleet") / "schemas" / "vda5050-2.1.0"
#: The longest id this robot takes (the factsheet's ``idLen``).
MAX_ID_CHARS = 200
UINT32_MAX = 2**32 - 1
#: How much of a value a message shows.
SHOWN_CHARS = 40
#: A refusal is cut to fit this, whatever the path and the value.
MAX_LINE_CHARS = 199


class MessageError(MailbotError):
    """A VDA 5050 message that does not parse: one line naming the topic, the field and the value."""


def show(value: object, limit: int = SHOWN_CHARS) -> str:
    """A value as JSON would write it, cut short: for one-line messages."""
    try:
        text = json.dumps(value, ensure_ascii=True)
    except (TypeError, ValueError, RecursionError):
        text = f"a {type(value).__name__} that cannot be shown"  # too deep, too many digits
    return _cut(text, limit)


def _cut(text: str, limit: int) -> str:
    return text if len(text) <= limit else text[: limit - 1] + "…"


# -- the project's limits -----------------------------------------------------------------------------

_ID = {"minLength": 1, "maxLength": MAX_ID_CHARS, "format": "printable"}
_UINT32 = {"minimum": 0, "maximum": UINT32_MAX}
_ACTIONS = {"items": {"properties": {"actionId": _ID}}}
_HEADER = {
    "headerId": _UINT32,
    # printable as well, since "$" in Python's re also matches before a final newline
    "version": {"pattern": r"^2\.[0-9]+\.[0-9]+$", "format": "printable"},
}
_LIMITS_COMMENT = (
    "mailbot's limits, checked after the official schema has passed (so the types are right): "
    "headerId, orderUpdateId and sequenceId are uint32, as the specification's tables say and its "
    f"schema does not; ids are 1-{MAX_ID_CHARS} printable characters (str.isprintable), as the "
    "robot's factsheet announces (idLen), so that they are safe to log, show and send on; the "
    "version is 2.x.y, the major version this robot speaks."
)
#: The project's own tightening of the official schemas, per topic.
LIMITS: dict[str, dict[str, Any]] = {
    "order": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$comment": _LIMITS_COMMENT,
        "properties": {
            **_HEADER,
            "orderId": _ID,
            "orderUpdateId": _UINT32,
            "zoneSetId": _ID,
            "nodes": {
                "items": {
                    "properties": {
                        "nodeId": _ID,
                        "sequenceId": _UINT32,
                        "nodePosition": {"properties": {"mapId": _ID}},
                        "actions": _ACTIONS,
                    }
                }
            },
            "edges": {
                "items": {
                    "properties": {
                        "edgeId": _ID,
                        "sequenceId": _UINT32,
                        "startNodeId": _ID,
                        "endNodeId": _ID,
                        "actions": _ACTIONS,
                    }
                }
            },
        },
    },
    "instantActions": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$comment": _LIMITS_COMMENT,
        "properties": {**_HEADER, "actions": _ACTIONS},
    },
    # What robots send, as the dispatcher reads it.
    "state": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$comment": _LIMITS_COMMENT,
        "properties": {
            **_HEADER,
            "orderId": {"maxLength": MAX_ID_CHARS, "format": "printable"},
            "orderUpdateId": _UINT32,
            "lastNodeId": {"maxLength": MAX_ID_CHARS, "format": "printable"},
            "actionStates": {"items": {"properties": {"actionId": _ID}}},
        },
    },
    "connection": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$comment": _LIMITS_COMMENT,
        "properties": _HEADER,
    },
}


def _printable(value: object) -> bool:
    return not isinstance(value, str) or value.isprintable()


#: jsonschema's formats (date-time among them) and the limits' "printable".
_FORMATS = FormatChecker()
_FORMATS.checks("printable")(_printable)


@cache
def _validators(topic_name: str) -> tuple[Draft202012Validator, Draft202012Validator]:
    """The official schema's validator of a topic and the limits' (each schema loaded once)."""
    official = json.loads((VDA5050_SCHEMAS / f"{topic_name}.schema").read_text(encoding="utf-8"))
    return (
        Draft202012Validator(official, format_checker=_FORMATS),
        Draft202012Validator(LIMITS[topic_name], format_checker=_FORMATS),
    )


def validate(topic_name: str, message: object) -> None:
    """Raise MessageError unless ``message`` (parsed JSON) follows the official schema of
    ``topic_name`` (``order``, ``instantActions``, ``state`` or ``connection``) and then
    :data:`LIMITS`."""
    for validator in _validators(topic_name):
        try:
            error = best_match(validator.iter_errors(message))
        except RecursionError:  # json.loads took it, but nested nearly as deep as Python goes
            raise MessageError(f"{topic_name}: nested too deeply to check") from None
        if error is not None:
            raise MessageError(error_line(topic_name, error))


# -- one line for an error ----------------------------------------------------------------------------

_KINDS = {
    "array": "an array",
    "boolean": "a boolean",
    "integer": "an integer",
    "null": "null",
    "number": "a number",
    "object": "an object",
    "string": "a string",
}
_FORMAT_WORDS = {"date-time": "an RFC 3339 date-time", "printable": "printable text"}
_BOUNDS = {"minimum": "≥", "maximum": "≤"}


def _kinds(types: str | list[str]) -> str:
    """A schema's ``type`` in words: "an array, a boolean or a number"."""
    words = [_KINDS.get(t, t) for t in ([types] if isinstance(types, str) else types)]
    return words[0] if len(words) == 1 else ", ".join(words[:-1]) + " or " + words[-1]


def _path(parts: Iterable[str | int]) -> str:
    """``nodes[1].released`` from the path ``nodes, 1, released``."""
    text = ""
    for part in parts:
        text += f"[{part}]" if isinstance(part, int) else f".{part}" if text else part
    return text


def error_line(topic_name: str, error: ValidationError) -> str:
    """``<topic>: <path>: <problem>``: one line under 200 characters for a jsonschema error, its
    problem in words that show the value cut short."""
    path, problem = _explain(error)
    line = f"{topic_name}: {path}: {problem}" if path else f"{topic_name}: {problem}"
    return _cut(line, MAX_LINE_CHARS)


def _explain(error: ValidationError) -> tuple[str, str]:
    """An error's path (that of a missing member for ``required``) and its problem."""
    keyword, wanted, value = error.validator, error.validator_value, error.instance
    parts = list(error.absolute_path)
    if keyword == "required":  # the path of what is missing, and what it must be
        missing = next(key for key in wanted if key not in value)
        member = error.schema.get("properties", {}).get(missing, {})
        kind = f"; must be {_kinds(member['type'])}" if "type" in member else ""
        return _path([*parts, missing]), "missing" + kind
    if keyword == "type":
        problem = f"must be {_kinds(wanted)}, not {show(value)}"
    elif keyword == "enum":
        choices = ", ".join(w if isinstance(w, str) else show(w) for w in wanted)
        problem = f"must be one of {choices}, not {show(value)}"
    elif keyword in _BOUNDS:
        problem = f"must be {_BOUNDS[keyword]} {wanted}, not {show(value)}"
    elif keyword == "pattern":
        problem = f"must match {wanted}, not {show(value)}"
    elif keyword == "minLength":
        problem = f"must have {wanted} or more characters, not {show(value)}"
    elif keyword == "maxLength":
        problem = f"must have {wanted} or fewer characters, not {len(value)}: {show(value)}"
    elif keyword == "format" and wanted in _FORMAT_WORDS:
        problem = f"must be {_FORMAT_WORDS[wanted]}, not {show(value)}"
    else:  # jsonschema's own words, which show the value as Python would
        problem = _cut(" ".join(error.message.splitlines()), 100)
    return _path(parts), problem
