"""The whole perception step on synthetic frames and on the simulator's rendered street: found or why not,
measured against the scene's own geometry, and bad input refused clearly."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from agent.config import PerceptionConfig
from agent.perception.depth import FrameDepth
from agent.perception.models import ModelError, ensure_models
from agent.perception.pipeline import Perception, PoiSpec, Sighting, annotate
from agent.kernel.interfaces import Frame, Intrinsics
from agent.app.eval.scenes import frontal_quad, sign_panel, street_frame, textured_background
from tests.agent.test_facade import plane_depth

INTR = Intrinsics.from_fov(640, 480, math.radians(70))
STAGES = {"detect", "recognize", "match", "depth", "measure"}


@pytest.fixture(scope="session")
def model_paths():
    return ensure_models()


@pytest.fixture(scope="module")
def perception(model_paths):
    return Perception(PerceptionConfig(), 0.5, depth=FrameDepth("sim"), models=model_paths)


SIGNS = [("PARIS BAGUETTE", frontal_quad(430, 100, 44, 6.5)), ("PARIS CROISSANT", frontal_quad(250, 220, 44, 7.0)),
         ("CAFE", frontal_quad(540, 330, 44, 2.4)), ("GS25", frontal_quad(110, 360, 44, 2.3))]


@pytest.fixture(scope="module")
def street():
    image, drawn = street_frame(SIGNS, seed=11)
    depth, normal = plane_depth((10.0, 0.0), 165.0)
    return Frame(image, INTR, 1.0, depth), drawn, normal


def test_poi_found_and_measured(perception, street):
    frame, drawn, normal = street
    panel, _ = sign_panel("PARIS BAGUETTE")
    s = perception.observe(frame, PoiSpec("Paris Baguette", "Paris Baguette", [panel]))
    assert s.found and s.reason.startswith("matched 'PARIS BAGUETTE'")
    assert s.match.score >= 0.5 and s.match.breakdown["text"] == 1.0
    o = s.observation
    u = drawn[0].text_quad[:, 0].mean()
    assert o.bearing == pytest.approx(math.atan2(-(u - INTR.cx) / INTR.fx, 1), abs=math.radians(0.3))
    x0, y0, x1, y1 = s.match.box.bounds()
    assert o.z_depth == pytest.approx(float(np.median(frame.depth_m[y0:y1, x0:x1])), rel=0.01)
    assert math.degrees(math.acos(abs(float(np.dot(o.normal, normal))))) < 0.5
    # the panel is its own template: sign height / image height
    assert o.height_ratio == pytest.approx(np.linalg.norm(drawn[0].quad[3] - drawn[0].quad[0]) / 480, rel=0.06)
    assert 0.4 < s.confidence <= 1.0
    assert set(s.timings_ms) == STAGES and all(t >= 0 for t in s.timings_ms.values())
    assert {b.text for b in s.boxes} >= {"PARIS BAGUETTE", "PARIS CROISSANT", "CAFE", "GS25"}


def test_distractors_do_not_pass_for_the_poi(perception, street):
    frame, _, _ = street
    s = perception.observe(frame, PoiSpec("Cafe Pascucci", "Cafe Pascucci"))
    assert not s.found and s.observation is None and s.match is None
    assert s.reason.startswith("best candidate 'CAFE' scored") and s.reason.endswith("< 0.50")
    assert s.candidates[0].text == "CAFE"
    assert set(s.timings_ms) == {"detect", "recognize", "match"}  # no depth is computed for nothing


def test_an_unaccepted_candidate_is_measured_as_if_it_were_the_sign(perception, street):
    """Where to look from to read a candidate: the CAFE box measured for Cafe Pascucci, like any sign."""
    frame, drawn, normal = street
    poi = PoiSpec("Cafe Pascucci", "Cafe Pascucci")
    cafe = perception.observe(frame, poi).candidates[0]
    o = perception.measure_candidate(frame, cafe, poi).observation
    x0, y0, x1, y1 = cafe.box.bounds()
    assert o.z_depth == pytest.approx(float(np.median(frame.depth_m[y0:y1, x0:x1])), rel=0.01)
    assert math.degrees(math.acos(abs(float(np.dot(o.normal, normal))))) < 0.5
    u = drawn[2].text_quad[:, 0].mean()
    assert o.bearing == pytest.approx(math.atan2(-(u - INTR.cx) / INTR.fx, 1), abs=math.radians(0.5))
    no_depth = replace(frame, depth_m=np.full((480, 640), np.inf, np.float32))
    assert perception.measure_candidate(no_depth, cafe, poi) is None


def test_a_frame_without_text(perception):
    s = perception.observe(Frame(textured_background(480, 640, seed=12), INTR, 0.0,
                                 np.full((480, 640), 5.0, np.float32)), PoiSpec("CU", "CU"))
    assert (s.found, s.reason, s.boxes, s.confidence) == (False, "no text in frame", [], 0.0)


def test_matched_but_no_depth_says_so(perception, street):
    frame, _, _ = street
    s = perception.observe(replace(frame, depth_m=np.full((480, 640), np.inf, np.float32)), PoiSpec("GS25", "GS25"))
    assert s.found and s.observation is None and s.confidence == 0.0
    assert "matched 'GS25'" in s.reason and "no depth on the sign" in s.reason


@pytest.mark.parametrize("color, why", [
    (None, "numpy image"),
    (np.zeros((0, 0, 3), np.uint8), "too small"),
    (np.zeros((480, 640), np.uint8), "H x W x 3 uint8"),
    (np.zeros((480, 640, 3), np.float32), "H x W x 3 uint8"),
    (np.zeros((240, 320, 3), np.uint8), "intrinsics are for 640x480 but the image is 320x240"),
])
def test_bad_frames_are_refused_clearly(perception, color, why):
    with pytest.raises(ValueError, match=why):
        perception.observe(Frame(color, INTR, 0.0), PoiSpec("CU", "CU"))


def test_not_a_frame_is_refused(perception):
    with pytest.raises(ValueError, match="needs a Frame, got ndarray"):
        perception.observe(np.zeros((480, 640, 3), np.uint8), PoiSpec("CU", "CU"))


def test_missing_or_corrupt_models_are_model_errors(tmp_path, model_paths):
    with pytest.raises(ModelError, match=r"text detection model .*nope\.onnx: file not found"):
        Perception(PerceptionConfig(), depth=FrameDepth(), models={**model_paths, "det": tmp_path / "nope.onnx"})
    bad = tmp_path / "rec.onnx"
    bad.write_bytes(b"\x08\x01garbage")
    with pytest.raises(ModelError, match=r"text recognition model .*rec\.onnx: not a usable ONNX model"):
        Perception(PerceptionConfig(), depth=FrameDepth(), models={**model_paths, "rec": bad})
    with pytest.raises(ModelError, match="embedding model"):
        Perception(PerceptionConfig(embedding_model=str(tmp_path / "emb.onnx")), depth=FrameDepth(),
                   models=model_paths)


def test_annotation_draws_on_a_copy(perception, street):
    frame, _, _ = street
    s = perception.observe(frame, PoiSpec("GS25", "GS25"))
    before = frame.color.copy()
    out = annotate(frame.color, s)
    assert out.shape == frame.color.shape and out.dtype == np.uint8
    assert np.array_equal(frame.color, before)
    assert np.count_nonzero(np.any(out != frame.color, axis=2)) > 2000
    x0, y0, x1, y1 = s.match.box.bounds()
    edge = out[y0:y1, x0:x1]
    assert np.any(np.all(edge == (40, 200, 40), axis=2))  # the match is outlined in green
    empty = Sighting("CU", False, "no text in frame", [], None, None, 0.0, {})
    assert annotate(frame.color, empty).shape == frame.color.shape


# --- the simulator's street ------------------------------------------------------------------------------------------

def _rendered_street(path: str):
    from mocks.renderer import Renderer
    from mocks.sign_templates import sign_templates
    from mocks.world import load_world

    world = load_world(path)
    return world, Renderer(world, INTR), sign_templates


@pytest.fixture(scope="module")
def sim():
    return _rendered_street("configs/worlds/kwanjeong_sim.yaml")


@pytest.fixture(scope="module")
def arcade():
    return _rendered_street("configs/worlds/arcade_sim.yaml")


def _view_of(renderer, sign, distance_share: float, angle_deg: float, off_deg: float = 0.0, **render_options):
    """The render from `distance_share` times the sign's optimal distance, `angle_deg` off its normal, the camera
    turned `off_deg` off the sign; and the camera's yaw."""
    from mocks.world import optimal_distance_m

    heading = sign.normal_yaw_rad + math.radians(angle_deg)
    distance = distance_share * optimal_distance_m(sign.height_m, INTR.fy, INTR.height)
    x, y = sign.x_m + distance * math.cos(heading), sign.y_m + distance * math.sin(heading)
    yaw = heading + math.pi + math.radians(off_deg)
    return renderer.render(x, y, 1.0, yaw, **render_options), yaw


