"""What the service remembers across a restart, beyond its jobs: the e-stop and where the robot is.

A restart (a crash, ``kill -9``, ``systemctl restart``, a pulled battery) must not clear an e-stop
an operator engaged, nor forget where the robot stood. Both are kept in the job file
(``JobStore.service_state``), written when they change, before the change takes effect. What a
restart finds is checked against the map, as anything read from a file is: a station the map no
longer has is forgotten with a warning, never trusted.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

from mailbot.service.jobs import JobStore
from mapping.model import TunnelMap

log = logging.getLogger("mailbot.service")

ESTOP_KEY = "estop"
PLACE_KEY = "place"


@dataclass(frozen=True, slots=True)
class Place:
    """Where the robot is between runs: at a station, or in a hallway facing ``ahead``. At a
    station with no dock, ``facing`` is the neighbour whose hallway's lane it stands in, facing
    down it, when that is known (a simulated robot put there); None: in the lane of its first
    run's first hallway, as a person puts it."""

    station: str | None = None
    behind: str | None = None
    ahead: str | None = None
    facing: str | None = None

    def describe(self) -> str:
        return self.station or f"between {self.behind} and {self.ahead}"

    def to_json(self) -> dict[str, str | None]:
        saved = {"station": self.station, "behind": self.behind, "ahead": self.ahead}
        return saved | ({"facing": self.facing} if self.facing else {})

    @classmethod
    def from_json(cls, value: Any, tmap: TunnelMap) -> Place | None:
        """The place saved as ``value``, or None when it is no place on ``tmap``."""
        if not isinstance(value, dict):
            return None
        station, behind, ahead = (value.get(k) for k in ("station", "behind", "ahead"))
        if isinstance(station, str) and station in tmap.junctions:
            facing = value.get("facing")
            known = isinstance(facing, str) and tmap.junctions[station].side_towards(facing) is not None
            return cls(station=station, facing=facing if known else None)
        if (
            isinstance(behind, str)
            and isinstance(ahead, str)
            and behind in tmap.junctions
            and tmap.junctions[behind].side_towards(ahead) is not None
        ):
            return cls(behind=behind, ahead=ahead)
        return None


def remembered_estop(jobs: JobStore) -> bool:
    """Was the e-stop engaged when the service last stopped? (A value that is not a clear
    "released" counts as engaged: an unreadable record must not let the robot drive.)"""
    value = jobs.service_state(ESTOP_KEY)
    return value is not False and value is not None


def remember_estop(jobs: JobStore, engaged: bool) -> None:
    jobs.save_service_state(ESTOP_KEY, engaged)


def remembered_place(jobs: JobStore, tmap: TunnelMap) -> Place | None:
    """Where the robot was when the service last stopped (None: never recorded, or not on this map)."""
    value = jobs.service_state(PLACE_KEY)
    place = Place.from_json(value, tmap)
    if value is not None and place is None:
        log.warning("the robot's last recorded place %r is not on this map: forgotten", value)
    return place


def remember_place(jobs: JobStore, place: Place) -> None:
    jobs.save_service_state(PLACE_KEY, place.to_json())
