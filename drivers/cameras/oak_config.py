"""The `camera:` section of a robot config for a Luxonis OAK-D (`driver: oak`).

The OAK reads its intrinsics from the device's own calibration, so the section has no intrinsics keys.
"""

from __future__ import annotations

from typing import Literal

from agent.kernel.camera_config import CameraConfig
from agent.kernel.validation import section, spec


@section(kw_only=True)
class OakCameraConfig(CameraConfig):
    driver: Literal["oak"]
    stereo_baseline_m: float = spec(0.075, gt=0, le=1.0, doc="the stereo pair's baseline (OAK-D: 75 mm); "
                                                              "used when a dry-run simulates this camera")
