"""`gope run` on the real-robot code path: an OpenCV camera replaying a recorded frame, an ONNX monocular depth
model, POI templates from image files. `--dry-plan` observes and prints the command without opening the base;
without `--yes` and with nobody to confirm, the robot never moves."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import pytest
import yaml

from agent.app.assembly import camera_intrinsics
from agent.app.replay import replay
from agent.app.robot_config import DEFAULT_ROBOT_CONFIG, load_robot_config
from mocks.mock_camera import camera_world_pose
from mocks.renderer import Renderer
from mocks.sign_templates import sign_templates
from mocks.world import load_world
from tests.onnx_models import constant_depth_model

TINY_WORLD = Path(__file__).resolve().parent.parent / "fixtures" / "tiny_street.yaml"
START = (2.0, 1.0, math.radians(60))
DEPTH_OUT = 0.3  # the model says "0.3 of M" everywhere: 5.76 m with the paper's M = 19.2


@pytest.fixture(scope="module")
def robot(tmp_path_factory) -> tuple[Path, float]:
    """A robot config for a USB camera replaying one rendered frame; returns it and the POI's true bearing."""
    root = tmp_path_factory.mktemp("robot")
    sim_cfg = load_robot_config(DEFAULT_ROBOT_CONFIG)
    world, intr = load_world(TINY_WORLD), camera_intrinsics(sim_cfg)
    renderer = Renderer(world, intr)
    pose = camera_world_pose(*START, sim_cfg.camera.mount)
    render = renderer.render(*pose)
    (root / "frames").mkdir()
    cv2.imwrite(str(root / "frames" / "img_000.png"), render.color)
    for i, t in enumerate(sign_templates(world, renderer, "CU")):
        cv2.imwrite(str(root / f"cu_{i}.png"), t)
    constant_depth_model(root / "depth.onnx", DEPTH_OUT)
    view = render.sign("CU")
    true_bearing = math.atan2(-(view.center_px[0] - intr.cx) / intr.fx, 1.0)
    m = sim_cfg.camera.mount
    cfg = {
        "name": "replay_bot",
        "camera": {"driver": "opencv", "device": str(root / "frames" / "img_%03d.png"), "width": intr.width,
                   "height": intr.height, "fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy,
                   "mount": {"x_m": m.x_m, "y_m": m.y_m, "yaw_deg": m.yaw_deg, "z_m": m.z_m}},
        "depth": {"source": "monocular", "monocular": {"model": "depth.onnx", "output": "normalized",
                                                        "scale_m": 19.2}},
        "base": {"driver": "dynamixel", "port": str(root / "no-such-port"), "baud": 1000000, "mirrored": "right",
                 "wheel_radius_m": 0.033, "wheel_separation_m": 0.16, "max_linear_m_s": 0.22,
                 "max_angular_rad_s": 2.84},
        "pois": [{"name": "CU", "text": "CU", "templates": [f"cu_{i}.png" for i in range(5)]}],
    }
    path = root / "replay_bot.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path, true_bearing


def _gope(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "agent.app.cli", *args], capture_output=True, text=True, timeout=120,
                          stdin=subprocess.DEVNULL)


