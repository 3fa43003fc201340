"""What every camera's config section has: the image size, the frame rate and where the camera sits on the base.

Each camera driver's own section (`drivers/cameras/opencv_config.py`, `oak_config.py`, `mocks/mock_camera_config.py`)
extends `CameraConfig`, or `PinholeCameraConfig` where the intrinsics come from the config, with the keys only that
device has.
"""

from __future__ import annotations

import math
from dataclasses import field

from agent.kernel.config_error import MISSING
from agent.kernel.validation import invalid, section, spec

MAX_IMAGE_SIDE_PX = 8192
MAX_FOCAL_PX = 100_000.0  # a 1 m lens on 10 um pixels: far past any robot camera, and 1e300 is a typo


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
    width: int = spec(ge=16, le=MAX_IMAGE_SIDE_PX)
    height: int = spec(ge=16, le=MAX_IMAGE_SIDE_PX)
    fps: float = spec(30.0, gt=0, le=240)
    mount: Mount = field(default_factory=Mount)


@section(kw_only=True)
class PinholeCameraConfig(CameraConfig):
    """A camera whose intrinsics the config gives: fx, fy, cx, cy, or a calibration file (OpenCV / ROS
    camera_info YAML), or a horizontal field of view."""

    fx: float | None = spec(None, gt=0, le=MAX_FOCAL_PX, doc="focal length along x, pixels")
    fy: float | None = spec(None, gt=0, le=MAX_FOCAL_PX, doc="focal length along y, pixels")
    cx: float | None = spec(None, ge=0, le=MAX_IMAGE_SIDE_PX, doc="principal point column, at most the width")
    cy: float | None = spec(None, ge=0, le=MAX_IMAGE_SIDE_PX, doc="principal point row, at most the height")
    hfov_deg: float | None = spec(None, gt=10, lt=170)
    calibration_file: str | None = None

    def __post_init__(self) -> None:
        pinhole = ("fx", "fy", "cx", "cy")
        absent = [k for k in pinhole if getattr(self, k) is None]
        if 0 < len(absent) < len(pinhole):
            raise invalid(absent[0], MISSING, "give all of fx, fy, cx, cy, or none of them")
        ways = [way for way, present in (("fx, fy, cx, cy", not absent),
                                          ("calibration_file", bool(self.calibration_file)),
                                          ("hfov_deg", self.hfov_deg is not None)) if present]
        if len(ways) != 1:
            found = f" (found {' and '.join(ways)})" if ways else ""
            raise invalid(ways[-1].split(",")[0] if ways else "", MISSING, "give the camera's intrinsics one way: "
                          f"fx, fy, cx, cy, or calibration_file, or hfov_deg{found}")
        for key, side, size in (("cx", "width", self.width), ("cy", "height", self.height)):
            value = getattr(self, key)
            if value is not None and value > size:
                raise invalid(key, value, f"the principal point lies in the image: expected at most the {side} {size}")
