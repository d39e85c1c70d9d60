"""Discrete actions as velocity commands, open loop (bags) and closed loop on odometry (robot).

Shared by ``cogrnav deploy bag`` and the rclpy node (:mod:`cogrnav.deploy.ros_node`); pure
Python, no ROS import. Conventions are ROS REP 103: ``linear.x`` forward (m/s), ``angular.z``
counter-clockwise (rad/s), so RotateLeft turns with positive ``angular.z``. The TurtleBot4's
OAK-D camera has no tilt, so LookUp / LookDown send no motion (the policy still sees them as its
previous action); Done stops the robot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

MOVE_AHEAD, ROTATE_LEFT, ROTATE_RIGHT, LOOK_UP, LOOK_DOWN, DONE = range(6)


@dataclass(frozen=True)
class MotionParams:
    move: float = 0.25
    """MoveAhead distance (m), the paper's 0.25"""
    rotate_deg: float = 45.0
    """rotation angle (degrees), the paper's 45"""
    linear_speed: float = 0.2
    """maximum forward speed (m/s); never exceeded"""
    angular_speed: float = 0.6
    """maximum rotation speed (rad/s); never exceeded"""
    distance_tolerance: float = 0.01
    """a move ends within this distance (m) of its goal"""
    angle_tolerance_deg: float = 2.0
    """a rotation ends within this angle (degrees) of its goal"""
    timeout: float = 6.0
    """an action that has not finished after this many seconds stops (blocked robot)"""


def open_loop(action: int, p: MotionParams) -> tuple[float, float, float]:
    """``(linear.x, angular.z, seconds)`` that perform ``action`` at constant speed."""
    if action == MOVE_AHEAD:
        return p.linear_speed, 0.0, p.move / p.linear_speed
    if action in (ROTATE_LEFT, ROTATE_RIGHT):
        w = p.angular_speed if action == ROTATE_LEFT else -p.angular_speed
        return 0.0, w, math.radians(p.rotate_deg) / p.angular_speed
    return 0.0, 0.0, 0.0


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class ActionExecutor:
    """Closed-loop execution of one action on odometry poses ``(x, y, yaw)`` (m, m, rad).

    ``start(action, pose, t)``, then ``update(pose, t) -> (linear.x, angular.z, finished)`` at
    the odometry rate. Proportional control with the speed limits of :class:`MotionParams`;
    a move holds its start heading. ``finished`` on goal, on timeout (``timed_out`` set) or for
    actions without motion.
    """

    def __init__(self, params: MotionParams) -> None:
        self.p = params
        self.action: int | None = None
        self.start_pose = (0.0, 0.0, 0.0)
        self.t0 = 0.0
        self.timed_out = False

    def start(self, action: int, pose: tuple[float, float, float], t: float) -> None:
        self.action, self.start_pose, self.t0, self.timed_out = action, pose, t, False

    def update(self, pose: tuple[float, float, float], t: float) -> tuple[float, float, bool]:
        p, a = self.p, self.action
        if a is None or a not in (MOVE_AHEAD, ROTATE_LEFT, ROTATE_RIGHT):
            return 0.0, 0.0, True
        if t - self.t0 > p.timeout:
            self.timed_out = True
            return 0.0, 0.0, True
        x0, y0, yaw0 = self.start_pose
        x, y, yaw = pose
        if a == MOVE_AHEAD:
            travelled = (x - x0) * math.cos(yaw0) + (y - y0) * math.sin(yaw0)
            left = p.move - travelled
            if left <= p.distance_tolerance:
                return 0.0, 0.0, True
            v = min(p.linear_speed, max(0.05, 2.0 * left))
            w = max(-p.angular_speed, min(p.angular_speed, 2.0 * _wrap(yaw0 - yaw)))
            return v, w, False
        sign = 1.0 if a == ROTATE_LEFT else -1.0
        goal = _wrap(yaw0 + sign * math.radians(p.rotate_deg))
        err = _wrap(goal - yaw)
        if abs(err) <= math.radians(p.angle_tolerance_deg):
            return 0.0, 0.0, True
        w = math.copysign(min(p.angular_speed, max(0.15, 2.0 * abs(err))), err)
        return 0.0, w, False
