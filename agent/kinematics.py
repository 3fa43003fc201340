"""Wheel odometry: dead reckoning from encoder readings (the kinematics themselves are `agent.kernel.wheel_base`).

Base frame x forward, y left; yaw CCW-positive; wheel angles positive when that wheel drives the robot forward.
"""

from __future__ import annotations

from agent.kernel.interfaces import WheelState
from agent.kernel.poses import Pose, integrate_arc, wrap_angle
from agent.kernel.wheel_base import DiffDrive


class Odometry:
    """Dead reckoning from wheel encoder readings, in the odometry frame (the pose at the last reset is the origin).

    Each reading's angle increments are taken as one circular arc (exact for constant wheel speeds in between).
    """

    def __init__(self, drive: DiffDrive) -> None:
        self.drive = drive
        self._last: WheelState | None = None
        self._x = self._y = self._yaw = 0.0

    def reset(self) -> None:
        """Pose back to (0, 0, 0); the next reading becomes the new reference."""
        self._last = None
        self._x = self._y = self._yaw = 0.0

    def update(self, wheels: WheelState) -> Pose:
        """Integrate the wheel motion since the previous reading; the first reading only sets the reference."""
        if self._last is not None:
            # The same linear map as for speeds: wheel angle increments -> arc length and turn.
            distance_m, turn_rad = self.drive.body_velocity(wheels.left_rad - self._last.left_rad,
                                                            wheels.right_rad - self._last.right_rad)
            self._x, self._y, self._yaw = integrate_arc((self._x, self._y, self._yaw), distance_m, turn_rad)
        self._last = wheels
        return self.pose

    @property
    def pose(self) -> Pose:
        """(x_m, y_m, yaw_rad) with yaw in (-pi, pi]."""
        return self._x, self._y, wrap_angle(self._yaw)

    @property
    def total_yaw_rad(self) -> float:
        """The heading without wrapping: turning 3 pi left gives 3 pi, so long rotations can be tracked."""
        return self._yaw

    @property
    def last_reading(self) -> WheelState | None:
        return self._last
