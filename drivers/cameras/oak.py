"""Luxonis OAK-D through depthai 3.x: colour from CAM_A and, with `stereo`, on-device stereo depth aligned to it.

The device side is one small function, `_build_device_pipeline`, because device nodes cannot be built without a
device. Everything after the output queues runs on the host and is tested without one: colour frames (BGR or NV12)
to uint8 BGR, depth (uint16 millimetres, 0 = no return) to float32 metres with inf for holes, colour paired with
the depth frame nearest in time within a tolerance, and the intrinsics from the device's factory calibration.
depthai is imported only when one of these runs (the `oak` extra).
"""

from __future__ import annotations

import os
import sys
from collections import deque
from contextlib import contextmanager
from typing import Any

import cv2
import numpy as np

from agent.kernel.clock import Clock, RealClock
from agent.kernel.interfaces import DeviceContext, DeviceError, Frame, Intrinsics

MONO_SIZE = (640, 400)  # per-eye resolution fed to the stereo matcher (OV9282: 1280x800 binned)
QUEUE_SIZE = 4
FRAME_TIMEOUT_S = 1.0
POLL_S = 0.002
BUFFERED_FRAMES = 8  # per stream, while waiting for a partner


@contextmanager
def _stdout_to_stderr():
    """depthai's C++ logger writes warnings to the process's stdout when it loads ("USB protocol not
    available"): sent to stderr, so a `--json` stdout stays one object."""
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    try:
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def import_depthai():
    """The depthai module, loaded with its start-up warnings on stderr; DeviceError naming the extra if absent."""
    try:
        with _stdout_to_stderr():
            import depthai
    except ImportError:
        raise DeviceError("the OAK camera needs the 'oak' extra: pip install -e '.[oak]'") from None
    return depthai


def _build_device_pipeline(dai, pipeline, width: int, height: int, fps: float, stereo: bool) -> dict[str, Any]:
    """Colour (NV12, width x height) and optionally depth aligned to it -> host output queues. Needs a device."""
    color = pipeline.create(dai.node.Camera).build(dai.CameraBoardSocket.CAM_A)
    queues = {"color": color.requestOutput((width, height), dai.ImgFrame.Type.NV12, fps=fps)
              .createOutputQueue(maxSize=QUEUE_SIZE, blocking=False)}
    if stereo:
        left = pipeline.create(dai.node.Camera).build(dai.CameraBoardSocket.CAM_B)
        right = pipeline.create(dai.node.Camera).build(dai.CameraBoardSocket.CAM_C)
        depth = pipeline.create(dai.node.StereoDepth).build(left.requestOutput(MONO_SIZE, fps=fps),
                                                             right.requestOutput(MONO_SIZE, fps=fps))
        depth.setLeftRightCheck(True)  # drop occluded matches instead of reporting wrong depth
        depth.setDepthAlign(dai.CameraBoardSocket.CAM_A)
        depth.setOutputSize(width, height)
        queues["depth"] = depth.depth.createOutputQueue(maxSize=QUEUE_SIZE, blocking=False)
    return queues


def intrinsics_from_calibration(calibration, width: int, height: int) -> Intrinsics:
    """CAM_A intrinsics at width x height from a dai.CalibrationHandler (the device's factory calibration)."""
    dai = import_depthai()
    try:
        k = np.asarray(calibration.getCameraIntrinsics(dai.CameraBoardSocket.CAM_A, width, height), dtype=float)
    except RuntimeError as exc:
        raise DeviceError(f"OAK: no usable factory calibration for the colour camera CAM_A ({exc})") from None
    if k.shape != (3, 3) or not np.all(np.isfinite(k)) or k[0, 0] <= 0 or k[1, 1] <= 0:
        raise DeviceError(f"OAK: the factory calibration gives an unusable colour camera matrix {k.tolist()}")
    return Intrinsics(width, height, float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]))


