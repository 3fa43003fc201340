"""The geometric depth source: the vanishing-point fit on synthetic segments, the scale cues and their combination,
the two-view formula, and the whole source on rendered views of two worlds against the renderer's truth.

Oracles, independent of the code under test: synthetic segments are projections of 3-D facade lines of a known
direction; on renders the true facade normal is the world file's sign normal turned into the camera frame, and the
true depth is the renderer's z-depth of the sign centre.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from agent.app.eval.geometric_eval import ARCADE_CAMERA_HEIGHT_M, ARCADE_WORLD
from agent.config import DepthConfig, PerceptionConfig
from agent.kernel.interfaces import Frame, Intrinsics
from agent.kernel.validation import build
from agent.perception.geometric import (GeometricDepth, GeometryError, ScaleCue, combine_scales,
                                        fit_vanishing_point, two_view_depth)

INTR = Intrinsics.from_fov(640, 480, math.radians(70))


def _angle_deg(a, b) -> float:
    return math.degrees(math.acos(min(1.0, abs(float(np.dot(a, b))))))


# --- the vanishing point on synthetic segments ---------------------------------------------------------------------

def facade_segments(theta: float, depth_m: float = 8.0, camera_height_m: float = 1.0) -> np.ndarray:
    """Image segments of horizontal lines on a facade through (depth_m, 0) with top-view direction (cos θ, sin θ):
    five heights, three pieces along each, projected with a pinhole (x forward, y left, z up -> u, v)."""
    d = np.array([math.cos(theta), math.sin(theta)])
    out = []
    for height in (1.8, 2.4, 3.1, 4.0, 5.5):
        for s0, s1 in ((-3.0, -1.6), (-1.0, 0.8), (1.2, 2.9)):
            ends = []
            for s in (s0, s1):
                x, y = np.array([depth_m, 0.0]) + s * d
                ends += [INTR.cx - INTR.fx * y / x, INTR.cy - INTR.fy * (height - camera_height_m) / x]
            out.append(ends)
    return np.array(out)


def _normal_of(theta: float) -> np.ndarray:
    return np.array([math.sin(theta), -math.cos(theta)])


@pytest.mark.parametrize("facade_deg", [-60.0, -20.0, 35.0, 70.0])
def test_exact_lines_give_the_exact_normal(facade_deg):
    theta = math.radians(facade_deg)
    fit = fit_vanishing_point(facade_segments(theta), INTR)
    assert fit.theta == pytest.approx(theta, abs=1e-9)
    assert fit.column_px == pytest.approx(INTR.cx - INTR.fx * math.tan(theta), rel=1e-9)
    assert fit.inliers.all() and fit.agreement == 1.0
    n = fit.normal((1.0, 0.0))
    assert _angle_deg(n, _normal_of(theta)) < 1e-6 and n[0] < 0  # toward the camera


def test_a_fronto_parallel_facade_has_its_vanishing_point_at_infinity():
    """The paper's degenerate case: parallel image lines, no vanishing column, the normal is the optical axis."""
    fit = fit_vanishing_point(facade_segments(math.pi / 2), INTR)
    assert fit.column_px is None
    assert fit.normal((1.0, 0.0)) == pytest.approx((-1.0, 0.0), abs=1e-12)


@pytest.mark.parametrize("facade_deg", [-60.0, -20.0, 90.0, 35.0, 70.0])
def test_thirty_percent_outliers_and_noisy_ends_stay_within_a_degree(facade_deg):
    rng = np.random.default_rng(int(facade_deg) + 100)
    theta = math.radians(facade_deg)
    lines = facade_segments(theta) + rng.normal(0.0, 0.3, (15, 4))  # 0.3 px on every end
    centre = rng.uniform([40, 20], [600, 230], (7, 2))  # 7 of 22 (32 %): any slope within 60° of horizontal
    slope, half = rng.uniform(-1.0, 1.0, 7) * math.radians(60), rng.uniform(10, 80, 7)
    offset = np.stack([np.cos(slope), np.sin(slope)], axis=1) * half[:, None]
    outliers = np.hstack([centre - offset, centre + offset])
    fit = fit_vanishing_point(np.vstack([lines, outliers]), INTR)
    assert _angle_deg(fit.normal((1.0, 0.0)), _normal_of(theta)) < 1.0
    assert not fit.inliers[15:].any()


