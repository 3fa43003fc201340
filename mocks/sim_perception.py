"""Simulated perception networks: the paper's monocular depth and normal nets, emulated from simulator truth.

The paper reads depth and surface normals from pretrained Taskonomy networks. In simulation these sources take the
renderer's true z-depth and normals (carried by the mock camera's Frame) and add the errors such networks make, so
the agent can be benchmarked in the paper's setting without the networks.

Monocular depth (`SimMonocularDepth`, name "monocular"), for a true z-depth Z at pixel p:

    Z_err(p) = Z(p) * s * exp(spatial_sigma * F(p)),        s = exp(scale_sigma * N(0, 1))
    out(p)   = quantise(clip(Z_err(p) / M, 0, 1))            sky and no-return pixels -> 1
    depth(p) = out(p) * M                                    (metres, always finite)

- `s` is one per image: a learned net gets the absolute scale of a scene wrong as a whole (lognormal, the log of
  the scale has one sigma `scale_sigma`; 0.15 is about +-15 %).
- `F` is a smooth zero-mean unit-variance Gaussian random field with autocorrelation
  exp(-d^2 / (2 L^2)), L = `spatial_scale_px` (correlation 0.61 at L pixels): relative error that varies slowly
  across the image (one sigma `spatial_sigma` in log depth), as a net's error follows scene regions, not pixels.
- `M` = `scale_m` (the paper's distance correction, 19.2 m): the net outputs [0, 1] with 1 meaning far, so
  everything beyond M saturates at M, and so does the sky.
- `quantise` rounds to `output_levels` steps (256: an 8-bit output image, 7.5 cm steps at M = 19.2 m; None keeps
  the value continuous). This is an assumption: the paper does not say how the output was stored.

Normals (`SimNormalNet`, name "sim"), emulating an indoor-trained normal net used outdoors: each true unit normal n
is tilted by a tangent vector t (perpendicular to n): n' = cos|t| n + sin|t| t/|t|. t is the projection onto the
tangent plane of a 3-vector field whose components are each Gaussian with one sigma `sigma_deg` (in radians):
half of the variance is one offset for the whole image, half a smooth field with correlation length
`spatial_scale_px` (same form as F above). So each tangent direction, in particular the facade's yaw seen in
top view, is off by N(0, sigma_deg), and the total angle |t| is Rayleigh distributed with median
sigma_deg * sqrt(2 ln 2) ~= 1.18 sigma_deg. Pixels without a valid true normal (not unit length) pass through.

Randomness: each call draws from `numpy.random.default_rng((seed, call_index))`, so a run with the same seed and the
same sequence of frames gives the same numbers, and every frame gets fresh errors.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from agent.kernel.interfaces import Frame
from mocks.sim_perception_config import SimDepthErrorConfig

# Share of the normal error variance that is one offset per image (the rest varies smoothly across the image).
NORMAL_IMAGE_VARIANCE_SHARE = 0.5
# Field samples per correlation length before interpolation to pixels: fine enough that interpolation loses <1 %
# of the variance, coarse enough to be cheap.
FIELD_SAMPLES_PER_CORRELATION = 8
# A unit normal from the renderer has length 1; anything farther off than this is "no normal here".
UNIT_TOLERANCE = 1e-3


def smooth_gaussian_field(rng: np.random.Generator, height: int, width: int, correlation_px: float,
                          channels: int = 1) -> np.ndarray:
    """Zero-mean, unit-variance Gaussian random field, float32 H x W x channels, autocorrelation
    exp(-d^2 / (2 correlation_px^2)).

    White noise on a coarse grid is filtered with a Gaussian of sigma correlation_px / sqrt(2) (filtering white
    noise with a Gaussian of sigma s gives autocorrelation sigma s * sqrt(2)), then linearly interpolated to pixels.
    The grid is padded by three filter sigmas and cropped, so the field is stationary up to the image border.
    """
    step = max(1.0, correlation_px / FIELD_SAMPLES_PER_CORRELATION)
    sigma_cells = correlation_px / math.sqrt(2.0) / step
    pad = int(math.ceil(3.0 * sigma_cells))
    rows = int(math.ceil((height - 1) / step)) + 2
    cols = int(math.ceil((width - 1) / step)) + 2
    kernel = cv2.getGaussianKernel(2 * pad + 1, sigma_cells)
    filtered_std = float(np.sum(kernel**2))  # std of unit white noise after the separable 2-D filter
    noise = rng.standard_normal((rows + 2 * pad, cols + 2 * pad, channels))
    filtered = cv2.sepFilter2D(noise, cv2.CV_64F, kernel, kernel, borderType=cv2.BORDER_CONSTANT)
    filtered = filtered.reshape(noise.shape)[pad:pad + rows, pad:pad + cols] / filtered_std
    interp_y = _linear_interpolation_matrix(height, rows, step)
    interp_x = _linear_interpolation_matrix(width, cols, step)
    field = np.einsum("yr,rcz,xc->yxz", interp_y, filtered, interp_x, optimize=True)
    return field.astype(np.float32)


def _linear_interpolation_matrix(n_pixels: int, n_cells: int, step: float) -> np.ndarray:
    """Weights (n_pixels x n_cells) that linearly interpolate grid samples at 0, step, 2 step, ... to pixels."""
    pos = np.arange(n_pixels) / step
    lower = np.minimum(np.floor(pos).astype(int), n_cells - 2)
    frac = pos - lower
    weights = np.zeros((n_pixels, n_cells))
    weights[np.arange(n_pixels), lower] = 1.0 - frac
    weights[np.arange(n_pixels), lower + 1] = frac
    return weights


def _true_field(frame: Frame, attribute: str, source: str) -> np.ndarray:
    value = getattr(frame, attribute)
    if value is None:
        raise ValueError(f"{source} needs the simulator's true {attribute} in the frame (a mock camera frame); "
                         f"this frame (stamp {frame.stamp_s:.3f} s) has none")
    return value


class SimMonocularDepth:
    """The paper's monocular depth net, emulated: true z-depth with per-image scale error, smooth spatial error,
    saturation at M and output quantisation. See the module docstring for the model."""

    name = "monocular"

    def __init__(self, scale_sigma: float = 0.15, spatial_sigma: float = 0.10, spatial_scale_px: float = 80.0,
                 scale_m: float = 19.2, output_levels: int | None = 256, seed: int = 0) -> None:
        if scale_sigma < 0 or spatial_sigma < 0:
            raise ValueError(f"SimMonocularDepth: sigmas must be >= 0, got scale_sigma={scale_sigma}, "
                             f"spatial_sigma={spatial_sigma}")
        if spatial_scale_px <= 0 or scale_m <= 0:
            raise ValueError(f"SimMonocularDepth: spatial_scale_px={spatial_scale_px} and scale_m={scale_m} "
                             "must be > 0")
        if output_levels is not None and output_levels < 2:
            raise ValueError(f"SimMonocularDepth: output_levels={output_levels} must be >= 2 or None")
        self.scale_sigma = scale_sigma
        self.spatial_sigma = spatial_sigma
        self.spatial_scale_px = spatial_scale_px
        self.scale_m = scale_m
        self.output_levels = output_levels
        self.seed = seed
        self._calls = 0

    @classmethod
    def from_config(cls, err: SimDepthErrorConfig, scale_m: float, seed: int = 0) -> "SimMonocularDepth":
        """`scale_m`: the emulated network's distance correction M (`depth.monocular.scale_m`)."""
        return cls(err.scale_sigma, err.spatial_sigma, err.spatial_scale_px, scale_m, seed=seed)

    def depth(self, frame: Frame) -> np.ndarray:
        true_depth = _true_field(frame, "depth_m", "SimMonocularDepth")
        rng = np.random.default_rng((self.seed, self._calls))
        self._calls += 1
        h, w = true_depth.shape
        log_error = np.full((h, w), self.scale_sigma * rng.standard_normal())
        if self.spatial_sigma > 0:
            log_error += self.spatial_sigma * smooth_gaussian_field(rng, h, w, self.spatial_scale_px)[..., 0]
        returned = np.isfinite(true_depth) & (true_depth > 0)
        out = np.ones((h, w))  # no return (sky): the net's "far" output
        out[returned] = np.minimum(true_depth[returned] * np.exp(log_error[returned]) / self.scale_m, 1.0)
        if self.output_levels is not None:
            out = np.round(out * (self.output_levels - 1)) / (self.output_levels - 1)
        return (out * self.scale_m).astype(np.float32)