def color_to_bgr(frame) -> np.ndarray:
    """A colour dai.ImgFrame (BGR, NV12, or anything depthai converts) as uint8 BGR H x W x 3."""
    try:
        image = frame.getCvFrame()
    except RuntimeError as exc:
        raise DeviceError(f"OAK: unreadable colour frame of type {frame.getType().name} ({exc})") from None
    if image.dtype != np.uint8:
        raise DeviceError(f"OAK: colour frame of type {frame.getType().name} is {image.dtype}, expected 8-bit")
    return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image


def depth_to_metres(frame) -> np.ndarray:
    """A stereo depth dai.ImgFrame (RAW16 millimetres, 0 = no return) as float32 z-depth metres, inf for holes."""
    dai = import_depthai()
    if frame.getType() != dai.ImgFrame.Type.RAW16:
        raise DeviceError(f"OAK: depth frame of type {frame.getType().name}, expected RAW16 millimetres")
    millimetres = frame.getFrame()
    depth = millimetres.astype(np.float32) / 1000.0
    depth[millimetres == 0] = np.inf
    return depth


def _stamp_s(message) -> float:
    return message.getTimestamp().total_seconds()


class TimestampPairing:
    """Pairs colour and depth frames by device timestamp: the newest colour frame with a depth frame within
    `tolerance_s`; everything older than a pair, or too old to ever find a partner, is dropped."""

    def __init__(self, tolerance_s: float) -> None:
        self.tolerance_s = tolerance_s
        self._color: deque = deque(maxlen=BUFFERED_FRAMES)
        self._depth: deque = deque(maxlen=BUFFERED_FRAMES)

    def add(self, color: list, depth: list) -> None:
        self._color.extend((_stamp_s(m), m) for m in color)
        self._depth.extend((_stamp_s(m), m) for m in depth)

    def pop(self) -> tuple[Any, Any] | None:
        for ci in range(len(self._color) - 1, -1, -1):
            t_color = self._color[ci][0]
            di = min(range(len(self._depth)), key=lambda i: abs(self._depth[i][0] - t_color), default=None)
            if di is not None and abs(self._depth[di][0] - t_color) <= self.tolerance_s:
                pair = self._color[ci][1], self._depth[di][1]
                for _ in range(ci + 1):
                    self._color.popleft()
                for _ in range(di + 1):
                    self._depth.popleft()
                return pair
        self._drop_unpairable()
        return None

    def _drop_unpairable(self) -> None:
        # timestamps only grow: a frame older than the other stream's newest by more than the tolerance is lost
        for mine, other in ((self._color, self._depth), (self._depth, self._color)):
            if other:
                newest_other = other[-1][0]
                while mine and mine[0][0] < newest_other - self.tolerance_s:
                    mine.popleft()


