"""Stereo matching: depth from a rectified pair against geometry computed independently of the matcher."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from agent.kernel.interfaces import Intrinsics
from mocks.stereo import StereoMatcher
from agent.app.eval.measure_stereo import band_stats, rendered_frames, sky_hole_share

INTR = Intrinsics.from_fov(640, 480, math.radians(70))  # the simulated OAK-D colour camera
BASELINE_M = 0.075
TEXEL_M = 0.01
SUPERSAMPLE = 2


def texture(seed: int, size_px: int = 2048, blur_texels: float = 3.0) -> np.ndarray:
    """Random grey texture, 1 cm texels, features a few centimetres across."""
    t = cv2.GaussianBlur(np.random.default_rng(seed).uniform(0, 255, (size_px, size_px)).astype(np.float32),
                         (0, 0), blur_texels)
    return np.clip((t - t.mean()) / t.std() * 50 + 128, 0, 255).astype(np.float32)


def view_of_plane(camera_x_m: float, normal: tuple[float, float, float], point: tuple[float, float, float],
                  tex: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Image (uint8 BGR) and z-depth of a textured plane seen by a camera at (camera_x_m, 0, 0), optical frame,
    ray-cast with 2x2 supersampling. Pixel (u, v) looks along ((u - cx) / fx, (v - cy) / fy, 1)."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    p0 = np.asarray(point, float)
    axis_a = np.cross(n, [0.0, 1.0, 0.0])
    axis_a /= np.linalg.norm(axis_a)
    axis_b = np.cross(n, axis_a)
    us = (np.arange(INTR.width * SUPERSAMPLE) + 0.5) / SUPERSAMPLE - 0.5
    vs = (np.arange(INTR.height * SUPERSAMPLE) + 0.5) / SUPERSAMPLE - 0.5
    u, v = np.meshgrid(us, vs)
    rays = np.stack([(u - INTR.cx) / INTR.fx, (v - INTR.cy) / INTR.fy, np.ones_like(u)], axis=-1)
    centre = np.array([camera_x_m, 0.0, 0.0])
    hits = centre + (((p0 - centre) @ n) / (rays @ n))[..., None] * rays
    tex_x = ((hits - p0) @ axis_a / TEXEL_M + tex.shape[1] / 2).astype(np.float32)
    tex_y = ((hits - p0) @ axis_b / TEXEL_M + tex.shape[0] / 2).astype(np.float32)
    fine = cv2.remap(tex, tex_x, tex_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    grey = cv2.resize(fine, (INTR.width, INTR.height), interpolation=cv2.INTER_AREA)
    z = cv2.resize(hits[..., 2].astype(np.float32), (INTR.width, INTR.height), interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(np.clip(grey, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR), z


def pair(normal, point, tex):
    left, z = view_of_plane(0.0, normal, point, tex)
    right, _ = view_of_plane(BASELINE_M, normal, point, tex)
    return left, right, z


def median_relative_error(depth: np.ndarray, truth: np.ndarray) -> float:
    valid = np.isfinite(depth)
    return float(np.median(np.abs(depth[valid] - truth[valid]) / truth[valid]))


@pytest.fixture(scope="module")
def tex() -> np.ndarray:
    return texture(1)


@pytest.mark.parametrize(("depth_m", "bound"), [(2.0, 0.005), (5.0, 0.01), (10.0, 0.025)])
def test_fronto_parallel_plane_depth_is_accurate(tex, depth_m, bound):
    left, right, truth = pair((0, 0, -1), (0, 0, depth_m), tex)
    depth = StereoMatcher(INTR, BASELINE_M).depth(left, right)
    assert depth.dtype == np.float32 and depth.shape == truth.shape
    assert np.mean(np.isfinite(depth)) > 0.9
    assert median_relative_error(depth, truth) < bound


def test_slanted_wall_depth_is_accurate_and_refinement_beats_plain_sgbm(tex):
    # A wall turned about 30 degrees, 4.3 to 9.7 m away across the image.
    left, right, truth = pair((0.55, 0, -1), (0, 0, 6.0), tex)
    refined = StereoMatcher(INTR, BASELINE_M).depth(left, right)
    plain = StereoMatcher(INTR, BASELINE_M, refine_iterations=0).depth(left, right)
    assert truth.min() < 4.5 and truth.max() > 9.5
    assert median_relative_error(refined, truth) < 0.01
    assert median_relative_error(refined, truth) < 0.5 * median_relative_error(plain, truth)


def test_textureless_regions_are_holes_with_infinite_depth(tex):
    left, right, _ = pair((0, 0, -1), (0, 0, 4.0), tex)
    left[:, 320:] = 128
    right[:, 320:] = 128
    depth = StereoMatcher(INTR, BASELINE_M).depth(left, right)
    blank = depth[:, 400:]
    assert np.mean(np.isinf(blank)) > 0.95
    assert not np.any(depth == 0) and not np.any(np.isnan(depth))
    # The leftmost columns have no partner in the right image within the search range.
    assert np.all(np.isinf(depth[:, :16]))


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="baseline_m"):
        StereoMatcher(INTR, 0.0)
    with pytest.raises(ValueError, match="num_disparities"):
        StereoMatcher(INTR, BASELINE_M, num_disparities=40)
    with pytest.raises(ValueError, match="block_size"):
        StereoMatcher(INTR, BASELINE_M, block_size=4)
    grey = np.zeros((480, 640), np.uint8)
    with pytest.raises(ValueError, match="left image"):
        StereoMatcher(INTR, BASELINE_M).depth(grey, grey)
    with pytest.raises(ValueError, match="right image"):
        StereoMatcher(INTR, BASELINE_M).depth(np.zeros((480, 640, 3), np.uint8), np.zeros((240, 320, 3), np.uint8))


def test_nearest_depth_follows_the_search_range():
    assert StereoMatcher(INTR, BASELINE_M, num_disparities=32).min_depth_m == pytest.approx(
        INTR.fx * BASELINE_M / 32)


# --- rendered street views --------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def street():
    frames, matcher = rendered_frames(16, seed=0)
    refined = [matcher.depth(f.left, f.right) for f in frames]
    plain_matcher = StereoMatcher(matcher.intrinsics, matcher.baseline_m, refine_iterations=0)
    plain = [plain_matcher.depth(f.left, f.right) for f in frames]
    return frames, refined, plain


def test_street_depth_error_per_band_is_small(street):
    frames, refined, _ = street
    stats = band_stats(refined, frames)
    # Measured on these frames: 1.0, 2.0, 4.0, 4.2 % (coverage 0.94, 0.84, 0.85, 0.82).
    for s, bound in zip(stats, (0.015, 0.03, 0.05, 0.05)):
        assert s.pixels > 50_000, s
        assert s.median_rel_error < bound, s
        assert s.coverage > 0.75, s


def test_street_sign_depth_is_refined_well_below_plain_sgbm(street):
    frames, refined, plain = street
    for s_ref, s_plain in zip(band_stats(refined, frames, signs_only=True)[1:],
                              band_stats(plain, frames, signs_only=True)[1:]):
        assert s_ref.pixels > 5_000, s_ref
        # Measured: 0.9 / 1.3 / 2.5 % refined against 2.3 / 2.8 / 5.3 % from SGBM alone at 4-6 / 6-8 / 8-10 m.
        assert s_ref.median_rel_error < 0.035, s_ref
        assert s_ref.median_rel_error < 0.7 * s_plain.median_rel_error, (s_ref, s_plain)


def test_street_holes_are_inf_and_the_sky_is_mostly_holes(street):
    frames, refined, _ = street
    for depth in refined:
        assert depth.dtype == np.float32
        assert not np.any(np.isnan(depth)) and not np.any(depth <= 0)
    assert sky_hole_share(refined, frames) > 0.7  # measured 0.81
