"""`depth.fallback: geometric`: where the configured network cannot measure the sign, geometry does; with
`depth.cross_check`, geometry also checks a confident network's scale.

A real ONNX network (a 1x1 convolution built with onnx.helper) that says "no depth" (or a constant) everywhere, run
by onnxruntime on a rendered frame of the small street; the truth is the renderer's.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from agent.app.assembly import camera_intrinsics, make_perception
from agent.app.robot_config import DEFAULT_ROBOT_CONFIG, load_robot_config
from agent.config import MonocularDepthConfig
from agent.kernel.interfaces import Frame
from agent.perception.matching import PoiSpec
from mocks.mock_camera import camera_world_pose
from mocks.renderer import Renderer
from mocks.sign_templates import sign_templates
from mocks.world import load_world
from tests.onnx_models import constant_depth_model

TINY_WORLD = Path(__file__).resolve().parent.parent / "fixtures" / "tiny_street.yaml"
START = (2.0, 1.0, math.radians(60))


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    root = tmp_path_factory.mktemp("fallback")
    model = root / "no_depth.onnx"
    constant_depth_model(model, 0.0)  # metric output 0: the depth reader keeps no pixel
    sim_cfg = load_robot_config(DEFAULT_ROBOT_CONFIG)
    world, intr = load_world(TINY_WORLD), camera_intrinsics(sim_cfg)
    renderer = Renderer(world, intr)
    render = renderer.render(*camera_world_pose(*START, sim_cfg.camera.mount))
    frame = Frame(render.color, intr, 0.0)  # a colour-only camera
    sign = world.sign("CU")
    poi = PoiSpec("CU", sign.text, sign_templates(world, renderer, "CU"), sign.height_m)
    cfg = sim_cfg.with_overrides(depth_source="monocular")
    cfg = dataclasses.replace(cfg, depth=dataclasses.replace(
        cfg.depth, monocular=MonocularDepthConfig(model=str(model), output="metric")))
    return cfg, frame, poi, render.sign("CU").center_z_depth_m


def test_without_a_fallback_the_sign_is_matched_but_not_measured(scene):
    cfg, frame, poi, _ = scene
    sighting = make_perception(cfg, simulated=False).observe(frame, poi)
    assert sighting.found and sighting.observation is None
    assert "depth" in sighting.reason


def test_with_the_geometric_fallback_the_sign_is_measured_by_its_lines_and_board(scene):
    cfg, frame, poi, true_z = scene
    cfg = dataclasses.replace(cfg, depth=dataclasses.replace(cfg.depth, fallback="geometric"))
    sighting = make_perception(cfg, simulated=False).observe(frame, poi)
    assert sighting.found and sighting.observation is not None, sighting.reason
    assert sighting.scale_cue in ("board", "board+ground") and sighting.normal_method == "vanishing"
    assert "fell_back_from" in sighting.details and "monocular" in sighting.details["fell_back_from"]
    assert sighting.observation.z_depth == pytest.approx(true_z, rel=0.1)


@pytest.fixture(scope="module")
def wrong_scale(scene, tmp_path_factory):
    """The same frame and network, but the network is confident and wrong: 3 m everywhere (a flat wall facing
    the camera, a measurement with full confidence)."""
    cfg, frame, poi, true_z = scene
    model = tmp_path_factory.mktemp("wrong_scale") / "three_metres.onnx"
    constant_depth_model(model, 3.0)
    depth = dataclasses.replace(cfg.depth, fallback="geometric",
                                monocular=dataclasses.replace(cfg.depth.monocular, model=str(model)))
    return dataclasses.replace(cfg, depth=depth), frame, poi, true_z


def test_a_confident_wrong_scale_passes_without_the_cross_check(wrong_scale):
    cfg, frame, poi, true_z = wrong_scale
    sighting = make_perception(cfg, simulated=False).observe(frame, poi)
    assert sighting.observation.z_depth == pytest.approx(3.0, rel=0.01) and true_z > 5.0
    assert "fell_back_from" not in sighting.details


def test_the_cross_check_replaces_a_scale_geometry_disagrees_with(wrong_scale):
    cfg, frame, poi, true_z = wrong_scale
    cfg = dataclasses.replace(cfg, depth=dataclasses.replace(cfg.depth, cross_check=0.25))
    sighting = make_perception(cfg, simulated=False).observe(frame, poi)
    assert sighting.observation.z_depth == pytest.approx(true_z, rel=0.1)
    check = sighting.details["cross_check"]
    assert check["z_depth_m"] == pytest.approx(3.0, rel=0.01) and check["geometric_z_depth_m"] == pytest.approx(
        sighting.observation.z_depth)
    assert "monocular: z-depth 3.00 m" in sighting.details["fell_back_from"]


def test_a_cross_check_without_the_geometric_fallback_is_refused():
    from agent.config import DepthConfig
    from agent.kernel.config_error import ConfigError

    with pytest.raises((ConfigError, ValueError), match="cross_check.*depth.fallback: geometric"):
        DepthConfig(source="monocular", cross_check=0.25)


def test_a_scale_geometry_agrees_with_is_kept(scene, tmp_path):
    cfg, frame, poi, true_z = scene
    model = tmp_path / "right_scale.onnx"
    constant_depth_model(model, 1.05 * true_z)
    cfg = dataclasses.replace(cfg, depth=dataclasses.replace(
        cfg.depth, fallback="geometric", cross_check=0.25,
        monocular=dataclasses.replace(cfg.depth.monocular, model=str(model))))
    sighting = make_perception(cfg, simulated=False).observe(frame, poi)
    assert sighting.observation.z_depth == pytest.approx(1.05 * true_z, rel=0.01)
    assert "fell_back_from" not in sighting.details
    assert sighting.details["cross_check"]["geometric_z_depth_m"] == pytest.approx(true_z, rel=0.1)
