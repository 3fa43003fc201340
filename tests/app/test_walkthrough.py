"""The README's real-robot walk-through ("On a robot:"), end to end through `gope` as a new user types it.

The shipped TurtleBot3 config is copied and edited as a user would (the camera's device, the base's port); the
camera replays what it would see from the CU sign's viewpoint on the tiny street, the base is the byte-level
Dynamixel emulator on a pseudo-terminal. Each step must succeed and do only what it says: probe, capture and the
dry plan never touch the servos; jog and the run move them and leave them stopped, torque off.
"""

from __future__ import annotations

import json
import math

import pytest

from mocks.world import load_world
from tests.app.test_hw_commands import assert_untouched, gope, servo_bus
from tests.app.test_poi_commands import TINY_WORLD, cu_view, replaying_config


@pytest.fixture
def bus():
    bus = servo_bus({1: "XL430-W250", 2: "XL430-W250"})
    yield bus
    bus.stop()


def test_the_walkthrough_from_a_shipped_config_to_a_run(tmp_path, bus, capsys):
    view = cu_view()
    config = str(replaying_config(tmp_path, view.image, port=bus.device_path))
    sign = load_world(TINY_WORLD).sign("CU")
    map_pose = f"{sign.x_m:.3f},{sign.y_m:.3f},{math.degrees(sign.normal_yaw_rad):.2f}"

    def step(*argv: str) -> str:
        code, out, err = gope(capsys, *argv)
        assert code == 0, f"gope {' '.join(argv)}: exit {code}: {err}{out[-2000:]}"
        return out

    assert "ok — robot 'turtlebot3_burger'" in step("config", "check", config)
    step("poi", "add", "--config", config, "--name", "CU", "--text", "CU", "--sign-height-m", f"{sign.height_m:g}",
         "--map-pose", map_pose)
    assert "2 template(s) added to POI 'CU'" in step("poi", "capture", "--config", config, "--name", "CU",
                                                     "--frames", "2", "--yes")
    assert "id 1: XL430-W250, id 2: XL430-W250" in step("hw", "probe", "--config", config)
    assert_untouched(bus)  # neither the capture nor the probe wrote a servo
    assert "odometry:" in step("hw", "jog", "--yes", "--config", config)
    counts = dict(bus.instruction_counts)

    plan = json.loads(step("run", "--config", config, "--poi", "CU", "--dry-plan", "--json", "--out",
                           str(tmp_path / "runs")))
    assert plan["outcome"] == "planned" and plan["commands"][0]["distance_m"] < 1.0  # it is at the viewpoint
    assert dict(bus.instruction_counts) == counts  # the dry plan never opened the base

    run = json.loads(step("run", "--config", config, "--poi", "CU", "--yes", "--json", "--out",
                          str(tmp_path / "runs")))
    assert run["outcome"] == "done" and run["states"][-1] == "done"
    x, y, yaw = run["relocalised_pose"]  # from the sign's map pose: where the camera's view was taken
    assert math.hypot(x - view.base_pose[0], y - view.base_pose[1]) < 0.5
    assert abs(math.degrees(math.remainder(yaw - view.base_pose[2], 2 * math.pi))) < 5
    for dxl_id in (1, 2):
        assert bus.read_register(dxl_id, "goal_velocity") == 0
        assert bus.read_register(dxl_id, "torque_enable") == 0
