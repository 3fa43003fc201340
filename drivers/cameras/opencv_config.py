"""The `camera:` section of a robot config for a USB / V4L2 camera read with OpenCV (`driver: opencv`)."""

from __future__ import annotations

from typing import Literal

from agent.kernel.camera_config import PinholeCameraConfig
from agent.kernel.validation import section, spec


@section(kw_only=True)
class OpenCVCameraConfig(PinholeCameraConfig):
    driver: Literal["opencv"]
    device: str | int = spec(0, doc="the V4L2 index (0 = /dev/video0) or a device path / stream URL")
