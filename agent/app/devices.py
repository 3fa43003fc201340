"""The registries of devices: a `camera.driver` / `base.driver` name -> its config section, how to build the
driver, how to probe it.

`gope run`, `gope dry-run --base ...` and `gope hw` all dispatch here; a config file's `camera:` and `base:` sections
are the tagged unions of the registered config classes (agent/app/robot_config.py), so adding a device is one entry.
Builders and probes import their driver lazily: `gope config check` never loads a hardware SDK.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Callable, NamedTuple

from drivers.bases.create2_config import Create2BaseConfig
from drivers.bases.dynamixel_config import DynamixelBaseConfig
from drivers.cameras.oak_config import OakCameraConfig
from drivers.cameras.opencv_config import OpenCVCameraConfig
from mocks.mock_base_config import MockBaseConfig
from mocks.mock_camera_config import SimCameraConfig

if TYPE_CHECKING:  # (the ports are imported with the drivers, when one is built or probed)
    from agent.kernel.clock import Clock
    from agent.kernel.interfaces import Camera, DifferentialBase

PROBE_IDS = range(0, 10)  # pinged besides the configured ids: finds servos whose id was never changed or mixed up


class BaseDriver(NamedTuple):
    config: type
    build: Callable[[Any, Clock | None], DifferentialBase] | None  # None: runs only inside the simulator
    probe: Callable[[Any], dict[str, Any]] | None  # looks, never moves
    # (config, clock, start pose) -> the emulated hardware a dry-run drives this driver on (mocks/hil.py)
    emulate: Callable[[Any, Clock, tuple[float, float, float]], Any] | None = None
    example: str | None = None  # a shipped robot config with this base, lent to `gope dry-run --base`


def _build_dynamixel(cfg: DynamixelBaseConfig, clock: Clock | None) -> DifferentialBase:
    from drivers.bases.dynamixel import DynamixelBase

    return DynamixelBase.from_config(cfg, clock)


def _probe_dynamixel(cfg: DynamixelBaseConfig) -> dict[str, Any]:
    from agent.kernel.interfaces import DeviceError
    from drivers.bases.dynamixel import probe

    expected = {cfg.left_id, cfg.right_id}
    try:
        found = probe(cfg.port, cfg.baud, ids=sorted(set(PROBE_IDS) | expected))
    except DeviceError as exc:
        return {"driver": "dynamixel", "port": cfg.port, "error": str(exc), "servos": []}
    servos = [{"id": i, "model_number": n, "model": name} for i, n, name in found]
    missing = sorted(expected - {s["id"] for s in servos})
    wrong = [s["id"] for s in servos if s["id"] in expected and s["model"] != cfg.model]
    return {"driver": "dynamixel", "port": cfg.port, "baud": cfg.baud, "model": cfg.model, "servos": servos,
            "missing_ids": missing, "wrong_model_ids": wrong}


def _build_create2(cfg: Create2BaseConfig, clock: Clock | None) -> DifferentialBase:
    from drivers.bases.create2 import Create2Base

    return Create2Base.from_config(cfg, clock)


def _probe_create2(cfg: Create2BaseConfig) -> dict[str, Any]:
    from agent.kernel.interfaces import DeviceError
    from drivers.bases.create2 import probe

    try:
        return {"driver": "create2", "port": cfg.port, **probe(cfg.port, cfg.baud)}
    except DeviceError as exc:
        return {"driver": "create2", "port": cfg.port, "error": str(exc)}


def _emulate_dynamixel(cfg: DynamixelBaseConfig, clock: Clock, start_pose):
    from mocks.hil import EmulatedDynamixelBase

    return EmulatedDynamixelBase(cfg, clock, start_pose)


def _emulate_create2(cfg: Create2BaseConfig, clock: Clock, start_pose):
    from mocks.hil import EmulatedCreate2

    return EmulatedCreate2(cfg, clock, start_pose)


BASE_DRIVERS: dict[str, BaseDriver] = {
    "sim": BaseDriver(MockBaseConfig, None, None),
    "dynamixel": BaseDriver(DynamixelBaseConfig, _build_dynamixel, _probe_dynamixel, _emulate_dynamixel,
                            "turtlebot3_burger.yaml"),
    "create2": BaseDriver(Create2BaseConfig, _build_create2, _probe_create2, _emulate_create2, "create2_oak.yaml"),
}


class CameraDriver(NamedTuple):
    config: type
    build: Callable[[Any, Any], Camera] | None  # (camera section, robot config) -> driver; None: simulator only


def _build_opencv(cam: OpenCVCameraConfig, robot) -> Camera:
    from drivers.cameras.opencv import OpenCVCamera

    return OpenCVCamera.from_config(cam, robot.resolve("."))


def _build_oak(cam: OakCameraConfig, robot) -> Camera:
    from drivers.cameras.oak import OakCamera

    return OakCamera.from_config(cam, stereo=robot.depth.source == "stereo")


CAMERA_DRIVERS: dict[str, CameraDriver] = {
    "sim": CameraDriver(SimCameraConfig, None),
    "opencv": CameraDriver(OpenCVCameraConfig, _build_opencv),
    "oak": CameraDriver(OakCameraConfig, _build_oak),
}
