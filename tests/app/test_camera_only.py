"""A camera-only robot needs nothing but the OCR models: the shipped TurtleBot3 config uses the geometric depth
source, `gope config check` refuses a config whose model files are missing (naming the key, the path and what to
do), and the TurtleBot3's dry-run, its low camera included, reaches the viewpoint."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from agent.app.robot_config import ROBOT_CONFIG_DIR, check_robot_config, load_robot_config
from agent.kernel.config_error import ConfigError
from agent.perception.depth import OnnxMonocularDepth, OnnxNormals
from agent.perception.models import ModelError, ensure_models
from tests.onnx_models import constant_depth_model

TURTLEBOT = ROBOT_CONFIG_DIR / "turtlebot3_burger.yaml"


def _gope(*args: str, cwd: Path, env: dict[str, str] | None = None, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "agent.app.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd, env=env, stdin=subprocess.DEVNULL)


def _turtlebot_with(tmp_path: Path, depth: dict, perception: dict | None = None) -> Path:
    """The shipped TurtleBot3 config with another depth section, in tmp_path/robots/ (models go in tmp_path/models)."""
    data = yaml.safe_load(TURTLEBOT.read_text())
    data["depth"] = depth
    if perception is not None:
        data["perception"] = perception
    path = tmp_path / "robots" / "tb3.yaml"
    path.parent.mkdir(exist_ok=True)
    path.write_text(yaml.safe_dump(data))
    return path


def test_the_shipped_turtlebot_is_camera_only_and_checks_ok(tmp_path):
    cfg = load_robot_config(TURTLEBOT)
    assert cfg.depth.source == "geometric" and cfg.camera.mount.z_m == pytest.approx(0.19)
    res = _gope("config", "check", str(TURTLEBOT), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "depth geometric" in res.stdout and res.stderr == ""


def test_a_missing_monocular_model_is_refused_naming_key_path_and_fix(tmp_path):
    path = _turtlebot_with(tmp_path, {"source": "monocular", "monocular": {"model": "../models/depth.onnx"}})
    res = _gope("config", "check", str(path.relative_to(tmp_path)), cwd=tmp_path)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    (line,) = res.stderr.strip().splitlines()
    assert line.startswith("gope: error: robots/tb3.yaml: depth.monocular.model = '../models/depth.onnx': ")
    assert "no file at models/depth.onnx" in line  # resolved against the config's folder, as typed from here
    assert "not fetchable" in line and "depth.source: geometric" in line

    (tmp_path / "models").mkdir()
    constant_depth_model(tmp_path / "models" / "depth.onnx", 0.3)
    res = _gope("config", "check", str(path), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "depth monocular" in res.stdout


def test_only_the_models_the_configured_sources_load_are_checked(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # paths shown as typed from here: a line is cut to a length with long ones
    unused = _turtlebot_with(tmp_path, {"source": "geometric", "monocular": {"model": "nowhere.onnx"}})
    assert check_robot_config(unused).depth.source == "geometric"
    needed = _turtlebot_with(tmp_path, {"source": "monocular"},
                             {"normal_source": "model", "det_model": "det.onnx", "embedding_model": "emb.onnx"})
    with pytest.raises(ConfigError) as info:
        check_robot_config(needed)
    lines = str(info.value).splitlines()
    assert [p.key for p in info.value.problems] == ["depth.monocular.model", "perception.normal_model",
                                                    "perception.det_model", "perception.embedding_model"]
    assert "missing key: depth.source 'monocular' needs it" in lines[0]
    assert "perception.normal_source: fit" in lines[1]
    assert "gope models fetch" in lines[2] and "not fetchable" not in lines[2]
    assert "remove perception.embedding_model" in lines[3]


def test_run_time_model_errors_say_the_networks_are_not_fetchable(tmp_path):
    with pytest.raises(ModelError, match=r"depth\.onnx: file not found; not fetchable .* depth\.source: geometric"):
        OnnxMonocularDepth(tmp_path / "depth.onnx")
    with pytest.raises(ModelError, match=r"normals\.onnx: file not found; not fetchable .*\.normal_source: fit"):
        OnnxNormals(tmp_path / "normals.onnx")


def _dry_run_turtlebot(tmp_path: Path, *extra: str, timeout: float) -> dict:
    """The TurtleBot3's dry-run with a model folder that holds the OCR models and nothing else."""
    models = tmp_path / "models"
    models.mkdir()
    for file in ensure_models().values():
        (models / file.name).symlink_to(file)
    env = {**os.environ, "GOPE_MODEL_DIR": str(models)}
    res = _gope("dry-run", "--config", str(TURTLEBOT), *extra, "--json", "--out", str(tmp_path / "runs"),
                cwd=tmp_path, env=env, timeout=timeout)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["depth"] == "geometric" and out["outcome"] == "done", out["reason"]
    assert out["position_error_m"] < 1.0 and out["heading_error_deg"] < 15
    return out


def test_the_turtlebot_dry_run_reaches_the_viewpoint_with_its_camera_0_19_m_up(tmp_path):
    # On the mock base (its geometry and limits): the real-time emulated Dynamixel bus takes minutes at 0.2 m/s.
    assert _dry_run_turtlebot(tmp_path, "--base", "sim", timeout=300)["base"] == "sim"


@pytest.mark.slow
def test_the_turtlebot_dry_run_on_its_emulated_dynamixel_bus(tmp_path):
    assert _dry_run_turtlebot(tmp_path, timeout=600)["base"] == "dynamixel"
