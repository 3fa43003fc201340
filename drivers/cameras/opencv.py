"""A camera through cv2.VideoCapture: a device index, a device path, a video file, an image sequence
(`frames/img_%03d.png`) or a capture pipeline string.

The frames must have the size the intrinsics were calibrated for; a lens distortion in the calibration is removed
from every frame, so what leaves here is a pinhole image with the reported intrinsics. A device that stops
delivering is released and reopened until `reconnect_timeout_s` has passed; a file or image sequence therefore
starts again from its first frame when it ends.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable

import cv2
import numpy as np

from agent.kernel.clock import Clock, RealClock
from drivers.cameras.calibration import load_calibration
from agent.kernel.interfaces import DeviceContext, DeviceError, Frame, Intrinsics

RECONNECT_RETRY_S = 0.1


class OpenCVCamera(DeviceContext):
    """Camera protocol over cv2.VideoCapture. Give `intrinsics` or a `calibration_file`, not both."""

    def __init__(self, device: int | str, width: int, height: int, intrinsics: Intrinsics | None = None,
                 calibration_file: str | Path | None = None, fps: float = 30.0, reconnect_timeout_s: float = 2.0,
                 clock: Clock | None = None, capture_factory: Callable[[int | str], Any] = cv2.VideoCapture) -> None:
        if (intrinsics is None) == (calibration_file is None):
            raise ValueError(f"camera {device}: give either intrinsics or calibration_file (exactly one)")
        distortion = np.zeros(0)
        calibrated_by = "the given intrinsics"
        if calibration_file is not None:
            intrinsics, distortion = load_calibration(calibration_file)
            calibrated_by = f"its calibration {calibration_file}"
        if (intrinsics.width, intrinsics.height) != (width, height):
            raise ValueError(f"camera {device}: {calibrated_by} is for {intrinsics.width}x{intrinsics.height} "
                             f"images, but {width}x{height} was asked for; calibrate at the size you use")
        self.device = device
        self._intrinsics = intrinsics
        self._calibrated_by = calibrated_by
        self._fps = fps
        self._reconnect_timeout_s = reconnect_timeout_s
        self._clock = clock or RealClock()
        self._capture_factory = capture_factory
        self._capture = None
        self._pending: tuple[np.ndarray, float] | None = None
        self._undistort_maps = None
        if np.any(distortion):
            size = (intrinsics.width, intrinsics.height)
            k = intrinsics.matrix()
            self._undistort_maps = cv2.initUndistortRectifyMap(k, distortion, None, k, size, cv2.CV_16SC2)

    @classmethod
    def from_config(cls, camera_cfg, config_dir: str | Path, clock: Clock | None = None) -> "OpenCVCamera":
        """From its config section (`OpenCVCameraConfig`); a relative calibration_file is under config_dir."""
        if camera_cfg.driver != "opencv":
            raise ValueError(f"OpenCVCamera.from_config: camera.driver is {camera_cfg.driver!r}, expected 'opencv'")
        if camera_cfg.fx is not None and camera_cfg.calibration_file:
            raise ValueError("camera: give fx, fy, cx, cy or calibration_file, not both")
        intrinsics, calibration = None, None
        if camera_cfg.calibration_file:
            calibration = Path(config_dir) / Path(camera_cfg.calibration_file).expanduser()
        elif camera_cfg.fx is not None:
            intrinsics = Intrinsics(camera_cfg.width, camera_cfg.height, camera_cfg.fx, camera_cfg.fy,
                                    camera_cfg.cx, camera_cfg.cy)
        else:
            intrinsics = Intrinsics.from_fov(camera_cfg.width, camera_cfg.height, math.radians(camera_cfg.hfov_deg))
        device = camera_cfg.device
        if isinstance(device, str) and device.isdigit():  # "0" in YAML means the index, not a file named 0
            device = int(device)
        return cls(device, camera_cfg.width, camera_cfg.height, intrinsics=intrinsics, calibration_file=calibration,
                   fps=camera_cfg.fps, clock=clock)

    @property
    def intrinsics(self) -> Intrinsics:
        return self._intrinsics

    def connect(self) -> None:
        if self._capture is not None:
            return
        self._capture = self._open()
        if self._capture is None:
            raise DeviceError(f"camera {self.device}: cannot be opened; check that it is plugged in, the index or "
                              "path is right, and no other program is using it")
        ok, image = self._capture.read()
        if not ok or image is None:
            self.close()
            raise DeviceError(f"camera {self.device}: opened but delivered no frame; check the cable and that "
                              f"it supports {self._intrinsics.width}x{self._intrinsics.height}")
        try:
            self._pending = (self._checked(image), self._clock.now())
        except DeviceError:
            self.close()
            raise

    def read(self) -> Frame:
        if self._capture is None:
            raise DeviceError(f"camera {self.device}: not connected; call connect() or use it in a `with` block")
        if self._pending is not None:
            (image, stamp_s), self._pending = self._pending, None
        else:
            image, stamp_s = self._grab(), self._clock.now()
        return Frame(color=image, intrinsics=self._intrinsics, stamp_s=stamp_s)

    def close(self) -> None:
        if self._capture is not None:
            self._capture.release()
            self._capture = None
        self._pending = None

    def _open(self):
        """A capture asked for the configured size and rate, or None when it does not open."""
        capture = self._capture_factory(self.device)
        if not capture.isOpened():
            capture.release()
            return None
        # requests only: files ignore them, and a device may pick another size (checked on every frame)
        capture.set(cv2.CAP_PROP_FRAME_WIDTH, self._intrinsics.width)
        capture.set(cv2.CAP_PROP_FRAME_HEIGHT, self._intrinsics.height)
        capture.set(cv2.CAP_PROP_FPS, self._fps)
        return capture

    def _grab(self) -> np.ndarray:
        ok, image = self._capture.read()
        if ok and image is not None:
            return self._checked(image)
        deadline_s = self._clock.now() + self._reconnect_timeout_s
        while True:  # reopen at once (a file that ended), then at a steady pace until the deadline
            if self._capture is not None:
                self._capture.release()
            self._capture = self._open()
            if self._capture is not None:
                ok, image = self._capture.read()
                if ok and image is not None:
                    return self._checked(image)
            if self._clock.now() >= deadline_s:
                self.close()
                raise DeviceError(f"camera {self.device} stopped delivering frames and did not come back within "
                                  f"{self._reconnect_timeout_s:g} s; check the cable")
            self._clock.sleep(RECONNECT_RETRY_S)

    def _checked(self, image: np.ndarray) -> np.ndarray:
        """The frame as uint8 BGR at the calibrated size, undistorted."""
        height, width = image.shape[:2]
        if (width, height) != (self._intrinsics.width, self._intrinsics.height):
            raise DeviceError(f"camera {self.device} delivers {width}x{height} frames, but "
                              f"{self._intrinsics.width}x{self._intrinsics.height} was asked for and "
                              f"{self._calibrated_by} is for that size; set camera.width/height to a size the "
                              "camera supports and calibrate at that size")
        if image.dtype != np.uint8:
            raise DeviceError(f"camera {self.device} delivers {image.dtype} images; expected 8-bit colour")
        if image.ndim == 2:
            image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        elif image.shape[2] == 4:
            image = cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
        if self._undistort_maps is not None:
            image = cv2.remap(image, *self._undistort_maps, cv2.INTER_LINEAR)
        return image
