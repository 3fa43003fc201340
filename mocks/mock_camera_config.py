"""The `camera:` section of a robot config for the simulated camera (`driver: sim`, used by `gope dry-run`)."""

from __future__ import annotations

from typing import Literal

from agent.kernel.camera_config import PinholeCameraConfig
from agent.kernel.validation import section, spec


@section(kw_only=True)
class SimCameraConfig(PinholeCameraConfig):
    driver: Literal["sim"]
    stereo_baseline_m: float = spec(0.075, gt=0, le=1.0, doc="baseline of the simulated stereo pair")
