"""Every number of a robot config has a physical range, and a check across keys names the key it is about."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterator

import pytest
import yaml

from agent.app.robot_config import DEFAULT_ROBOT_CONFIG, ROBOT_CONFIG_DIR, load_robot_config, robot_config_schema
from agent.kernel.config_error import ConfigError


def _numbers(node: Any, path: str) -> Iterator[tuple[str, dict]]:
    if isinstance(node, dict):
        if node.get("type") in ("number", "integer") and "enum" not in node:
            yield path, node
        for key, child in node.items():
            yield from _numbers(child, f"{path}/{key}")
    elif isinstance(node, list):
        for i, child in enumerate(node):
            yield from _numbers(child, f"{path}[{i}]")


def test_every_number_of_a_robot_config_has_an_upper_bound():
    """1e300 anywhere is a typo. The one exception: a V4L2 device index (`camera.device: 0` for /dev/video0)."""
    numbers = list(_numbers(robot_config_schema(), ""))
    unbounded = [path for path, n in numbers if not {"maximum", "exclusiveMaximum"} & n.keys()]
    assert len(numbers) > 60 and unbounded == ["/$defs/OpenCVCameraConfig/properties/device/anyOf[1]"], unbounded


def _refused(tmp_path: Path, robot: str, edit) -> str:
    data = yaml.safe_load((ROBOT_CONFIG_DIR / f"{robot}.yaml").read_text())
    edit(data)
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as info:
        load_robot_config(path)
    assert len(str(info.value).splitlines()) == 1, str(info.value)
    return str(info.value).removeprefix(f"{path}: ")


@pytest.mark.parametrize("robot, edit, message", [
    ("turtlebot3_burger", lambda d: d["camera"].update(fx=1e300),
     "camera.fx = 1e+300: out of range: expected a value ≤ 100000"),
    ("turtlebot3_burger", lambda d: d["camera"].update(cx=640.5),
     "camera.cx = 640.5: the principal point lies in the image: expected at most the width 640"),
    ("turtlebot3_burger", lambda d: d["camera"].update(cy=9000.0), "camera.cy = 9000.0: out of range"),
    ("turtlebot3_burger", lambda d: d["camera"].pop("fy"), "camera.fy: give all of fx, fy, cx, cy, or none of them"),
    ("turtlebot3_burger", lambda d: d["camera"].update(hfov_deg=70.0),
     "camera.hfov_deg: give the camera's intrinsics one way: fx, fy, cx, cy, or calibration_file, or hfov_deg "
     "(found fx, fy, cx, cy and hfov_deg)"),
    ("sim", lambda d: d["camera"].update(width=100_000), "camera.width = 100000: out of range"),
    ("sim", lambda d: d["depth"]["monocular"].update(scale_m=1e6),
     "depth.monocular.scale_m = 1000000.0: out of range: expected a value ≤ 1000"),
    ("sim", lambda d: d["depth"]["monocular"].update(inverse_shift=-1e9), "depth.monocular.inverse_shift"),
    ("sim", lambda d: d["depth"]["monocular"].update(input_std=[0.2, 0.0, 0.2]),
     "depth.monocular.input_std[1] = 0.0: out of range: expected a value > 0"),
    ("sim", lambda d: d["depth"]["monocular"].update(input_mean=[0.5, 127.0, 0.5]),
     "depth.monocular.input_mean[1] = 127.0: out of range: expected a value ≤ 1"),
    ("sim", lambda d: d["depth"].update(sim_error={"spatial_scale_px": 1e300}), "depth.sim_error.spatial_scale_px"),
    ("sim", lambda d: d.setdefault("perception", {}).update(detection_scales=[]),
     "perception.detection_scales: expected at least one scale"),
    ("sim", lambda d: d.setdefault("perception", {}).update(detection_scales=[1.0, 8.0]),
     "perception.detection_scales[1] = 8.0: out of range: expected a value ≤ 4"),
    ("sim", lambda d: d.update(pois=[{"name": "A", "text": "A", "map_pose": {"x_m": 1e300, "y_m": 0, "yaw_deg": 0}}]),
     "pois[0].map_pose.x_m = 1e+300: out of range"),
    ("sim", lambda d: d.update(pois=[{"name": "A", "text": "A"}, {"name": "A", "text": "B"}]),
     "pois: duplicate POI name(s) 'A'"),
    ("create2_oak", lambda d: d["base"].update(max_linear_m_s=0.7),
     "base.max_linear_m_s = 0.7: the Create 2 drives its wheels at most 0.5 m/s (Drive Direct)"),
])
def test_a_value_out_of_its_range_is_named_with_its_key(tmp_path, robot, edit, message):
    assert _refused(tmp_path, robot, edit).startswith(message)


def test_the_principal_point_may_lie_on_the_image_edge(tmp_path):
    data = yaml.safe_load((ROBOT_CONFIG_DIR / "turtlebot3_burger.yaml").read_text())
    data["camera"].update(cx=640.0, cy=0.0)
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data))
    assert load_robot_config(path).camera.cx == 640.0
    assert load_robot_config(DEFAULT_ROBOT_CONFIG).depth.monocular.input_std == (0.5, 0.5, 0.5)
