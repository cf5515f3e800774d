"""Intersection: take the junction ahead the way the route says.

While the robot nears the junction's square it keeps following the wall; within ``approach_m``
the manoeuvre takes over: plan the path for the step's action from the map (hallway widths, the
square's size), drive it point by point with turns in place measured by the odometry pose, then
hand back to wall follow and move the route on to the next leg. The manoeuvre in progress lives
on the blackboard, so a collision recovery that preempts it resumes from the point it reached.
"""

from __future__ import annotations

import math
from dataclasses import replace

import py_trees
from py_trees.common import Status

from mailbot.messages import DriveCommand, MapPose
from mapping.planner import Action, Leg
from trees import keys
from trees.common import report_junction
from trees.context import TreeContext
from trees.manoeuvres import Manoeuvre, plan
from trees.motion import drive_to, limit, turn_towards, wall_follow
from trees.wall_follow import angle_trusted

#: A point counts as reached this close; a turn is done within this many radians.
REACHED_M = 0.04
TURNED_RAD = math.radians(2.0)
#: Driving a segment, the robot's edge keeps at least this far from a right wall it sees: closer,
#: the wall-follow law steers instead of the map pose (whose heading may be a few degrees off:
#: driven blind on it, an arrival closed on a wall it saw all the way in).
WALL_GUARD_M = 0.08


def within_approach(ctx: TreeContext, junction: str, pose: MapPose | None) -> bool:
    """Is the robot within ``approach_m`` of ``junction``'s square, on the hallway leading to it?"""
    if pose is None or pose.hallway is None:
        return False
    return pose.along_m >= pose.length_m - ctx.geometry.square_m(junction) / 2 - ctx.approach_m


class IsJunctionAhead(py_trees.behaviour.Behaviour):
    """Is a junction (not the destination) within reach, or its manoeuvre under way?"""

    def __init__(self, ctx: TreeContext, name: str = "IsJunctionAhead?") -> None:
        super().__init__(name)
        self.ctx = ctx
        self.bb = keys.attach(self, read=(keys.ROUTE, keys.LEG, keys.POSE, keys.MANOEUVRE))

    def update(self) -> Status:
        if keys.get(self.bb, keys.MANOEUVRE) is not None:
            return Status.SUCCESS
        leg = keys.leg_ahead(self.bb)
        if leg is None or leg.action is Action.ARRIVE:
            return Status.FAILURE
        pose = keys.get(self.bb, keys.POSE, None)
        return Status.SUCCESS if within_approach(self.ctx, leg.junction, pose) else Status.FAILURE


class PlanManoeuvre(py_trees.behaviour.Behaviour):
    """Put the junction's path on the blackboard (once: a resumed manoeuvre keeps its own).

    The path is :meth:`plan`'s for the leg the robot is on (the undock plans its own)."""

    def __init__(self, ctx: TreeContext, name: str = "PlanManoeuvre") -> None:
        super().__init__(name)
        self.ctx = ctx
        self.bb = keys.attach(self, read=(keys.ROUTE, keys.LEG), write=(keys.MANOEUVRE,))

    def update(self) -> Status:
        if keys.get(self.bb, keys.MANOEUVRE) is not None:
            return Status.SUCCESS
        leg = keys.leg_ahead(self.bb)
        if leg is None:
            return Status.FAILURE
        manoeuvre = self.plan(leg)
        keys.put(self.bb, keys.MANOEUVRE, manoeuvre)
        self.feedback_message = f"{manoeuvre.action} at {manoeuvre.junction}: {len(manoeuvre.points)} points"
        return Status.SUCCESS

    def plan(self, leg: Leg) -> Manoeuvre:
        """The path through the junction ahead, from the map."""
        return plan(self.ctx, leg)


