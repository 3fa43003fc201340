"""The facade fit finds the plane the sign is on when the band around it holds neighbours: rendered scenes whose
truth is the world file's (each sign's facade normal), seen with the simulator's true depth and with stereo
matching, and synthetic depth where no plane passes through the sign.

One world holds every neighbour, each beside its own sign and 25 m from the next, so a sign's band (one box width
either side) sees only its own: an outside corner (a side wall turning away, a row farther back beyond it), an
inside corner (a side wall coming toward the camera), a recessed and a protruding neighbour (a short side wall, then
a front parallel to the sign's) and a glass curtain wall set back a little, each starting 0.3 or 0.8 sign widths
beyond the sign's edge.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from agent.kernel.interfaces import Intrinsics
from agent.perception.facade import FacadeError, facade_points, fit_facade_normal
from agent.perception.measure import poi_depth
from tests.agent.test_facade import SIGN_QUAD, plane_depth

INTR = Intrinsics.from_fov(640, 480, math.radians(70))
SPACING_M = 25.0
FACADE_Y = 10.0  # every sign's facade runs along +x here, facing -y (the camera side)
KINDS = ("outside", "inside", "recessed", "protruding", "glass")
GAPS = (0.3, 0.8)  # sign widths from the sign's edge to where its facade ends
SIGNS = [("PHARMACY", 1.6, "FONT_HERSHEY_DUPLEX"), ("BAKERY", 2.2, "FONT_HERSHEY_COMPLEX")]


def _neighbour(kind: str, name: str, x_end: float) -> list[dict]:
    """The facades beyond a sign's facade that ends at x_end (a facade faces right of start -> end)."""
    y = FACADE_Y
    if kind == "outside":
        return [{"name": name, "start": [x_end, y], "end": [x_end, y + 3.0], "shopfront": False}]
    if kind == "inside":
        return [{"name": name, "start": [x_end, y], "end": [x_end, y - 3.0], "shopfront": False}]
    step = {"recessed": 0.8, "protruding": -0.8, "glass": 0.35}[kind]
    front = {"name": name + " front", "start": [x_end, y + step], "end": [x_end + 5.0, y + step]}
    if kind == "glass":
        front.update(texture="glass", shopfront=False)
    return [{"name": name, "start": [x_end, y], "end": [x_end, y + step], "shopfront": False}, front]


def _scene_world():
    from mocks.world import world_from_data

    facades, signs = [], []
    for i, (kind, gap) in enumerate((k, g) for k in KINDS for g in GAPS):
        text, width, font = SIGNS[i % len(SIGNS)]
        x0, x_end = i * SPACING_M, i * SPACING_M + width * (0.5 + gap)
        facades.append({"name": f"wall {i}", "start": [x0 - 5.0, FACADE_Y], "end": [x_end, FACADE_Y],
                        "texture": ("brick", "plaster")[i % 2]})
        facades += _neighbour(kind, f"{kind} {i}", x_end)
        # a row farther back, seen past an outside corner
        facades.append({"name": f"back {i}", "start": [x_end, FACADE_Y + 3.0], "end": [x_end + 6.0, FACADE_Y + 3.0],
                        "height_m": 8.0, "shopfront": False})
        signs.append({"name": f"{kind} {gap}", "text": text, "facade": f"wall {i}", "along_m": 5.0,
                      "center_height_m": 2.6, "width_m": width, "height_m": 0.6, "font": font,
                      "background_bgr": [40, 90 + 15 * i, 200], "text_bgr": [255, 255, 255]})
    for f in facades:
        f.setdefault("height_m", 4.5)
    return world_from_data({"name": "neighbours", "seed": 4, "facades": facades, "signs": signs,
                            "walkable_area": [[-10, 0], [250, 0], [250, 9], [-10, 9]],
                            "start_grid": {"origin": [0.0, 5.0], "spacing_m": 1.0, "count_x": 1, "count_y": 1}},
                           "neighbours")


@pytest.fixture(scope="module")
def scenes():
    from mocks.renderer import Renderer
    from mocks.stereo import StereoMatcher

    world = _scene_world()
    return world, Renderer(world, INTR), StereoMatcher(INTR, 0.075)


