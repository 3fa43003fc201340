"""Default starts of a dry-run naming a POI: a seeded start-grid pose from which that POI is in view."""

from __future__ import annotations

import math

import pytest

from agent.app.dry_run import SimSetup
from agent.app.robot_config import DEFAULT_ROBOT_CONFIG, DEFAULT_WORLD, load_robot_config
from agent.app.sim_starts import start_in_view, view_pois
from agent.kernel.config_error import ConfigError
from mocks.mock_camera import camera_world_pose
from mocks.world import load_world


@pytest.fixture(scope="module")
def sim() -> SimSetup:
    return SimSetup.build(load_robot_config(DEFAULT_ROBOT_CONFIG), load_world(DEFAULT_WORLD))


@pytest.mark.parametrize("poi", ["CU", "Hugh Gimbap", "Paris Baguette"])
def test_the_start_sees_the_whole_sign_from_the_start_grid(sim, poi):
    start = start_in_view(sim, poi, seed=0)
    assert start[:2] in [tuple(n) for n in sim.world.start_nodes()]
    assert any(math.isclose(start[2], h) for h in sim.world.start_headings_rad())
    render = sim.renderer.render(*camera_world_pose(*start, sim.cfg.camera.mount), noise=False)
    view = next(s for s in render.signs if s.name == poi)  # the renderer's own account of what is visible
    assert view.visible_fraction >= 0.9
    x0, y0, x1, y1 = view.box
    assert 0 <= x0 < x1 <= sim.intrinsics.width and y1 - y0 >= sim.cfg.perception.min_text_height_px
    assert poi in view_pois(sim, start)  # and perception's text detector finds a box on it (the benchmark's test)


def test_the_start_is_seeded(sim):
    assert start_in_view(sim, "CU", seed=4) == start_in_view(sim, "CU", seed=4)
    assert len({start_in_view(sim, "CU", seed=s) for s in range(4)}) > 1


def test_a_poi_no_start_sees_is_one_clear_error(sim, monkeypatch):
    monkeypatch.setattr("agent.app.sim_starts.MAX_START_RANGE_M", 0.5)  # nothing on the grid is that near
    with pytest.raises(ConfigError) as err:
        start_in_view(sim, "CU", seed=0)
    assert "--start=X,Y,YAW_DEG" in str(err.value) and "CU" in str(err.value)


@pytest.mark.parametrize("seed", [0, 1])
def test_the_default_start_sees_the_poi_nearest_to_it(sim, seed):
    from agent.app.sim_starts import default_start_in_view

    start = default_start_in_view(sim, seed)
    nearest = min(sim.world.pois(), key=lambda s: math.hypot(s.x_m - start[0], s.y_m - start[1]))
    render = sim.renderer.render(*camera_world_pose(*start, sim.cfg.camera.mount), noise=False)
    assert next(s for s in render.signs if s.name == nearest.name).visible_fraction >= 0.9