def test_too_few_lines_are_refused():
    with pytest.raises(GeometryError, match="straight line"):
        fit_vanishing_point(facade_segments(0.5)[:1], INTR)
    on_horizon = np.array([[100.0, INTR.cy, 200.0, INTR.cy + 1.0], [300.0, INTR.cy, 400.0, INTR.cy - 1.0]])
    with pytest.raises(GeometryError):
        fit_vanishing_point(on_horizon, INTR)  # lines at the camera's height say nothing about V


# --- scale ------------------------------------------------------------------------------------------------------

def test_a_ground_line_that_agrees_with_the_board_is_averaged_by_inverse_variance():
    board = ScaleCue("board", 10.0, 0.04, 0.6)
    ground = [ScaleCue("ground", 7.0, 0.01, 1.0), ScaleCue("ground", 10.3, 0.01, 1.0)]  # a kerb, then the foot
    fused = combine_scales(board, ground)
    wb, wg = 0.04 ** -2, 0.01 ** -2
    assert fused.cue == "board+ground"
    assert fused.z_m == pytest.approx(math.exp((wb * math.log(10.0) + wg * math.log(10.3)) / (wb + wg)))
    assert fused.sigma_log == pytest.approx((wb + wg) ** -0.5)
    assert fused.confidence == pytest.approx(1 / (1 + (fused.sigma_log / 0.05) ** 2))  # the kerb does not agree


def test_many_agreeing_lines_leave_the_nearest_with_a_low_confidence():
    """Brick courses under the sign: any of them could be the foot."""
    board = ScaleCue("board", 10.0, 0.05, 0.5)
    courses = [ScaleCue("ground", z, 0.005, 1.0) for z in (11.0, 10.5, 10.1, 9.5, 9.0)]
    fused = combine_scales(board, courses)
    alone = combine_scales(board, courses[2:3])
    assert fused.z_m == alone.z_m and fused.z_m == pytest.approx(10.1, rel=1e-3)
    assert fused.confidence == pytest.approx(alone.confidence / 5)


def test_a_board_and_ground_that_disagree_give_the_nearer_depth_disputed():
    """Either may be the wrong one: the nearer depth, for a measuring leg to settle, whichever cue gives it."""
    ground = [ScaleCue("ground", 7.0, 0.01, 1.0), ScaleCue("ground", 14.0, 0.01, 1.0)]
    cue = combine_scales(ScaleCue("board", 10.0, 0.04, 0.6), ground)
    assert cue.cue == "disputed" and cue.z_m == 7.0 and cue.sigma_log == 0.01  # the ground's lowest line
    far_ground = [ScaleCue("ground", 14.0, 0.01, 1.0), ScaleCue("ground", 20.0, 0.01, 1.0)]
    cue = combine_scales(ScaleCue("board", 10.0, 0.04, 0.6), far_ground)
    assert cue.cue == "disputed" and cue.z_m == 10.0 and cue.sigma_log == 0.04  # the board


def test_one_cue_alone():
    board = ScaleCue("board", 10.0, 0.04, 0.6)
    assert combine_scales(board, []) is board
    ground = [ScaleCue("ground", 7.0, 0.01, 0.9), ScaleCue("ground", 10.3, 0.01, 1.0)]
    alone = combine_scales(None, ground)
    assert (alone.cue, alone.z_m) == ("ground", 7.0)  # the lowest line
    assert alone.confidence == pytest.approx(0.9 / (1 + (0.01 / 0.05) ** 2) / 2)  # two lines compete
    with pytest.raises(GeometryError, match="no scale"):
        combine_scales(None, [])


def test_two_views_give_the_depth_and_its_error():
    fy, board_m, z1, drive = 457.0, 0.6, 10.0, 4.0
    h1, h2 = fy * board_m / z1, fy * board_m / (z1 - drive)
    exact = two_view_depth(drive, h1, h2)
    assert (exact.z_before_m, exact.z_after_m) == (pytest.approx(10.0, rel=1e-12), pytest.approx(6.0, rel=1e-12))
    rng = np.random.default_rng(7)
    n = 20000
    d, a, b = drive + rng.normal(0, 0.03, n), h1 + rng.normal(0, 0.4, n), h2 + rng.normal(0, 0.4, n)
    est = two_view_depth(drive, h1, h2, sigma_height_px=0.4, sigma_drive_m=0.03)
    assert np.std(d * b / (b - a)) == pytest.approx(est.sigma_before_m, rel=0.1)
    assert np.std(d * a / (b - a)) == pytest.approx(est.sigma_after_m, rel=0.1)
    with pytest.raises(ValueError, match="did not grow"):
        two_view_depth(drive, h2, h1)
    with pytest.raises(ValueError, match="forward drive"):
        two_view_depth(-1.0, h1, h2)


