"""Builds the parts a robot config names: camera intrinsics, drivers, depth and normal sources, perception.

The one place that maps config choices to classes, so swapping a depth source or a base is a config change only.
Hardware SDKs and the simulator are imported lazily: a real robot never loads the simulator, and a dry-run never
needs depthai.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Iterable

from agent.config import RobotConfig
from agent.kernel.camera_config import PinholeCameraConfig
from agent.kernel.interfaces import Intrinsics
from agent.kernel.config_error import ConfigError


def camera_intrinsics(cfg: RobotConfig) -> Intrinsics:
    """Intrinsics from the config: explicit fx fy cx cy, a calibration file, or a field of view."""
    cam = cfg.camera
    if not isinstance(cam, PinholeCameraConfig):
        raise ConfigError(cfg.source, "camera.driver", cam.driver,
                          "no intrinsics in the config: this camera reads them from the device at connect")
    if cam.fx is not None:
        return Intrinsics(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy)
    if cam.calibration_file:
        from drivers.cameras.calibration import load_calibration

        intrinsics, _ = load_calibration(cfg.resolve(cam.calibration_file))
        if (intrinsics.width, intrinsics.height) != (cam.width, cam.height):
            raise ConfigError(cfg.source, "camera.calibration_file", cam.calibration_file,
                              f"calibrated for {intrinsics.width}x{intrinsics.height}, but camera.width/height "
                              f"are {cam.width}x{cam.height}")
        return intrinsics
    return Intrinsics.from_fov(cam.width, cam.height, math.radians(cam.hfov_deg))


def make_camera(cfg: RobotConfig):
    """The real camera driver the config names (not connected yet), from the registry of camera drivers."""
    from agent.app.devices import CAMERA_DRIVERS

    build = CAMERA_DRIVERS[cfg.camera.driver].build
    if build is None:
        raise ConfigError(cfg.source, "camera.driver", cfg.camera.driver,
                          "the simulated camera runs only under `gope dry-run`")
    return build(cfg.camera, cfg)


def make_base(cfg: RobotConfig, clock=None):
    """The real base driver the config names (not connected yet), from the one registry of base drivers."""
    from agent.app.devices import BASE_DRIVERS

    build = BASE_DRIVERS[cfg.base.driver].build
    if build is None:
        raise ConfigError(cfg.source, "base.driver", cfg.base.driver,
                          "the simulated base runs only under `gope dry-run`")
    return build(cfg.base, clock)


def make_depth_estimator(cfg: RobotConfig, *, simulated: bool, seed: int = 0):
    """The depth source of the config. `simulated`: the camera is the simulator's (its frames carry true depth)."""
    from agent.perception.depth import FrameDepth, OnnxMonocularDepth

    source = cfg.depth.source
    if source == "geometric":  # no model: vanishing lines, the ground under the camera's known height, board heights
        from agent.perception.geometric import GeometricDepth

        return GeometricDepth(cfg.camera.mount.z_m)
    if source in ("stereo", "sim"):
        if source == "sim" and not simulated:
            raise ConfigError(cfg.source, "depth.source", source, "'sim' depth exists only in the simulator; "
                                                                  "use 'monocular' or 'stereo' on a robot")
        return FrameDepth(name=source)
    mono = cfg.depth.monocular
    if mono.model:
        return OnnxMonocularDepth.from_config(mono, cfg.resolve(mono.model))
    if simulated:
        from mocks.sim_perception import SimMonocularDepth

        return SimMonocularDepth.from_config(cfg.depth.sim_error, mono.scale_m, seed)
    raise ConfigError(cfg.source, "depth.monocular.model", None,
                      "depth.source is 'monocular' but no model is configured: give your own ONNX depth model (none "
                      "is fetchable) or set depth.source: geometric")


def make_normal_estimator(cfg: RobotConfig, *, simulated: bool, seed: int = 0):
    """Per-pixel normals, or None to fit the facade from depth (the default)."""
    source = cfg.perception.normal_source
    if source == "fit":
        return None
    if source == "sim":
        if not simulated:
            raise ConfigError(cfg.source, "perception.normal_source", source, "'sim' exists only in the simulator")
        from mocks.sim_perception import SimNormalNet

        return SimNormalNet.from_config(cfg.depth.sim_error, seed)
    if not cfg.perception.normal_model:
        raise ConfigError(cfg.source, "perception.normal_model", None, "normal_source 'model' needs a model path")
    from agent.perception.depth import OnnxNormals

    return OnnxNormals(cfg.resolve(cfg.perception.normal_model))


def make_perception(cfg: RobotConfig, *, simulated: bool, seed: int = 0, known_names: Iterable[str] | None = None):
    """Perception with the config's depth and normal sources; model paths resolved against the config file.
    `known_names` (default: the config's POIs' texts) are the names matching tells apart."""
    from agent.perception.pipeline import Perception

    p = cfg.perception
    if p.model_dir:
        p = replace(p, model_dir=str(cfg.resolve(p.model_dir)))
    models = {name: cfg.resolve(path) for name, path in
              (("det", p.det_model), ("rec", p.rec_model), ("embedding", p.embedding_model)) if path}
    fallback, vanishing = None, None
    if cfg.depth.source != "geometric" and (cfg.depth.fallback == "geometric" or p.vanishing_normals):
        from agent.perception.geometric import GeometricDepth

        geometric = GeometricDepth(cfg.camera.mount.z_m)
        fallback = geometric if cfg.depth.fallback == "geometric" else None
        vanishing = geometric if p.vanishing_normals and p.normal_source == "fit" else None
    return Perception(p, cfg.agent.accept_score, depth=make_depth_estimator(cfg, simulated=simulated, seed=seed),
                      normals=make_normal_estimator(cfg, simulated=simulated, seed=seed), models=models,
                      fallback=fallback, fallback_below=cfg.depth.fallback_below, cross_check=cfg.depth.cross_check,
                      vanishing=vanishing,
                      known_names=[poi.text for poi in cfg.pois] if known_names is None else known_names)