def _camera_frame_normal(normal_world: np.ndarray, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * normal_world[0] + s * normal_world[1], -s * normal_world[0] + c * normal_world[1]])


@pytest.mark.parametrize("name, distance_share, angle_deg, off_deg", [
    ("Paris Baguette", 1.6, 0, -12), ("Lotteria", 1.0, -35, 10), ("CU", 1.6, 35, -15),
    ("Cafe Pascucci", 1.0, -35, 10), ("Hugh Gimbap", 0.7, 0, 10),
])
def test_rendered_street(perception, sim, name, distance_share, angle_deg, off_deg):
    """A POI seen from off its normal and off the image centre, against the renderer's geometry."""
    world, renderer, sign_templates = sim
    sign = world.sign(name)
    poi = PoiSpec(sign.name, sign.text, sign_templates(world, renderer, name), sign.height_m)
    render, yaw = _view_of(renderer, sign, distance_share, angle_deg, off_deg)
    view = render.sign(name)
    s = perception.observe(Frame(render.color, INTR, 0.0, render.depth_m, render.normals), poi)
    assert s.found, s.reason
    o = s.observation
    true_bearing = math.atan2(-(view.center_px[0] - INTR.cx) / INTR.fx, 1)
    assert abs(math.degrees(o.bearing - true_bearing)) < 0.75
    assert o.z_depth == pytest.approx(view.center_z_depth_m, rel=0.03)
    true_normal = _camera_frame_normal(sign.normal, yaw)
    assert math.degrees(math.acos(min(1.0, abs(float(np.dot(o.normal, true_normal)))))) < 1.5
    q = view.quad
    true_ratio = (np.linalg.norm(q[3] - q[0]) + np.linalg.norm(q[2] - q[1])) / 2 / INTR.height
    assert o.height_ratio == pytest.approx(true_ratio, rel=0.08)


