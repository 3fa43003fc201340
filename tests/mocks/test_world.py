"""The world file: the shipped Kwanjeong-like street, sign poses, optimal viewpoints and validation messages."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from agent.app.robot_config import DEFAULT_WORLD
from agent.kernel.config_error import ConfigError
from mocks.world import load_world, optimal_viewpoint

PAPER_POIS = ["Frangcors Fancy", "CU", "Hugh Gimbap", "Lotteria", "Paris Baguette", "Cafe Pascucci", "Lotte Tour"]
FY_PX, IMAGE_H = 457.0, 480  # 640 x 480 with a 70 degree horizontal field of view
CAMERA_Z_M = 1.0
HALF_VFOV_TAN = (IMAGE_H - 1) / 2 / FY_PX


@pytest.fixture(scope="module")
def world():
    return load_world(DEFAULT_WORLD)


@pytest.fixture(scope="module")
def raw():
    return yaml.safe_load(Path(DEFAULT_WORLD).read_text())


# --- the shipped street ------------------------------------------------------------------------------------------

def test_grid_is_the_papers_44_by_7_nodes_with_12_headings(world):
    nodes = np.array(world.start_nodes())
    assert len(nodes) == 44 * 7
    xs, ys = np.unique(nodes[:, 0].round(6)), np.unique(nodes[:, 1].round(6))
    assert len(xs) == 44 and len(ys) == 7
    assert np.allclose(np.diff(xs), 1.2) and np.allclose(np.diff(ys), 1.2)
    assert (xs[0], ys[0]) == (0.0, 0.0)  # node (0, 0) at a corner
    headings = np.degrees(world.start_headings_rad())
    assert len(headings) == 12 and np.allclose(np.diff(headings), 30.0)
    assert all(world.walkable(x, y) for x, y in nodes)


def test_the_seven_pois_carry_the_papers_names_and_texts(world):
    pois = world.pois()
    assert [p.name for p in pois] == PAPER_POIS
    for p in pois:
        assert p.text.upper() == p.name.upper()
    # all on the far side of the street, beyond the last node row
    last_row_y = max(y for _, y in world.start_nodes())
    assert all(p.y_m > last_row_y for p in pois)


def test_storefronts_are_not_on_one_line(world):
    pois = world.pois()
    facing_street = -math.pi / 2
    tilts = [abs(math.degrees(math.remainder(p.normal_yaw_rad - facing_street, 2 * math.pi))) for p in pois]
    assert sum(10 <= t <= 35 for t in tilts) >= 4
    assert max(p.y_m for p in pois) - min(p.y_m for p in pois) > 1.0  # recessed and protruding fronts


def test_distractors_and_occluders_are_there(world):
    distractors = {s.text for s in world.all_signs() if not s.is_poi}
    assert {"CAFE", "OPEN", "GS25", "PARIS CROISSANT"} <= distractors
    textures = {o.texture for o in world.occluders}
    assert {"bark", "foliage", "metal", "van"} <= textures


def test_sign_pose_is_its_centre_on_the_facade_and_the_outward_normal(world, raw):
    facades = {f["name"]: f for f in raw["facades"]}
    for entry in raw["signs"]:
        f = facades[entry["facade"]]
        start, end = np.array(f["start"], float), np.array(f["end"], float)
        direction = (end - start) / np.linalg.norm(end - start)
        centre = start + entry["along_m"] * direction
        outward = np.array([direction[1], -direction[0]])  # right of start -> end
        x, y, yaw = world.sign(entry["name"]).map_pose()
        assert (x, y) == pytest.approx(tuple(centre), abs=1e-9)
        assert (math.cos(yaw), math.sin(yaw)) == pytest.approx(tuple(outward), abs=1e-9)


def test_optimal_viewpoint_is_on_the_normal_at_the_ratio_distance_facing_the_sign(world):
    for sign in world.pois():
        x, y, yaw = optimal_viewpoint(sign, FY_PX, IMAGE_H)
        z = FY_PX * sign.height_m / (0.10 * IMAGE_H)
        offset = np.array([x - sign.x_m, y - sign.y_m])
        assert np.linalg.norm(offset) == pytest.approx(z, rel=1e-9)
        assert offset / z == pytest.approx(tuple(sign.normal), abs=1e-9)
        assert (math.cos(yaw), math.sin(yaw)) == pytest.approx(tuple(-sign.normal), abs=1e-9)
        assert 4.0 <= z <= 7.0
        assert world.walkable(x, y), sign.name
        # the whole sign stays inside the vertical field of view of a level camera 1 m up
        assert (sign.z_m + sign.height_m / 2 - CAMERA_Z_M) / z < HALF_VFOV_TAN


def test_optimal_viewpoint_scales_with_the_ratio(world):
    sign = world.sign("Lotteria")
    near = optimal_viewpoint(sign, FY_PX, IMAGE_H, optimal_ratio=0.2)
    far = optimal_viewpoint(sign, FY_PX, IMAGE_H, optimal_ratio=0.1)
    assert math.dist(far[:2], (sign.x_m, sign.y_m)) == pytest.approx(2 * math.dist(near[:2], (sign.x_m, sign.y_m)))
    with pytest.raises(ValueError, match="ratio"):
        optimal_viewpoint(sign, FY_PX, IMAGE_H, optimal_ratio=0.0)


def test_walkable_excludes_ground_occluders_but_not_raised_canopies(world):
    assert world.walkable(10.0, 3.0)
    assert not world.walkable(10.0, 8.5)  # sidewalk, outside the node area
    van = next(o for o in world.occluders if o.texture == "van")
    assert not world.walkable(van.center[0], van.center[1] - 0.9 + 0.05)  # inside the van, inside the area
    canopy = next(o for o in world.occluders
                  if o.texture == "foliage" and o.center[1] - o.radius_m < 7.5 and 0 < o.center[0] < 50)
    under = (canopy.center[0], canopy.center[1] - canopy.radius_m + 0.1)
    assert canopy.contains(*under) and world.walkable(*under)


def test_first_contact_finds_where_a_path_reaches_a_wall_or_a_ground_occluder(world):
    # The store side's fronts lie at y ~ 9-12 m, the opposite row at y = -3 m (configs/worlds/kwanjeong_sim.yaml).
    assert world.first_contact(np.array([[5.0, 0.0], [5.0, 4.0]]), 0.2) is None
    index, wall = world.first_contact(np.array([[5.0, 0.0], [5.0, 5.0], [5.0, 20.0], [5.0, 25.0]]), 0.2)
    assert (index, wall) == (2, "frangcors_front")  # the long step is searched finely, not jumped over
    assert world.first_contact(np.array([[5.0, 0.0], [5.0, -2.81]]), 0.2) == (1, "library_row")  # the disc touches
    assert world.first_contact(np.array([[5.0, 0.0], [5.0, -2.79]]), 0.2) is None
    van = next(o for o in world.occluders if o.texture == "van")  # a box 4.4 x 1.8 m
    beside = (van.center[0] + 2.2 + 0.3, van.center[1])
    assert world.first_contact(np.array([beside, (beside[0] - 0.15, beside[1])]), 0.2)[1] == van.name
    assert world.first_contact(np.array([beside, (beside[0] - 0.05, beside[1])]), 0.2) is None
    canopy = next(o for o in world.occluders if o.texture == "foliage" and o.center[1] < 8.6)
    under = (canopy.center[0] - canopy.radius_m + 0.05, canopy.center[1] - 0.6)
    assert world.first_contact(np.array([under, (under[0], under[1] + 0.05)]), 0.01) is None  # raised: no contact
    inside_van = np.array([van.center, (van.center[0], 4.0)])  # a start already touching the van: ignored
    assert world.first_contact(inside_van, 0.2) is None


def test_unknown_sign_name_suggests_the_closest(world):
    with pytest.raises(KeyError, match="did you mean 'Lotteria'"):
        world.sign("Loteria")


# --- validation --------------------------------------------------------------------------------------------------

MINIMAL = {
    "name": "test street",
    "facades": [{"name": "shop_front", "start": [-5.0, 5.0], "end": [5.0, 5.0], "height_m": 6.0}],
    "signs": [{"name": "Shop", "text": "SHOP", "facade": "shop_front", "along_m": 5.0, "center_height_m": 2.5,
               "width_m": 2.0, "height_m": 0.5, "poi": True}],
    "walkable_area": [[-4, -1], [4, -1], [4, 3], [-4, 3]],
    "start_grid": {"origin": [-2.0, 0.0], "spacing_m": 1.0, "count_x": 5, "count_y": 2},
}


def write(tmp_path: Path, data: dict) -> Path:
    path = tmp_path / "world.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def edited(**changes) -> dict:
    data = copy.deepcopy(MINIMAL)
    for dotted, value in changes.items():
        *parents, last = dotted.split("__")
        node = data
        for p in parents:
            node = node[int(p)] if p.isdigit() else node[p]
        node[last] = value
    return data


def test_minimal_world_loads(tmp_path):
    w = load_world(write(tmp_path, MINIMAL))
    assert [s.name for s in w.pois()] == ["Shop"]
    assert w.sign("Shop").map_pose() == pytest.approx((0.0, 5.0, -math.pi / 2))


@pytest.mark.parametrize("changes, key, message", [
    ({"facades__0__heigth_m": 6.0}, "facades[0].heigth_m", "did you mean 'height_m'"),
    ({"start_grid__spacing": 1.0}, "start_grid.spacing", "did you mean 'spacing_m'"),
    ({"facades__0__height_m": "tall"}, "facades[0].height_m", "expected a number"),
    ({"start_grid__count_x": 2.5}, "start_grid.count_x", "expected a whole number"),
    ({"signs__0__poi": "yes"}, "signs[0].poi", "expected true or false"),
    ({"facades__0__height_m": -1.0}, "facades[0].height_m", "out of range"),
    ({"signs__0__width_m": 0.0}, "signs[0].width_m", "out of range"),
    ({"facades__0__texture": "bricks"}, "facades[0].texture", "did you mean 'brick'"),
    ({"signs__0__font": "FONT_HERSHEY_DUPLX"}, "signs[0].font", "did you mean 'FONT_HERSHEY_DUPLEX'"),
    ({"facades__0__start": [1.0]}, "facades[0].start", "expected 2 items, got 1"),
    ({"signs__0__background_bgr": [0, 300, 0]}, "signs[0].background_bgr[1]", "out of range: expected a value ≤ 255"),
])
def test_field_errors_name_the_key_and_say_what_is_expected(tmp_path, changes, key, message):
    with pytest.raises(ConfigError) as err:
        load_world(write(tmp_path, edited(**changes)))
    assert err.value.key == key
    assert message in str(err.value)
    assert str(tmp_path / "world.yaml") in str(err.value)


@pytest.mark.parametrize("changes, message", [
    ({"signs__0__facade": "shop_fron"}, "no facade of that name (did you mean 'shop_front'?)"),
    ({"signs__0__along_m": 9.5}, "leaves facade 'shop_front'"),
    ({"signs__0__center_height_m": 5.9}, "leaves facade 'shop_front'"),
    ({"walkable_area": [[0, 0], [1, 1]]}, "walkable_area"),
    ({"start_grid__count_x": 9}, "is not walkable"),
    ({"facades__0__end": [-5.0, 5.0]}, "apart"),
])
def test_cross_checks_explain_the_mistake(tmp_path, changes, message):
    with pytest.raises(ConfigError) as err:
        load_world(write(tmp_path, edited(**changes)))
    assert message in str(err.value)


def test_overlapping_signs_and_duplicate_names_are_refused(tmp_path):
    data = copy.deepcopy(MINIMAL)
    data["signs"].append({**data["signs"][0], "name": "Other", "along_m": 5.5})
    with pytest.raises(ConfigError, match="signs 'Shop' and 'Other' overlap"):
        load_world(write(tmp_path, data))
    data["signs"][1].update(name="Shop", along_m=8.0, width_m=1.0)
    with pytest.raises(ConfigError, match="duplicate name"):
        load_world(write(tmp_path, data))


def test_occluder_shape_needs_its_sizes(tmp_path):
    data = copy.deepcopy(MINIMAL)
    data["occluders"] = [{"name": "van", "shape": "box", "center": [0, 4], "length_m": 4.0, "z_max_m": 2.0}]
    with pytest.raises(ConfigError, match="a box needs length_m and width_m"):
        load_world(write(tmp_path, data))
    data["occluders"] = [{"name": "pole", "shape": "cylinder", "center": [0, 4], "radius_m": 0.1, "width_m": 1.0,
                          "z_max_m": 2.0}]
    with pytest.raises(ConfigError, match="width_m does not apply to a cylinder"):
        load_world(write(tmp_path, data))


def test_missing_file_and_bad_yaml_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_world(tmp_path / "nowhere.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("facades: [\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_world(bad)
