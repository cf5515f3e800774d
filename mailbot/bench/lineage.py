"""``mailbot bench lineage``: the lineage's wall following beside ours, on the same simulated
robot, sensors and seeds.

Every scenario runs under the lineage sensor profile and its wheel slip (``SensorNoise.LINEAGE``):
- ``section``: the seed report's speed runs (§3.2): 4.04 m of wall from a start 15 cm off it;
- ``band``: the same section from starts 5 to 30 cm off the wall (``BAND_GAPS_M``), for the
  seed's Table 4 (the robot followed the wall only from 10–15 cm);
- ``hallway``: 20 m of straight wall from a start 10–15 cm off it (§3.1.1's band);
- ``right``, ``straight``, ``left``: a four-way crossing, entered 2–4 m before its square from the
  same band, with the widths of the field's tests (§6.2: straight across 2 m and 3 m, left into
  1 m and 2 m; ``crossing_widths``).
Heading offsets of up to ±3° and the 2 m width of the straight hallway are assumed (the seed does
not give them). A run's numbers come from the seed, the scenario and the run's index alone, and
every controller drives the same draws.

Controllers: ``ours`` (the whole stack: ``simulate()``), ``pid`` (``mailbot.lineage.pid_driver``)
and ``thresholds`` (``mailbot.lineage.threshold_driver``, which can only turn right). Judged the
same way for all, on the true pose:
- speed: the measured length over the time to cover it (progress over the limit if it did not);
- the wall lost: the controller's own view of the wall going from seen to not seen (ours: its
  wall estimate's ``visible``; the lineage's: its "-1"), counted while in the measured part;
- ITAE: ∫ t·|d − setpoint| dt over the hallway's first ``ITAE_WINDOW_S``, d the right edge's true
  distance to the wall, each against its own setpoint (both 0.15 m);
- a junction: the centre at least ``EXIT_PAST_M`` into the exit hallway past the square, within
  the limit, with no collision (ours is held to the collisions of its whole run, to its delivery).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from mailbot.config import Config
    from mailbot.messages import PerceptionState
    from mailbot.sim.robot import TruePose
    from mapping.geometry import TunnelGeometry
    from mapping.model import TunnelMap

CONTROLLERS: tuple[str, ...] = ("ours", "pid", "thresholds")
CONTROLLER_NAMES = {
    "ours": "ours (whole stack)",
    "pid": "lineage PID 2022–23",
    "thresholds": "lineage thresholds 2021–22",
}
#: The straight scenarios whose speed and lost walls are reported.
STRAIGHT: tuple[str, ...] = ("section", "hallway")
#: The section again, from a start further and further off the wall (seed Table 4).
BAND = "band"
JUNCTIONS: tuple[str, ...] = ("right", "straight", "left")
SCENARIOS = (*STRAIGHT, BAND, *JUNCTIONS)
ALONG_A_WALL = (*STRAIGHT, BAND)
#: What each controller can be asked to do: the 2021–22 driver only ever turns right.
CAN = {"ours": SCENARIOS, "pid": SCENARIOS, "thresholds": (*ALONG_A_WALL, "right")}
#: The band's starts, the right edge's distance to the wall: run i starts at BAND_GAPS_M[i % 9].
BAND_GAPS_M = (0.05, 0.08, 0.10, 0.125, 0.15, 0.175, 0.20, 0.25, 0.30)

SECTION_M = 4.04
SECTION_GAP_M = 0.15
HALLWAY_M = 20.0
GAP_RANGE_M = (0.10, 0.15)
HEADING_OFF_DEG = 3.0
STRAIGHT_WIDTH_M = 2.0
#: The start lies this far past the first station's square; the hallway runs on this far past
#: the measured part before the last station's square.
LEAD_M, RUN_OUT_M = 0.5, 3.0
BEFORE_RANGE_M = (2.0, 4.0)
EXIT_PAST_M = 1.5
#: The lineage's beacon node scanned every 0.5 s; its captain spoke on each rising reading.
CAPTAIN_PERIOD_S = 0.5
LIMIT_S = {"section": 60.0, "hallway": 200.0, BAND: 60.0, "right": 60.0, "straight": 60.0, "left": 60.0}
ITAE_WINDOW_S = 20.0
SETPOINT_M = 0.15
_MACS = {"A": "02:00:00:00:00:0a", "B": "02:00:00:00:00:0b"}


@dataclass(frozen=True, slots=True)
class LineageJob:
    controller: str
    scenario: str
    run: int
    gap_m: float  # the right edge's distance to the wall at the start
    heading_off_rad: float  # positive: towards the wall
    before_m: float  # junctions: the start lies this far before the square
    sim_seed: int


def draw_jobs(runs: int, seed: int) -> list[LineageJob]:
    """``runs`` runs of every scenario for every controller that can drive it; run ``i`` of a
    scenario is drawn from (seed, scenario, i) alone, the same for every controller."""
    import numpy as np

    jobs: list[LineageJob] = []
    for k, scenario in enumerate(SCENARIOS):
        for i in range(runs):
            rng = np.random.default_rng([seed & 0xFFFFFFFF, k, i])
            gap = float(rng.uniform(*GAP_RANGE_M))
            heading = math.radians(float(rng.uniform(-HEADING_OFF_DEG, HEADING_OFF_DEG)))
            before = float(rng.uniform(*BEFORE_RANGE_M))
            sim_seed = int(rng.integers(2**31))
            if scenario == "section":
                gap, heading = SECTION_GAP_M, 0.0
            elif scenario == BAND:
                gap, heading = BAND_GAPS_M[i % len(BAND_GAPS_M)], 0.0
            jobs.extend(
                LineageJob(c, scenario, i, round(gap, 4), heading, round(before, 3), sim_seed)
                for c in CONTROLLERS
                if scenario in CAN[c]
            )
    return jobs


# ---------------------------------------------------------------------- the scenarios' maps


def measured_m(scenario: str) -> float:
    """The length of wall a straight scenario is measured over."""
    return HALLWAY_M if scenario == "hallway" else SECTION_M


@functools.lru_cache(maxsize=4)
def straight_map(measured: float) -> tuple[TunnelMap, TunnelGeometry]:
    """Stations A (0, 0) and B east of it, one 2 m hallway between: the start's lead, the
    measured part and the run-out, between the two stations' squares."""
    from mapping.geometry import build_geometry
    from mapping.model import Junction, Side, TunnelMap

    length = STRAIGHT_WIDTH_M + LEAD_M + measured + RUN_OUT_M
    tmap = TunnelMap(beacons=dict(_MACS))
    tmap.add_junction(Junction("A", "start", (0.0, 0.0), station=True))
    tmap.add_junction(Junction("B", "end", (length, 0.0), station=True))
    tmap.link("A", Side.E, "B", beacon="B", back_beacon="A", length_m=length, width_m=STRAIGHT_WIDTH_M)
    return tmap, build_geometry(tmap)