def test_dry_plan_prints_the_command_without_opening_the_base(robot, tmp_path):
    config, true_bearing = robot
    res = _gope("run", "--config", str(config), "--poi", "CU", "--dry-plan", "--json", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["outcome"] == "planned"
    cmd = out["commands"][0]
    # The centring turn points the camera at the POI; with the camera 12 cm ahead of the axle it is a little
    # larger than the bearing, never of the other sign.
    assert math.copysign(1, cmd["center_turn_deg"]) == math.copysign(1, true_bearing)
    assert abs(math.radians(cmd["center_turn_deg"]) - true_bearing) < math.radians(3)
    # With everything at 5.76 m the sign's distance and size fix the drive: the target is PT = Z * ratio / 0.1.
    assert 0 < cmd["distance_m"] < 8
    assert cmd["text"].startswith("1. ")
    assert (Path(out["run_dir"]) / "view.png").is_file()


def test_run_without_confirmation_never_moves(robot, tmp_path):
    config, _ = robot
    res = _gope("run", "--config", str(config), "--poi", "CU", "--json", "--out", str(tmp_path))
    assert res.returncode == 1
    out = json.loads(res.stdout)
    assert out["outcome"] == "failed" and "not confirmed" in out["reason"]


def test_run_with_yes_and_no_base_is_one_clear_error(robot, tmp_path):
    config, _ = robot
    res = _gope("run", "--config", str(config), "--poi", "CU", "--yes", "--out", str(tmp_path))
    assert res.returncode == 2
    assert "no-such-port" in res.stderr and "Traceback" not in res.stderr


def test_unknown_poi_is_refused(robot, tmp_path):
    config, _ = robot
    res = _gope("run", "--config", str(config), "--poi", "Nowhere", "--dry-plan", "--out", str(tmp_path))
    assert res.returncode == 2 and "known: CU" in res.stderr


def test_run_yes_on_an_emulated_bus_whose_port_vanishes_mid_drive_leaves_its_record(robot, tmp_path):
    """`gope run --yes` through the real Dynamixel driver on the byte-level emulator, in real time; the adapter is
    pulled once the wheels turn. The run must end FAILED with one stderr line that says what stops the wheels,
    `result.json` written and the log ending in the safe stop's failure (nothing can be sent any more)."""
    import time

    from drivers.bases.dynamixel_table import BUS_WATCHDOG_UNIT_MS
    from mocks.dynamixel_bus import DynamixelBusEmulator

    config, _ = robot
    cfg = yaml.safe_load(config.read_text())
    with DynamixelBusEmulator({1: "XL430-W250", 2: "XL430-W250"}) as bus:
        for dxl_id in (1, 2):
            bus.set_register(dxl_id, "baud_rate", 3)  # 1 Mbaud, as the config says
        cfg["base"].update(port=bus.device_path, max_linear_m_s=0.2)
        path = config.parent / "emulated_bot.yaml"
        path.write_text(yaml.safe_dump(cfg))
        proc = subprocess.Popen([sys.executable, "-m", "agent.app.cli", "run", "--config", str(path), "--poi", "CU",
                                 "--yes", "--json", "--out", str(tmp_path)], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
        try:
            deadline = time.monotonic() + 60
            while not any(v != 0.0 for _, v in bus.shaft_history(1)):
                assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
                time.sleep(0.01)
            time.sleep(0.2)
            watchdog_s = bus.read_register(1, "bus_watchdog") * BUS_WATCHDOG_UNIT_MS / 1000.0
            assert watchdog_s > 0  # armed by the driver
            vanished_s = time.monotonic()
            bus.vanish()
            stdout, stderr = proc.communicate(timeout=60)
        finally:
            proc.kill()
        # The servos stop at their watchdog's deadline after the last packet, which the process may outlive or not.
        time.sleep(max(0.0, vanished_s + watchdog_s + 0.05 - time.monotonic()))
        stopped_s, speed = bus.shaft_history(1)[-1]
        assert speed == 0.0 and stopped_s <= vanished_s + watchdog_s + 0.02  # the servos' watchdog stopped the wheels
    assert proc.returncode == 1, stderr
    assert "Traceback" not in stderr and len(stderr.strip().splitlines()) == 1, stderr
    assert "bus watchdog stops them" in stderr
    out = json.loads(stdout)
    run_dir = Path(out["run_dir"])
    assert json.loads((run_dir / "result.json").read_text())["outcome"] == "failed"
    events = [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]
    assert events[-1]["event"] == "safe_stop_failed"
    # its recording replays: a robot's run takes its POIs and depth source from its own config
    replayed = replay(run_dir, config_path=None, world_path=TINY_WORLD)
    assert replayed["replayed"] == replayed["observations"] >= 1
    assert replayed["identical"] == replayed["replayed"], replayed["per_frame"]
