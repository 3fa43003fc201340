"""A differential base: its config section (wheel geometry, motion limits) and its kinematics.

`WheelBaseConfig` is what every base's config section has.

Each driver's own section (`dynamixel_config.py`, `create2_config.py`, `mocks/mock_base_config.py`) extends this
class with the keys only that device has, so a key of another device is an unknown key. The limits are enforced in
one place, `DiffDrive.wheel_speeds` below.

Base frame x forward, y left; yaw CCW-positive; wheel speeds positive when that wheel drives the robot forward.
"""

from __future__ import annotations

import math

from agent.kernel.validation import section, spec


@section(kw_only=True)
class WheelBaseConfig:
    wheel_radius_m: float = spec(gt=0.005, lt=1.0)
    wheel_separation_m: float = spec(gt=0.02, lt=3.0)
    max_linear_m_s: float = spec(gt=0, le=5.0)
    max_angular_rad_s: float = spec(gt=0, le=20.0)
    max_linear_accel_m_s2: float = spec(0.5, gt=0, le=20.0)
    max_angular_accel_rad_s2: float = spec(3.0, gt=0, le=100.0)

    @property
    def footprint_radius_m(self) -> float:
        """Half the wheel separation: the least room the robot takes either side of its centre line."""
        return self.wheel_separation_m / 2.0

    @property
    def max_wheel_rad_s(self) -> float:
        """The fastest a wheel may turn (driving straight at max_linear), the cap `DiffDrive` enforces: a driver
        checks at connect that the hardware can do it."""
        return DiffDrive.from_config(self).max_wheel_rad_s


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"DiffDrive: {name} must be a positive finite number, got {value!r}")
    return value


def _finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"DiffDrive: {name} must be finite, got {value!r}")
    return value


class DiffDrive:
    """Wheel speeds <-> body velocity for a differential base, clamped to the robot's limits."""

    def __init__(self, wheel_radius_m: float, wheel_separation_m: float, max_linear_m_s: float,
                 max_angular_rad_s: float) -> None:
        self.wheel_radius_m = _positive("wheel_radius_m", wheel_radius_m)
        self.wheel_separation_m = _positive("wheel_separation_m", wheel_separation_m)
        self.max_linear_m_s = _positive("max_linear_m_s", max_linear_m_s)
        self.max_angular_rad_s = _positive("max_angular_rad_s", max_angular_rad_s)

    @classmethod
    def from_config(cls, base_cfg: WheelBaseConfig) -> "DiffDrive":
        return cls(base_cfg.wheel_radius_m, base_cfg.wheel_separation_m, base_cfg.max_linear_m_s,
                   base_cfg.max_angular_rad_s)

    @property
    def max_wheel_rad_s(self) -> float:
        """The fastest a wheel may turn: the speed that drives the robot straight at max_linear."""
        return self.max_linear_m_s / self.wheel_radius_m

    def wheel_speeds(self, v_m_s: float, w_rad_s: float) -> tuple[float, float]:
        """(left, right) wheel speeds in rad/s for body velocity (v, w), scaled down to stay inside every limit.

        One common factor scales v and w, so the curvature w / v (the path's shape) is kept when a limit bites.
        """
        v = _finite("v_m_s", v_m_s)
        w = _finite("w_rad_s", w_rad_s)
        half_track = 0.5 * self.wheel_separation_m
        left = (v - w * half_track) / self.wheel_radius_m
        right = (v + w * half_track) / self.wheel_radius_m
        ratios = (abs(v) / self.max_linear_m_s, abs(w) / self.max_angular_rad_s,
                  max(abs(left), abs(right)) / self.max_wheel_rad_s)
        excess = max(ratios)
        if excess > 1.0:
            left, right = left / excess, right / excess
        return left, right

    def body_velocity(self, left_rad_s: float, right_rad_s: float) -> tuple[float, float]:
        """(v_m_s, w_rad_s) of the body for the given wheel speeds (no clamping: this is what the wheels did)."""
        left = _finite("left_rad_s", left_rad_s)
        right = _finite("right_rad_s", right_rad_s)
        v = 0.5 * self.wheel_radius_m * (left + right)
        w = self.wheel_radius_m * (right - left) / self.wheel_separation_m
        return v, w
