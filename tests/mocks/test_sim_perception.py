"""The simulated monocular depth and normal nets: measured error statistics match the documented model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agent.kernel.interfaces import Frame, Intrinsics
from mocks.sim_perception import SimMonocularDepth, SimNormalNet, smooth_gaussian_field
from mocks.sim_perception_config import SimDepthErrorConfig

H, W = 120, 160
INTR = Intrinsics.from_fov(W, H, math.radians(70))


def frame(depth: np.ndarray | None = None, normals: np.ndarray | None = None, stamp_s: float = 0.0) -> Frame:
    return Frame(np.zeros((H, W, 3), np.uint8), INTR, stamp_s, depth, normals)


def constant_depth(z: float) -> np.ndarray:
    return np.full((H, W), z, np.float32)


def random_unit_normals(seed: int) -> np.ndarray:
    v = np.random.default_rng(seed).standard_normal((H, W, 3))
    return (v / np.linalg.norm(v, axis=2, keepdims=True)).astype(np.float32)


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.arccos(np.clip(np.sum(a.astype(np.float64) * b, axis=-1), -1.0, 1.0))


def pooled_correlation(fields: np.ndarray, shift: int) -> float:
    """Correlation of a zero-mean field with itself `shift` columns over, pooled over all fields."""
    return float(np.mean(fields[:, :, shift:] * fields[:, :, :-shift]) / np.mean(fields**2))


# --- the random field -------------------------------------------------------------------------------------------

def test_smooth_field_has_unit_variance_and_the_documented_correlation():
    fields = np.stack([smooth_gaussian_field(np.random.default_rng(i), 200, 400, 40.0)[..., 0] for i in range(60)])
    assert abs(np.mean(fields)) < 0.05
    assert np.var(fields) == pytest.approx(1.0, abs=0.08)
    assert pooled_correlation(fields, 1) > 0.99
    assert pooled_correlation(fields, 40) == pytest.approx(math.exp(-0.5), abs=0.08)
    assert pooled_correlation(fields, 120) < 0.1


# --- monocular depth --------------------------------------------------------------------------------------------

def test_per_image_scale_error_is_lognormal_with_scale_sigma():
    net = SimMonocularDepth(scale_sigma=0.15, spatial_sigma=0.0, output_levels=None, seed=3)
    log_scales = []
    for _ in range(500):
        out = net.depth(frame(constant_depth(5.0)))
        assert np.ptp(out) < 1e-5  # no spatial error: one scale for the whole image
        log_scales.append(math.log(float(out[0, 0]) / 5.0))
    assert np.mean(log_scales) == pytest.approx(0.0, abs=0.02)
    assert np.std(log_scales) == pytest.approx(0.15, abs=0.015)


def test_scale_error_differs_between_seeds_with_the_same_spread():
    first_frame_scales = [math.log(float(SimMonocularDepth(spatial_sigma=0.0, output_levels=None, seed=s)
                                        .depth(frame(constant_depth(4.0)))[0, 0]) / 4.0) for s in range(400)]
    assert np.std(first_frame_scales) == pytest.approx(0.15, abs=0.015)


def test_spatial_error_is_smooth_with_spatial_sigma():
    net = SimMonocularDepth(scale_sigma=0.0, spatial_sigma=0.10, spatial_scale_px=40.0, output_levels=None, seed=5)
    truth = np.tile(np.linspace(2.0, 10.0, W, dtype=np.float32), (H, 1))
    logs = np.stack([np.log(net.depth(frame(truth)) / truth) for _ in range(60)])
    assert np.std(logs) == pytest.approx(0.10, abs=0.01)
    assert pooled_correlation(logs, 1) > 0.99
    assert pooled_correlation(logs, 40) == pytest.approx(math.exp(-0.5), abs=0.1)


def test_far_and_sky_saturate_at_m():
    truth = constant_depth(3.0)
    truth[:, :40] = 40.0
    truth[:10] = np.inf
    truth[10:20] = np.nan
    out = SimMonocularDepth(scale_sigma=0.1, spatial_sigma=0.05, scale_m=19.2, seed=1).depth(frame(truth))
    assert out.dtype == np.float32 and out.shape == (H, W)
    assert np.all(np.isfinite(out))
    assert np.all(out[:20] == np.float32(19.2))
    assert np.all(out[:, :40] == np.float32(19.2))
    assert np.all(out[20:, 40:] < 5.0)


def test_output_is_quantised_to_the_output_levels():
    truth = np.tile(np.linspace(1.0, 18.0, W, dtype=np.float32), (H, 1))
    out = SimMonocularDepth(scale_m=19.2, output_levels=256, seed=2).depth(frame(truth))
    steps = out.astype(np.float64) / 19.2 * 255
    assert np.allclose(steps, np.round(steps), atol=1e-3)


def test_depth_is_reproducible_per_seed_and_fresh_per_frame():
    truth = constant_depth(6.0)
    a, b, c = SimMonocularDepth(seed=7), SimMonocularDepth(seed=7), SimMonocularDepth(seed=8)
    a1, a2 = a.depth(frame(truth)), a.depth(frame(truth))
    b1, b2 = b.depth(frame(truth)), b.depth(frame(truth))
    assert np.array_equal(a1, b1) and np.array_equal(a2, b2)
    assert not np.array_equal(a1, a2)
    assert not np.array_equal(a1, c.depth(frame(truth)))


def test_depth_without_true_depth_is_refused():
    with pytest.raises(ValueError, match="depth_m"):
        SimMonocularDepth().depth(frame())


def test_depth_from_config_reads_the_error_model():
    err = SimDepthErrorConfig(scale_sigma=0.2, spatial_sigma=0.05, spatial_scale_px=30.0)
    net = SimMonocularDepth.from_config(err, scale_m=12.0, seed=4)
    assert (net.scale_sigma, net.spatial_sigma, net.spatial_scale_px, net.scale_m, net.seed) == (0.2, 0.05, 30.0,
                                                                                                 12.0, 4)
    assert net.name == "monocular"


# --- normals ----------------------------------------------------------------------------------------------------

def test_normal_error_angle_matches_sigma():
    sigma_deg = 15.0
    net = SimNormalNet(sigma_deg=sigma_deg, spatial_scale_px=40.0, seed=11)
    facade = np.zeros((H, W, 3), np.float32)
    facade[..., 2] = -1.0  # a wall facing the camera
    angles, yaw_errors = [], []
    for _ in range(300):
        out = net.normals(frame(normals=facade))
        assert np.allclose(np.linalg.norm(out, axis=2), 1.0, atol=1e-5)
        angles.append(angle_between(out, facade)[::10, ::10].ravel())
        yaw_errors.append(np.arctan2(out[::10, ::10, 0], -out[::10, ::10, 2]).ravel())
    # Each tangent component is N(0, sigma): the angle is Rayleigh(sigma), median sigma * sqrt(2 ln 2).
    assert math.degrees(np.median(np.concatenate(angles))) == pytest.approx(sigma_deg * math.sqrt(2 * math.log(2)),
                                                                            rel=0.08)
    assert math.degrees(np.std(np.concatenate(yaw_errors))) == pytest.approx(sigma_deg, rel=0.08)


def test_normal_error_is_the_same_for_any_true_normal_and_smooth():
    truth = random_unit_normals(0)
    net = SimNormalNet(sigma_deg=10.0, spatial_scale_px=40.0, seed=2)
    outs = [net.normals(frame(normals=truth)) for _ in range(200)]
    angles = np.concatenate([angle_between(o, truth)[::10, ::10].ravel() for o in outs])
    assert math.degrees(np.median(angles)) == pytest.approx(10.0 * math.sqrt(2 * math.log(2)), rel=0.08)
    # A constant normal field stays nearly constant: neighbouring pixels get nearly the same tilt.
    facade = np.zeros((H, W, 3), np.float32)
    facade[..., 0] = 1.0
    out = net.normals(frame(normals=facade))
    assert math.degrees(np.max(angle_between(out[:, 1:], out[:, :-1]))) < 1.0


def test_pixels_without_a_normal_pass_through():
    truth = random_unit_normals(1)
    truth[:5] = np.nan
    truth[5:10] = 0.0
    out = SimNormalNet(seed=0).normals(frame(normals=truth))
    assert np.all(np.isnan(out[:5])) and np.all(out[5:10] == 0.0)
    assert np.allclose(np.linalg.norm(out[10:], axis=2), 1.0, atol=1e-5)


def test_normals_are_reproducible_per_seed_and_fresh_per_frame():
    truth = random_unit_normals(2)
    a, b, c = SimNormalNet(seed=5), SimNormalNet(seed=5), SimNormalNet(seed=6)
    a1, a2 = a.normals(frame(normals=truth)), a.normals(frame(normals=truth))
    assert np.array_equal(a1, b.normals(frame(normals=truth))) and np.array_equal(a2, b.normals(frame(normals=truth)))
    assert not np.array_equal(a1, a2)
    assert not np.array_equal(a1, c.normals(frame(normals=truth)))


def test_normals_without_true_normals_are_refused_and_config_is_read():
    with pytest.raises(ValueError, match="normals"):
        SimNormalNet().normals(frame(depth=constant_depth(2.0)))
    net = SimNormalNet.from_config(SimDepthErrorConfig(normal_sigma_deg=7.0, spatial_scale_px=50.0), seed=9)
    assert (net.sigma_deg, net.spatial_scale_px, net.seed, net.name) == (7.0, 50.0, 9, "sim")