def _view(scenes, name: str, angle_deg: float, distance_m: float, stereo: bool):
    """The sign's box, its depth map, the sign's centre (z-depth from its box, as measure_poi takes it) and its
    facade's true normal in the camera's top view, from `distance_m` along a ray `angle_deg` off its normal."""
    world, renderer, matcher = scenes
    sign = world.sign(name)
    heading = sign.normal_yaw_rad + math.radians(angle_deg)
    x, y = sign.x_m + distance_m * math.cos(heading), sign.y_m + distance_m * math.sin(heading)
    yaw = heading + math.pi
    if stereo:
        render, right = renderer.render_stereo(x, y, 1.0, yaw, baseline_m=matcher.baseline_m, frame_index=1)
        depth = matcher.depth(render.color, right)
    else:
        render = renderer.render(x, y, 1.0, yaw)
        depth = render.depth_m
    view = render.sign(name)
    assert view is not None and view.visible_fraction > 0.9
    quad = view.quad.astype(np.float32)
    z = poi_depth(depth, quad)[0]
    poi = (z, -(view.center_px[0] - INTR.cx) / INTR.fx * z)
    c, s = math.cos(yaw), math.sin(yaw)
    truth = np.array([c * sign.normal[0] + s * sign.normal[1], -s * sign.normal[0] + c * sign.normal[1]])
    return quad, depth, poi, truth


def _error_deg(normal, truth) -> float:
    return math.degrees(math.acos(min(1.0, abs(float(np.dot(normal, truth))))))


def _one_line_deg(points: np.ndarray, truth: np.ndarray) -> float:
    """The error of a single total-least-squares line through the whole band: what the neighbours do to a fit
    that does not look for the sign's plane."""
    centred = points - points.mean(axis=0)
    return _error_deg(np.linalg.svd(centred, full_matrices=False)[2][1], truth)


# (angle off the sign's normal, distance): from either side and head-on, near and far; an inside corner's side wall
# hides the sign from beyond it
VIEWS = {kind: ((-35.0, 8.0), (0.0, 4.0), (0.0, 11.0), (35.0, 8.0)) for kind in KINDS}
VIEWS["inside"] = ((-35.0, 4.0), (-35.0, 11.0), (-15.0, 8.0), (0.0, 8.0))
SIM_VIEWS = [(f"{kind} {gap}", angle, distance) for kind in KINDS for gap in GAPS for angle, distance in VIEWS[kind]]


def test_true_depth_finds_the_signs_plane_beside_every_neighbour(scenes):
    one_line = []
    for name, angle, distance in SIM_VIEWS:
        quad, depth, poi, truth = _view(scenes, name, angle, distance, stereo=False)
        points = facade_points(depth, INTR, quad)
        est = fit_facade_normal(points, poi)
        assert _error_deg(est.normal, truth) < 1.0, (name, angle, distance)
        assert np.dot(est.normal, poi) < 0  # toward the camera
        wall_distance = distance * math.cos(math.radians(angle))
        assert est.distance_m == pytest.approx(wall_distance, abs=0.01)
        # the fit keeps the band's points on the sign's facade (from the world), and only those
        on_wall = np.abs(points @ truth + wall_distance) < 0.01
        assert est.inlier_share == pytest.approx(on_wall.mean(), abs=0.05), (name, angle, distance)
        assert est.residual_m < 0.01 and est.confidence > 0.5
        one_line.append(_one_line_deg(points, truth))
    # the scenes are hard: one line through the whole band is more than 3 degrees off in most of them
    assert np.mean(np.array(one_line) > 3.0) > 0.5


@pytest.mark.parametrize("name, angle", [("outside 0.3", 25.0), ("recessed 0.3", -25.0), ("glass 0.8", 0.0)])
def test_stereo_depth_finds_the_signs_plane_near_a_neighbour(scenes, name, angle):
    quad, depth, poi, truth = _view(scenes, name, angle, 4.5, stereo=True)
    est = fit_facade_normal(facade_points(depth, INTR, quad), poi)
    assert _error_deg(est.normal, truth) < 6.0