#: The crossing's branches beyond J (entered from the south): where each action leaves by.
EXIT_SIDE = {"straight": "N", "right": "E", "left": "W"}
ENTRY_M, BRANCH_M = 10.0, 10.0


def crossing_widths(job: LineageJob) -> dict[str, float]:
    """Each branch's width. The field's: a straight across a crossing 2 m wide (runs 0, 2, …) or
    3 m (1, 3, …); a left into a hallway 1 m wide or 2 m (the other branch as wide). The rest,
    the entry and the right turn's hallways among them, 2 m (assumed)."""
    widths = {"S": STRAIGHT_WIDTH_M, "N": STRAIGHT_WIDTH_M, "E": STRAIGHT_WIDTH_M, "W": STRAIGHT_WIDTH_M}
    if job.scenario == "straight":
        widths["E"] = widths["W"] = 2.0 if job.run % 2 == 0 else 3.0
    elif job.scenario == "left":
        widths["E"] = widths["W"] = 1.0 if job.run % 2 == 0 else 2.0
    return widths


@functools.lru_cache(maxsize=16)
def crossing_map(widths: tuple[tuple[str, float], ...]) -> tuple[TunnelMap, TunnelGeometry]:
    """A four-way crossing J at (0, 0) with a station at the end of each branch (S the entry,
    ENTRY_M long; the others BRANCH_M), each branch its own width."""
    from mapping.geometry import build_geometry
    from mapping.model import Junction, Side, TunnelMap

    tmap = TunnelMap(beacons={f"X{side}": f"02:00:00:00:01:0{i}" for i, side in enumerate("SNEW")} | _J_MAC)
    tmap.add_junction(Junction("J", "crossing", (0.0, 0.0)))
    for side, width in widths:
        length = ENTRY_M if side == "S" else BRANCH_M
        dx, dy = Junction("J").side_direction(Side(side))
        tmap.add_junction(Junction(f"X{side}", side, (dx * length + 0.0, dy * length + 0.0), station=True))
        tmap.link(
            "J", Side(side), f"X{side}", beacon=f"X{side}", back_beacon="J", length_m=length, width_m=width
        )
    return tmap, build_geometry(tmap)


