"""The small interfaces every camera and base adapter implements, real or mock.

Conventions (REP 103 / OpenCV):
- colour images are uint8 BGR, H x W x 3;
- depth is z-depth in metres (distance along the optical axis), float32 H x W, inf or nan where there is no return;
- per-pixel normals, when a source provides them, are unit vectors in the OpenCV optical frame
  (x right, y down, z forward), float32 H x W x 3;
- wheel angles are radians, positive when that wheel drives the robot forward (mirrored mounting is the driver's job).
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass
from types import TracebackType
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:  # arrays pass through; `gope config check` imports these ports and must not load numpy
    import numpy as np


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of the colour image, in pixels."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def matrix(self) -> np.ndarray:
        import numpy as np

        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def horizontal_fov_rad(self) -> float:
        return 2.0 * math.atan2(self.width / 2.0, self.fx)

    @staticmethod
    def from_fov(width: int, height: int, horizontal_fov_rad: float) -> "Intrinsics":
        """Square pixels, principal point at the image centre."""
        f = (width / 2.0) / math.tan(horizontal_fov_rad / 2.0)
        return Intrinsics(width, height, f, f, (width - 1) / 2.0, (height - 1) / 2.0)


@dataclass(frozen=True)
class Frame:
    """One camera observation. `depth_m` and `normals` are optional: a monocular camera has neither."""

    color: np.ndarray
    intrinsics: Intrinsics
    stamp_s: float
    depth_m: np.ndarray | None = None
    normals: np.ndarray | None = None


@dataclass(frozen=True)
class WheelState:
    """Wheel encoder reading: accumulated angle (multi-turn) and measured angular speed per wheel."""

    stamp_s: float
    left_rad: float
    right_rad: float
    left_rad_s: float
    right_rad_s: float


class DeviceError(RuntimeError):
    """A device could not be reached or reported a fault. The message names the device and what to check."""


class HazardStop(DeviceError):
    """The base's own sensors reported a hazard (bump, wheel drop, cliff, blocked wheel); zero was commanded."""


class Camera(Protocol):
    """A camera yields frames. Use as a context manager: the device is released on exit, error or not."""

    @property
    def intrinsics(self) -> Intrinsics: ...

    def connect(self) -> None: ...

    def read(self) -> Frame: ...

    def close(self) -> None: ...

    def __enter__(self) -> "Camera": ...

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None: ...


class DifferentialBase(Protocol):
    """A differential-drive base: wheel angular-velocity setpoints in, wheel encoder state out.

    `close()` and `__exit__` must command zero velocity before releasing the hardware, also after an error.
    """

    def connect(self) -> None: ...

    def set_wheel_velocities(self, left_rad_s: float, right_rad_s: float) -> None: ...

    def read_wheels(self) -> WheelState: ...

    def stop(self) -> None: ...

    def close(self) -> None: ...

    def __enter__(self) -> "DifferentialBase": ...

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None: ...


class DeviceContext(abc.ABC):
    """Base giving a driver the context-manager protocol: connect on enter, close (which stops) on exit."""

    @abc.abstractmethod
    def connect(self) -> None: ...

    @abc.abstractmethod
    def close(self) -> None: ...

    def __enter__(self):
        self.connect()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()
