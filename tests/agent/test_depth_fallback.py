"""`depth.fallback: geometric`: where the configured network cannot measure the sign, geometry does.

A real ONNX network (a 1x1 convolution built with onnx.helper) that says "no depth" everywhere, run by onnxruntime
on a rendered frame of the small street; the truth is the renderer's.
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
