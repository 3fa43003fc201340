"""The street renderer: projection, depth and normals against analytic geometry, occlusion, the POIs' optimal
viewpoints, seeded noise, stereo, and that signs read like a camera's (not mirrored, area-filtered far away)."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from agent.app.robot_config import DEFAULT_WORLD
from agent.kernel.camera_config import Mount
from agent.kernel.validation import build
from agent.kernel.interfaces import Intrinsics
from mocks import textures
from mocks.map_view import MapView
from mocks.renderer import Renderer
from mocks.sign_templates import sign_templates
from mocks.sim_render import write_render_outputs
from mocks.world import World, load_world, optimal_viewpoint

K = Intrinsics.from_fov(640, 480, math.radians(70))
CAM_Z = 1.0


@pytest.fixture(scope="module")
def world():
    return load_world(DEFAULT_WORLD)


@pytest.fixture(scope="module")
def renderer(world):
    return Renderer(world, K, seed=5)


@pytest.fixture(scope="module")
def raw():
    return yaml.safe_load(Path(DEFAULT_WORLD).read_text())


def project(point_xyz, cam_x, cam_y, cam_z, yaw):
    """Pinhole projection of a world point for a level camera (x along the axis, y left in the top view)."""
    rel = np.array(point_xyz[:2], float) - (cam_x, cam_y)
    forward = rel @ (math.cos(yaw), math.sin(yaw))
    left = rel @ (-math.sin(yaw), math.cos(yaw))
    return K.cx - K.fx * left / forward, K.cy - K.fy * (point_xyz[2] - cam_z) / forward, forward


def raw_sign_corners(raw, name):
    """TL, TR, BR, BL of a sign seen from the front, from the numbers in the world file."""
    s = next(e for e in raw["signs"] if e["name"] == name)
    f = next(e for e in raw["facades"] if e["name"] == s["facade"])
    start, end = np.array(f["start"], float), np.array(f["end"], float)
    right = (end - start) / np.linalg.norm(end - start)
    left_xy = start + (s["along_m"] - s["width_m"] / 2) * right
    right_xy = start + (s["along_m"] + s["width_m"] / 2) * right
    top, bottom = s["center_height_m"] + s["height_m"] / 2, s["center_height_m"] - s["height_m"] / 2
    return [(*left_xy, top), (*right_xy, top), (*right_xy, bottom), (*left_xy, bottom)]


# --- geometry ----------------------------------------------------------------------------------------------------

def test_sign_corners_land_on_the_predicted_pixels(renderer, raw):
    pose = (20.0, 3.0, CAM_Z, math.radians(75))
    view = renderer.render(*pose, noise=False).sign("Lotteria")
    expected = np.array([project(c, *pose)[:2] for c in raw_sign_corners(raw, "Lotteria")])
    assert view.quad == pytest.approx(expected, abs=1e-6)
    # and the painted pixels fill that quad: the visible box is the quad's extent to the pixel
    x0, y0, x1, y1 = view.box
    assert x0 == pytest.approx(expected[:, 0].min(), abs=1.0) and x1 - 1 == pytest.approx(expected[:, 0].max(), abs=1.0)
    assert y0 == pytest.approx(expected[:, 1].min(), abs=1.0) and y1 - 1 == pytest.approx(expected[:, 1].max(), abs=1.0)
    assert view.visible_fraction > 0.95


def test_facade_and_ground_depth_are_analytic_z_depth(renderer):
    x, y, yaw = 20.0, 2.0, math.radians(60)
    render = renderer.render(x, y, CAM_Z, yaw, noise=False)
    fwd, left = np.array([math.cos(yaw), math.sin(yaw)]), np.array([-math.sin(yaw), math.cos(yaw)])
    checked = 0
    for u in range(0, K.width, 7):
        ray = fwd - (u - K.cx) / K.fx * left  # forward component 1: the parameter is z-depth
        t = (9.3 - y) / ray[1]  # lotteria_front, y = 9.3 from x = 18.6 to 26.0
        hit_x = x + t * ray[0]
        if not 19.0 < hit_x < 25.5:
            continue
        v = int(round(K.cy - K.fy * (3.6 - CAM_Z) / t))  # 3.6 m up: above the sign, clear of the trees
        assert 0 <= v < K.height
        assert render.depth_m[v, u] == pytest.approx(t, rel=1e-3)
        checked += 1
    assert checked > 20
    bottom = K.height - 1
    assert render.depth_m[bottom, ::50] == pytest.approx(CAM_Z * K.fy / (bottom - K.cy), rel=1e-5)


def test_normals_face_the_camera_in_the_optical_frame(renderer):
    yaw = math.radians(70)
    render = renderer.render(22.3, 3.0, CAM_Z, yaw, noise=False)
    # lotteria_front faces -y in the world; optical x = -(n . left), z = n . forward
    n_world = np.array([0.0, -1.0])
    expected = (-(n_world @ (-math.sin(yaw), math.cos(yaw))), 0.0, n_world @ (math.cos(yaw), math.sin(yaw)))
    u = int(K.cx)
    v = int(round(K.cy - K.fy * (3.6 - CAM_Z) / render.depth_m[int(K.cy), u]))
    assert tuple(render.normals[v, u]) == pytest.approx(expected, abs=1e-5)
    assert tuple(render.normals[K.height - 1, u]) == pytest.approx((0.0, -1.0, 0.0))
    assert np.allclose(np.linalg.norm(render.normals[np.isfinite(render.depth_m)], axis=1), 1.0, atol=1e-5)


def test_sky_has_no_depth_and_no_normal(renderer):
    render = renderer.render(30.0, 3.0, CAM_Z, -math.pi / 2, noise=False)  # the 3.6 m library row, 6 m away
    assert np.isinf(render.depth_m[0]).all()
    assert not render.normals[0].any()


# --- occlusion ---------------------------------------------------------------------------------------------------

def small_world(occluder_x_m: tuple[float, float] | None) -> World:
    """A 10 m facade 5 m ahead of the origin with a 2 m sign at x = 0, and optionally a box at y = 3."""
    data = {
        "name": "occlusion test",
        "facades": [{"name": "wall", "start": [-5.0, 5.0], "end": [5.0, 5.0], "height_m": 4.0}],
        "signs": [{"name": "Shop", "text": "SHOP", "facade": "wall", "along_m": 5.0, "center_height_m": 1.0,
                   "width_m": 2.0, "height_m": 0.5, "poi": True}],
        "walkable_area": [[-4, -1], [4, -1], [4, 1], [-4, 1]],
        "start_grid": {"origin": [0.0, 0.0], "spacing_m": 1.0, "count_x": 1, "count_y": 1},
    }
    if occluder_x_m is not None:
        x0, x1 = occluder_x_m
        data["occluders"] = [{"name": "box", "shape": "box", "center": [(x0 + x1) / 2, 3.0], "length_m": x1 - x0,
                              "width_m": 0.2, "z_max_m": 3.0}]
    return build(World, data, "test")


def test_an_occluder_between_camera_and_sign_lowers_its_visible_fraction():
    # seen from the origin, a box from x = 0 to 1 at y = 3 hides the sign's right half (x > 0) exactly
    world = small_world((0.0, 1.0))
    r = Renderer(world, K)
    hidden = r.render(0.0, 0.0, CAM_Z, math.pi / 2, noise=False).sign("Shop")
    clear = r.render(0.0, 0.0, CAM_Z, math.pi / 2, noise=False, with_occluders=False).sign("Shop")
    assert clear.visible_fraction == pytest.approx(1.0, abs=0.02)
    assert hidden.visible_fraction == pytest.approx(0.5, abs=0.02)
    assert hidden.box[2] == pytest.approx(K.cx + 1, abs=1)  # visible part ends at the image centre column


def test_a_fully_hidden_sign_is_not_in_view():
    r = Renderer(small_world((-1.5, 1.5)), K)
    render = r.render(0.0, 0.0, CAM_Z, math.pi / 2, noise=False)
    assert render.sign("Shop") is None
    assert render.depth_m[int(K.cy), int(K.cx)] == pytest.approx(2.9, rel=1e-4)  # the box's front face


def test_a_sign_is_not_seen_through_the_back_of_its_facade():
    r = Renderer(small_world(None), K)
    assert r.render(0.0, 0.0, CAM_Z, math.pi / 2, noise=False).sign("Shop") is not None
    behind = r.render(0.0, 10.0, CAM_Z, -math.pi / 2, noise=False)
    assert behind.sign("Shop") is None
    assert behind.depth_m[int(K.cy), int(K.cx)] == pytest.approx(5.0, rel=1e-4)  # the wall's back


def test_street_occluders_hide_pois_from_some_nodes(world, renderer):
    rng = np.random.default_rng(1)
    nodes = world.start_nodes()
    occluded_pois = set()
    for sign in world.pois():
        for i in rng.choice(len(nodes), 12, replace=False):
            x, y = nodes[i]
            yaw = math.atan2(sign.y_m - y, sign.x_m - x)
            with_occ = renderer.render(x, y, CAM_Z, yaw, noise=False).sign(sign.name)
            without = renderer.render(x, y, CAM_Z, yaw, noise=False, with_occluders=False).sign(sign.name)
            if without is not None and without.visible_fraction > 0.5 and (
                    with_occ is None or with_occ.visible_fraction < without.visible_fraction - 0.2):
                occluded_pois.add(sign.name)
    assert len(occluded_pois) >= 3


def clipped_area(quad: np.ndarray, x_max: float) -> float:
    """Area of a convex polygon clipped to x <= x_max (one Sutherland-Hodgman pass)."""
    out = []
    for p, q in zip(quad, np.roll(quad, -1, axis=0)):
        if p[0] <= x_max:
            out.append(p)
        if (p[0] <= x_max) != (q[0] <= x_max):
            out.append(p + (x_max - p[0]) / (q[0] - p[0]) * (q - p))
    if len(out) < 3:
        return 0.0
    x, y = np.array(out).T
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def test_image_bounds_cut_the_visible_fraction(world, renderer):
    sign = world.sign("Lotteria")
    x, y, yaw = optimal_viewpoint(sign, K.fy, K.height)
    yaw += math.atan2(K.width / 2, K.fx)  # turn left by half the field of view: the sign centre at the right edge
    view = renderer.render(x, y, CAM_Z, yaw, noise=False).sign("Lotteria")
    full = clipped_area(view.quad, 1e9)
    inside = clipped_area(view.quad, K.width - 0.5)
    assert view.visible_fraction == pytest.approx(inside / full, abs=0.02)
    assert 0.3 < view.visible_fraction < 0.7
    assert view.box[2] == K.width


# --- the POIs at their optimal viewpoints --------------------------------------------------------------------------

def test_every_poi_fills_ten_percent_of_the_image_height_at_its_optimal_viewpoint(world, renderer):
    for sign in world.pois():
        x, y, yaw = optimal_viewpoint(sign, K.fy, K.height)
        assert world.walkable(x, y)
        view = renderer.render(x, y, CAM_Z, yaw, noise=False).sign(sign.name)
        assert view is not None, sign.name
        assert view.visible_fraction > 0.97, sign.name
        assert (view.quad[:, 0] >= 0).all() and (view.quad[:, 0] <= K.width - 1).all()
        assert (view.quad[:, 1] >= 0).all() and (view.quad[:, 1] <= K.height - 1).all()
        assert (view.quad[3, 1] - view.quad[0, 1]) / K.height == pytest.approx(0.10, abs=0.005)
        assert (view.quad[2, 1] - view.quad[1, 1]) / K.height == pytest.approx(0.10, abs=0.005)
        assert (view.box[3] - view.box[1]) / K.height == pytest.approx(0.10, abs=0.005)
        assert view.center_px[0] == pytest.approx(K.cx, abs=1e-6)
        assert view.center_z_depth_m == pytest.approx(K.fy * sign.height_m / (0.1 * K.height), rel=1e-9)


# --- noise, seeds, stereo ------------------------------------------------------------------------------------------

def test_same_seed_same_image_other_frame_other_noise(world, renderer):
    pose = (12.0, 2.4, CAM_Z, math.radians(80))
    a = renderer.render(*pose, frame_index=3)
    b = Renderer(world, K, seed=5).render(*pose, frame_index=3)
    c = renderer.render(*pose, frame_index=4)
    d = Renderer(world, K, seed=6).render(*pose, frame_index=3)
    assert np.array_equal(a.color, b.color)
    assert not np.array_equal(a.color, c.color) and not np.array_equal(a.color, d.color)
    assert np.array_equal(a.depth_m, c.depth_m)  # noise is in the colour only
    clean = renderer.render(*pose, noise=False, frame_index=3)
    assert np.array_equal(clean.color, renderer.render(*pose, noise=False, frame_index=9).color)
    diff = a.color.astype(float) - clean.color
    assert 0.5 < np.std(diff - np.mean(diff)) < 20  # some, but not overwhelming, noise


def test_stereo_pair_is_rectified_with_the_right_camera_to_the_right(renderer):
    x, y, yaw, baseline = 22.3, 3.0, math.pi / 2, 0.075
    left, right = renderer.render_stereo(x, y, CAM_Z, yaw, baseline_m=baseline, noise=False)
    shifted = renderer.render(x + baseline * math.sin(yaw), y - baseline * math.cos(yaw), CAM_Z, yaw, noise=False)
    assert np.array_equal(right, shifted.color)
    lv, rv = left.sign("Lotteria"), shifted.sign("Lotteria")
    assert lv.center_px[0] - rv.center_px[0] == pytest.approx(K.fx * baseline / lv.center_z_depth_m, rel=1e-6)
    with pytest.raises(ValueError, match="baseline"):
        renderer.render_stereo(x, y, CAM_Z, yaw, baseline_m=0.0)


def test_bad_pose_is_refused(renderer):
    with pytest.raises(ValueError, match="finite"):
        renderer.render(float("nan"), 0.0, CAM_Z, 0.0)
    with pytest.raises(ValueError, match="above the ground"):
        renderer.render(0.0, 0.0, 0.0, 0.0)


# --- signs read like a camera's ------------------------------------------------------------------------------------

def ncc(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a.astype(float).ravel(), b.astype(float).ravel()
    a, b = a - a.mean(), b - b.mean()
    return float(a @ b / math.sqrt((a @ a) * (b @ b)))


def sign_crop_and_reference(world, renderer, name: str, distance_m: float) -> tuple[np.ndarray, np.ndarray]:
    sign = world.sign(name)
    x, y = sign.x_m + distance_m * sign.normal[0], sign.y_m + distance_m * sign.normal[1]
    render = renderer.render(x, y, sign.z_m, sign.normal_yaw_rad + math.pi, noise=False)
    q = render.sign(name).quad
    x0, x1 = int(math.ceil(q[:, 0].min())), int(math.floor(q[:, 0].max()))
    y0, y1 = int(math.ceil(q[:, 1].min())), int(math.floor(q[:, 1].max()))
    crop = cv2.cvtColor(render.color[y0:y1 + 1, x0:x1 + 1], cv2.COLOR_BGR2GRAY)
    board = textures.sign_texture(sign.text, sign.width_m, sign.height_m, 256, sign.background_bgr, sign.text_bgr,
                                  sign.font, sign.bold)
    reference = cv2.resize(cv2.cvtColor(board, cv2.COLOR_BGR2GRAY), crop.shape[::-1], interpolation=cv2.INTER_AREA)
    return crop, reference


def test_sign_text_reads_left_to_right(world, renderer):
    crop, reference = sign_crop_and_reference(world, renderer, "Paris Baguette", 4.0)
    assert ncc(crop, reference) > 0.9
    assert ncc(crop, reference) > ncc(crop, reference[:, ::-1]) + 0.2


def high_frequency(gray: np.ndarray) -> float:
    """Mean absolute Laplacian per unit of contrast: grows with sharpness, and with aliasing."""
    g = gray.astype(np.float32)
    return float(np.abs(cv2.Laplacian(g, cv2.CV_32F)).mean() / g.std())


def test_a_distant_sign_is_area_filtered_not_aliased(world, renderer):
    crop, reference = sign_crop_and_reference(world, renderer, "Lotteria", 11.5)
    assert crop.shape[1] < 120  # the texture (717 px wide) minified about 6 times
    assert ncc(crop, reference) > 0.9
    # point-sampling the full-resolution texture would be sharper than the area-averaged board (about 1.14 x)
    assert high_frequency(crop) < high_frequency(reference)


# --- the helpers around the renderer -------------------------------------------------------------------------------

def test_templates_show_the_sign_from_each_angle(world):
    sign = world.sign("Cafe Pascucci")
    angles = (-40, -20, 0, 20, 40)
    crops = sign_templates(world, K, sign.name, angles, margin_px=0)
    assert len(crops) == 5
    widths = [c.shape[1] for c in crops]
    assert widths[2] == max(widths)  # widest seen straight on
    distance = K.fy * sign.height_m / (0.1 * K.height)  # the optimal distance
    for angle, crop in zip(angles, crops):
        nearest_edge_m = distance - sign.width_m / 2 * math.sin(math.radians(abs(angle)))
        assert 0.1 * K.height - 1 <= crop.shape[0] <= K.fy * sign.height_m / nearest_edge_m + 3  # floor / ceil


def test_sim_render_writes_the_pictures(world, tmp_path):
    paths = write_render_outputs(world, (22.3, 3.0, math.pi / 2), tmp_path / "out", K, Mount(x_m=0.1), seed=1)
    assert {p.name for p in paths} == {"color.png", "depth.png", "normals.png", "signs.png", "map.png"}
    for p in paths:
        img = cv2.imread(str(p))
        assert img is not None and img.std() > 5


def test_map_view_puts_world_points_where_they_belong(world):
    view = MapView(world, px_per_m=10)
    img = view.draw()
    assert img.shape[:2] == (view.height, view.width)
    u0, v0 = view.to_px(0.0, 0.0)
    u1, v1 = view.to_px(10.0, 5.0)
    assert (u1 - u0, v0 - v1) == (100, 50)  # x right, y up
    before = img.copy()
    view.draw_fov(img, 10.0, 3.0, math.pi / 2, math.radians(70), 5.0, (255, 0, 0))
    view.draw_path(img, [(0.0, 0.0), (10.0, 3.0)], (0, 0, 255))
    view.draw_pose(img, 10.0, 3.0, math.pi / 2, (0, 0, 0), "robot")
    ahead = view.to_px(10.0, 6.0)
    assert not np.array_equal(img[ahead[1], ahead[0]], before[ahead[1], ahead[0]])  # inside the FOV wedge
