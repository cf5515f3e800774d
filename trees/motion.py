"""Motion laws the behaviours share: the wall-follow curvature law and the path segment driver.

Pure functions of what perception reports, so the behaviours stay thin and the laws can be
tested (and tuned: docs/tuning.md) on their own.
"""

from __future__ import annotations

import math

from mailbot.config import RobotGeometry, WallFollowConfig
from mailbot.messages import DriveCommand, MapPose


def wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def limit(command: DriveCommand, max_speed: float, robot: RobotGeometry) -> DriveCommand:
    """Scale a command so no wheel exceeds ``robot``'s limit and the body keeps ``max_speed``."""
    v = max(-max_speed, min(max_speed, command.linear_mps))
    w = command.angular_radps
    left, right = v - w * robot.wheel_base_m / 2, v + w * robot.wheel_base_m / 2
    worst = max(abs(left), abs(right))
    if worst > robot.max_wheel_mps:
        scale = robot.max_wheel_mps / worst
        v, w = v * scale, w * scale
    return DriveCommand(v, w)


def wall_follow(distance_m: float, angle_rad: float, speed: float, gains: WallFollowConfig) -> DriveCommand:
    """κ = −c_e·e + c_a·a: e the distance error, a the wall angle (the derivative term, since
    ė = −v·sin a). Critically damped when c_a = 2√c_e; 1/√c_e is the settling length."""
    error = distance_m - gains.setpoint_m
    curvature = -gains.c_e * error + gains.c_a * angle_rad
    curvature = max(-gains.max_curvature, min(gains.max_curvature, curvature))
    return DriveCommand(speed, speed * curvature)


def turn_towards(heading: float, target: float, rate: float = 1.6) -> tuple[DriveCommand, float]:
    """Rotate in place towards ``target``; returns the command and the remaining error."""
    error = wrap(target - heading)
    w = max(-rate, min(rate, 4.0 * error))
    if abs(w) < 0.25 and abs(error) > 0.005:
        w = math.copysign(0.25, error)  # do not crawl the last degrees
    return DriveCommand(0.0, w), error


def drive_to(pose: MapPose, x: float, y: float, speed: float) -> tuple[DriveCommand, float, float]:
    """Drive towards a point, steering onto the line to it; returns the command, the distance
    left along the way and the heading error."""
    dx, dy = x - pose.x, y - pose.y
    distance = math.hypot(dx, dy)
    bearing = math.atan2(dy, dx)
    error = wrap(bearing - pose.heading)
    along = distance * math.cos(error)
    v = min(speed, max(0.06, 1.2 * along)) if along > 0 else 0.0
    return DriveCommand(v, max(-2.0, min(2.0, 3.0 * error))), along, error
