"""What every camera's config section has: the image size, the frame rate and where the camera sits on the base.

Each camera driver's own section (`drivers/cameras/opencv_config.py`, `oak_config.py`, `mocks/mock_camera_config.py`)
extends `CameraConfig`, or `PinholeCameraConfig` where the intrinsics come from the config, with the keys only that
device has.
"""

from __future__ import annotations

import math
from dataclasses import field

from agent.kernel.validation import section, spec


@section
class Mount:
    """Camera pose on the base, base frame (x forward, y left), yaw CCW-positive."""

    x_m: float = spec(0.0, ge=-2.0, le=2.0)
    y_m: float = spec(0.0, ge=-2.0, le=2.0)
    yaw_deg: float = spec(0.0, ge=-180.0, le=180.0)
    z_m: float = spec(1.0, ge=0.0, le=5.0, doc="optical centre height above the ground (the camera is level)")

    @property
    def yaw_rad(self) -> float:
        return math.radians(self.yaw_deg)


@section(kw_only=True)
class CameraConfig:
    width: int = spec(ge=16, le=8192)
    height: int = spec(ge=16, le=8192)
    fps: float = spec(30.0, gt=0, le=240)
    mount: Mount = field(default_factory=Mount)


@section(kw_only=True)
class PinholeCameraConfig(CameraConfig):
    """A camera whose intrinsics the config gives: fx, fy, cx, cy, or a calibration file (OpenCV / ROS
    camera_info YAML), or a horizontal field of view."""

    fx: float | None = spec(None, gt=0)
    fy: float | None = spec(None, gt=0)
    cx: float | None = spec(None, ge=0)
    cy: float | None = spec(None, ge=0)
    hfov_deg: float | None = spec(None, gt=10, lt=170)
    calibration_file: str | None = None

    def __post_init__(self) -> None:
        given = [v is not None for v in (self.fx, self.fy, self.cx, self.cy)]
        if any(given) and not all(given):
            raise ValueError("give all of fx, fy, cx, cy, or none of them")
        sources = [name for name, present in (("fx, fy, cx, cy", all(given)), ("calibration_file",
                   bool(self.calibration_file)), ("hfov_deg", self.hfov_deg is not None)) if present]
        if len(sources) != 1:
            raise ValueError("give the camera's intrinsics one way: fx, fy, cx, cy, or calibration_file, or "
                             "hfov_deg" + (f" (found {' and '.join(sources)})" if sources else ""))
