"""The dispatch database's tables, as SQLAlchemy 2.0 typed declarative models.

These models are the schema: the migrations in ``migrations/versions`` create exactly this, and a
test compares a migrated database with ``Base.metadata`` on SQLite and on PostgreSQL. States are
Python ``StrEnum``s stored as text under a CHECK constraint (not a PostgreSQL enum type), so both
backends hold the same thing. Every constraint and index is named by ``NAMING_CONVENTION``, so a
later migration can name what it alters on either backend.

Times are timezone-aware UTC ``datetime``s, from the caller's clock; SQLite keeps them as UTC text
and gets them back as UTC (``UTCDateTime``).
"""

from __future__ import annotations

import datetime as dt
from enum import StrEnum
from typing import Any

from sqlalchemy import CheckConstraint, DateTime, Dialect, Double, Enum, ForeignKey, MetaData, String, Text
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column
from sqlalchemy.types import TypeDecorator

NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}
#: Sender and recipient names, and actors: what a person types, or an account name.
NAME_LENGTH = 100
#: A VDA 5050 serial number is one MQTT topic level of 1–64 characters (docs/fleet.md).
SERIAL_LENGTH = 64
#: Room for a state name longer than today's, so that adding one changes the CHECK only.
STATE_LENGTH = 16
#: Ids are INTEGER columns, 32 bits on PostgreSQL: no row has a larger one.
MAX_ID = 2**31 - 1


class RequestState(StrEnum):
    """Where a delivery request is: waiting, given to a robot, on its way, or finished."""

    QUEUED = "queued"
    ASSIGNED = "assigned"
    UNDERWAY = "underway"
    DELIVERED = "delivered"
    FAILED = "failed"
    CANCELLED = "cancelled"


class RequestSource(StrEnum):
    """How a request came in: the command line, an MQTT message, or (next issue) the web app."""

    CLI = "cli"
    MQTT = "mqtt"
    WEB = "web"


class AssignmentState(StrEnum):
    """Where one robot's order for a request is."""

    ASSIGNED = "assigned"
    UNDERWAY = "underway"
    DONE = "done"
    FAILED = "failed"
    CANCELLED = "cancelled"


class UTCDateTime(TypeDecorator[dt.datetime]):
    """A timezone-aware datetime, kept in UTC: PostgreSQL's ``timestamptz``, SQLite's UTC text.
    A naive datetime is refused: its zone would be a guess."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: dt.datetime | None, dialect: Dialect) -> dt.datetime | None:
        if value is None:
            return None
        if value.tzinfo is None or value.utcoffset() is None:
            raise ValueError(f"a naive datetime has no time zone: {value.isoformat()}")
        return value.astimezone(dt.UTC)

    def process_result_value(self, value: dt.datetime | None, dialect: Dialect) -> dt.datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=dt.UTC) if value.tzinfo is None else value.astimezone(dt.UTC)


def _state_type(states: type[StrEnum], name: str) -> Enum:
    """``states`` as text with a CHECK constraint named ``ck_<table>_<name>``."""
    return Enum(
        states,
        name=name,
        native_enum=False,
        create_constraint=True,
        length=STATE_LENGTH,
        values_callable=lambda members: [m.value for m in members],
        validate_strings=True,
    )


class Base(DeclarativeBase):
    """The declarative base of the dispatch database's models (one ``MetaData``)."""

    metadata = MetaData(naming_convention=NAMING_CONVENTION)


class Request(Base):
    """A delivery someone asked for: from one station to another, from a sender to a recipient."""

    __tablename__ = "requests"

    id: Mapped[int] = mapped_column(primary_key=True)
    origin: Mapped[str] = mapped_column(Text)  # junction ids of the map
    destination: Mapped[str] = mapped_column(Text)
    sender: Mapped[str] = mapped_column(String(NAME_LENGTH))
    recipient: Mapped[str] = mapped_column(String(NAME_LENGTH))
    state: Mapped[RequestState] = mapped_column(_state_type(RequestState, "request_state"), index=True)
    created_t: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    updated_t: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    reason: Mapped[str | None] = mapped_column(Text)  # why it failed or was cancelled
    source: Mapped[RequestSource] = mapped_column(_state_type(RequestSource, "request_source"))

    def as_dict(self) -> dict[str, Any]:
        """The request as JSON-able values (times in ISO 8601, UTC)."""
        return {
            "id": self.id,
            "origin": self.origin,
            "destination": self.destination,
            "sender": self.sender,
            "recipient": self.recipient,
            "state": self.state.value,
            "created_t": self.created_t.isoformat(),
            "updated_t": self.updated_t.isoformat(),
            "reason": self.reason,
            "source": self.source.value,
        }


class Robot(Base):
    """A robot of the fleet, by its VDA 5050 serial number, as its last message left it."""

    __tablename__ = "robots"
    __table_args__ = (
        CheckConstraint("battery_fraction >= 0 AND battery_fraction <= 1", name="battery_fraction"),
    )

    serial: Mapped[str] = mapped_column(String(SERIAL_LENGTH), primary_key=True)
    online: Mapped[bool]
    battery_fraction: Mapped[float | None] = mapped_column(Double)
    last_node: Mapped[str | None] = mapped_column(Text)
    last_seen_t: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)


class Assignment(Base):
    """One robot's VDA 5050 order carrying out one request (a request retried gets a new one)."""

    __tablename__ = "assignments"
    __table_args__ = (CheckConstraint("order_update_id >= 0", name="order_update_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    request_id: Mapped[int] = mapped_column(ForeignKey("requests.id"), index=True)
    robot_serial: Mapped[str] = mapped_column(ForeignKey("robots.serial"), index=True)
    order_id: Mapped[str] = mapped_column(Text, unique=True)
    order_update_id: Mapped[int]
    state: Mapped[AssignmentState] = mapped_column(_state_type(AssignmentState, "assignment_state"))
    #: The order sent, as its VDA 5050 JSON: sent again as it was when the robot has not taken it.
    order_json: Mapped[str] = mapped_column(Text, server_default="{}")
    created_t: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    updated_t: Mapped[dt.datetime] = mapped_column(UTCDateTime)


class AuditEvent(Base):
    """Who did what, when: one row per change, written in the change's own transaction."""

    __tablename__ = "audit_events"

    id: Mapped[int] = mapped_column(primary_key=True)
    t: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    actor: Mapped[str] = mapped_column(String(NAME_LENGTH))  # "cli:alice", "dispatcher", "robot:mb-1"
    action: Mapped[str] = mapped_column(Text)  # "request.add", "request.cancel", …
    request_id: Mapped[int | None] = mapped_column(ForeignKey("requests.id"), index=True)
    detail: Mapped[str] = mapped_column(Text)  # a JSON object
