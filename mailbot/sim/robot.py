"""A simulated Create 2 behind the same interface as the real one: ``read()`` and ``drive()``.

The robot is passive: ``read()`` has the world step everything in it (this robot's physics
among them) up to the injected clock's time in fixed 15 ms steps (the Create's stream period),
then samples the sensors. So the runner's one loop owns time, and a run is a pure function of its
seed. Several robots may share one world (``World.add_robot``): each sees the others as discs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import StrEnum

import numpy as np

from mailbot import light_bumper
from mailbot.clock import Clock
from mailbot.config import BleConfig, Config, IrMount
from mailbot.ir import PROFILES, counts, distance_from_counts
from mailbot.ir import volts as ir_volts
from mailbot.messages import (
    BaseSensors,
    BeaconSighting,
    ChargingState,
    DriveCommand,
    IrSample,
    OiMode,
    SensorFrame,
    Song,
    count_delta,
)
from mailbot.sim import dock as dock_ir
from mailbot.sim.ir import IrSensor
from mailbot.sim.radio import BeaconRadio
from mailbot.sim.world import STEP_S, TOUCH_M, Dock, World
from mapping.geometry import Placement

__all__ = ["STEP_S", "RobotParams", "SensorNoise", "SimRobot", "TruePose"]

IR_REACH_M = 1.5
GRAZING_RAD = math.radians(85.0)
#: Contact within this angle of straight ahead presses both bumpers.
BUMP_BOTH_RAD = math.radians(10.0)


class SensorNoise(StrEnum):
    NONE = "none"  # ideal sensors: true ranges within the profile's range, every packet, no fading
    NOMINAL = "nominal"  # the configured sensor models
    LINEAGE = "lineage"  # the lineage robot: its IR profile, and wheel slip


@dataclass(frozen=True, slots=True)
class RobotParams:
    """What only the simulator needs to know of the Create 2 (its geometry is in the config)."""

    accel_mps2: float = 1.0
    #: 1σ of the fraction by which each wheel slips in a step (odometry over-counts by that much).
    slip_sigma: float = 0.0
    battery_capacity_ah: float = 2.068
    idle_current_a: float = 0.15
    drive_current_a_per_mps: float = 1.0
    charge_current_a: float = 1.232


#: Where the simulated robot really is: a placement in the map frame (the ground truth).
TruePose = Placement


class SimRobot:
    def __init__(
        self,
        world: World,
        clock: Clock,
        rng: np.random.Generator,
        *,
        start: TruePose,
        config: Config | None = None,
        params: RobotParams | None = None,
        noise: SensorNoise = SensorNoise.NOMINAL,
        charge_fraction: float = 1.0,
    ) -> None:
        """The robot joins ``world`` at ``start`` at the clock's time (people, if any, are the
        world's: ``World.populate``)."""
        self.world = world
        self.clock = clock
        self.config = config or Config()
        self.params = params or RobotParams()
        self.geometry = self.config.robot
        self.body_radius_m = self.geometry.body_radius_m
        if noise is SensorNoise.LINEAGE and self.params.slip_sigma == 0.0:
            self.params = replace(self.params, slip_sigma=0.02)
        self.noise = noise
        self._rng = rng
        profile_name = "lineage" if noise is SensorNoise.LINEAGE else self.config.ir.profile
        self.ir_profile = PROFILES[profile_name]
        self._ir = [IrSensor(self.ir_profile, rng) for _ in range(2)]
        self._mounts: tuple[IrMount, IrMount] = (self.config.ir.front, self.config.ir.rear)
        self._ir_next = [clock.now() + self.ir_profile.period_s * (0.5 * i) for i in range(2)]
        #: Each sensor's output voltage at its latest reading: what the OI emulator's sensor link
        #: hands to a simulated ADC (docs/emulator.md).
        self.ir_volts = [ir_volts(self.ir_profile, None)] * 2
        ble = self.config.ble if noise is not SensorNoise.NONE else _ideal_radio(self.config.ble)
        self._radio = BeaconRadio(ble, {site.beacon: site.mac for site in world.beacons}, rng)
        self._pose = start
        self._beacons_heard_to = clock.now()
        self._command = DriveCommand()
        self._wheels = [0.0, 0.0]  # actual left, right speeds (m/s)
        self._encoders = [0.0, 0.0]
        self.mode = OiMode.OFF
        self._charge_ah = self.params.battery_capacity_ah * charge_fraction
        self._current_a = 0.0
        self._cliff = False
        self._wheel_drop = False
        self._bump = (False, False)
        #: Contacts with walls and fixed obstacles (a bumper closing on one), and with people
        #: (any touch of the body with a person's disc, whoever moved), counted apart.
        self.collisions = 0
        self.person_contacts = 0
        self.min_clearance_m = math.inf  # to anything: walls, obstacles, people
        self.min_person_clearance_m = math.inf
        self._touching_person = False
        self._touching_robot = False
        #: The songs asked for, with when: (t, notes).
        self.songs: list[tuple[float, Song]] = []
        self._clearance = 0.0  # a lower bound on the distance to the nearest surface
        self._on_dock = self._docked()
        self._view = world.add_robot(self, clock.now())

    # ------------------------------------------------------------------ commands

    def start(self) -> None:
        self.mode = OiMode.PASSIVE

    def safe(self) -> None:
        if self.mode is not OiMode.OFF:
            self.mode = OiMode.SAFE

    def full(self) -> None:
        if self.mode is not OiMode.OFF:
            self.mode = OiMode.FULL

    def passive(self) -> None:
        if self.mode is not OiMode.OFF:
            self.mode = OiMode.PASSIVE

    def set_mode(self, mode: OiMode) -> None:
        """Start (from Off) and then the mode asked for, as the driver sends the opcodes."""
        if self.mode is OiMode.OFF and mode is not OiMode.OFF:
            self.start()
        {OiMode.PASSIVE: self.passive, OiMode.SAFE: self.safe, OiMode.FULL: self.full}.get(
            mode, self.passive
        )()

    def drive(self, command: DriveCommand) -> None:
        self._command = command

    def sing(self, notes: Song) -> None:
        """Play a song (the OI plays only in Safe or Full mode; Passive is silent)."""
        if self.mode in (OiMode.SAFE, OiMode.FULL):
            self.songs.append((self.clock.now(), notes))

    def set_hazard(self, *, cliff: bool | None = None, wheel_drop: bool | None = None) -> None:
        """Lift the robot or put a step under it (the tunnels have neither, tests need both)."""
        if cliff is not None:
            self._cliff = cliff
        if wheel_drop is not None:
            self._wheel_drop = wheel_drop

    @property
    def truth(self) -> TruePose:
        return self._pose

    # ------------------------------------------------------------------ physics

    def _docks_near(self, within_m: float) -> list[Dock]:
        p = self._pose
        return [d for d in self.world.docks if (d.x - p.x) ** 2 + (d.y - p.y) ** 2 <= within_m**2]

    def _docked(self) -> bool:
        p = self._pose
        return any(
            dock_ir.on_contacts(d, p.x, p.y, p.heading, self.geometry.body_radius_m)
            for d in self._docks_near(0.5)
        )

    def step(self, dt: float) -> None:
        """This robot's physics on by ``dt`` (the world calls it: ``World.advance_to``)."""
        params, geometry = self.params, self.geometry
        docked = self._on_dock = self._docked()
        if self.mode is OiMode.SAFE and (self._cliff or self._wheel_drop or docked):
            self.mode = OiMode.PASSIVE  # Safe mode's trips: motors stop, the robot goes passive
            self._wheels = [0.0, 0.0]
        targets = (0.0, 0.0)
        if self.mode in (OiMode.SAFE, OiMode.FULL):
            left, right = self._command.wheel_speeds(geometry.wheel_base_m)
            limit = geometry.max_wheel_mps
            targets = (max(-limit, min(limit, left)), max(-limit, min(limit, right)))
        step = params.accel_mps2 * dt
        for i in (0, 1):
            self._wheels[i] += max(-step, min(step, targets[i] - self._wheels[i]))
        vl, vr = self._wheels
        self._encoders[0] += vl * dt / geometry.metres_per_count
        self._encoders[1] += vr * dt / geometry.metres_per_count
        if params.slip_sigma:
            slip = self._rng.normal(0.0, params.slip_sigma, 2)
            vl, vr = vl * (1 - abs(slip[0])), vr * (1 - abs(slip[1]))
        self._move((vl + vr) / 2, (vr - vl) / geometry.wheel_base_m, dt)
        self._battery(dt, docked)

    def _move(self, v: float, w: float, dt: float) -> None:
        p, radius = self._pose, self.geometry.body_radius_m
        heading = p.heading + w * dt
        mid = p.heading + w * dt / 2
        x, y = p.x + v * dt * math.cos(mid), p.y + v * dt * math.sin(mid)
        before = self._clearance
        moved = math.hypot(x - p.x, y - p.y)
        view = self._view
        people = view.people_gap(x, y)
        self._people_contact(people - radius)
        robots = view.robot_gap(x, y)
        self._touching_robot = robots - radius <= TOUCH_M
        if before - moved > radius + 0.01 and min(people, robots) > radius + 0.01:
            # Far from everything: no contact is possible this step. Walls cannot have come
            # nearer than the distance moved (a lower bound is enough until it gets close);
            # people and robots move by themselves, so their distance is taken afresh every step.
            self._pose = TruePose(x, y, (heading + math.pi) % (2 * math.pi) - math.pi)
            self._clearance = min(before - moved, people, robots)
            self._bump = (False, False)
            return
        before, _ = view.nearest_contact(p.x, p.y)
        after, toward = view.nearest_contact(x, y)
        if after < radius and after < before:
            # Pushing into a wall: the robot gets as far as touching it, and the wheels turn on.
            f = max(0.0, min(1.0, (before - radius) / (before - after)))
            x, y = p.x + f * (x - p.x), p.y + f * (y - p.y)
            after, toward = view.nearest_contact(x, y)
        self._pose = TruePose(x, y, (heading + math.pi) % (2 * math.pi) - math.pi)
        self._clearance = after
        self.min_clearance_m = min(self.min_clearance_m, after - radius)
        bump = (False, False)
        if after <= radius + 0.002:
            relative = (toward - heading + math.pi) % (2 * math.pi) - math.pi
            if abs(relative) <= BUMP_BOTH_RAD:
                bump = (True, True)
            elif 0 < relative <= math.pi / 2:
                bump = (True, False)
            elif -math.pi / 2 <= relative < 0:
                bump = (False, True)
        if any(bump) and not any(self._bump) and not (self._touching_person or self._touching_robot):
            self.collisions += 1  # people and robots are counted on their own
        self._bump = bump

    def _people_contact(self, gap: float) -> None:
        """Count a touch of a person (its start) and keep the closest the body came to one."""
        self.min_person_clearance_m = min(self.min_person_clearance_m, gap)
        touching = gap <= TOUCH_M
        if touching and not self._touching_person:
            self.person_contacts += 1
        self._touching_person = touching

    def _battery(self, dt: float, docked: bool) -> None:
        params = self.params
        current = -(
            params.idle_current_a
            + params.drive_current_a_per_mps * (abs(self._wheels[0]) + abs(self._wheels[1])) / 2
        )
        if docked and self.mode is OiMode.PASSIVE:
            current += params.charge_current_a  # Safe and Full stop charging
        self._charge_ah = min(params.battery_capacity_ah, max(0.0, self._charge_ah + current * dt / 3600))
        self._current_a = current

    # ------------------------------------------------------------------ sensors

    def read(self) -> SensorFrame:
        now = self.clock.now()
        self.world.advance_to(now)
        light, ir = self._cast(now)
        return SensorFrame(now, self._base(light), ir, self._read_beacons(now))

    def _base(self, light_bumper: tuple[int, int, int, int, int, int]) -> BaseSensors:
        p, params = self._pose, self.params
        docked = self._on_dock
        charging = ChargingState.NOT_CHARGING
        if docked and self.mode is OiMode.PASSIVE:
            full = self._charge_ah >= params.battery_capacity_ah * 0.999
            charging = ChargingState.TRICKLE_CHARGING if full else ChargingState.FULL_CHARGING
        fraction = self._charge_ah / params.battery_capacity_ah
        return BaseSensors(
            left_encoder=count_delta(round(self._encoders[0])),
            right_encoder=count_delta(round(self._encoders[1])),
            bump_left=self._bump[0],
            bump_right=self._bump[1],
            wheel_drop_left=self._wheel_drop,
            wheel_drop_right=self._wheel_drop,
            cliff=self._cliff,
            light_bumper=light_bumper,
            dock_ir=max(
                (dock_ir.ir_character(d, p.x, p.y) for d in self._docks_near(dock_ir.BEAM_RANGE_M)), default=0
            ),
            charging_state=charging,
            home_base=docked,
            battery_charge_ah=self._charge_ah,
            battery_capacity_ah=params.battery_capacity_ah,
            battery_voltage_v=13.2 + 3.6 * fraction,
            battery_current_a=self._current_a,
            mode=self.mode,
        )

    def _cast(self, now: float) -> tuple[tuple[int, int, int, int, int, int], tuple[IrSample, ...]]:
        """Light bumper and due IR readings from one ray cast (the simulator's hot path)."""
        p, radius = self._pose, self.geometry.body_radius_m
        cos_h, sin_h = math.cos(p.heading), math.sin(p.heading)
        due: list[tuple[float, int]] = []
        for i in (0, 1):
            while self._ir_next[i] <= now + 1e-9:
                due.append((self._ir_next[i], i))
                self._ir_next[i] += self.ir_profile.period_s
        due.sort()
        # Light-bumper channels look out radially, so rays from the centre, less the radius, serve;
        # with nothing within their reach (the clearance says so) they all read idle uncast.
        light = self._clearance <= radius + light_bumper.REACH_M
        reach = radius + light_bumper.REACH_M
        rays = [(p.x, p.y, p.heading + a, reach) for a in light_bumper.CHANNEL_ANGLES_RAD] if light else []
        for _, i in due:
            mount = self._mounts[i]
            rays.append(
                (
                    p.x + mount.x_m * cos_h - mount.y_m * sin_h,
                    p.y + mount.x_m * sin_h + mount.y_m * cos_h,
                    p.heading + math.radians(mount.angle_deg),
                    IR_REACH_M,
                )
            )
        hits = self._view.raycast_from(p.x, p.y, rays)
        idle = light_bumper.IDLE
        s = [light_bumper.signal(r - radius) for r, _ in hits[:6]] if light else [idle] * 6
        samples = []
        profile = self.ir_profile
        for (t, i), (r, incidence) in zip(due, hits[6:] if light else hits, strict=True):
            # A beam grazing a surface gets no light back: the sensor sees nothing there.
            true_range = None if math.isinf(r) or incidence >= GRAZING_RAD else r
            if self.noise is SensorNoise.NONE:
                ok = true_range is not None and profile.min_range_m <= true_range <= profile.max_range_m
                distance = true_range if ok else None
                self.ir_volts[i] = ir_volts(profile, true_range)
            else:
                v = self.ir_volts[i] = self._ir[i].read_volts(true_range, incidence if true_range else 0.0)
                reading = distance_from_counts(profile, counts(profile, v))
                distance = reading if profile.min_range_m <= reading <= profile.max_range_m else None
            samples.append(IrSample(t, i, distance))
        return (s[0], s[1], s[2], s[3], s[4], s[5]), tuple(samples)

    def _read_beacons(self, now: float) -> tuple[BeaconSighting, ...]:
        if not self.world.beacons:
            return ()
        p = self._pose
        # The world checks the crowd's positions (set after its last step) against each beacon's
        # line of sight, every world.PEOPLE_REFRESH_S of simulated time.
        links = self._view.links(p.x, p.y, now)
        heard = self._radio.hear(self._beacons_heard_to, now, links)
        self._beacons_heard_to = now
        return tuple(heard)


def _ideal_radio(ble: BleConfig) -> BleConfig:
    return replace(
        ble,
        packet_sigma_db=0.0,
        beacon_spread_sigma_db=0.0,
        reception=1.0,
        reception_with_people=1.0,
        people_loss_db=0.0,
        sensitivity_dbm=-200.0,
    )
