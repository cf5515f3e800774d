"""Perception as the loop calls it: one SensorFrame in, one PerceptionState out.

Odometry runs on every frame; the wall filter predicts from it and takes each IR reading in time
order; the beacon tracker takes each sighting; the light bumper's signals become gaps in metres.
Nothing here reads a clock: time comes in the frame.
"""

from __future__ import annotations

from collections.abc import Mapping

from mailbot import light_bumper
from mailbot.config import Config
from mailbot.ir import PROFILES, IrProfile
from mailbot.messages import BeaconEvent, PerceptionState, SensorFrame
from mailbot.perception.beacons import BeaconTracker, TrackerParams
from mailbot.perception.odometry import Odometry
from mailbot.perception.wall import WallEstimator, WallParams


class Perception:
    def __init__(
        self,
        config: Config,
        macs: Mapping[str, str],
        *,
        profile: IrProfile | None = None,
        wall: WallParams | None = None,
        tracker: TrackerParams | None = None,
        fuse_light_bumper: bool = False,
    ) -> None:
        """``macs`` maps beacon MACs to the map's beacon ids (the map's beacon list, inverted)."""
        self.odometry = Odometry(config.robot)
        self.wall = WallEstimator(
            config.ir.front, config.ir.rear, profile or PROFILES[config.ir.profile], config.robot, wall
        )
        self.beacons = BeaconTracker(macs, tracker)
        self._fuse_light_bumper = fuse_light_bumper
        self.last_motion = (0.0, 0.0)  # distance and turn of the latest frame, for the localiser
        self._ir_m: list[float | None] = [None, None]  # the latest range per sensor

    def update(self, frame: SensorFrame) -> PerceptionState:
        ds, dtheta = self.odometry.update(frame.base.left_encoder, frame.base.right_encoder)
        self.last_motion = (ds, dtheta)
        self.wall.predict(ds, dtheta)
        for sample in frame.ir:
            self.wall.update(sample)
            if 0 <= sample.sensor < len(self._ir_m):
                self._ir_m[sample.sensor] = sample.distance_m
        if self._fuse_light_bumper:
            self.wall.update_light_bumper(frame.base.light_bumper[5])
        events: list[BeaconEvent] = self.beacons.update(frame.beacons, frame.t)
        return PerceptionState(
            frame.t,
            self.odometry.pose,
            self.wall.estimate(frame.t),
            self.beacons.tracks(),
            tuple(events),
            (self._ir_m[0], self._ir_m[1]),
            tuple(light_bumper.gap_m(signal) for signal in frame.base.light_bumper),
        )
