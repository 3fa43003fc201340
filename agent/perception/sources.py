"""The two pluggable estimators perception reads geometry from; which one runs is a config choice only.

- a depth estimator turns a frame into a z-depth map (metres, inf/nan for no return): the camera's own depth
  (stereo, simulator) or a monocular network run on the colour image;
- a normal estimator turns a frame into per-pixel unit normals in the OpenCV optical frame (x right, y down,
  z forward), or None when normals are to be fitted from depth instead.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from agent.kernel.interfaces import Frame


class DepthEstimator(Protocol):
    name: str

    def depth(self, frame: Frame) -> np.ndarray:
        """z-depth in metres, float32, the frame's height x width."""


class NormalEstimator(Protocol):
    name: str

    def normals(self, frame: Frame) -> np.ndarray | None:
        """Unit normals H x W x 3 (optical frame), or None to fit the facade from depth."""
