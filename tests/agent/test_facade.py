"""Facade normal: a line fit to back-projected depth, and the optical-frame normal map rotated to top view.

Ground truth depth maps are built here from the scene geometry: a vertical plane through a top-view point P0 with
unit normal n; the ray of image column u, direction (1, -(u - cx)/fx) in top view, meets it at
t = n.P0 / n.(1, -(u - cx)/fx), which is that column's z-depth.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from agent.perception.facade import FacadeError, facade_points, fit_facade_normal, normal_from_estimate
from agent.kernel.interfaces import Intrinsics

INTR = Intrinsics.from_fov(640, 480, math.radians(70))


def plane_depth(p0: tuple[float, float], normal_deg: float, shape=(480, 640)) -> tuple[np.ndarray, np.ndarray]:
    """z-depth of a facade through p0 whose top-view normal points at `normal_deg` (0 = along the optical axis)."""
    n = np.array([math.cos(math.radians(normal_deg)), math.sin(math.radians(normal_deg))])
    u = np.arange(shape[1], dtype=float)
    ray = np.stack([np.ones_like(u), -(u - INTR.cx) / INTR.fx], axis=1)
    z = (n @ np.asarray(p0)) / (ray @ n)
    return np.tile(z, (shape[0], 1)).astype(np.float32), n


def _angle_deg(a, b) -> float:
    return math.degrees(math.acos(np.clip(abs(np.dot(a, b)), -1, 1)))


SIGN_QUAD = np.array([[280, 150], [360, 150], [360, 180], [280, 180]], np.float32)


@pytest.mark.parametrize("normal_deg", [180.0, 150.0, -140.0, 115.0])
def test_fit_recovers_the_facade_normal_and_points_it_at_the_camera(normal_deg):
    depth, n_true = plane_depth((8.0, -0.5), normal_deg)
    pts = facade_points(depth, INTR, SIGN_QUAD)
    u = (SIGN_QUAD[:, 0].mean())
    z = float(np.median(depth[150:181, 280:361]))
    poi = (z, -(u - INTR.cx) / INTR.fx * z)
    est = fit_facade_normal(pts, poi)
    assert _angle_deg(est.normal, n_true) < 0.05
    assert np.dot(est.normal, poi) < 0  # toward the camera
    assert est.confidence > 0.9 and est.inlier_share == 1.0
    assert len(pts) > 100


def test_band_reaches_a_box_width_left_and_right_at_sign_height():
    depth = np.full((480, 640), 10.0, np.float32)
    pts = facade_points(depth, INTR, SIGN_QUAD)
    y = pts[:, 1]
    # columns 200 .. 440 (80 px box, 80 px either side): lateral offsets at 10 m
    assert y.max() == pytest.approx(-(200 - INTR.cx) / INTR.fx * 10, abs=0.05)
    assert y.min() == pytest.approx(-(440 - INTR.cx) / INTR.fx * 10, abs=0.05)
    assert np.all(pts[:, 0] == 10.0)


def test_fit_is_robust_to_noise_holes_and_a_pole_in_front():
    rng = np.random.default_rng(1)
    depth, n_true = plane_depth((9.0, 0.0), 160.0)
    depth *= (1 + 0.03 * rng.standard_normal(depth.shape)).astype(np.float32)  # 3 % pixel noise
    depth[rng.random(depth.shape) < 0.3] = np.nan                               # holes
    depth[:, 210:250] = 4.0                                                     # a pole, nearer
    depth[:, 420:430] = np.inf                                                  # no return
    pts = facade_points(depth, INTR, SIGN_QUAD)
    est = fit_facade_normal(pts, (9.0, 0.0))
    assert _angle_deg(est.normal, n_true) < 1.5
    assert 0.6 < est.inlier_share < 0.95


def test_too_little_depth_is_refused():
    depth = np.full((480, 640), np.nan, np.float32)
    with pytest.raises(FacadeError, match="only 0 facade depth points"):
        fit_facade_normal(facade_points(depth, INTR, SIGN_QUAD), (8.0, 0.0))


@pytest.mark.parametrize("seed", range(2, 8))
def test_points_that_fit_no_line_have_no_confidence(seed):
    rng = np.random.default_rng(seed)
    pts = np.stack([rng.uniform(5, 15, 60), rng.uniform(-5, 5, 60)], axis=1)
    assert fit_facade_normal(pts, (10.0, 0.0)).confidence < 0.05  # far under the agent's doubtful 0.5


# --- normals from an estimator -----------------------------------------------------------------------------------

def test_optical_normals_rotate_into_the_top_view():
    # a facade facing the camera head-on: optical normal (0, 0, -1) -> top view (-1, 0)
    normals = np.zeros((480, 640, 3), np.float32)
    normals[..., 2] = -1.0
    est = normal_from_estimate(normals, SIGN_QUAD, (8.0, 0.0))
    assert est.normal == pytest.approx((-1.0, 0.0))
    # facing back toward the camera and to its left (optical x negative = left): top view x -0.866, y +0.5
    normals[:] = (-0.5, 0.0, -math.sqrt(3) / 2)
    est = normal_from_estimate(normals, SIGN_QUAD, (8.0, 0.0))
    assert est.normal == pytest.approx((-math.sqrt(3) / 2, 0.5))
    assert est.confidence == pytest.approx(1.0)


def test_estimated_normals_are_averaged_flipped_and_cleaned():
    rng = np.random.default_rng(3)
    n_top = np.array([-math.cos(math.radians(20)), -math.sin(math.radians(20))])  # toward camera, to the right
    optical = np.array([-n_top[1], 0.1, n_top[0]])  # top x = optical z, top y = -optical x; some tilt in y
    normals = np.tile(optical / np.linalg.norm(optical), (480, 640, 1)).astype(np.float32)
    normals += rng.normal(0, 0.1, normals.shape).astype(np.float32)
    normals /= np.linalg.norm(normals, axis=2, keepdims=True)
    normals *= -1.0                                   # the estimator's sign convention does not matter
    normals[150:160] = np.nan                         # invalid pixels ignored
    normals[160:165] = 0.0
    est = normal_from_estimate(normals, SIGN_QUAD, (8.0, 0.5))
    assert _angle_deg(est.normal, n_top) < 1.0
    assert np.dot(est.normal, (8.0, 0.5)) < 0
    assert 0.9 < est.confidence <= 1.0


def test_no_valid_normals_is_refused():
    with pytest.raises(FacadeError, match="valid normals"):
        normal_from_estimate(np.zeros((480, 640, 3), np.float32), SIGN_QUAD, (8.0, 0.0))