# --- config and assembly ----------------------------------------------------------------------------------------

def test_the_config_builds_the_geometric_source_with_the_cameras_height():
    from agent.app.assembly import make_depth_estimator
    from agent.app.robot_config import DEFAULT_ROBOT_CONFIG, load_robot_config

    assert build(DepthConfig, {"source": "geometric"}, "test").source == "geometric"
    cfg = load_robot_config(DEFAULT_ROBOT_CONFIG)
    cfg = replace(cfg, camera=replace(cfg.camera, mount=replace(cfg.camera.mount, z_m=0.42)))
    source = make_depth_estimator(cfg.with_overrides(depth_source="geometric"), simulated=False)
    assert isinstance(source, GeometricDepth) and source.camera_height_m == 0.42


# --- rendered views of two worlds --------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def worlds():
    from mocks.renderer import Renderer
    from mocks.world import load_world

    out = {}
    for world, camera_height in ((load_world("configs/worlds/kwanjeong_sim.yaml"), 1.0),
                                 (load_world(ARCADE_WORLD), ARCADE_CAMERA_HEIGHT_M)):
        out[world.name] = (world, Renderer(world, INTR), camera_height)
    return out


@pytest.fixture(scope="module")
def perception():
    from agent.perception.models import ensure_models
    from agent.perception.pipeline import Perception

    return Perception(PerceptionConfig(), 0.5, depth=GeometricDepth(1.0), models=ensure_models())


def _poi(world, renderer, name, board_height=True):
    from agent.perception.pipeline import PoiSpec
    from mocks.sign_templates import cached_sign_templates

    sign = world.sign(name)
    return PoiSpec(name, sign.text, cached_sign_templates(world, renderer, name),
                   sign.height_m if board_height else None)


def render_view(worlds, world_name, sign_name, distance_share, angle_deg, off_deg):
    """A camera `distance_share` of the sign's optimal distance away, `angle_deg` off its normal (positive: to the
    sign's left as it faces out), looking `off_deg` past it: the frame, the render, the true normal in the camera
    frame and the true z-depth of the sign centre."""
    from mocks.world import optimal_distance_m

    world, renderer, camera_height = worlds[world_name]
    sign = world.sign(sign_name)
    heading = sign.normal_yaw_rad + math.radians(angle_deg)
    distance = distance_share * optimal_distance_m(sign.height_m, INTR.fy, INTR.height)
    x, y = sign.x_m + distance * math.cos(heading), sign.y_m + distance * math.sin(heading)
    yaw = heading + math.pi + math.radians(off_deg)
    render = renderer.render(x, y, camera_height, yaw)
    normal_yaw = sign.normal_yaw_rad - yaw
    return (Frame(render.color, INTR, 0.0), render, np.array([math.cos(normal_yaw), math.sin(normal_yaw)]),
            render.sign(sign_name).center_z_depth_m)


# oblique left and right, fronto-parallel, near and far, in each world
VIEWS = [
    ("kwanjeong_sim", "Lotteria", 1.0, 40, 8), ("kwanjeong_sim", "Lotteria", 1.0, -40, -8),
    ("kwanjeong_sim", "Lotteria", 1.0, 0, 0), ("kwanjeong_sim", "Lotteria", 0.6, 15, 5),
    ("kwanjeong_sim", "Paris Baguette", 1.6, -15, -5), ("kwanjeong_sim", "CU", 1.0, -40, -8),
    ("arcade_sim", "Morning Bakery", 1.0, 40, 8), ("arcade_sim", "Morning Bakery", 1.0, 0, 0),
    ("arcade_sim", "City Books", 1.0, -40, -8), ("arcade_sim", "Tous les Jours", 1.0, 25, 5),
    ("arcade_sim", "Grand Hotel", 1.0, 0, 0), ("arcade_sim", "Grand Hotel", 1.6, -15, -5),
    ("arcade_sim", "Cinema", 1.0, 0, 0),  # letters on the wall, no board
]


