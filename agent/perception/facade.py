"""The facade's normal around a sign, in the top-view camera frame (x along the optical axis, y left).

Two ways, both returning a unit normal flipped to point back toward the camera:
- `fit_facade_normal`: a robust line fit (RANSAC, then total least squares on the inliers) to back-projected depth
  points of the facade in a band left and right of the sign at the sign's height. Each image column of the band
  gives one point from its median depth, so pixel noise averages out and other objects in the band (a pole,
  a protruding sign) are outliers to RANSAC;
- `normal_from_estimate`: per-pixel normals from a normal estimator (OpenCV optical frame: x right, y down,
  z forward) averaged over the sign and rotated into the top view: optical z is top-view x, optical x is top-view -y
  (the y-down component is dropped: facades are vertical).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from agent.kernel.interfaces import Intrinsics

BAND_WIDTHS = 1.0          # the band reaches this many box widths left and right of the box
MAX_COLUMNS = 160          # columns sampled across the band (more adds time, not accuracy)
MIN_POINTS = 6
MIN_INLIER_SHARE = 0.3     # the facade must be at least this share of the band around its sign
RANSAC_ITERATIONS = 64
RANSAC_SEED = 0            # the fit is deterministic: same frame, same normal
INLIER_M = 0.05            # inlier distance: this, or INLIER_SHARE of the depth, whichever is larger
INLIER_SHARE = 0.03
ANGLE_SCALE_RAD = math.radians(3.0)  # angle uncertainty at which the fit's confidence halves


@dataclass(frozen=True)
class NormalEstimate:
    """Unit top-view normal toward the camera, a confidence in [0, 1], and how it was obtained."""

    normal: tuple[float, float]
    confidence: float
    method: str
    points: int = 0
    inlier_share: float = 0.0
    residual_m: float = 0.0
    distance_m: float | None = None  # the fitted line's distance from the camera (a fit only)


class FacadeError(ValueError):
    """The facade normal could not be determined (too few depth points, degenerate geometry)."""


def facade_points(depth_m: np.ndarray, intrinsics: Intrinsics, quad: np.ndarray) -> np.ndarray:
    """Top-view points (x forward, y left; N x 2 metres): one per image column of the band around the sign,
    from the median of that column's valid depths over the sign's rows."""
    h, w = depth_m.shape
    x0, y0 = np.floor(quad.min(axis=0)).astype(int)
    x1, y1 = np.ceil(quad.max(axis=0)).astype(int) + 1
    reach = int(round(BAND_WIDTHS * (x1 - x0)))
    c0, c1 = max(0, x0 - reach), min(w, x1 + reach)
    r0, r1 = max(0, y0), min(h, y1)
    if c1 <= c0 or r1 <= r0:
        return np.zeros((0, 2))
    columns = np.unique(np.linspace(c0, c1 - 1, min(MAX_COLUMNS, c1 - c0)).round().astype(int))
    band = depth_m[r0:r1, columns].astype(np.float64)
    band[~(np.isfinite(band) & (band > 0))] = np.nan
    enough = np.sum(np.isfinite(band), axis=0) >= max(1, (r1 - r0) // 4)
    if not enough.any():
        return np.zeros((0, 2))
    z = np.nanmedian(band[:, enough], axis=0)
    u = columns[enough].astype(np.float64)
    return np.stack([z, -(u - intrinsics.cx) / intrinsics.fx * z], axis=1)


def fit_facade_normal(points: np.ndarray, poi_xy: tuple[float, float]) -> NormalEstimate:
    """RANSAC line through top-view points, refined on its inliers; the normal flipped so n . P < 0."""
    n_points = len(points)
    if n_points < MIN_POINTS:
        raise FacadeError(f"only {n_points} facade depth points around the sign (need {MIN_POINTS})")
    rng = np.random.default_rng(RANSAC_SEED)
    tolerance = max(INLIER_M, INLIER_SHARE * float(np.median(points[:, 0])))
    best = np.zeros(n_points, bool)
    for _ in range(RANSAC_ITERATIONS):
        i, j = rng.choice(n_points, 2, replace=False)
        d = points[j] - points[i]
        length = float(np.hypot(*d))
        if length < 1e-9:
            continue
        normal = np.array([-d[1], d[0]]) / length
        inliers = np.abs((points - points[i]) @ normal) <= tolerance
        if inliers.sum() > best.sum():
            best = inliers
    if best.sum() < max(MIN_POINTS, MIN_INLIER_SHARE * n_points):
        raise FacadeError(f"no line fits the facade points around the sign ({int(best.sum())} of {n_points} agree)")
    inl = points[best]
    centre = inl.mean(axis=0)
    _, _, vt = np.linalg.svd(inl - centre, full_matrices=False)
    direction, normal = vt[0], vt[1]
    residual = float(np.sqrt(np.mean(((inl - centre) @ normal) ** 2)))
    spread = float(np.ptp((inl - centre) @ direction))
    if spread < 1e-6:
        raise FacadeError("the facade points around the sign do not span a line")
    if normal @ np.asarray(poi_xy) > 0:
        normal = -normal
    # slope uncertainty of a least-squares line over a uniform spread L of n points: sigma / (L sqrt(n / 12))
    angle_sigma = residual / (spread * math.sqrt(len(inl) / 12.0))
    share = len(inl) / n_points
    confidence = share / (1.0 + (angle_sigma / ANGLE_SCALE_RAD) ** 2)
    return NormalEstimate((float(normal[0]), float(normal[1])), float(confidence), "fit", n_points, share, residual,
                          float(-(normal @ centre)))


def normal_from_estimate(normals: np.ndarray, quad: np.ndarray, poi_xy: tuple[float, float]) -> NormalEstimate:
    """Mean of the valid per-pixel optical-frame normals inside the quad, as a top-view unit normal toward the
    camera. Confidence is the mean resultant length of the top-view directions (1 when they all agree)."""
    h, w = normals.shape[:2]
    mask = np.zeros((h, w), np.uint8)
    cv2.fillPoly(mask, [np.round(quad).astype(np.int32)], 1)
    n = normals[mask.astype(bool)].astype(np.float64)
    length = np.linalg.norm(n, axis=1)
    n = n[np.isfinite(length) & (length > 0.5) & (length < 1.5)]
    top = np.stack([n[:, 2], -n[:, 0]], axis=1)  # optical z -> top x, optical x (right) -> top -y
    top_len = np.linalg.norm(top, axis=1)
    top = top[top_len > 1e-6] / top_len[top_len > 1e-6, None]
    if len(top) < MIN_POINTS:
        raise FacadeError(f"only {len(top)} valid normals on the sign (need {MIN_POINTS})")
    mean = top.mean(axis=0)
    resultant = float(np.hypot(*mean))
    if resultant < 1e-6:
        raise FacadeError("the normals on the sign cancel out: no dominant facade direction")
    normal = mean / resultant
    if normal @ np.asarray(poi_xy) > 0:
        normal = -normal
    return NormalEstimate((float(normal[0]), float(normal[1])), resultant, "estimator", len(top), 1.0, 0.0)
