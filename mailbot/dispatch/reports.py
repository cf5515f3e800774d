"""What a robot's VDA 5050 state says about the order the dispatcher gave it: the pickup's and
drop-off's waits, a rejection or a failed run naming the order, an order forgotten on restart."""

from __future__ import annotations

import functools
import json

from mailbot.fleet.messages import WAIT_FOR_TRIGGER, ActionStatus
from mailbot.fleet.vda5050 import Report


@functools.lru_cache(maxsize=256)
def trigger_waits(order_json: str) -> tuple[str, str]:
    """The actionIds of an order's first and last waitForTrigger: the pickup and the drop-off
    (asked on every state a robot sends, so each order is parsed once)."""
    try:
        nodes = json.loads(order_json)["nodes"]
    except (ValueError, KeyError, TypeError):
        return "", ""
    ids = [
        a["actionId"] for n in nodes for a in n.get("actions", []) if a.get("actionType") == WAIT_FOR_TRIGGER
    ]
    return (ids[0], ids[-1]) if ids else ("", "")


def rejection(report: Report, order_id: str) -> str | None:
    """Why the robot refused order ``order_id`` outright (an order error naming it), if it did."""
    return next(
        (d for kind, d, order in report.errors if kind.startswith("order") and order == order_id), None
    )


def run_failure(report: Report, order_id: str) -> str | None:
    """The robot's reason when its run of order ``order_id`` failed (``runFailed``), if it did."""
    return next((d for kind, d, order in report.errors if kind == "runFailed" and order == order_id), None)


def pending(report: Report) -> bool:
    """An action of the robot's order is still waiting or running."""
    return any(status in (ActionStatus.WAITING, ActionStatus.RUNNING) for status in report.actions.values())


def forgot(report: Report) -> bool:
    """The robot holds no order at all: it restarted (the service forgets its order)."""
    return report.order_id == "" and report.nodes_left == 0 and not pending(report)