_J_MAC = {"J": "02:00:00:00:01:0f"}


# ---------------------------------------------------------------------- judging a run


class Judge:
    """Watches one run's true pose (and its controller's view of the wall) frame by frame."""

    def __init__(self, job: LineageJob, radius_m: float) -> None:
        self.job = job
        self.radius_m = radius_m
        self.limit_s = LIMIT_S[job.scenario]
        self.done_t: float | None = None
        self.progress_m = 0.0
        self.itae = 0.0
        self.lost_events = 0
        self._last_t = 0.0
        from mailbot.lineage.harness import LostWall

        self._wall = LostWall()  # ours: its wall estimate's visible, frame by frame
        if job.scenario in ALONG_A_WALL:
            self.measured_m = measured_m(job.scenario)
            self.start_x = STRAIGHT_WIDTH_M / 2 + LEAD_M
            self.wall_y = -STRAIGHT_WIDTH_M / 2
        else:
            from mapping.model import Junction, Side

            widths = crossing_widths(job)
            side = EXIT_SIDE[job.scenario]
            self.exit_direction = Junction("J").side_direction(Side(side))
            self.exit_width_m = widths[side]
            self.measured_m = max(widths.values()) / 2 + EXIT_PAST_M

    def pose(self, t: float, pose: TruePose) -> bool:
        """Take the pose at ``t``; True once the run has done what it was asked."""
        dt, self._last_t = t - self._last_t, t
        if self.done_t is not None:
            return True
        if self.job.scenario in ALONG_A_WALL:
            self.progress_m = max(self.progress_m, float(pose.x) - self.start_x)
            if self.job.scenario == "hallway" and t <= ITAE_WINDOW_S:
                self.itae += t * abs(float(pose.y) - self.wall_y - self.radius_m - SETPOINT_M) * dt
        else:
            ux, uy = self.exit_direction
            x, y = float(pose.x), float(pose.y)
            along, across = x * ux + y * uy, abs(x * uy - y * ux)
            if across <= self.exit_width_m / 2:
                self.progress_m = max(self.progress_m, along)
        if self.progress_m >= self.measured_m and t <= self.limit_s:
            self.done_t = t
        return self.done_t is not None

    def wall(self, visible: bool) -> None:
        """The controller's own view of the wall now, at the last pose's time: seen → not seen
        is the wall lost (``LostWall``, as the lineage's readings are counted)."""
        before = self._wall.events
        self._wall.reading(visible, self._last_t)
        if self._wall.events > before:
            self.lost_event()

    def lost_event(self) -> None:
        """The controller lost the wall (counted only while in the measured part)."""
        if self.done_t is None:
            self.lost_events += 1

    def result(self, collisions: int) -> dict[str, Any]:
        job = self.job
        time_s = self.done_t if self.done_t is not None else self.limit_s
        out: dict[str, Any] = {
            "controller": job.controller,
            "scenario": job.scenario,
            "run": job.run,
            "finished": self.done_t is not None,
            "time_s": round(time_s, 3),
            "collisions": collisions,
            "lost_events": self.lost_events,
        }
        if job.scenario in ALONG_A_WALL:
            metres = min(self.progress_m, self.measured_m)
            out |= {"metres": round(metres, 3), "speed_mps": round(metres / time_s, 4)}
            if job.scenario == BAND:
                out["gap_m"] = job.gap_m
            if job.scenario == "hallway":
                out["itae"] = round(self.itae, 5)
        else:
            out["success"] = self.done_t is not None and collisions == 0
        return out


