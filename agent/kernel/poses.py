"""Planar poses: SE(2) in the ground plane, x forward, y left, yaw CCW-positive radians.

The one pose vocabulary every layer shares (the brain's planner, the odometry, the simulator and the emulators).
"""

from __future__ import annotations

import math
from typing import Sequence

Pose = tuple[float, float, float]


def wrap_angle(angle: float) -> float:
    """The angle wrapped to (−π, π]."""
    if not math.isfinite(angle):
        raise ValueError(f"cannot wrap a non-finite angle: {angle!r}")
    wrapped = math.remainder(angle, math.tau)
    return math.pi if wrapped <= -math.pi else wrapped


def rotate(angle: float, x: float, y: float) -> tuple[float, float]:
    """The vector (x, y) rotated CCW by `angle` radians."""
    c, s = math.cos(angle), math.sin(angle)
    return c * x - s * y, s * x + c * y


def compose(pose_xy_yaw: Sequence[float], local_xy_yaw: Sequence[float]) -> tuple[float, float, float]:
    """SE(2): the pose `local_xy_yaw`, given in the frame of `pose_xy_yaw`, expressed in that pose's parent frame."""
    x, y, yaw = pose_xy_yaw
    dx, dy = rotate(yaw, local_xy_yaw[0], local_xy_yaw[1])
    return x + dx, y + dy, yaw + local_xy_yaw[2]


def relative(pose_xy_yaw: Sequence[float], other_xy_yaw: Sequence[float]) -> tuple[float, float, float]:
    """SE(2): `other_xy_yaw` expressed in the frame of `pose_xy_yaw`, so compose(pose, relative(pose, other)) is
    other (yaw wrapped)."""
    x, y, yaw = pose_xy_yaw
    dx, dy = rotate(-yaw, other_xy_yaw[0] - x, other_xy_yaw[1] - y)
    return dx, dy, wrap_angle(other_xy_yaw[2] - yaw)


def integrate_arc(pose: Pose, distance_m: float, turn_rad: float) -> Pose:
    """The pose after moving `distance_m` along a circular arc that turns by `turn_rad` (exact, any arc length).

    The chord has length distance * sinc(turn / 2) and points along the mean heading, which stays well defined
    for a straight line (turn 0).
    """
    x, y, yaw = pose
    half = 0.5 * turn_rad
    chord = distance_m * math.sin(half) / half if half != 0.0 else distance_m
    heading = yaw + half
    return x + chord * math.cos(heading), y + chord * math.sin(heading), yaw + turn_rad
