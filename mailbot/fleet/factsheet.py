"""The ``factsheet`` a mailbot sends (retained): what the master control needs to know of it, an
iRobot Create 2 carrying a passive mail box."""

from __future__ import annotations

import math
from typing import Any

from mailbot.config import RobotGeometry
from mailbot.fleet.messages import START_CHARGING, WAIT_FOR_TRIGGER, InstantActionType
from mailbot.fleet.validation import MAX_ID_CHARS
from mailbot.fleet.vda5050 import MAX_PAYLOAD_BYTES, Headers

#: What a factsheet says of the Create 2 that the project's config does not hold: the bare robot's
#: height (83–92 mm by model; the higher taken), the speed controller's step (about 28.5 mm/s, OI
#: spec p. 13-14), the acceleration the simulator assumes (the OI publishes none) and the 9 kg
#: payload usually quoted for the Create 2 (not measured here).
CREATE2_HEIGHT_M = 0.092
CREATE2_SPEED_STEP_MPS = 0.0285
CREATE2_ACCELERATION_MPS2 = 1.0
CREATE2_MAX_LOAD_KG = 9.0


def factsheet_message(
    headers: Headers,
    now: float,
    *,
    geometry: RobotGeometry | None = None,
    height_m: float = CREATE2_HEIGHT_M,
    max_load_kg: float = CREATE2_MAX_LOAD_KG,
) -> dict[str, Any]:
    """``factsheet`` (retained): what the master control needs to know of a mailbot, an iRobot
    Create 2 (a differential-drive disc) carrying a passive mail box; ``height_m`` defaults to the
    bare robot's, so pass the height with the box on."""
    geometry = geometry or RobotGeometry()
    diameter = round(2 * geometry.body_radius_m, 3)
    corners = 16  # the disc as a polygon drawn around it, so the envelope holds all of the robot
    reach = geometry.body_radius_m / math.cos(math.pi / corners)
    envelope = [
        {
            "x": round(reach * math.cos(2 * math.pi * k / corners), 4),
            "y": round(reach * math.sin(2 * math.pi * k / corners), 4),
        }
        for k in range(corners)
    ]
    instant = [{"actionType": str(kind), "actionScopes": ["INSTANT"]} for kind in InstantActionType]
    return {
        **headers.next("factsheet", now),
        "typeSpecification": {
            "seriesName": "mailbot",
            "seriesDescription": "iRobot Create 2 with a Raspberry Pi, carrying campus mail through tunnels",
            "agvKinematic": "DIFF",
            "agvClass": "CARRIER",
            "maxLoadMass": max_load_kg,
            # Beacons at the junctions tell it where it is; between them it follows the hallway's
            # wall as a line-guided vehicle follows its line, turning at junctions by edge.direction.
            "localizationTypes": ["SPOT"],
            "navigationTypes": ["PHYSICAL_LINE_GUIDED"],
        },
        "physicalParameters": {
            "speedMin": CREATE2_SPEED_STEP_MPS,
            "speedMax": geometry.max_wheel_mps,
            "accelerationMax": CREATE2_ACCELERATION_MPS2,
            "decelerationMax": CREATE2_ACCELERATION_MPS2,
            "heightMax": height_m,
            "width": diameter,
            "length": diameter,
        },
        "protocolLimits": {
            "maxStringLens": {
                "msgLen": MAX_PAYLOAD_BYTES,
                "topicSerialLen": 64,
                "topicElemLen": 64,
                "idLen": MAX_ID_CHARS,
                "idNumericalOnly": False,
            },
            "maxArrayLens": {},
            "timing": {"minOrderInterval": 1.0, "minStateInterval": 1.0, "defaultStateInterval": 30.0},
        },
        "protocolFeatures": {
            "optionalParameters": [
                {
                    "parameter": "order.edges.direction",
                    "support": "SUPPORTED",
                    "description": "the turn at the edge's start junction: straight, left, right or u-turn",
                },
                {"parameter": "order.edges.length", "support": "SUPPORTED"},
                {"parameter": "state.distanceSinceLastNode", "support": "SUPPORTED"},
                {"parameter": "state.paused", "support": "SUPPORTED"},
            ],
            "agvActions": [
                {
                    "actionType": WAIT_FOR_TRIGGER,
                    "actionDescription": "wait at a station while the sender loads or the recipient collects",
                    "actionScopes": ["NODE"],
                },
                {
                    "actionType": START_CHARGING,
                    "actionDescription": "dock at a station that has a dock, and charge there; without it a "
                    "stop at such a station ends in front of the dock",
                    "actionScopes": ["NODE"],
                },
                *instant,
            ],
        },
        "agvGeometry": {
            "envelopes2d": [
                {
                    "set": "base",
                    "polygonPoints": envelope,
                    "description": f"the {diameter} m disc of the robot",
                }
            ]
        },
        # No load handling device: the mail box is passive (an empty loadSpecification says so).
        "loadSpecification": {},
    }