# ---------------------------------------------------------------------- running one job


def run_job(job: LineageJob, config: Config | None = None) -> dict[str, Any]:
    from mailbot.config import Config

    config = config or Config()
    judge = Judge(job, config.robot.body_radius_m)
    if job.controller == "ours":
        collisions = _run_ours(job, config, judge)
    else:
        collisions = _run_lineage(job, config, judge)
    return judge.result(collisions)


def _start(job: LineageJob, radius_m: float) -> tuple[TunnelMap, TunnelGeometry, str, str, TruePose]:
    """The job's map, its geometry, the stations it drives between and its start."""
    from mapping.geometry import Placement

    if job.scenario in ALONG_A_WALL:
        tmap, geometry = straight_map(measured_m(job.scenario))
        origin, destination, towards = "A", "B", "B"
        along = LEAD_M + STRAIGHT_WIDTH_M / 2
    else:
        widths = crossing_widths(job)
        tmap, geometry = crossing_map(tuple(widths.items()))
        origin, destination, towards = "XS", f"X{EXIT_SIDE[job.scenario]}", "J"
        along = ENTRY_M - geometry.square_m("J") / 2 - job.before_m
    x, y, heading = geometry.hallway_pose(origin, towards, along, radius_m + job.gap_m)
    return tmap, geometry, origin, destination, Placement(x, y, heading - job.heading_off_rad)


def _run_ours(job: LineageJob, config: Config, judge: Judge) -> int:
    from mailbot.sim.robot import SensorNoise
    from mailbot.simulation import simulate
    from mapping.planner import plan

    tmap, _, origin, destination, start = _start(job, config.robot.body_radius_m)
    route = plan(tmap, origin, destination)

    def observe(t: float, pose: TruePose, state: PerceptionState | None) -> None:
        judge.pose(t, pose)
        if state is not None:
            judge.wall(state.wall.visible)

    summary = simulate(
        tmap,
        route.origin,
        route.destination,
        start=start,
        route=route,
        seed=job.sim_seed,
        noise=SensorNoise.LINEAGE,
        config=config,
        max_sim_s=LIMIT_S[job.scenario],
        observe=observe,
    )
    return summary.collisions


def _run_lineage(job: LineageJob, config: Config, judge: Judge) -> int:
    from mailbot.lineage.harness import drive
    from mailbot.lineage.pid_driver import PidController
    from mailbot.lineage.threshold_driver import ThresholdController
    from mailbot.sim.robot import SensorNoise
    from mailbot.sim.world import World

    tmap, geometry, _, _, start = _start(job, config.robot.body_radius_m)
    controller = PidController() if job.controller == "pid" else ThresholdController()
    counted = 0

    def until(t: float, pose: TruePose) -> bool:
        nonlocal counted
        for _ in range(controller.lost.events - counted):  # lost since the last frame
            judge.lost_event()
        counted = controller.lost.events
        return judge.pose(t, pose)

    run = drive(
        controller,
        World(tmap, geometry),
        start,
        seed=job.sim_seed,
        duration_s=LIMIT_S[job.scenario],
        noise=SensorNoise.LINEAGE,
        config=config,
        captain=None if job.scenario in ALONG_A_WALL else _captain(job.scenario, geometry.square_m("J") / 2),
        until=until,
    )
    return run.collisions


def _captain(turn: str, half_square_m: float) -> Callable[[float, TruePose], str | None]:
    """A captain that never misses: the turn, every ``CAPTAIN_PERIOD_S`` until the robot's centre
    is in the junction's square (the lineage's told the driver on each rising beacon reading)."""
    due = 0.0

    def captain(t: float, pose: TruePose) -> str | None:
        nonlocal due
        if t + 1e-9 < due or float(pose.y) > -half_square_m:  # J's square; the entry runs north
            return None
        due = t + CAPTAIN_PERIOD_S
        return turn

    return captain
