"""Measuring a matched sign: bearing, robust depths, text height from ink at both ends, the whole observation."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from agent.perception.measure import (MeasureError, bearing_rad, center_depth, measure_poi,
                                      perspective_centre_column, poi_depth, sign_to_text_ratio, text_edge_heights)
from agent.kernel.interfaces import Intrinsics
from agent.app.eval.scenes import frontal_quad, oblique_quad, sign_panel, street_frame
from tests.agent.test_facade import plane_depth

INTR = Intrinsics.from_fov(640, 480, math.radians(70))


def test_bearing_is_ccw_positive_right_of_centre_negative():
    assert bearing_rad(INTR.cx, INTR) == 0.0
    assert bearing_rad(INTR.cx + INTR.fx, INTR) == pytest.approx(-math.pi / 4)
    assert bearing_rad(INTR.cx - INTR.fx * math.tan(0.3), INTR) == pytest.approx(0.3)


def test_sign_centre_column_from_a_projected_rectangle():
    """A 3 m x 0.6 m sign on a facade turned 40 degrees, 6 m ahead: the image of its 3-D centre is where the
    trapezoid's diagonals cross: toward the far end from the middle of its image (the far half looks shorter)."""
    centre, along = np.array([6.0, 0.5]), np.array([math.sin(math.radians(40)), -math.cos(math.radians(40))])
    ends = [centre - 1.5 * along, centre + 1.5 * along]  # top view (x forward, y left): left end first

    def column(p):
        return INTR.cx - INTR.fx * p[1] / p[0]

    def height(p):
        return INTR.fy * 0.6 / p[0]

    xl, xr = column(ends[0]), column(ends[1])
    quad = np.array([[xl, 0], [xr, 0], [xr, 1], [xl, 1]], np.float32)
    u = perspective_centre_column(quad, height(ends[0]), height(ends[1]))
    assert u == pytest.approx(column(centre), abs=1e-3)
    assert u > (xl + xr) / 2 + 10  # the left end is nearer


QUAD = np.array([[100, 100], [200, 100], [200, 140], [100, 140]], np.float32)


def test_poi_depth_is_the_median_of_valid_pixels_in_the_box():
    rng = np.random.default_rng(0)
    depth = np.full((480, 640), 99.0, np.float32)  # outside the box: must not count
    inside = rng.uniform(4.0, 6.0, (41, 101)).astype(np.float32)
    depth[100:141, 100:201] = inside
    holes = rng.random(inside.shape) < 0.4
    depth[100:141, 100:201][holes] = np.nan
    depth[100:141, 100:110] = np.inf
    depth[100:141, 110:115] = 0.0
    kept = depth[100:141, 100:201]
    expected = np.median(kept[np.isfinite(kept) & (kept > 0)])
    z, share, spread = poi_depth(depth, QUAD)
    assert z == pytest.approx(expected, rel=1e-6)
    assert share == pytest.approx(np.mean(np.isfinite(kept) & (kept > 0)), abs=0.01)
    assert 0.1 < spread < 0.3  # uniform 4..6 around 5: MAD-based sigma ~ 0.29 m / 5 m


def test_no_depth_on_the_sign_is_refused_with_counts():
    depth = np.full((480, 640), 7.0, np.float32)
    depth[90:150, 90:210] = np.inf
    depth[120, 150] = 7.0
    with pytest.raises(MeasureError, match=r"no depth on the sign: 1 of \d+ pixels"):
        poi_depth(depth, QUAD)


def test_centre_depth_is_robust_and_none_without_returns():
    depth = np.full((480, 640), 12.0, np.float32)
    depth[240, 320] = 1.0  # one bad pixel at the centre
    assert center_depth(depth) == 12.0
    assert center_depth(np.full((480, 640), np.inf, np.float32)) is None


# --- text height ---------------------------------------------------------------------------------------------------

