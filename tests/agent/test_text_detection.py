"""DB text detection: boxes land on the drawn signs, quads follow perspective, scales merge, geometry helpers."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from agent.perception.models import ensure_models, onnx_session
from agent.perception.text_detection import (UNCLIP_RATIO, TextBox, TextDetector, kernel_to_quad, line_runs,
                                             merge_boxes, quad_iou)
from agent.app.eval.scenes import frontal_quad, oblique_quad, street_frame, textured_background


@pytest.fixture(scope="session")
def det_session():
    return onnx_session(ensure_models()["det"], "text detection model")


@pytest.fixture(scope="module")
def detector(det_session):
    return TextDetector(det_session)


def _covering(boxes: list[TextBox], text_quad: np.ndarray) -> list[TextBox]:
    """Boxes that contain at least 85 % of the text's ink box."""
    area = cv2.contourArea(text_quad)
    out = []
    for b in boxes:
        inter, _ = cv2.intersectConvexConvex(b.quad, text_quad.astype(np.float32))
        if inter >= 0.85 * area:
            out.append(b)
    return out


SIGNS = [("PARIS BAGUETTE", frontal_quad(320, 90, 40, 6.5)), ("GS25", frontal_quad(520, 260, 44, 2.5)),
         ("Cafe Pascucci", oblique_quad(260, 380, 56, 34, 240)), ("CU", frontal_quad(90, 250, 42, 1.6))]


def test_every_sign_gets_one_box_around_its_text(detector):
    frame, drawn = street_frame(SIGNS, seed=3)
    boxes = detector.detect(frame, (1.0,))
    for sign in drawn:
        covering = _covering(boxes, sign.text_quad)
        assert len(covering) == 1, sign.text
        b = covering[0]
        ink_h = np.linalg.norm(sign.text_quad[3] - sign.text_quad[0])
        assert ink_h <= b.height_px <= 2.0 * ink_h + 8, sign.text  # grown to the text, not to the whole sign
        assert 0.5 <= b.score <= 1.0
        assert np.allclose(b.center, sign.text_quad.mean(axis=0), atol=0.03 * b.width_px)
    assert len(boxes) == len(drawn)


def test_no_text_no_boxes(detector):
    assert detector.detect(textured_background(480, 640, seed=5), (1.0, 2.0)) == []


def test_quad_of_slanted_text_follows_its_slant(detector):
    # a sign rotated by 8 degrees: the quad's first edge runs along the text, corners in tl tr br bl order
    angle = np.radians(8.0)
    c, half = np.array([320.0, 240.0]), np.array([[-200, -40], [200, -40], [200, 40], [-200, 40]], float)
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    frame, drawn = street_frame([("LOTTERIA", (half @ rot.T + c).astype(np.float32))], seed=4)
    (box,) = detector.detect(frame, (1.0,))
    q = box.quad
    edge = q[1] - q[0]
    assert np.degrees(np.arctan2(edge[1], edge[0])) == pytest.approx(8.0, abs=1.5)
    assert q[0, 0] < q[1, 0] and q[0, 1] < q[3, 1]


def _tiny_text_frame():
    """~4-5 px tall text: at 1x the detector misses some of it."""
    th = 6
    small = [("PARIS BAGUETTE", frontal_quad(320, 150, th * 1.9, 6.5)), ("GS25", frontal_quad(500, 300, th * 1.9, 2.5)),
             ("Cafe Pascucci", oblique_quad(300, 400, th * 2.2, th * 1.4, th * 9)),
             ("CU", oblique_quad(100, 300, th * 2, th * 2.5, th * 2.4)), ("LOTTERIA", frontal_quad(150, 100, th * 1.9, 5))]
    return street_frame(small, seed=2)


def test_larger_scale_finds_small_text_and_merges_duplicates(det_session):
    # re-detecting at 2x where the 1x pass responded at all finds more; the full 2x pass finds the most.
    # Boxes found at both scales appear once.
    frame, drawn = _tiny_text_frame()

    def found(boxes):
        return sum(bool(_covering(boxes, s.text_quad)) for s in drawn)

    single = TextDetector(det_session).detect(frame, (1.0,))
    refined = TextDetector(det_session).detect(frame, (1.0, 2.0))
    full = TextDetector(det_session, multiscale="full").detect(frame, (1.0, 2.0))
    assert found(single) < found(refined) <= found(full)
    per_call = TextDetector(det_session).detect(frame, (1.0, 2.0), multiscale="full")  # the agent's thorough look
    assert [b.quad.tolist() for b in per_call] == [b.quad.tolist() for b in full]
    with pytest.raises(ValueError, match="expected 'refine' or 'full'"):
        TextDetector(det_session).detect(frame, (1.0, 2.0), multiscale="everything")
    assert found(full) == len(drawn)
    for boxes in (refined, full):
        for i, b in enumerate(boxes):
            assert all(quad_iou(b.quad, c.quad) <= 0.5 for c in boxes[i + 1:])
    assert any(b.scale == 2.0 for b in refined)


