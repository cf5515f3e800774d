"""The wall estimate against the simulator's ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mailbot.config import Config, IrConfig
from mailbot.messages import DriveCommand, IrSample
from mailbot.perception.pipeline import Perception
from mailbot.sim.robot import SimRobot, TruePose
from mailbot.sim.world import Disc
from tests.sim.worlds import hallway_map, robot_in

RADIUS = 0.17


def true_wall(robot: SimRobot, wall_y: float = -1.0) -> tuple[float, float]:
    """Distance from the right edge to the wall y = wall_y, and the angle towards it."""
    pose = robot.truth
    return pose.y - wall_y - RADIUS, -pose.heading


def drive(
    robot: SimRobot, clock: object, perception: Perception, seconds: float, command: DriveCommand
) -> list[tuple[float, float, float, float, bool]]:
    """(true d, true a, estimated d, estimated a, visible) after every 15 ms tick."""
    out = []
    robot.drive(command)
    for _ in range(round(seconds / 0.015)):
        clock.advance(0.015)  # type: ignore[attr-defined]
        state = perception.update(robot.read())
        d, a = true_wall(robot)
        out.append((d, a, state.wall.distance_m, state.wall.angle_rad, state.wall.visible))
    return out


def setup(
    profile: str = "gp2y0a41", y: float = -0.66, heading: float = 0.0, seed: int = 0, **kw: object
) -> tuple[SimRobot, object, Perception]:
    config = Config(ir=IrConfig(profile=profile))
    robot, clock = robot_in(
        hallway_map(length=30.0, width=2.0), TruePose(2.0, y, heading), seed=seed, config=config, **kw
    )  # type: ignore[arg-type]
    return robot, clock, Perception(config, {}, profile=robot.ir_profile)


@pytest.mark.parametrize("profile", ["gp2y0a41", "gp2y0a21"])
def test_parallel_run_tracks_distance_and_angle(profile: str) -> None:
    robot, clock, perception = setup(profile, y=-0.66 if profile == "gp2y0a41" else -0.6)
    trace = drive(robot, clock, perception, 8.0, DriveCommand(0.3, 0.0))
    settled = [row for row in trace[100:] if row[4]]
    assert len(settled) > 0.95 * len(trace[100:])
    d_err = np.array([r[2] - r[0] for r in settled])
    a_err = np.array([r[3] - r[1] for r in settled])
    assert float(np.sqrt(np.mean(d_err**2))) < 0.01
    assert float(np.sqrt(np.mean(a_err**2))) < math.radians(3)


def test_angled_approach_is_tracked() -> None:
    robot, clock, perception = setup(y=-0.55, heading=math.radians(-8))
    trace = drive(robot, clock, perception, 1.5, DriveCommand(0.2, 0.0))
    late = [row for row in trace[40:] if row[4]]
    assert late
    assert all(abs(r[2] - r[0]) < 0.02 for r in late)
    assert all(abs(r[3] - r[1]) < math.radians(5) for r in late)


def test_the_wall_is_lost_at_an_opening_and_found_after_it() -> None:
    # Drive out of the hallway's far end into junction B's 2 m square: the right wall at y = -1
    # goes on; a gap is made by a side hallway instead.
    from mapping.model import Hallway, Junction, Side, TunnelMap, hallway_key

    tmap = TunnelMap()
    tmap.add_junction(Junction("A", position=(0.0, 0.0)))
    tmap.add_junction(Junction("X", position=(10.0, 0.0)))
    tmap.add_junction(Junction("B", position=(20.0, 0.0)))
    tmap.add_junction(Junction("S", position=(10.0, -8.0)))
    tmap.link("A", Side.E, "X")
    tmap.link("X", Side.E, "B")
    tmap.link("X", Side.S, "S")
    for a, b in (("A", "X"), ("X", "B"), ("X", "S")):
        tmap.hallways[hallway_key(a, b)] = Hallway(a, b, None, 2.0)
    config = Config()
    clock_robot = robot_in(tmap, TruePose(4.0, -0.66, 0.0), config=config)
    robot, clock = clock_robot
    perception = Perception(config, {}, profile=robot.ir_profile)
    robot.drive(DriveCommand(0.3, 0.0))
    seen = []
    for _ in range(round(40 / 0.015)):
        clock.advance(0.015)
        state = perception.update(robot.read())
        seen.append((robot.truth.x, state.wall.visible))
        if robot.truth.x > 16:
            break
    lost = [x for (x, v), (_, before) in zip(seen[1:], seen, strict=False) if before and not v]
    found = [x for (x, v), (_, before) in zip(seen[1:], seen, strict=False) if v and not before]
    # The side hallway's opening spans x = 9..11; the robot's sensors look ahead of its centre.
    assert len(lost) == 1 and 8.5 < lost[0] < 9.3
    assert found[-1] > 10.9 and found[-1] < 11.6


def test_fold_back_and_outliers_are_gated() -> None:
    robot, clock, perception = setup()
    drive(robot, clock, perception, 2.0, DriveCommand(0.2, 0.0))
    before = perception.wall.estimate(0.0)
    assert before.visible
    # A reading of 28 cm from a wall ~15 cm away: what a too-near (folded) or saturated sensor gives.
    assert not perception.wall.update(IrSample(clock.now(), 1, 0.28))  # type: ignore[attr-defined]
    after = perception.wall.estimate(0.0)
    assert after.distance_m == before.distance_m and after.visible


def test_a_person_passing_between_does_not_move_the_wall() -> None:
    person = Disc(3.2, -0.93, 0.05)  # a leg 2 cm off the wall, briefly in the beams
    robot, clock, perception = setup(obstacles=(person,))
    trace = drive(robot, clock, perception, 5.0, DriveCommand(0.3, 0.0))
    visible = [r for r in trace[60:] if r[4]]
    assert all(abs(r[2] - r[0]) < 0.03 for r in visible)


def test_hand_written_filter_steps_match_filterpys() -> None:
    from filterpy.kalman import ExtendedKalmanFilter

    from mailbot.perception.wall import _WallFilter

    mine, ref = _WallFilter(dim_x=2, dim_z=1), ExtendedKalmanFilter(dim_x=2, dim_z=1)
    for f in (mine, ref):
        f.x = np.array([[0.15], [0.05]])
        f.P = np.array([[4e-4, 1e-5], [1e-5, 2e-2]])
    ds, dtheta, q_d, q_a = 0.01, 0.002, 1e-7, 4e-5
    mine.predict_odometry(ds, dtheta, q_d, q_a)
    ref.F = np.array([[1.0, -ds * math.cos(0.05)], [0.0, 1.0]])
    ref.Q = np.diag([q_d, q_a])
    ref.predict()
    assert np.allclose(mine.P, ref.P, rtol=1e-12, atol=0)
    assert np.allclose(mine.x, [[0.15 - ds * math.sin(0.05)], [0.05 - dtheta]])
    ref.x = mine.x.copy()
    h, r, z, expected = np.array([[1.3, -0.2]]), 2.5e-5, 0.171, 0.168
    mine.update_scalar(z - expected, (1.3, -0.2), r)
    ref.update(
        np.array([[z]]), HJacobian=lambda _x: h, Hx=lambda _x: np.array([[expected]]), R=np.array([[r]])
    )
    assert np.allclose(mine.x, ref.x, rtol=1e-12, atol=1e-15)
    assert np.allclose(mine.P, ref.P, rtol=1e-9, atol=1e-15)


def test_lineage_readings_beyond_the_clamp_are_no_wall() -> None:
    # 40 cm from the wall the lineage chain reads about 27 cm: believed, that is a wall 25 cm
    # away, and the robot would think itself on its lane. It is no measurement at all.
    robot, clock, perception = setup("lineage", y=-1.0 + RADIUS + 0.40)
    trace = drive(robot, clock, perception, 4.0, DriveCommand(0.3, 0.0))
    assert not any(row[4] for row in trace)


def test_lineage_wall_at_the_setpoint_is_tracked() -> None:
    robot, clock, perception = setup("lineage", y=-1.0 + RADIUS + 0.15)
    trace = drive(robot, clock, perception, 4.0, DriveCommand(0.3, 0.0))
    settled = [row for row in trace[60:] if row[4]]
    assert len(settled) > 0.9 * len(trace[60:])
    assert all(abs(r[2] - r[0]) < 0.02 for r in settled)
    assert all(abs(r[3] - r[1]) < math.radians(3) for r in settled)


def test_clipped_beams_report_the_angle_as_unknown() -> None:
    # 5 cm from the wall, heading 10° into it: both lineage beams read the ADC's full scale
    # (10.2 cm), which bounds the distance and says nothing of the angle.
    robot, clock, perception = setup("lineage", y=-1.0 + RADIUS + 0.05, heading=math.radians(-10))
    robot.drive(DriveCommand(0.03, 0.0))
    stds = []
    for _ in range(40):
        clock.advance(0.015)  # type: ignore[attr-defined]
        wall = perception.update(robot.read()).wall
        if wall.visible:
            stds.append(wall.angle_std_rad)
            assert wall.distance_m < 0.10
    assert stds and min(stds) > math.radians(15)