def _extended(text_quad: np.ndarray, along: float, across_px: float) -> np.ndarray:
    """The ink quad lengthened by `along` of its length at both ends (on its own top and bottom lines) and grown by
    `across_px` above and below: a detector box around the same text."""
    tl, tr, br, bl = text_quad.astype(float)
    tl2, tr2 = tl + (tl - tr) * along, tr + (tr - tl) * along
    bl2, br2 = bl + (bl - br) * along, br + (br - bl) * along
    up = np.array([0.0, -across_px])
    return np.array([tl2 + up, tr2 + up, br2 - up, bl2 - up], np.float32)


@pytest.mark.parametrize("colors", [((255, 255, 255), (20, 20, 20)), ((30, 30, 30), (240, 240, 240))])
def test_ink_height_at_both_ends_of_a_sign_seen_at_an_angle(colors):
    frame, (sign,) = street_frame([("LOTTERIA", oblique_quad(320, 240, 150, 90, 460))], seed=1, colors=[colors])
    q = sign.text_quad
    h_left, h_right = np.linalg.norm(q[3] - q[0]), np.linalg.norm(q[2] - q[1])
    m = 0.05
    left, right = text_edge_heights(frame, _extended(q, m, 8.0))
    # on a plane, image height is linear along the line, so the box's ends extrapolate the ink's ends
    assert left == pytest.approx(h_left + (h_left - h_right) * m, rel=0.05)
    assert right == pytest.approx(h_right - (h_left - h_right) * m, rel=0.05)


@pytest.mark.parametrize("ink_px", [6, 9, 14])
def test_small_text_height_is_the_ink_not_the_box(ink_px):
    frame, (sign,) = street_frame([("GS25", frontal_quad(320, 240, ink_px / 0.62, 2.6))], seed=2)
    q = sign.text_quad
    truth = np.linalg.norm(q[3] - q[0])
    box = _extended(q, 0.08, 5.0)  # a detector's margin is several pixels at any size
    left, right = text_edge_heights(frame, box)
    assert (left + right) / 2 == pytest.approx(truth, rel=0.2, abs=1.0)
    assert np.linalg.norm(box[3] - box[0]) > 1.4 * truth


@pytest.mark.parametrize("text", ["HUGH GIMBAP", "Cinema", "happy yoga", "Morning Bakery"])
@pytest.mark.parametrize("border, margin", [(False, 0), (True, 2), (True, 3), (False, 4)])
def test_sign_height_over_text_height_in_a_template(border, margin, text):
    """With or without a border in the text colour, cropped exactly or with some facade around it, the ratio times
    the text's measured height is the sign's height; also for mixed- and lower-case texts, whose strips differ in
    height (a capital, an i's dot, a descender, the gap between words)."""
    panel, ink_box = sign_panel(text, text_height_px=24, color=(30, 140, 240), ink=(20, 20, 20))
    if border:
        cv2.rectangle(panel, (1, 1), (panel.shape[1] - 2, panel.shape[0] - 2), (20, 20, 20), 2)
    template = cv2.copyMakeBorder(panel, margin, margin, margin, margin, cv2.BORDER_CONSTANT, value=(90, 95, 100))
    box = _extended((ink_box + margin).astype(np.float32), 0.03, 5.0)
    ratio = sign_to_text_ratio(template, box)
    left, right = text_edge_heights(template, box)
    assert ratio * (left + right) / 2 == pytest.approx(panel.shape[0], rel=0.04)


def test_no_ink_no_text_height():
    flat = np.full((100, 200, 3), 90, np.uint8)
    assert text_edge_heights(flat, QUAD - 50) is None
    assert sign_to_text_ratio(flat, QUAD - 50) is None


# --- the whole observation -------------------------------------------------------------------------------------------