class SimNormalNet:
    """An indoor-trained normal net used outdoors, emulated: true normals tilted by a per-image plus smooth
    spatial angular error. See the module docstring for the model."""

    name = "sim"

    def __init__(self, sigma_deg: float = 15.0, spatial_scale_px: float = 80.0, seed: int = 0) -> None:
        if not 0 <= sigma_deg <= 90:
            raise ValueError(f"SimNormalNet: sigma_deg={sigma_deg} must be in [0, 90]")
        if spatial_scale_px <= 0:
            raise ValueError(f"SimNormalNet: spatial_scale_px={spatial_scale_px} must be > 0")
        self.sigma_deg = sigma_deg
        self.spatial_scale_px = spatial_scale_px
        self.seed = seed
        self._calls = 0

    @classmethod
    def from_config(cls, err: SimDepthErrorConfig, seed: int = 0) -> "SimNormalNet":
        return cls(err.normal_sigma_deg, err.spatial_scale_px, seed=seed)

    def normals(self, frame: Frame) -> np.ndarray:
        true_normals = _true_field(frame, "normals", "SimNormalNet").astype(np.float64)
        rng = np.random.default_rng((self.seed, self._calls))
        self._calls += 1
        h, w, _ = true_normals.shape
        sigma = math.radians(self.sigma_deg)
        per_image = math.sqrt(NORMAL_IMAGE_VARIANCE_SHARE) * sigma * rng.standard_normal(3)
        spatial = math.sqrt(1.0 - NORMAL_IMAGE_VARIANCE_SHARE) * sigma * smooth_gaussian_field(
            rng, h, w, self.spatial_scale_px, channels=3)
        with np.errstate(invalid="ignore"):
            valid = np.abs(np.linalg.norm(true_normals, axis=2) - 1.0) < UNIT_TOLERANCE
        n = true_normals[valid]
        error = (per_image + spatial)[valid]
        tangent = error - np.sum(error * n, axis=1, keepdims=True) * n
        angle = np.linalg.norm(tangent, axis=1, keepdims=True)
        direction = np.divide(tangent, angle, out=np.zeros_like(tangent), where=angle > 0)
        tilted = np.cos(angle) * n + np.sin(angle) * direction
        out = true_normals.copy()
        out[valid] = tilted / np.linalg.norm(tilted, axis=1, keepdims=True)
        return out.astype(np.float32)
