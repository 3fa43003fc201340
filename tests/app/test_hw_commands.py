"""`gope hw probe` and `gope hw jog` on the shipped robot configs, pointed at the byte-level emulators.

Probe must only look (no servo written, no OI command that moves or enables driving); jog must move only after
"yes", and then by what it says: 10° left and 0.1 m forward, checked on the emulators' own wheel positions.
"""

from __future__ import annotations

import io
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from agent.app.cli import main
from agent.app.robot_config import load_robot_config
from mocks.create2_oi import Create2Emulator, WheelCommand
from mocks.dynamixel_bus import DynamixelBusEmulator
from tests.drivers.test_executor_on_buses import (
    DXL_BAUD_CODE_1M, DXL_TICKS_PER_REV, OI_COUNTS_PER_REV, REPO, robot_config,
)

JOG_TURN_RAD = math.radians(10.0)  # what `gope hw jog --help` promises
JOG_DRIVE_M = 0.1
DRIVING_OPCODES = {131, 132, 137, 145, 146}  # Safe, Full, Drive, Drive Direct, Drive PWM


def servo_bus(servos: dict[int, str]) -> DynamixelBusEmulator:
    bus = DynamixelBusEmulator(servos).start()
    for dxl_id in servos:
        bus.set_register(dxl_id, "baud_rate", DXL_BAUD_CODE_1M)  # the TurtleBot3 config's 1 Mbps
    return bus


@pytest.fixture
def bus():
    bus = servo_bus({1: "XL430-W250", 2: "XL430-W250"})
    yield bus
    bus.stop()


@pytest.fixture
def robot():
    with Create2Emulator() as emulator:
        yield emulator


@pytest.fixture
def silent_port():
    """A serial port that exists but has no device behind it."""
    master, slave = os.openpty()
    yield os.ttyname(slave)
    os.close(slave)
    os.close(master)


def config_file(tmp_path: Path, name: str, port: str, **base: object) -> str:
    return robot_config(tmp_path, name, port, **base).source