class OakStreams:
    """Host side of the OAK: output queues in, Frames out. `depth_queue` None: colour only."""

    def __init__(self, color_queue, depth_queue, intrinsics: Intrinsics, clock: Clock, pair_tolerance_s: float,
                 frame_timeout_s: float = FRAME_TIMEOUT_S) -> None:
        self._color_queue, self._depth_queue = color_queue, depth_queue
        self._intrinsics = intrinsics
        self._clock = clock
        self._pairing = TimestampPairing(pair_tolerance_s)
        self._frame_timeout_s = frame_timeout_s

    @property
    def intrinsics(self) -> Intrinsics:
        return self._intrinsics

    def read(self) -> Frame:
        deadline_s = self._clock.now() + self._frame_timeout_s
        while True:
            found = self._take()
            if found is not None:
                return self._frame(*found)
            if self._clock.now() >= deadline_s:
                what = "colour and depth frames close enough in time" if self._depth_queue else "colour frames"
                raise DeviceError(f"OAK stopped delivering {what} for {self._frame_timeout_s:g} s; check the USB "
                                  "cable (USB 3, a powered port) and the camera's power")
            self._clock.sleep(POLL_S)

    def _take(self):
        dai = import_depthai()
        try:
            colors = self._color_queue.tryGetAll()
            depths = self._depth_queue.tryGetAll() if self._depth_queue else []
        except (RuntimeError, dai.MessageQueue.QueueException) as exc:
            raise DeviceError(f"OAK: the device stopped ({exc}); check the USB cable") from None
        if self._depth_queue is None:
            return (colors[-1], None) if colors else None
        self._pairing.add(colors, depths)
        return self._pairing.pop()

    def _frame(self, color, depth) -> Frame:
        image = color_to_bgr(color)
        size = (self._intrinsics.width, self._intrinsics.height)
        if (image.shape[1], image.shape[0]) != size:
            raise DeviceError(f"OAK: colour frame is {image.shape[1]}x{image.shape[0]}, expected {size[0]}x{size[1]}")
        depth_m = None
        if depth is not None:
            depth_m = depth_to_metres(depth)
            if depth_m.shape != image.shape[:2]:
                raise DeviceError(f"OAK: depth frame is {depth_m.shape[1]}x{depth_m.shape[0]}, not aligned to the "
                                  f"{size[0]}x{size[1]} colour image")
        return Frame(color=image, intrinsics=self._intrinsics, stamp_s=self._clock.now(), depth_m=depth_m)


class OakCamera(DeviceContext):
    """Camera protocol for an OAK-D. Intrinsics come from the device at connect."""

    def __init__(self, width: int, height: int, fps: float = 30.0, stereo: bool = True,
                 clock: Clock | None = None) -> None:
        self.width, self.height, self.fps, self.stereo = width, height, fps, stereo
        self._clock = clock or RealClock()
        self._device = None
        self._pipeline = None
        self._streams: OakStreams | None = None

    @classmethod
    def from_config(cls, camera_cfg, *, stereo: bool, clock: Clock | None = None) -> "OakCamera":
        """From its config section (`OakCameraConfig`); `stereo`: whether depth comes from the camera."""
        if camera_cfg.driver != "oak":
            raise ValueError(f"OakCamera.from_config: camera.driver is {camera_cfg.driver!r}, expected 'oak'")
        return cls(camera_cfg.width, camera_cfg.height, camera_cfg.fps, stereo=stereo, clock=clock)

    @property
    def intrinsics(self) -> Intrinsics:
        if self._streams is None:
            raise DeviceError("OAK: not connected; the intrinsics are read from the device at connect()")
        return self._streams.intrinsics

    def connect(self) -> None:
        if self._streams is not None:
            return
        dai = import_depthai()
        if not dai.Device.getAllAvailableDevices():
            raise DeviceError("no OAK device found; check USB (cable, a USB 3 port, `lsusb` shows Movidius/Luxonis) "
                              "and, in a container or on Linux, the udev rules for 03e7 devices")
        try:
            self._device = dai.Device()
            self._pipeline = dai.Pipeline(self._device)
            queues = _build_device_pipeline(dai, self._pipeline, self.width, self.height, self.fps, self.stereo)
            intrinsics = intrinsics_from_calibration(self._device.readCalibration(), self.width, self.height)
            self._pipeline.start()
        except RuntimeError as exc:
            self.close()
            raise DeviceError(f"OAK: could not start the camera at {self.width}x{self.height} {self.fps:g} fps "
                              f"({exc})") from None
        except DeviceError:
            self.close()
            raise
        self._streams = OakStreams(queues["color"], queues.get("depth"), intrinsics, self._clock,
                                   pair_tolerance_s=0.5 / self.fps)

    def read(self) -> Frame:
        if self._streams is None:
            raise DeviceError("OAK: not connected; call connect() or use it in a `with` block")
        return self._streams.read()

    def close(self) -> None:
        self._streams = None
        pipeline, device, self._pipeline, self._device = self._pipeline, self._device, None, None
        if pipeline is not None and pipeline.isRunning():
            pipeline.stop()
        if device is not None:
            device.close()