@pytest.fixture(scope="module")
def measured(worlds, perception):
    """Each view's (normal error in degrees, relative z-depth error, sighting)."""
    out = []
    for world_name, sign_name, share, angle, off in VIEWS:
        world, renderer, camera_height = worlds[world_name]
        frame, _, normal, z_true = render_view(worlds, world_name, sign_name, share, angle, off)
        perception.depth = GeometricDepth(camera_height)
        s = perception.observe(frame, _poi(world, renderer, sign_name))
        assert s.observation is not None, (world_name, sign_name, share, angle, s.reason)
        o = s.observation
        out.append((_angle_deg(o.normal, normal), (o.z_depth - z_true) / z_true, s))
    return out


def test_rendered_normals_against_the_world_file(measured):
    """Measured: median 0.08°, largest 0.6° (Paris Baguette at 1.6 times its optimal distance). A normal always
    along the optical axis, or mirrored, would be 15° to 80° off on the oblique views."""
    errors = np.array([e for e, _, _ in measured])
    assert np.median(errors) < 0.5
    assert errors.max() < 2.5


def test_rendered_depths_against_the_renderer(measured):
    """Board height and ground line together. Measured: median 0.34 %, largest 7.1 % (Morning Bakery 40° off its
    normal: the text's ink height in a view depends on the letters each strip covers, and its template ratio is
    the same line through the strips as the view's, which puts the board 9 % tall from there; the next largest
    2.8 %, Lotteria near, 28 candidate lines under it: pavers); the board alone errs 2 to 4 % (median)."""
    errors = np.abs([z for _, z, _ in measured])
    assert np.median(errors) < 0.015
    assert errors.max() < 0.08
    for _, _, s in measured:
        assert s.details["depth_source"] == "geometric" and s.details["normal_method"] == "vanishing"
        assert s.details["scale_cue"] == "board+ground"
        assert 0.0 < s.confidence <= 1.0


@pytest.mark.parametrize("world_name, sign_name, share, angle, off", [
    ("arcade_sim", "Tous les Jours", 1.0, 0, 0), ("arcade_sim", "Grand Hotel", 1.6, -15, -5),
    ("kwanjeong_sim", "Paris Baguette", 0.6, 15, 5),
    # a plain plaster wall in shade under a low sun: its foot barely steps from the asphalt, and the top of the
    # plaster's dark bottom band (0.12 m up) is taken for it, 26 % too far
    pytest.param("arcade_sim", "Pharmacy", 1.0, 0, 0,
                 marks=pytest.mark.xfail(strict=True, reason="a shaded wall's foot is not found"))])
def test_the_ground_line_alone(worlds, perception, world_name, sign_name, share, angle, off):
    """Where the wall's foot is the lowest line under the sign (no kerb or joint parallel to it in between), the
    camera height alone gives the depth. Measured: 0.6, 0.8 and 0.0 %."""
    world, renderer, camera_height = worlds[world_name]
    frame, _, _, z_true = render_view(worlds, world_name, sign_name, share, angle, off)
    perception.depth = GeometricDepth(camera_height)
    s = perception.observe(frame, _poi(world, renderer, sign_name, board_height=False))
    assert s.details["scale_cue"] == "ground"
    assert s.observation.z_depth == pytest.approx(z_true, rel=0.02)
    assert perception.candidate_range_m(frame, s.match) == pytest.approx(z_true, rel=0.02)


def test_a_candidate_is_measured_without_the_pois_board_height(worlds, perception):
    """A box the matcher did not accept may be another sign's, and the POI's board height on it a wrong scale: the
    candidate's viewpoint is planned from the ground's (here its wall's foot, see test_the_ground_line_alone)."""
    world, renderer, camera_height = worlds["arcade_sim"]
    frame, _, _, z_true = render_view(worlds, "arcade_sim", "Tous les Jours", 1.0, 0, 0)
    perception.depth = GeometricDepth(camera_height)
    poi = replace(_poi(world, renderer, "Tous les Jours"), sign_height_m=2.0 * world.sign("Tous les Jours").height_m)
    match = perception.observe(frame, poi).match
    measured = perception.measure_candidate(frame, match, poi)
    assert measured.scale_cue == "ground" and measured.details["z_board_m"] is None
    assert measured.observation.z_depth == pytest.approx(z_true, rel=0.02)


