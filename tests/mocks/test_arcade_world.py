"""The second shipped street, arcade_sim: it loads, every POI is benchmarkable, and it differs from kwanjeong_sim where
that one is narrow (both sides of the street, other cases and faces, signs by corners, side walls and glass,
lettering without a board, other lighting and start grid). Also the two world keys it brought: `font_file` and
`board: false`.

Oracles: the world file's own geometry (facade ends, sign rectangles, the node grid) and analytic top-view line of
sight; the first street's file for "differs"; for lettering, the same view rendered without the sign.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from agent.app.assembly import camera_intrinsics
from agent.app.robot_config import DEFAULT_ROBOT_CONFIG, DEFAULT_WORLD, WORLD_DIR, load_robot_config
from agent.kernel.config_error import ConfigError
from agent.kernel.interfaces import Intrinsics
from mocks.mock_camera import camera_world_pose
from mocks.world import World, load_world, optimal_viewpoint, world_from_data

ARCADE = WORLD_DIR / "arcade_sim.yaml"
DESCENDERS = set("gjpqy")


@pytest.fixture(scope="module")
def world() -> World:
    return load_world(ARCADE)


@pytest.fixture(scope="module")
def first() -> World:
    return load_world(DEFAULT_WORLD)


@pytest.fixture(scope="module")
def robot():
    return load_robot_config(DEFAULT_ROBOT_CONFIG)


def _node_box(w: World) -> tuple[float, float, float, float]:
    nodes = np.array(w.start_nodes())
    return (*nodes.min(axis=0), *nodes.max(axis=0))


def _facade(w: World, name: str):
    return next(f for f in w.facades if f.name == name)


# --- benchmarkable -------------------------------------------------------------------------------------------------

def test_every_poi_is_seen_whole_at_its_optimal_viewpoint_inside_the_node_area(world, robot):
    k = camera_intrinsics(robot)
    half_vfov_tan = (k.height - 1) / 2 / k.fy
    x0, y0, x1, y1 = _node_box(world)
    mount = robot.camera.mount
    assert len(world.pois()) >= 7
    for sign in world.pois():
        x, y, yaw = optimal_viewpoint(sign, k.fy, k.height, robot.planner.optimal_ratio)
        assert x0 <= x <= x1 and y0 <= y <= y1, sign.name
        # the base behind the camera stands in the walkable area too
        base = (x - mount.x_m * math.cos(yaw), y - mount.x_m * math.sin(yaw))
        assert world.walkable(x, y) and world.walkable(*base), sign.name
        z = math.dist((x, y), (sign.x_m, sign.y_m))
        assert (sign.z_m + sign.height_m / 2 - mount.z_m) / z < half_vfov_tan, sign.name
        assert (mount.z_m - (sign.z_m - sign.height_m / 2)) / z < half_vfov_tan, sign.name


def _crosses(p: np.ndarray, q: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    """Do the top-view segments p-q and a-b properly intersect?"""
    def side(u, v, w):
        return np.sign((v[0] - u[0]) * (w[1] - u[1]) - (v[1] - u[1]) * (w[0] - u[0]))
    return side(p, q, a) * side(p, q, b) < 0 and side(a, b, p) * side(a, b, q) < 0


def _views_facing(w: World, sign, intrinsics: Intrinsics, mount) -> int:
    """Start node x heading poses whose camera has the sign's centre in its field of view, at most 15 m away, seen
    less than 70 degrees off its normal, with no facade or ground occluder's footprint on the line of sight."""
    half_fov = math.atan2(intrinsics.width / 2, intrinsics.fx)
    centre = np.array([sign.x_m, sign.y_m])
    target = centre + 0.05 * sign.normal  # just in front of the board: its own facade does not count
    walls = [(np.array(f.start), np.array(f.end)) for f in w.facades]
    for o in w.occluders:
        if o.stands_on_ground and o.shape == "box":
            c = o.box_corners()
            walls += [(c[i], c[(i + 1) % 4]) for i in range(4)]
    count = 0
    for x, y in w.start_nodes():
        for heading in w.start_headings_rad():
            cx, cy, _, cyaw = camera_world_pose(x, y, heading, mount)
            cam = np.array([cx, cy])
            d = centre - cam
            distance = float(np.linalg.norm(d))
            bearing = math.remainder(math.atan2(d[1], d[0]) - cyaw, 2 * math.pi)
            off_normal = math.acos(float(np.clip(-d @ sign.normal / distance, -1, 1)))
            if distance > 15 or abs(bearing) > half_fov or off_normal > math.radians(70):
                continue
            if not any(_crosses(cam, target, a, b) for a, b in walls):
                count += 1
    return count


