"""The texture atlas holds any world the validator accepts: a world with more texture than one atlas has room for
is drawn at half, quarter, ... resolution (cv2.remap samples at most 32766 px a side), the shipped street at full
resolution, as before."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from agent.app.robot_config import DEFAULT_WORLD
from agent.kernel.config_error import ConfigError
from agent.kernel.interfaces import Intrinsics
from mocks import renderer as rd
from mocks import textures as tx
from mocks.world import MAX_FACADE_LENGTH_M, MAX_GROUND_ZONES, World, load_world, world_from_data

K = Intrinsics.from_fov(320, 240, math.radians(70))
MAX_FACADE_HEIGHT_M = 200.0  # Facade.height_m's bound in mocks/world.py


def street(facades: int, length_m: float, height_m: float, zones: int = 0, sign_width_m: float = 1.6) -> World:
    """`facades` facades side by side along y = 6, facing the origin, rows of ten behind each other; a POI on the
    first, `zones` ground zones behind them."""
    rows = [{"name": f"f{i}", "start": [(i % 10) * length_m, 6.0 + i // 10], "end": [(i % 10 + 1) * length_m,
                                                                                     6.0 + i // 10],
             "height_m": height_m, "texture": ("brick", "plaster", "glass")[i % 3]} for i in range(facades)]
    return world_from_data({
        "name": "big street",
        "facades": rows,
        "signs": [{"name": "Shop", "text": "SHOP", "facade": "f0", "along_m": length_m / 2, "center_height_m": 2.6,
                   "width_m": sign_width_m, "height_m": 0.6, "poi": True}],
        "ground": {"zones": [{"texture": "pavers", "x_min_m": i, "y_min_m": -9.0, "x_max_m": i + 1.0, "y_max_m": -8.0}
                             for i in range(zones)]},
        "walkable_area": [[-1, -1], [1, -1], [1, 1], [-1, 1]],
        "start_grid": {"origin": [0.0, 0.0], "spacing_m": 1.0, "count_x": 1, "count_y": 1},
    }, "test")


def texture_scale(world: World) -> float:
    """The resolution the renderer draws the world's textures at, found without drawing them."""
    ground = rd._ground_block(world, 1.0)[0]
    sky = tx.sky_strip((0, 0, 0), (0, 0, 0), rd.SKY_ROWS, rd.SKY_MAX_TAN)
    builder = rd._SceneBuilder(world, tuple(world.all_signs()))
    return builder.texture_scale([(im.shape[1], im.shape[0]) for im in (ground, sky)])


def test_the_shipped_street_is_drawn_at_full_resolution():
    assert texture_scale(load_world(DEFAULT_WORLD)) == 1.0


def test_a_world_at_the_validators_limits_fits_one_atlas():
    """Four hundred facades 80 m long and 200 m high, a sign 50 m wide (wider than the atlas at 256 px/m) and the
    most ground zones: far more than 32766 x 8192 px at full resolution."""
    world = street(400, MAX_FACADE_LENGTH_M, MAX_FACADE_HEIGHT_M, zones=MAX_GROUND_ZONES, sign_width_m=50.0)
    scale = texture_scale(world)
    assert scale == 1 / 32
    chains = [tx.mip_sizes(*tx.texture_size(MAX_FACADE_LENGTH_M, MAX_FACADE_HEIGHT_M, rd.FACADE_PX_PER_M * scale))]
    assert tx.TextureAtlas.fits(chains * 400) and not tx.TextureAtlas.fits(
        [tx.mip_sizes(*tx.texture_size(MAX_FACADE_LENGTH_M, MAX_FACADE_HEIGHT_M, rd.FACADE_PX_PER_M * scale * 2))]
        * 400)


def test_one_sign_wider_than_the_atlas_halves_the_resolution():
    assert texture_scale(street(1, 40.0, 4.0, sign_width_m=32.0)) == 0.5  # 8192 px at 256 px/m


def test_more_ground_zones_than_the_atlas_holds_are_refused():
    with pytest.raises(ConfigError, match=rf"test: ground\.zones: {MAX_GROUND_ZONES + 1} zones: expected at most"):
        street(1, 10.0, 4.0, zones=MAX_GROUND_ZONES + 1)


def test_textures_that_do_not_fit_at_any_resolution_are_a_clear_error():
    with pytest.raises(ValueError, match=r"textures \(2\) need an atlas 40004 px tall, more than OpenCV samples"):
        tx.fitting_scale(lambda scale: [[(4, 40_000)], tx.mip_sizes(*tx.texture_size(1.0, 1.0, 96 * scale))])


def _renderer(world: World) -> rd.Renderer:
    rd._prepare.cache_clear()  # one scene per world and process: this one is drawn under the atlas size in force
    return rd.Renderer(world, K, cache_scene=False)


def test_a_world_too_large_for_the_atlas_renders_the_same_geometry_with_coarser_textures(monkeypatch):
    world = street(3, 20.0, 10.0)
    full = _renderer(world).render(10.0, 0.0, 1.0, math.pi / 2, noise=False)
    monkeypatch.setattr(tx, "MAX_ATLAS_SIDE", 1024)  # three 20 x 10 m facades at 96 px/m need 1700 px
    assert texture_scale(world) == 0.5
    renderer = _renderer(world)
    coarse = renderer.render(10.0, 0.0, 1.0, math.pi / 2, noise=False)
    rd._prepare.cache_clear()
    assert renderer._scene.atlas.shape[0] <= 1024
    assert np.array_equal(full.depth_m, coarse.depth_m) and np.array_equal(full.normals, coarse.normals)
    assert [(s.name, s.box) for s in full.signs] == [(s.name, s.box) for s in coarse.signs] == [
        ("Shop", full.sign("Shop").box)]
    x0, y0, x1, y1 = full.sign("Shop").box
    inside = np.s_[y0 + 2:y1 - 2, x0 + 2:x1 - 2]  # its edge pixels are blurred with the facade behind
    board = np.abs(full.color[inside].astype(float) - coarse.color[inside])
    assert board.mean() < 4  # a sign has no random detail: the same board, from a coarser texture
    # the ground keeps its resolution (its band is not scaled), only its place in the atlas (float rounding)
    ground = cv2.erode((full.normals[..., 1] == -1).astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    asphalt = np.abs(full.color[ground].astype(int) - coarse.color[ground])
    assert ground.sum() > 0.3 * ground.size and asphalt.max() <= 2 and asphalt.mean() < 0.05


@pytest.mark.slow
def test_a_world_of_the_tallest_facades_renders():
    """Three facades at the validator's limits (80 m x 200 m, 147 Mpx each at 96 px/m) and the most ground
    zones (17 028 px of ground texture): drawn at a quarter of the resolution, the POI in view."""
    world = street(3, MAX_FACADE_LENGTH_M, MAX_FACADE_HEIGHT_M, zones=MAX_GROUND_ZONES)
    assert texture_scale(world) == 0.25
    render = _renderer(world).render(MAX_FACADE_LENGTH_M / 2, 0.0, 1.0, math.pi / 2, noise=False)
    rd._prepare.cache_clear()
    assert render.sign("Shop") is not None and render.color.std() > 5