@pytest.mark.parametrize("street, name, distance_share, angle_deg", [
    ("sim", "Paris Baguette", 2.5, 60), ("arcade", "Coffee Bean", 1.5, -68), ("arcade", "Tous les Jours", 1.5, -60),
])
def test_rendered_sign_far_off_its_normal_is_read(perception, request, street, name, distance_share, angle_deg):
    """Lettering seen 60-70° off its normal is foreshortened to letters a third to a half as wide as tall; read at
    its own aspect only, none of these is found."""
    world, renderer, sign_templates = request.getfixturevalue(street)
    sign = world.sign(name)
    poi = PoiSpec(sign.name, sign.text, sign_templates(world, renderer, name), sign.height_m)
    render, _ = _view_of(renderer, sign, distance_share, angle_deg, noise=True, frame_index=3)
    s = perception.observe(Frame(render.color, INTR, 0.0, render.depth_m, render.normals), poi)
    assert s.found, s.reason
    x0, y0, x1, y1 = render.sign(name).box
    cx, cy = s.match.box.center
    assert x0 <= cx < x1 and y0 <= cy < y1  # the box read is on the sign's own pixels


def test_rendered_distractor_is_not_the_poi(perception, sim):
    """From in front of the corner cafe ('CAFE'), Cafe Pascucci is not found."""
    world, renderer, sign_templates = sim
    cafe = world.sign("corner cafe sign")
    heading = cafe.normal_yaw_rad
    render = renderer.render(cafe.x_m + 6 * math.cos(heading), cafe.y_m + 6 * math.sin(heading), 1.0,
                             heading + math.pi)
    assert render.sign("corner cafe sign") is not None and render.sign("Cafe Pascucci") is None
    poi = PoiSpec("Cafe Pascucci", "CAFE PASCUCCI", sign_templates(world, renderer, "Cafe Pascucci"))
    s = perception.observe(Frame(render.color, INTR, 0.0, render.depth_m), poi)
    assert not s.found
    assert any(b.text == "CAFE" for b in s.boxes)