def test_every_poi_is_in_sight_from_start_poses(world, robot):
    k = camera_intrinsics(robot)
    for sign in world.pois():
        assert _views_facing(world, sign, k, robot.camera.mount) >= 10, sign.name


# --- where it differs from the first street -------------------------------------------------------------------------

def test_pois_stand_on_both_sides_of_the_street_facing_the_nodes(world):
    x0, y0, x1, y1 = _node_box(world)
    far = [s for s in world.pois() if s.y_m > y1 and s.normal[1] < -0.5]
    near = [s for s in world.pois() if s.y_m < y0 and s.normal[1] > 0.5]
    assert len(far) >= 3 and len(near) >= 3
    assert len(far) + len(near) == len(world.pois())


def test_texts_are_in_lower_and_mixed_case_with_descenders(world, first):
    texts = [s.text for s in world.pois()]
    assert all(s.text == s.text.upper() for s in first.pois())  # what the first street lacks
    assert sum(t == t.lower() for t in texts) >= 2  # all lower case
    assert sum(t not in (t.lower(), t.upper()) for t in texts) >= 4  # mixed
    assert sum(bool(DESCENDERS & set(t)) for t in texts) >= 5


def test_signs_use_faces_the_first_street_does_not(world, first):
    faces = {s.font_file for s in world.pois()} - {None}
    assert len(faces) >= 5 and all(Path(f).is_file() for f in faces)
    assert all(s.font_file is None for s in first.all_signs())


def test_distractors_share_a_word_with_a_poi(world):
    words = {w for s in world.pois() for w in s.text.upper().split()}
    sharing = [s for s in world.all_signs() if not s.is_poi and words & set(s.text.upper().split())]
    assert len(sharing) >= 5


def _ends_near(w: World, sign) -> list[tuple[float, object]]:
    """(gap from the sign's edge to its facade's end, the facade that meets that end) for both ends."""
    f = _facade(w, sign.facade)
    out = []
    for gap, end in ((sign.along_m - sign.width_m / 2, f.start),
                     (f.length_m - sign.along_m - sign.width_m / 2, f.end)):
        for g in w.facades:
            if g is not f and (np.allclose(g.start, end) or np.allclose(g.end, end)):
                out.append((gap, g))
    return out


def _turn_deg(a, b) -> float:
    return math.degrees(math.acos(min(1.0, abs(float(a.direction @ b.direction)))))


def test_signs_stand_by_corners_side_walls_and_glass(world):
    by_corner = by_side_wall = by_glass = 0
    for sign in world.pois():
        f = _facade(world, sign.facade)
        for gap, g in _ends_near(world, sign):
            if gap > sign.width_m or _turn_deg(f, g) < 45:
                continue
            # the wall turning there is a cross street's (long, across the street) or a neighbour's side wall
            cross_street = abs(g.direction[0]) < 0.5 and g.length_m > 5
            by_corner += cross_street
            by_side_wall += not cross_street
        by_glass += f.texture == "glass" or any(gap <= sign.width_m and g.texture == "glass"
                                                for gap, g in _ends_near(world, sign))
    assert by_corner >= 2 and by_side_wall >= 3 and by_glass >= 2


def test_lettering_without_a_board_on_a_wall_and_on_glass(world):
    textures = {_facade(world, s.facade).texture for s in world.pois() if not s.board}
    assert {"glass"} < textures


