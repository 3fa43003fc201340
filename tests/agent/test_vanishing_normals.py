"""A facade normal fitted to stereo depth gets a rival from the facade's own lines (`perception.vanishing_normals`):
the surer of the two is kept, the depth stays the depth map's.

Rendered views of the second street's Cinema (lettering straight on plain plaster, next to an inside corner: stereo
matches little on it) and of a brick facade's board, with stereo matching on the rendered pair; the truth is the
world file's facade normal.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from agent.kernel.interfaces import Frame, Intrinsics
from agent.perception.geometric import GeometricDepth
from agent.perception.measure import measure_poi
from configs import WORLD_DIR
from tests.agent.test_facade_planes import _error_deg

INTR = Intrinsics.from_fov(640, 480, math.radians(70))
CAMERA_HEIGHT_M = 1.0


@pytest.fixture(scope="module")
def street():
    from mocks.renderer import Renderer
    from mocks.stereo import StereoMatcher
    from mocks.world import load_world

    world = load_world(WORLD_DIR / "arcade_sim.yaml")
    return world, Renderer(world, INTR, seed=0), StereoMatcher(INTR, 0.075)


def _stereo_view(street, name: str, distance_m: float, angle_deg: float, frame_index: int):
    """A stereo frame from `distance_m` along a ray `angle_deg` off the sign's normal, the sign's box and its
    facade's true normal in the camera's top view."""
    world, renderer, matcher = street
    sign = world.sign(name)
    heading = sign.normal_yaw_rad + math.radians(angle_deg)
    x, y = sign.x_m + distance_m * math.cos(heading), sign.y_m + distance_m * math.sin(heading)
    yaw = heading + math.pi
    render, right = renderer.render_stereo(x, y, CAMERA_HEIGHT_M, yaw, baseline_m=matcher.baseline_m,
                                           frame_index=frame_index)
    view = render.sign(name)
    assert view is not None and view.visible_fraction > 0.9
    c, s = math.cos(yaw), math.sin(yaw)
    truth = np.array([c * sign.normal[0] + s * sign.normal[1], -s * sign.normal[0] + c * sign.normal[1]])
    frame = Frame(render.color, INTR, 0.0, depth_m=matcher.depth(render.color, right))
    return frame, view.quad.astype(np.float32), truth


def _both(frame: Frame, quad: np.ndarray):
    lines = functools.partial(GeometricDepth(CAMERA_HEIGHT_M).facade_normal, frame)
    fitted = measure_poi(frame.color, frame.depth_m, INTR, quad)
    kept = measure_poi(frame.color, frame.depth_m, INTR, quad, vanishing=lines)
    return fitted, kept


# Cinema from 9 m (its viewpoint is 7.6 m out), square on and 10 degrees to either side, two noise draws each
CINEMA_VIEWS = [(angle, index) for angle in (-10, 0, 10) for index in (1, 2)]


@pytest.mark.parametrize("angle, index", CINEMA_VIEWS)
def test_lettering_on_plaster_takes_the_lines_normal(street, angle, index):
    frame, quad, truth = _stereo_view(street, "Cinema", 9.0, angle, index)
    fitted, kept = _both(frame, quad)
    assert kept.normal_method == "vanishing" and kept.normal_confidence > fitted.normal_confidence
    assert kept.details["fitted_normal_confidence"] == fitted.normal_confidence
    assert _error_deg(kept.observation.normal, truth) < 3.0  # square on, the lines are parallel: 2.5 degrees
    assert kept.observation.z_depth == fitted.observation.z_depth  # the depth map's, not a geometric scale


def test_over_the_views_the_kept_normal_errs_less_than_the_fit(street):
    """Measured: the fit 4-19 degrees off, the kept normal 0.4-2.5."""
    errors = {"fit": [], "kept": []}
    for angle, index in CINEMA_VIEWS:
        frame, quad, truth = _stereo_view(street, "Cinema", 9.0, angle, index)
        fitted, kept = _both(frame, quad)
        errors["fit"].append(_error_deg(fitted.observation.normal, truth))
        errors["kept"].append(_error_deg(kept.observation.normal, truth))
    assert np.mean(errors["kept"]) < np.mean(errors["fit"]) / 4 and max(errors["kept"]) < 3.0, errors


def test_a_surer_fit_is_kept(street):
    """A board on a textured shopfront from 5 m, square on: stereo has texture to match, and its fit (confidence
    0.98) is surer than the lines: it stands, untouched."""
    frame, quad, truth = _stereo_view(street, "Morning Bakery", 5.0, 0, 1)
    fitted, kept = _both(frame, quad)
    assert kept.normal_method == "fit" and kept.observation == fitted.observation
    assert "fitted_normal_confidence" not in kept.details
    assert _error_deg(kept.observation.normal, truth) < 3.0


def test_vanishing_normals_without_a_fitted_normal_are_refused():
    from agent.config import PerceptionConfig
    from agent.kernel.config_error import ConfigError

    assert PerceptionConfig(vanishing_normals=True).normal_source == "fit"
    with pytest.raises(ConfigError, match="vanishing_normals.*normal_source model"):
        PerceptionConfig(vanishing_normals=True, normal_source="model", normal_model="normals.onnx")


def test_the_benchmark_gives_the_lines_only_to_variants_that_fit_their_normals():
    from agent.app.eval.bench import select_variants
    from agent.app.robot_config import DEFAULT_ROBOT_CONFIG, load_robot_config

    cfg = load_robot_config(DEFAULT_ROBOT_CONFIG)
    assert cfg.perception.vanishing_normals  # the simulated robot ships with them
    variants = {v.key: v.robot_config(cfg).perception for v in select_variants("both", None, False)}
    assert variants["exact/stereo"].vanishing_normals
    assert not variants["exact/monocular"].vanishing_normals and not variants["paper/monocular"].vanishing_normals
