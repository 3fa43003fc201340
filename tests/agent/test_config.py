"""Robot configs: the shipped ones load, and every kind of mistake gets one message naming file, key and value."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from agent.kernel.config_error import ConfigError

from agent.app.robot_config import DEFAULT_ROBOT_CONFIG, ROBOT_CONFIG_DIR, load_robot_config

SHIPPED = sorted(ROBOT_CONFIG_DIR.glob("*.yaml"))


def test_three_robots_are_shipped():
    assert {p.stem for p in SHIPPED} >= {"sim", "turtlebot3_burger", "create2_oak"}


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_configs_load(path):
    cfg = load_robot_config(path)
    assert cfg.base.wheel_radius_m > 0 and cfg.base.wheel_separation_m > 0
    assert cfg.source == str(path)


def test_robot_constants_match_the_hardware():
    tb3 = load_robot_config(ROBOT_CONFIG_DIR / "turtlebot3_burger.yaml")
    assert (tb3.base.driver, tb3.base.model) == ("dynamixel", "XL430-W250")
    assert (tb3.base.wheel_radius_m, tb3.base.wheel_separation_m) == (0.033, 0.160)
    # TurtleBot3's 0.22 m/s needs more than the XL430-W250's factory Velocity Limit (265 x 0.229 rpm = 6.35 rad/s
    # on 33 mm wheels is 0.2097 m/s), which the driver refuses at connect: the config stays below it.
    assert (tb3.base.max_linear_m_s, tb3.base.max_angular_rad_s) == (0.2, 2.84)
    assert tb3.base.max_wheel_rad_s <= 265 * 0.229 * 2 * math.pi / 60
    c2 = load_robot_config(ROBOT_CONFIG_DIR / "create2_oak.yaml")
    assert c2.base.driver == "create2" and math.isclose(2 * c2.base.wheel_radius_m, 0.072)  # the OI spec's
    assert c2.base.wheel_separation_m == 0.235
    assert (c2.camera.driver, c2.depth.source) == ("oak", "stereo")
    sim = load_robot_config(DEFAULT_ROBOT_CONFIG)
    assert sim.depth.monocular.scale_m == 19.2 and sim.planner.optimal_ratio == 0.10


def _write_variant(tmp_path: Path, edit) -> Path:
    data = yaml.safe_load(DEFAULT_ROBOT_CONFIG.read_text())
    edit(data)
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("edit, key, words", [
    (lambda d: d["base"].update(wheel_radus_m=0.05), "base.wheel_radus_m", "did you mean 'wheel_radius_m'"),
    (lambda d: d["base"].update(left_id=1), "base.left_id", "not a key of the sim driver"),
    (lambda d: d["base"].update(driver="dynamixl"), "base.driver", "did you mean 'dynamixel'"),
    (lambda d: d["base"].pop("driver"), "base.driver", "missing key: expected one of 'sim', 'dynamixel'"),
    (lambda d: d["base"].update(wheel_radius_m="big"), "base.wheel_radius_m", "expected a number"),
    (lambda d: d["base"].update(wheel_radius_m=-0.05), "base.wheel_radius_m", "out of range"),
    (lambda d: d["base"].pop("wheel_separation_m"), "base.wheel_separation_m", "missing key"),
    (lambda d: d["planner"].update(method="exakt"), "planner.method", "did you mean 'exact'"),
    (lambda d: d["depth"].update(source="lidar"), "depth.source", "one of 'monocular', 'stereo', 'sim'"),
    (lambda d: d["camera"]["mount"].update(yaw_deg=400), "camera.mount.yaw_deg", "out of range"),
    (lambda d: d["executor"].update(slip_cycles=2.5), "executor.slip_cycles", "whole number"),
    (lambda d: d.update(pois=[{"name": "A", "text": "A"}, {"name": "A", "text": "B"}]), "pois",
     "duplicate POI"),
])
def test_bad_configs_name_file_key_value(tmp_path, edit, key, words):
    path = _write_variant(tmp_path, edit)
    with pytest.raises(ConfigError) as info:
        load_robot_config(path)
    message = str(info.value)
    assert message.startswith(str(path)), message
    assert key in message and words in message, message


@pytest.mark.parametrize("robot, edit, key, words", [
    ("create2_oak", lambda b: b.update(left_id=1), "base.left_id", "not a key of the create2 driver"),
    ("create2_oak", lambda b: b.update(ticks_per_rev=4096), "base.ticks_per_rev", "not a key of the create2"),
    ("create2_oak", lambda b: b.update(model="XM430-W350"), "base.model", "not a key of the create2 driver"),
    ("create2_oak", lambda b: b.update(baud=57600), "base.baud", "one of 115200, 19200"),
    ("create2_oak", lambda b: b.update(max_linear_m_s=0.7), "base", "at most 0.5 m/s"),
    ("turtlebot3_burger", lambda b: b.update(baud=1_000_001), "base.baud", "did you mean '1000000'"),
    ("turtlebot3_burger", lambda b: b.update(ticks_per_rev=1000), "base.ticks_per_rev", "not a key of the dyn"),
    ("turtlebot3_burger", lambda b: b.update(watchdog_ms=110), "base.watchdog_ms", "multiple of 20"),
    ("turtlebot3_burger", lambda b: b.update(watchdog_ms=0), "base.watchdog_ms", "out of range"),
    ("turtlebot3_burger", lambda b: b.update(right_id=1), "base.right_id", "must differ"),
    ("turtlebot3_burger", lambda b: b.pop("port"), "base.port", "missing key"),
    ("turtlebot3_burger", lambda b: b.update(model="XL320"), "base.model", "one of 'XL430-W250'"),
])
def test_a_base_section_holds_only_its_own_drivers_keys_each_validated(tmp_path, robot, edit, key, words):
    data = yaml.safe_load((ROBOT_CONFIG_DIR / f"{robot}.yaml").read_text())
    edit(data["base"])
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as info:
        load_robot_config(path)
    message = str(info.value)
    assert message.startswith(f"{path}: {key}") and words in message, message


def test_yaml_syntax_error_names_the_line(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("name: x\ncamera: [unclosed\n")
    with pytest.raises(ConfigError, match=r"not valid YAML .* line \d+"):
        load_robot_config(path)


def test_missing_file_and_missing_template(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_robot_config(tmp_path / "nope.yaml")
    path = _write_variant(tmp_path, lambda d: d.update(pois=[{"name": "CU", "text": "CU",
                                                              "templates": ["cu.png"]}]))
    with pytest.raises(ConfigError, match=r"pois\[0\]\.templates\[0\].*template image not found"):
        load_robot_config(path)


def test_yaml_is_read_safely(tmp_path):
    path = tmp_path / "evil.yaml"
    path.write_text("name: !!python/object/apply:os.system ['echo hacked']\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_robot_config(path)


def _gope(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "agent.app.cli", *args], capture_output=True, text=True, timeout=60)


def test_cli_config_check_ok_and_bad(tmp_path):
    ok = _gope("config", "check", str(DEFAULT_ROBOT_CONFIG))
    assert ok.returncode == 0 and "ok" in ok.stdout
    bad = _write_variant(tmp_path, lambda d: d["base"].update(max_linear_m_s=-1))
    res = _gope("config", "check", str(bad))
    assert res.returncode == 2
    assert "base.max_linear_m_s = -1" in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_a_create2_config_with_a_dynamixel_key_names_the_key(tmp_path):
    data = yaml.safe_load((ROBOT_CONFIG_DIR / "create2_oak.yaml").read_text())
    data["base"]["watchdog_ms"] = 100
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data))
    res = _gope("config", "check", str(path))
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert f"{path}: base.watchdog_ms = 100: not a key of the create2 driver" in res.stderr


@pytest.mark.parametrize("robot, edit, key, words", [
    ("create2_oak", lambda d: d["executor"].update(rate_hz=100), "executor.rate_hz", "at most 66"),
    ("turtlebot3_burger", lambda d: d.update(depth={"source": "stereo"}), "depth.source", "needs a stereo camera"),
])
def test_checks_across_sections_name_their_key(tmp_path, robot, edit, key, words):
    data = yaml.safe_load((ROBOT_CONFIG_DIR / f"{robot}.yaml").read_text())
    edit(data)
    path = tmp_path / f"{robot}.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as info:
        load_robot_config(path)
    assert f"{path}: {key} = " in str(info.value) and words in str(info.value), str(info.value)


def test_a_file_with_four_mistakes_reports_all_four(tmp_path):
    path = tmp_path / "four.yaml"
    path.write_text("name: four\n"
                    "camera: {driver: oak, width: 640, height: 480, fx: 500}\n"
                    "base: {driver: create2, port: /dev/ttyUSB0, left_id: 3, max_linear_m_s: 0.3, "
                    "max_angular_rad_s: 2.0}\n"
                    "executor: {rate_hz: fast}\n"
                    "planner: {method: exakt}\n")
    with pytest.raises(ConfigError) as info:
        load_robot_config(path)
    keys = [p.key for p in info.value.problems]
    assert keys == ["camera.fx", "base.left_id", "executor.rate_hz", "planner.method"]
    lines = str(info.value).splitlines()
    assert len(lines) == 4 and all(line.startswith(f"{path}: ") for line in lines)
    assert "not a key of the oak driver" in lines[0] and "not a key of the create2 driver" in lines[1]
    assert "expected a number" in lines[2] and "did you mean 'exact'" in lines[3]
    res = _gope("config", "check", str(path))
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 4 and "Traceback" not in res.stderr


def test_config_schema_is_json_schema_with_a_section_per_driver():
    res = _gope("config", "schema")
    assert res.returncode == 0
    schema = json.loads(res.stdout)
    assert schema["$schema"].startswith("https://json-schema.org/") and schema["additionalProperties"] is False
    base = schema["properties"]["base"]
    assert base["discriminator"]["propertyName"] == "driver"
    assert set(base["discriminator"]["mapping"]) == {"sim", "dynamixel", "create2"}
    assert set(schema["properties"]["camera"]["discriminator"]["mapping"]) == {"sim", "opencv", "oak"}
    create2 = schema["$defs"]["Create2BaseConfig"]
    assert "watchdog_ms" not in create2["properties"] and create2["additionalProperties"] is False
    assert "source" not in schema["properties"]  # set by the loader