def test_lighting_and_start_grid_are_other_than_the_first_streets(world, first):
    assert world.lighting != first.lighting and world.sky != first.sky
    a, b = world.start_grid, first.start_grid
    for key in ("spacing_m", "count_x", "count_y", "heading_count", "heading_step_deg", "first_heading_deg"):
        assert getattr(a, key) != getattr(b, key), key


# --- the keys it brought ---------------------------------------------------------------------------------------------

def _one_sign_world(sign: dict) -> dict:
    return {"name": "wall", "facades": [{"name": "wall", "start": [0.0, 4.0], "end": [4.0, 4.0], "height_m": 4.0,
                                         "texture": "brick", "shopfront": False}],
            "walkable_area": [[-1, -1], [5, -1], [5, 2], [-1, 2]],
            "start_grid": {"origin": [2.0, 0.0], "spacing_m": 1.0, "count_x": 1, "count_y": 1},
            "signs": [{"name": "s", "text": "Gypsy", "facade": "wall", "along_m": 2.0, "center_height_m": 1.5,
                       "width_m": 2.0, "height_m": 0.6, "background_bgr": [250, 250, 250],
                       "text_bgr": [250, 250, 250], **sign}]}


def test_a_missing_or_bold_font_file_is_refused_naming_the_key(world):
    face = next(s.font_file for s in world.pois() if s.font_file)
    assert world_from_data(_one_sign_world({"font_file": face}), "w.yaml").sign("s").font_file == face
    with pytest.raises(ConfigError, match=r"signs\[0\]\.font_file = 'NoSuchFace\.ttf': no such font file"):
        world_from_data(_one_sign_world({"font_file": "NoSuchFace.ttf"}), "w.yaml")
    with pytest.raises(ConfigError, match=r"signs\[0\]\.bold.*name the file of a bold face"):
        world_from_data(_one_sign_world({"font_file": face, "bold": True}), "w.yaml")


@pytest.mark.parametrize("board", [True, False])
def test_lettering_shows_the_wall_between_its_letters(board):
    """The same view with and without the sign: without a board most of the sign's pixels are the wall's (the
    letters cover little of it; the sign's texture is sampled at its own mip level, so the bricks differ by a few
    grey levels), a board covers them all. Measured: median difference 7 grey levels, 15 % letters."""
    from mocks.renderer import Renderer

    k = Intrinsics.from_fov(320, 240, math.radians(70))
    with_sign = world_from_data(_one_sign_world({"board": board}), "w.yaml")
    bare = world_from_data({**_one_sign_world({}), "signs": []}, "w.yaml")
    pose = (2.0, 0.0, 1.5, math.pi / 2)
    seen = Renderer(with_sign, k, cache_scene=False).render(*pose, noise=False)
    wall = Renderer(bare, k, cache_scene=False).render(*pose, noise=False).color
    x0, y0, x1, y1 = seen.sign("s").box
    diff = np.abs(seen.color[y0:y1, x0:x1].astype(int) - wall[y0:y1, x0:x1].astype(int)).max(axis=2)
    letters = float(np.mean(diff > 60))  # bright on the dark brick
    if board:
        assert np.median(diff) > 60 and letters > 0.9
    else:
        assert np.median(diff) < 12 and 0.05 < letters < 0.4


def test_the_shipped_file_names_every_font_by_file_name_only():
    """So that it loads wherever the fonts are installed, not only where they were on the author's machine."""
    data = yaml.safe_load(ARCADE.read_text())
    names = [s["font_file"] for s in data["signs"] if "font_file" in s]
    assert names and all(Path(n).name == n for n in names)
    broken = copy.deepcopy(data)
    broken["signs"][0]["font_file"] = "/nowhere/" + names[0]
    with pytest.raises(ConfigError, match=r"signs\[0\]\.font_file.*no such font file$"):
        world_from_data(broken, str(ARCADE))
