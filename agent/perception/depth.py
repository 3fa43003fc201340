"""Depth and normal sources that are not simulator-specific (they implement agent.perception.sources' protocols).

- `FrameDepth`: the depth the frame carries (a stereo camera's, or the simulator's).
- `OnnxMonocularDepth`: an ONNX network run on the colour image; its output read, per config, as metres, as
  normalised depth in [0, 1] (1 = far) times the paper's factor M, or as relative inverse depth with a calibration
  (MiDaS / Depth Anything style: metres = 1 / (scale * out + shift)); resized back to the frame.
- `OnnxNormals`: an ONNX network whose 3-channel output in [-1, 1] is a normal per pixel, taken to be in the OpenCV
  optical frame (x right, y down, z forward); resized back and renormalised.
(The geometric source, which needs no model and measures the sign itself rather than a depth map, is
agent.perception.geometric.)
Both networks get the colour image as RGB, resized to their input size, scaled to [0, 1] and normalised with the
given per-channel mean and standard deviation.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from agent.config import MonocularDepthConfig
from agent.perception.model_hints import DEPTH_MODEL_HINT, NORMAL_MODEL_HINT
from agent.perception.models import ModelError, onnx_session
from agent.kernel.interfaces import Frame

UNIT_INPUT = ((0.5, 0.5, 0.5), (0.5, 0.5, 0.5))  # mean, std: [0, 1] -> [-1, 1]


class FrameDepth:
    """The z-depth the frame itself carries."""

    def __init__(self, name: str = "frame") -> None:
        self.name = name

    def depth(self, frame: Frame) -> np.ndarray:
        if frame.depth_m is None:
            raise ValueError(f"depth source {self.name!r}: the frame carries no depth (a colour-only camera); use "
                             f"depth.source 'geometric' (no model), 'monocular' with your own model, or a stereo "
                             f"camera")
        d = np.asarray(frame.depth_m, dtype=np.float32)
        if d.shape != frame.color.shape[:2]:
            raise ValueError(f"depth source {self.name!r}: depth is {d.shape[1]}x{d.shape[0]} but the colour image "
                             f"is {frame.color.shape[1]}x{frame.color.shape[0]}")
        return d


class _OnnxImageNet:
    """An ONNX network on the colour image: input preparation and raw output at the frame's size."""

    def __init__(self, model_path: str | Path, role: str, hint: str, input_width: int, input_height: int,
                 input_mean: tuple[float, float, float], input_std: tuple[float, float, float]) -> None:
        self.role = role
        self.session = onnx_session(model_path, role, hint)
        self.path = Path(model_path)
        inp = self.session.get_inputs()[0]
        if len(inp.shape) != 4:
            raise ModelError(f"{role} {self.path}: input {inp.name!r} has shape {inp.shape}, expected N x 3 x H x W")
        fixed = [d for d in inp.shape[2:] if isinstance(d, int)]
        if len(fixed) == 2 and tuple(fixed) != (input_height, input_width):
            raise ModelError(f"{role} {self.path}: the model takes {fixed[1]}x{fixed[0]} images but the config says "
                             f"{input_width}x{input_height}; set the configured input size to the model's")
        self.input_name = inp.name
        self.size = (input_width, input_height)
        self.mean = np.asarray(input_mean, np.float32)
        self.std = np.asarray(input_std, np.float32)

    def raw_output(self, frame: Frame, channels: int) -> np.ndarray:
        """The first output as H x W (channels 1) or H x W x C, resized to the frame."""
        color = frame.color
        if not (isinstance(color, np.ndarray) and color.ndim == 3 and color.shape[2] == 3 and color.size):
            raise ValueError(f"{self.role}: the frame's colour image must be H x W x 3, got "
                             f"{getattr(color, 'shape', type(color).__name__)}")
        rgb = cv2.cvtColor(cv2.resize(color, self.size, interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB)
        x = ((rgb.astype(np.float32) / 255.0 - self.mean) / self.std).transpose(2, 0, 1)[None]
        out = np.asarray(self.session.run(None, {self.input_name: x})[0], np.float32)
        out = self._to_hwc(out, channels)
        h, w = color.shape[:2]
        resized = cv2.resize(out, (w, h), interpolation=cv2.INTER_LINEAR)
        return resized.reshape(h, w, channels) if channels > 1 else resized.reshape(h, w)

    def _to_hwc(self, out: np.ndarray, channels: int) -> np.ndarray:
        shape = out.shape
        squeezed = out.reshape([d for d in shape if d != 1] or [1])
        if channels == 1 and squeezed.ndim == 2:
            return squeezed
        if channels > 1 and squeezed.ndim == 3:
            if squeezed.shape[0] == channels:
                return np.ascontiguousarray(squeezed.transpose(1, 2, 0))
            if squeezed.shape[2] == channels:
                return squeezed
        raise ModelError(f"{self.role} {self.path}: output of shape {list(shape)} is not a "
                         f"{'single map' if channels == 1 else f'{channels}-channel map'}")


class OnnxMonocularDepth:
    """Monocular depth from an ONNX network, read as metres, normalised depth x M, or calibrated inverse depth."""

    name = "monocular"

    def __init__(self, model_path: str | Path, output: str = "normalized", scale_m: float = 19.2,
                 inverse_scale: float = 1.0, inverse_shift: float = 0.0, input_width: int = 256,
                 input_height: int = 256, input_mean: tuple[float, float, float] = UNIT_INPUT[0],
                 input_std: tuple[float, float, float] = UNIT_INPUT[1]) -> None:
        if output not in ("metric", "normalized", "inverse_relative"):
            raise ValueError(f"monocular depth output {output!r}: expected metric, normalized or inverse_relative")
        self.net = _OnnxImageNet(model_path, "monocular depth model", DEPTH_MODEL_HINT, input_width, input_height,
                                 input_mean, input_std)
        self.output, self.scale_m = output, scale_m
        self.inverse_scale, self.inverse_shift = inverse_scale, inverse_shift

    @classmethod
    def from_config(cls, cfg: MonocularDepthConfig, model_path: str | Path) -> "OnnxMonocularDepth":
        return cls(model_path, cfg.output, cfg.scale_m, cfg.inverse_scale, cfg.inverse_shift, cfg.input_width,
                   cfg.input_height, cfg.input_mean, cfg.input_std)

    def depth(self, frame: Frame) -> np.ndarray:
        out = self.net.raw_output(frame, 1)
        with np.errstate(divide="ignore", invalid="ignore"):
            if self.output == "metric":
                d = np.where(out > 0, out, np.nan)
            elif self.output == "normalized":
                d = np.clip(out, 0.0, 1.0) * self.scale_m
            else:
                denom = self.inverse_scale * out + self.inverse_shift
                d = np.where(denom > 0, 1.0 / denom, np.inf)
        return np.where(np.isfinite(out), d, np.nan).astype(np.float32)


class OnnxNormals:
    """Per-pixel normals from an ONNX network with a 3-channel output in [-1, 1] (optical frame)."""

    name = "model"

    def __init__(self, model_path: str | Path, input_width: int = 256, input_height: int = 256,
                 input_mean: tuple[float, float, float] = UNIT_INPUT[0],
                 input_std: tuple[float, float, float] = UNIT_INPUT[1]) -> None:
        self.net = _OnnxImageNet(model_path, "normal model", NORMAL_MODEL_HINT, input_width, input_height,
                                 input_mean, input_std)

    def normals(self, frame: Frame) -> np.ndarray | None:
        out = self.net.raw_output(frame, 3)
        length = np.linalg.norm(out, axis=2, keepdims=True)
        with np.errstate(divide="ignore", invalid="ignore"):
            unit = np.where(length > 1e-6, out / length, np.nan)
        return unit.astype(np.float32)