def test_refinement_looks_only_where_the_first_pass_saw_text(det_session):
    det = TextDetector(det_session)
    frame, drawn = _tiny_text_frame()
    boxes, prob = det._detect_region(frame, (0, 0, 640, 480), 1.0)
    regions = det._unresolved_regions(prob, boxes, 2.0)
    assert 0 < sum((x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in regions) < 0.05 * 640 * 480
    paris = drawn[0].text_quad.mean(axis=0)
    assert any(x0 <= paris[0] <= x1 and y0 <= paris[1] <= y1 for x0, y0, x1, y1 in regions)
    assert not _covering(boxes, drawn[0].text_quad)  # it was not found at 1x


def test_unknown_multiscale_mode_is_refused(det_session):
    with pytest.raises(ValueError, match="multiscale"):
        TextDetector(det_session, multiscale="sometimes")


# --- geometry helpers, checked against hand computation ----------------------------------------------------------

def _rect(x0, y0, x1, y1) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], np.float32)


def test_quad_iou_against_hand_computation():
    assert quad_iou(_rect(0, 0, 10, 10), _rect(0, 0, 10, 10)) == pytest.approx(1.0)
    assert quad_iou(_rect(0, 0, 10, 10), _rect(20, 0, 30, 10)) == 0.0
    # overlap 5 x 10 = 50, union 100 + 100 - 50 = 150
    assert quad_iou(_rect(0, 0, 10, 10), _rect(5, 0, 15, 10)) == pytest.approx(50 / 150)


def test_merge_keeps_the_best_of_overlapping_boxes():
    a = TextBox(_rect(0, 0, 100, 20), 0.9, 1.0)
    b = TextBox(_rect(2, 1, 101, 21), 0.95, 2.0)   # same text at another scale
    c = TextBox(_rect(0, 100, 50, 120), 0.6, 1.0)  # elsewhere
    kept = merge_boxes([a, b, c])
    assert kept == [b, c]


def test_kernel_grows_by_the_unclip_distance():
    # a 200 x 20 kernel turned by 10 degrees: the quad is the same rectangle grown by d on every side
    rect = ((100.0, 50.0), (200.0, 20.0), 10.0)
    quad = kernel_to_quad(rect)
    d = 200 * 20 * UNCLIP_RATIO / (2 * (200 + 20))
    assert np.linalg.norm(quad[1] - quad[0]) == pytest.approx(200 + 2 * d, abs=1e-3)
    assert np.linalg.norm(quad[3] - quad[0]) == pytest.approx(20 + 2 * d, abs=1e-3)
    assert quad.mean(axis=0) == pytest.approx([100.0, 50.0], abs=1e-3)
    edge = quad[1] - quad[0]
    assert np.degrees(np.arctan2(edge[1], edge[0])) == pytest.approx(10.0, abs=1e-3)
    # OpenCV may report the same rectangle as 90 x 200 turned by -80 degrees: same quad
    assert np.allclose(kernel_to_quad(((100.0, 50.0), (20.0, 200.0), -80.0)), quad, atol=1e-3)


def test_box_measures():
    b = TextBox(np.array([[0, 0], [100, 0], [100, 10], [0, 30]], np.float32), 0.8, 1.0)
    assert b.height_px == pytest.approx(20.0)
    assert b.width_px == pytest.approx((100 + np.hypot(100, 20)) / 2)
    assert b.center == pytest.approx((50.0, 10.0))
    assert b.bounds() == (0, 0, 101, 31)


def test_words_on_one_line_are_joined_into_runs():
    a = TextBox(_rect(100, 100, 180, 120), 0.9, 1.0, "CAFEPA", 0.9)
    b = TextBox(_rect(190, 101, 260, 121), 0.8, 1.0, "SCUCCI", 0.7)
    c = TextBox(_rect(270, 99, 300, 119), 0.9, 1.0, "OK", 0.9)
    far = TextBox(_rect(400, 100, 450, 120), 0.9, 1.0, "FAR", 0.9)       # a gap of 5 text heights
    other_line = TextBox(_rect(100, 160, 180, 180), 0.9, 1.0, "LOW", 0.9)
    tall = TextBox(_rect(310, 80, 360, 140), 0.9, 1.0, "BIG", 0.9)        # three times as tall
    runs = {r.text: r for r in line_runs([far, c, b, a, other_line, tall])}
    assert set(runs) == {"CAFEPA SCUCCI", "CAFEPA SCUCCI OK", "SCUCCI OK"}
    ab = runs["CAFEPA SCUCCI"]
    assert np.array_equal(ab.quad, np.array([a.quad[0], b.quad[1], b.quad[2], a.quad[3]]))
    assert ab.score == 0.8 and ab.text_score == pytest.approx((6 * 0.9 + 6 * 0.7) / 12)
    assert len(line_runs([a, b, c], max_words=2)) == 2