@pytest.mark.slow
def test_stereo_depth_beside_every_neighbour():
    """Every neighbour from three sides at 4, 5.5 and 11 m. Near, the normal is within 6 degrees or the fit says
    it is doubtful (as the agent reads its confidence), and mostly the former; at 11 m the stereo depth (3 px of
    disparity, a plain fascia beside the sign) is too poor for that, and the fit's confidence, or a refusal, says
    so."""
    from agent.config import AgentConfig
    from mocks.renderer import Renderer
    from mocks.stereo import StereoMatcher

    doubtful = AgentConfig().doubtful_normal_confidence
    world = _scene_world()
    here = (world, Renderer(world, INTR), StereoMatcher(INTR, 0.075))
    confidence = {4.0: [], 5.5: [], 11.0: []}
    for kind in KINDS:
        for name, angle in ((f"{kind} {gap}", angle) for gap in GAPS
                            for angle in ((-30.0, -15.0, 0.0) if kind == "inside" else (-30.0, 0.0, 30.0))):
            for distance in confidence:
                quad, depth, poi, truth = _view(here, name, angle, distance, stereo=True)
                try:
                    est = fit_facade_normal(facade_points(depth, INTR, quad), poi)
                except FacadeError:
                    assert distance > 10, (name, angle, distance)
                    confidence[distance].append(0.0)
                    continue
                confidence[distance].append(est.confidence)
                if distance < 10:
                    assert _error_deg(est.normal, truth) < 6.0 or est.confidence < doubtful, (name, angle, distance)
    near = np.array(confidence[4.0] + confidence[5.5])
    assert np.mean(near >= doubtful) > 0.8
    assert np.median(confidence[11.0]) < doubtful


# --- synthetic depth: a plane the sign is not on, one too narrow, a sign without depth ---------------------------

def test_no_plane_through_the_signs_depth_has_no_confidence():
    """The sign's box reads 6 m (something in front of it, or a board hung off the wall) while the band around it
    is a wall at 10 m: the wall is not the sign's facade, and the fit says so by its confidence."""
    wall, _ = plane_depth((10.0, 0.0), 170.0)
    assert fit_facade_normal(facade_points(wall, INTR, SIGN_QUAD), (6.0, 0.0)).confidence < 0.01
    assert fit_facade_normal(facade_points(wall, INTR, SIGN_QUAD), (9.9, 0.0)).confidence > 0.5


@pytest.mark.parametrize("pillar", [(300, 340), (294, 347)])
def test_a_plane_narrower_than_the_sign_is_doubtful(pillar):
    """Only part of the sign's columns (280-360) lie on one plane, a pillar, the rest on planes steeply turned away:
    too few points of the band on the sign's line, or too little of the sign spanned by it. The pillar's line is
    kept with a confidence under the agent's doubtful threshold (0.5), so the agent measures again."""
    depth, n_pillar = plane_depth((8.0, 0.0), 180.0)
    left, _ = plane_depth((8.0, 0.0), 120.0)
    right, _ = plane_depth((8.0, 0.0), -120.0)
    a, b = pillar
    depth[:, :a], depth[:, b:] = left[:, :a] + 0.4, right[:, b:] + 0.4
    est = fit_facade_normal(facade_points(depth, INTR, SIGN_QUAD), (8.0, 0.0))
    assert est.confidence < 0.25
    assert _error_deg(est.normal, n_pillar) < 1.0


def test_a_sign_without_depth_takes_the_plane_either_side_of_it():
    """No depth on the sign (stereo on a plain board): the plane on both sides of its ray, past a recessed
    neighbour on one; and refused when the two sides are different planes."""
    depth, n_true = plane_depth((8.0, -0.5), 160.0)
    recessed, _ = plane_depth((8.8, -0.5), 160.0)
    depth[:, 430:] = recessed[:, 430:]
    depth[150:181, 280:361] = np.nan
    u = float(SIGN_QUAD[:, 0].mean())
    ray = (1.0, -(u - INTR.cx) / INTR.fx)
    est = fit_facade_normal(facade_points(depth, INTR, SIGN_QUAD), ray, sign_depth_known=False)
    assert _error_deg(est.normal, n_true) < 0.1
    depth[:, 361:] = recessed[:, 361:]  # the neighbour starts at the sign's right edge
    with pytest.raises(FacadeError, match="left and right of the sign"):
        fit_facade_normal(facade_points(depth, INTR, SIGN_QUAD), ray, sign_depth_known=False)


@pytest.mark.parametrize("side", [-1, 1])
def test_a_band_wholly_on_one_side_of_the_signs_ray_is_fitted(side):
    """The sign at the image's edge: every point of its band lies on one side of its ray (a crash once)."""
    depth, n_true = plane_depth((8.0, 0.0), 160.0)
    points = facade_points(depth, INTR, SIGN_QUAD)
    ray_y = side * (np.abs(points[:, 1]).max() + 1.0)  # a centre beyond every point, left or right
    est = fit_facade_normal(points, (8.0, ray_y), sign_depth_known=False)
    assert _error_deg(est.normal, n_true) < 0.5
