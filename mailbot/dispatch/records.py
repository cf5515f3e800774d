"""The dispatcher's rows: a request's state changed with its audit row, a robot's row, the
assignments still live. Each call works inside the caller's transaction and writes at ``t``."""

from __future__ import annotations

import datetime as dt
import json

from sqlalchemy import select
from sqlalchemy.orm import Session

from mailbot.dispatch.models import Assignment, AssignmentState, AuditEvent, Request, RequestState, Robot

#: Who the audit log names for what the dispatcher does.
ACTOR = "dispatcher"
#: An assignment in one of these states holds its robot.
LIVE = (AssignmentState.ASSIGNED, AssignmentState.UNDERWAY)


def audit(
    session: Session, request: Request, action: str, detail: dict[str, object], *, t: dt.datetime
) -> None:
    session.add(
        AuditEvent(
            t=t, actor=ACTOR, action=action, request_id=request.id, detail=json.dumps(detail, sort_keys=True)
        )
    )


def set_state(
    session: Session,
    request: Request,
    state: RequestState,
    action: str,
    detail: dict[str, object],
    *,
    t: dt.datetime,
) -> None:
    """``request`` to ``state``, audited as ``action`` with ``detail``."""
    request.state = state
    request.updated_t = t
    audit(session, request, action, detail, t=t)


def robot_row(session: Session, serial: str) -> Robot:
    """The robot's row, added when it is heard from for the first time."""
    row = session.get(Robot, serial)
    if row is None:
        row = Robot(serial=serial, online=False, battery_fraction=None, last_node=None, last_seen_t=None)
        session.add(row)
    return row


def busy_robots(session: Session) -> set[str]:
    """The robots with a live assignment."""
    return {a.robot_serial for a in session.scalars(select(Assignment).where(Assignment.state.in_(LIVE)))}


def live_assignment(session: Session, serial: str) -> Assignment | None:
    """The robot's latest live assignment, if it has one."""
    return session.scalars(
        select(Assignment)
        .where(Assignment.robot_serial == serial, Assignment.state.in_(LIVE))
        .order_by(Assignment.id.desc())
    ).first()