def gope(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def assert_untouched(bus: DynamixelBusEmulator, ids=(1, 2)) -> None:
    assert set(bus.instruction_counts) <= {"ping"}  # not a single read or write
    for dxl_id in ids:
        assert bus.read_register(dxl_id, "goal_velocity") == 0
        assert bus.read_register(dxl_id, "torque_enable") == 0


# --- probe: Dynamixel ---------------------------------------------------------------------------------------------

def test_probe_lists_the_servos_and_moves_nothing(tmp_path, bus, capsys):
    code, out, err = gope(capsys, "hw", "probe", "--config", config_file(tmp_path, "turtlebot3_burger",
                                                                          bus.device_path))
    assert code == 0 and err == ""
    assert f"base (dynamixel on {bus.device_path} at 1000000 baud): id 1: XL430-W250, id 2: XL430-W250" in out
    assert "missing" not in out and "not the configured model" not in out
    assert bus.instruction_counts["ping"] >= 2
    assert_untouched(bus)


def test_probe_json_parses_and_names_missing_and_wrong_servos(tmp_path, capsys):
    bus = servo_bus({1: "XM430-W350", 7: "XL430-W250"})
    try:
        code, out, _ = gope(capsys, "hw", "probe", "--json", "--config",
                            config_file(tmp_path, "turtlebot3_burger", bus.device_path))
        assert_untouched(bus, ids=(1, 7))
    finally:
        bus.stop()
    assert code == 2  # the report is printed, and the exit status says the base is not usable as configured
    base = json.loads(out)["base"]
    assert base["servos"] == [{"id": 1, "model_number": 1020, "model": "XM430-W350"},
                              {"id": 7, "model_number": 1060, "model": "XL430-W250"}]
    assert base["missing_ids"] == [2]
    assert base["wrong_model_ids"] == [1]  # the config says XL430-W250


def test_probe_text_says_which_ids_are_missing_or_wrong(tmp_path, capsys):
    bus = servo_bus({1: "XM430-W350"})
    try:
        _, out, _ = gope(capsys, "hw", "probe", "--config", config_file(tmp_path, "turtlebot3_burger",
                                                                        bus.device_path))
    finally:
        bus.stop()
    assert "missing configured ids: [2] — check power, ids and baud rate" in out
    assert "ids [1] are not the configured model XL430-W250" in out


def test_probe_finds_configured_ids_outside_the_default_scan(tmp_path, capsys):
    bus = servo_bus({11: "XL430-W250", 12: "XL430-W250"})
    try:
        _, out, _ = gope(capsys, "hw", "probe", "--config",
                         config_file(tmp_path, "turtlebot3_burger", bus.device_path, left_id=11, right_id=12))
        assert_untouched(bus, ids=(11, 12))
    finally:
        bus.stop()
    assert "id 11: XL430-W250, id 12: XL430-W250" in out and "missing" not in out


def test_probe_with_nothing_on_the_port_says_so(tmp_path, silent_port, capsys):
    code, out, err = gope(capsys, "hw", "probe", "--config", config_file(tmp_path, "turtlebot3_burger",
                                                                          silent_port))
    assert code == 2 and err == ""
    assert "no servo answered" in out and "missing configured ids: [1, 2]" in out


def test_probe_of_a_port_that_does_not_exist_is_one_clear_line_without_a_traceback(tmp_path):
    missing = str(tmp_path / "ttyACM7")
    done = subprocess.run([sys.executable, "-m", "agent.app.cli", "hw", "probe", "--config",
                           config_file(tmp_path, "turtlebot3_burger", missing)],
                          capture_output=True, text=True, timeout=60, cwd=REPO)
    assert done.returncode == 2  # the probe ran and printed its report; the base is not usable
    assert "Traceback" not in done.stderr + done.stdout
    assert f"base (dynamixel on {missing}): Dynamixel base: cannot open the serial port {missing}" in done.stdout
    assert "plugged in" in done.stdout


# --- probe: Create 2 ----------------------------------------------------------------------------------------------

def test_probe_create2_reads_mode_and_battery_without_enabling_the_wheels(tmp_path, robot, capsys):
    code, out, _ = gope(capsys, "hw", "probe", "--json", "--config", config_file(tmp_path, "create2_oak",
                                                                                 robot.port))
    assert code == 0
    base = json.loads(out)["base"]
    assert base["driver"] == "create2" and base["oi_mode"] == "passive"
    assert 10.0 < base["battery_V"] < 20.0
    assert robot.mode == "passive" and robot.last_drive_direct is None
    assert not DRIVING_OPCODES & set(robot.received)


def test_probe_create2_with_nothing_on_the_port_says_so(tmp_path, silent_port, capsys):
    code, out, _ = gope(capsys, "hw", "probe", "--config", config_file(tmp_path, "create2_oak", silent_port))
    assert code == 2
    assert f"base (create2 on {silent_port}): Create 2 on {silent_port}: 0 of" in out
    assert "check that the robot is on" in out


# --- jog ----------------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("answer", ["no\n", ""], ids=["no", "eof"])
def test_jog_without_yes_moves_nothing_unless_confirmed(tmp_path, bus, robot, capsys, monkeypatch, answer):
    for name, port in (("turtlebot3_burger", bus.device_path), ("create2_oak", robot.port)):
        monkeypatch.setattr(sys, "stdin", io.StringIO(answer))
        code, out, err = gope(capsys, "hw", "jog", "--config", config_file(tmp_path, name, port))
        assert code == 1
        assert "Type 'yes' to move" in err and "did not move" in out  # the prompt goes to stderr
    assert not bus.instruction_counts  # the port was never even opened
    assert_untouched(bus)
    assert robot.received == b"" and robot.wheel_velocities_mm_s == WheelCommand(0, 0)


def assert_jogged(left_m: float, right_m: float, separation_m: float, heading_tol_rad: float,
                  position_tol_m: float) -> None:
    """Turn in place by 10° (wheels -/+ b/2 * angle), then 0.1 m straight (both wheels), within the executor's
    tolerances (its odometry is these encoders) plus one encoder count."""
    assert (right_m - left_m) / separation_m == pytest.approx(JOG_TURN_RAD, abs=heading_tol_rad)
    assert 0.5 * (left_m + right_m) == pytest.approx(JOG_DRIVE_M, abs=position_tol_m)


def test_jog_yes_on_the_dynamixel_turns_10_degrees_and_drives_a_decimetre(tmp_path, bus, capsys):
    path = config_file(tmp_path, "turtlebot3_burger", bus.device_path)
    code, out, _ = gope(capsys, "hw", "jog", "--yes", "--config", path)
    assert code == 0, out
    cfg = load_robot_config(path)
    metres_per_tick = 2 * math.pi / DXL_TICKS_PER_REV * cfg.base.wheel_radius_m
    left_m = bus.read_register(1, "present_position") * metres_per_tick
    right_m = -bus.read_register(2, "present_position") * metres_per_tick  # mirrored
    quantum = 2 * metres_per_tick
    assert_jogged(left_m, right_m, cfg.base.wheel_separation_m,
                  cfg.executor.heading_tolerance_rad + quantum / cfg.base.wheel_separation_m,
                  cfg.executor.position_tolerance_m + quantum)
    assert bus.read_register(1, "goal_velocity") == 0 and bus.read_register(2, "goal_velocity") == 0
    assert bus.read_register(1, "torque_enable") == 0  # closed: torque off
    assert "rotate: goal +0.175" in out and "drive: goal +0.100" in out and "odometry:" in out


def test_jog_yes_on_the_create2_turns_10_degrees_and_drives_a_decimetre(tmp_path, robot, capsys):
    path = config_file(tmp_path, "create2_oak", robot.port)
    code, out, _ = gope(capsys, "hw", "jog", "--yes", "--json", "--config", path)
    report = json.loads(out)
    assert code == 0 and report["ok"]
    assert [(p["kind"], p["goal"]) for p in report["primitives"]] == [("rotate", pytest.approx(JOG_TURN_RAD)),
                                                                    ("drive", pytest.approx(JOG_DRIVE_M))]
    cfg = load_robot_config(path)
    metres_per_count = 2 * math.pi / OI_COUNTS_PER_REV * cfg.base.wheel_radius_m
    left, right = (((c + 32768) % 65536 - 32768) * metres_per_count for c in robot.encoder_counts)
    quantum = 2 * metres_per_count
    assert_jogged(left, right, cfg.base.wheel_separation_m,
                  cfg.executor.heading_tolerance_rad + quantum / cfg.base.wheel_separation_m,
                  cfg.executor.position_tolerance_m + quantum)
    robot.wait_for(lambda e: e.mode == "passive")  # closed: handed back
    assert robot.wheel_velocities_mm_s == WheelCommand(0, 0)