def _scene(normal_deg=155.0):
    """A sign drawn on a facade plane: colour, depth, and the truth."""
    frame, (sign,) = street_frame([("LOTTE TOUR", frontal_quad(400, 200, 70, 5.5))], seed=3)
    depth, n_true = plane_depth((9.0, -1.5), normal_deg)
    return frame, depth, sign, n_true


def test_measurement_of_a_sign_on_a_facade():
    frame, depth, sign, n_true = _scene()
    box = _extended(sign.text_quad, 0.05, 6.0)
    m = measure_poi(frame, depth, INTR, box, sign_to_text=2.0)
    o = m.observation
    u = sign.text_quad[:, 0].mean()  # drawn front-on: the centre is the middle
    assert o.bearing == pytest.approx(math.atan2(-(u - INTR.cx) / INTR.fx, 1), abs=math.radians(0.1))
    mask = np.zeros((480, 640), np.uint8)
    cv2.fillPoly(mask, [np.round(box).astype(np.int32)], 1)
    assert o.z_depth == pytest.approx(float(np.median(depth[mask.astype(bool)])), rel=1e-5)
    assert math.degrees(math.acos(abs(np.dot(o.normal, n_true)))) < 0.1
    assert np.dot(o.normal, o.poi_xy) < 0
    ink = np.linalg.norm(sign.text_quad[3] - sign.text_quad[0])
    assert o.height_ratio == pytest.approx(2.0 * ink / 480, rel=0.06)
    assert o.center_z_depth == pytest.approx(float(depth[240, 320]), rel=1e-3)
    assert 0.8 < m.confidence <= 1.0
    assert m.details["normal_method"] == "fit" and m.details["text_height_source"] == "ink"


def test_a_sign_without_depth_takes_it_from_the_facade_beside_it():
    # a plain board gives stereo nothing to match; the wall around it does, and the sign sits on that wall
    frame, depth, sign, n_true = _scene()
    box = _extended(sign.text_quad, 0.05, 6.0)
    x0, y0 = np.floor(box.min(axis=0)).astype(int)
    x1, y1 = np.ceil(box.max(axis=0)).astype(int)
    holed = depth.copy()
    holed[y0 - 5:y1 + 6, x0 - 5:x1 + 6] = np.inf
    m = measure_poi(frame, holed, INTR, box, sign_to_text=2.0)
    u = m.details["centre_column_px"]
    assert m.details["depth_source"] == "facade" and m.details["depth_valid_share"] == 0.0
    assert m.observation.z_depth == pytest.approx(float(depth[240, int(round(u))]), rel=0.01)
    assert math.degrees(math.acos(abs(np.dot(m.observation.normal, n_true)))) < 0.5
    assert 0.0 < m.confidence <= 1.0
    assert measure_poi(frame, depth, INTR, box).details["depth_source"] == "sign"


def test_measurement_with_an_estimators_normals():
    frame, depth, sign, _ = _scene()
    normals = np.zeros((480, 640, 3), np.float32)
    normals[..., 2] = -1.0  # says: facing the camera head-on
    m = measure_poi(frame, depth, INTR, _extended(sign.text_quad, 0.05, 6.0), normals)
    assert m.observation.normal == pytest.approx((-1.0, 0.0))
    assert m.details["normal_method"] == "estimator"


def test_a_sign_without_depth_or_facade_is_refused_and_one_on_no_plane_doubted():
    frame, depth, sign, _ = _scene()
    box = _extended(sign.text_quad, 0.05, 6.0)
    with pytest.raises(MeasureError, match="no depth on the sign: 0 of .* and none beside it: only 0 facade depth"):
        measure_poi(frame, np.full_like(depth, np.nan), INTR, box)
    # per-pixel random depth: its column medians make a noisy wall; measured, but doubtful (the agent looks again)
    scattered = np.random.default_rng(4).uniform(2, 30, depth.shape).astype(np.float32)
    assert measure_poi(frame, scattered, INTR, box).normal_confidence < 0.5  # the agent's doubtful_normal_confidence
