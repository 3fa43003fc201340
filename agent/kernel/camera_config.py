"""What every camera's config section has: the image size, the frame rate and where the camera sits on the base."""

from __future__ import annotations

import math
from dataclasses import dataclass

from agent.kernel.validation import spec


@dataclass(frozen=True)
class Mount:
    """Camera pose on the base, base frame (x forward, y left), yaw CCW-positive."""

    x_m: float = spec(0.0, ge=-2.0, le=2.0)
    y_m: float = spec(0.0, ge=-2.0, le=2.0)
    yaw_deg: float = spec(0.0, ge=-180.0, le=180.0)
    z_m: float = spec(1.0, ge=0.0, le=5.0, doc="optical centre height above the ground (the camera is level)")

    @property
    def yaw_rad(self) -> float:
        return math.radians(self.yaw_deg)
