"""The `base:` section of a robot config for the simulated base (`driver: sim`, used by `gope dry-run`)."""

from __future__ import annotations

from dataclasses import field
from typing import Literal

from agent.kernel.validation import section, spec
from agent.kernel.wheel_base import WheelBaseConfig


@section
class SimBaseConfig:
    """Imperfections of the simulated base, so odometry drifts from the true pose as on a real robot."""

    wheel_radius_error: float = spec(0.002, ge=0, le=0.2, doc="relative radius mismatch, one sigma per wheel")
    slip_sigma: float = spec(0.01, ge=0, le=0.5, doc="relative per-step wheel slip noise")
    motor_time_constant_s: float = spec(0.05, ge=0, le=2)


@section(kw_only=True)
class MockBaseConfig(WheelBaseConfig):
    driver: Literal["sim"]
    ticks_per_rev: float = spec(4096.0, gt=0, le=1e7, doc="simulated encoder resolution")
    sim: SimBaseConfig = field(default_factory=SimBaseConfig)
