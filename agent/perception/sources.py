"""The pluggable estimators perception reads geometry from; which one runs is a config choice only.

- a depth estimator turns a frame into a z-depth map (metres, inf/nan for no return): the camera's own depth
  (stereo, simulator) or a monocular network run on the colour image;
- a sign-geometry source measures the sign's z-depth and its facade's normal itself, from the sign's place in the
  image (`SignImage`), with no depth map: the geometric source (agent.perception.geometric) is one;
- a normal estimator turns a frame into per-pixel unit normals in the OpenCV optical frame (x right, y down,
  z forward), or None when normals are to be fitted from depth instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from agent.kernel.interfaces import Frame
from agent.perception.facade import NormalEstimate


class DepthEstimator(Protocol):
    name: str

    def depth(self, frame: Frame) -> np.ndarray:
        """z-depth in metres, float32, the frame's height x width."""


@dataclass(frozen=True)
class SignImage:
    """What measuring found of a sign in the image, in image pixels: its text box, the column of its centre, its
    height there (the sign's when its template gave the sign-to-text ratio, else the text's) with a one-sigma
    error, and the text's ink top and base points (N x 2 each, left to right; empty when no ink was found)."""

    quad: np.ndarray
    centre_column_px: float
    height_px: float
    height_sigma_px: float
    is_sign_height: bool
    text_top_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    text_base_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))


@dataclass(frozen=True)
class SignGeometry:
    """A sign's z-depth and facade normal, measured without a depth map; `center_z_depth_m` is where the facade
    plane crosses the optical axis (None when it does not, in front of the camera)."""

    z_depth_m: float
    normal: NormalEstimate
    depth_confidence: float
    center_z_depth_m: float | None
    scale_cue: str  # where the z-depth's scale came from (see the source), e.g. "board", "ground", "board+ground"
    details: dict = field(default_factory=dict)


@runtime_checkable
class SignGeometrySource(Protocol):
    name: str

    def sign_geometry(self, frame: Frame, sign: SignImage, board_height_m: float | None) -> SignGeometry:
        """The sign's z-depth and facade normal; `board_height_m` is the sign board's height when the POI's config
        gives it. Raises ValueError (a reason for a person) when the frame does not show enough of it."""


class NormalEstimator(Protocol):
    name: str

    def normals(self, frame: Frame) -> np.ndarray | None:
        """Unit normals H x W x 3 (optical frame), or None to fit the facade from depth."""