def test_a_wrong_board_height_is_disputed_by_the_ground(worlds, perception):
    """A board height saying the sign is 40 % nearer than it is agrees with no line under it (here the wall's foot is
    the lowest: see test_the_ground_line_alone): the sighting says the scale is disputed and takes the nearer depth,
    the board's, for the agent's measuring leg to settle."""
    world, renderer, camera_height = worlds["arcade_sim"]
    frame, _, _, z_true = render_view(worlds, "arcade_sim", "Tous les Jours", 1.0, 0, 0)
    perception.depth = GeometricDepth(camera_height)
    sign = world.sign("Tous les Jours")
    poi = replace(_poi(world, renderer, "Tous les Jours"), sign_height_m=0.6 * sign.height_m)
    s = perception.observe(frame, poi)
    assert s.scale_cue == "disputed" and s.details["scale_disputed"]
    assert s.details["z_ground_m"] == pytest.approx(z_true, rel=0.02)
    assert s.observation.z_depth == pytest.approx(s.details["z_board_m"]) == pytest.approx(0.6 * z_true, rel=0.1)


def test_the_facade_plane_gives_the_depth_on_the_optical_axis(worlds, perception):
    """The paper's CR: where the optical axis meets the facade (here the same wall, seen fronto-parallel).
    Measured: 0.3 % off the renderer's depth at the image centre."""
    world, renderer, camera_height = worlds["kwanjeong_sim"]
    frame, render, _, _ = render_view(worlds, "kwanjeong_sim", "Lotteria", 1.0, 0, 0)
    perception.depth = GeometricDepth(camera_height)
    o = perception.observe(frame, _poi(world, renderer, "Lotteria")).observation
    assert o.center_z_depth == pytest.approx(float(render.depth_m[int(INTR.cy), int(INTR.cx)]), rel=0.02)


@pytest.mark.parametrize("world_name, sign_name", [("kwanjeong_sim", "Lotteria"), ("arcade_sim", "City Books")])
def test_without_a_line_segment_detector_hough_lines_do(worlds, perception, world_name, sign_name):
    """OpenCV builds without LSD: Canny and the probabilistic Hough transform. Measured: 0.1° and 0.3°."""
    world, renderer, camera_height = worlds[world_name]
    frame, _, normal, _ = render_view(worlds, world_name, sign_name, 1.0, 40, 8)
    source = GeometricDepth(camera_height)
    source.detector = None
    perception.depth = source
    o = perception.observe(frame, _poi(world, renderer, sign_name)).observation
    assert _angle_deg(o.normal, normal) < 2.0


def test_the_evaluation_bands_errors_by_depth_and_facade_angle():
    from agent.app.eval.geometric_eval import summarise

    def record(source, z, angle, normal_deg=None, z_rel=None, reason=None):
        truth = {"z_depth_m": z, "facade_angle_deg": angle}
        if reason is not None:
            return {"source": source, "found": True, "truth": truth, "measured": False, "reason": reason}
        return {"source": source, "found": True, "truth": truth, "measured": True, "normal_deg": normal_deg,
                "z_rel": z_rel, "details": {"scale_cue": "board+ground"}}

    records = [record("geometric", 3.0, 2.0, 0.1, 0.01), record("geometric", 9.0, 45.0, -0.3, -0.03),
               record("geometric", 13.0, 70.0, reason="no geometry: the scale cues disagree: 5.1 m vs 3.2 m"),
               {"source": None, "found": False, "truth": {}, "reason": "no text in frame"}]
    s = summarise(records)
    geometric = s["sources"]["geometric"]
    assert (s["queries"], s["found"], geometric["attempted"], geometric["measured"]) == (4, 3, 3, 2)
    assert geometric["z_rel"]["median"] == pytest.approx(0.02)
    assert [b["n"] for b in geometric["by_depth"]["z_rel"]] == [1, 0, 1, 0]
    assert geometric["by_angle"]["normal_deg"][0] == {"min": 0.0, "max": 5.0, "n": 1, "median": pytest.approx(0.1),
                                                      "p90": pytest.approx(0.1)}
    assert geometric["refused"] == {"the scale cues disagree": 1}