class DriveManoeuvre(py_trees.behaviour.Behaviour):
    """Drive the planned points: turn in place to face each, drive to it; then face the exit."""

    def __init__(self, ctx: TreeContext, name: str = "DriveManoeuvre") -> None:
        super().__init__(name)
        self.ctx = ctx
        self.bb = keys.attach(
            self, read=(keys.POSE, keys.MAX_SPEED, keys.PERCEPTION), write=(keys.MANOEUVRE, keys.COMMAND)
        )

    def update(self) -> Status:
        manoeuvre = keys.get(self.bb, keys.MANOEUVRE)
        pose = keys.get(self.bb, keys.POSE, None)
        if manoeuvre is None or pose is None:
            return Status.FAILURE
        speed = min(self.ctx.junction_speed_mps, keys.get(self.bb, keys.MAX_SPEED))
        while True:
            if manoeuvre.done:
                command, error = turn_towards(pose.heading, manoeuvre.final_heading)
                if abs(error) <= TURNED_RAD:
                    keys.put(self.bb, keys.COMMAND, DriveCommand())
                    return Status.SUCCESS
                keys.put(self.bb, keys.COMMAND, command)
                return Status.RUNNING
            x, y = manoeuvre.points[manoeuvre.index]
            distance = math.hypot(x - pose.x, y - pose.y)
            if distance <= REACHED_M:
                manoeuvre = manoeuvre.advanced()
                keys.put(self.bb, keys.MANOEUVRE, manoeuvre)
                continue
            bearing = math.atan2(y - pose.y, x - pose.x)
            if manoeuvre.turning:
                command, error = turn_towards(pose.heading, bearing)
                if abs(error) > TURNED_RAD:
                    keys.put(self.bb, keys.COMMAND, command)
                    self.feedback_message = f"turning to point {manoeuvre.index}"
                    return Status.RUNNING
                manoeuvre = replace(manoeuvre, turning=False)
                keys.put(self.bb, keys.MANOEUVRE, manoeuvre)
            command, along, error = drive_to(pose, x, y, speed)
            if abs(error) > math.radians(60):
                # Pushed off the line (a bump, a recovery): face the point again. Only a point
                # driven towards and passed counts as reached, never one behind the robot.
                manoeuvre = replace(manoeuvre, turning=True)
                keys.put(self.bb, keys.MANOEUVRE, manoeuvre)
                continue
            if along <= REACHED_M:
                manoeuvre = manoeuvre.advanced()
                keys.put(self.bb, keys.MANOEUVRE, manoeuvre)
                continue
            keys.put(self.bb, keys.COMMAND, limit(self._guarded(command), speed, self.ctx.robot))
            self.feedback_message = f"driving to point {manoeuvre.index}, {distance:.2f} m"
            return Status.RUNNING

    def _guarded(self, command: DriveCommand) -> DriveCommand:
        state = keys.get(self.bb, keys.PERCEPTION, None)
        if state is None or not state.wall.visible or state.wall.distance_m >= WALL_GUARD_M:
            return command
        wall = state.wall
        angle = wall.angle_rad if angle_trusted(wall) else 0.0
        return wall_follow(wall.distance_m, angle, command.linear_mps, self.ctx.gains)


class CompleteJunction(py_trees.behaviour.Behaviour):
    """The junction is behind: report it, clear the manoeuvre, and move to the next leg."""

    def __init__(self, name: str = "CompleteJunction") -> None:
        super().__init__(name)
        self.bb = keys.attach(self, write=(keys.LEG, keys.MANOEUVRE, keys.JUNCTIONS))

    def update(self) -> Status:
        manoeuvre = keys.get(self.bb, keys.MANOEUVRE)
        leg = keys.get(self.bb, keys.LEG)
        if manoeuvre is not None:
            report_junction(self.bb, manoeuvre.junction, str(manoeuvre.action))
        keys.put(self.bb, keys.MANOEUVRE, None)
        keys.put(self.bb, keys.LEG, leg + 1)
        return Status.SUCCESS


def create_intersection(ctx: TreeContext) -> py_trees.composites.Sequence:
    """Plan, drive and complete the junction ahead (memory: it resumes mid-manoeuvre)."""
    root = py_trees.composites.Sequence("Intersection", memory=True)
    root.add_children([PlanManoeuvre(ctx), DriveManoeuvre(ctx), CompleteJunction()])
    return root
