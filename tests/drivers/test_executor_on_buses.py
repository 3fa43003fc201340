"""The real executor driving the real base drivers against the byte-level emulators: a whole turn / drive / turn.

Ground truth is the emulators' own integrated wheel positions, sampled once per control cycle and turned into
metres and a pose here, with the e-manual / OI units, independently of the drivers and of agent.kinematics.

The Dynamixel run shares one SimClock between the emulated servos, the driver and the executor (fast and
deterministic). The Create 2 run is in real time: its driver waits for a *new* sensor frame on every read, and the
executor reads twice at the same instant when a command starts, which a SimClock that only moves in sleep() can
never satisfy.
"""

from __future__ import annotations

import math
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Callable

import pytest
import yaml

from agent.kernel.clock import Clock, RealClock, SimClock
from agent.config import RobotConfig
from agent.app.robot_config import load_robot_config
from agent.executor import ExecutionFault, Executor
from drivers.bases.create2 import Create2Base
from drivers.bases.dynamixel import DynamixelBase
from mocks.create2_oi import Create2Emulator, WheelCommand
from mocks.dynamixel_bus import DynamixelBusEmulator

REPO = Path(__file__).resolve().parents[2]
COMMAND = SimpleNamespace(center_turn=-0.4, turn1=0.3, distance=0.5, turn2=0.6)

# Units from the manuals, not from the drivers.
DXL_TICKS_PER_REV = 4096
DXL_BAUD_CODE_1M = 3  # Baud Rate (8) = 3 is 1 Mbps, as on a TurtleBot3
OI_COUNTS_PER_REV = 508.8
OI_STOP = bytes([145, 0, 0, 0, 0])  # Drive Direct 0, 0


def robot_config(folder: Path, name: str, port: str, **base: object) -> RobotConfig:
    """The shipped robot config, written to `folder`, with the base port pointing at the emulator (and any other
    base keys replaced). `.source` is the file."""
    data = yaml.safe_load((REPO / "configs" / "robots" / f"{name}.yaml").read_text())
    data["base"].update(port=port, **base)
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return load_robot_config(path)


class TickClock:
    """A clock that calls `on_tick` after every sleep: once per executor cycle, to sample or to inject a fault."""

    def __init__(self, inner: Clock, on_tick: Callable[[], None]) -> None:
        self.inner, self.on_tick = inner, on_tick

    def now(self) -> float:
        return self.inner.now()

    def sleep(self, duration_s: float) -> None:
        self.inner.sleep(duration_s)
        self.on_tick()


@dataclass
class WheelTrack:
    """Wheel travel in metres (forward positive) read off an emulator, one sample per tick."""

    read_m: Callable[[], tuple[float, float]]
    samples: list[tuple[float, float]] = field(default_factory=list)

    def sample(self) -> None:
        self.samples.append(self.read_m())

    @property
    def net_m(self) -> tuple[float, float]:
        (l0, r0), (l1, r1) = self.samples[0], self.samples[-1]
        return l1 - l0, r1 - r0

    def path_m(self) -> tuple[float, float]:
        """Each wheel's rolled length, |travel| summed sample to sample."""
        pairs = list(zip(self.samples, self.samples[1:]))
        return (sum(abs(b[0] - a[0]) for a, b in pairs), sum(abs(b[1] - a[1]) for a, b in pairs))

    def poses(self, separation_m: float) -> list[tuple[float, float, float]]:
        """Dead reckoning on the emulator's wheels (mid-point rule; samples 20 ms apart make its error microns)."""
        x = y = yaw = 0.0
        out = [(x, y, yaw)]
        for (l0, r0), (l1, r1) in zip(self.samples, self.samples[1:]):
            ds, dyaw = 0.5 * ((l1 - l0) + (r1 - r0)), ((r1 - r0) - (l1 - l0)) / separation_m
            x += ds * math.cos(yaw + 0.5 * dyaw)
            y += ds * math.sin(yaw + 0.5 * dyaw)
            yaw += dyaw
            out.append((x, y, yaw))
        return out


def dynamixel_track(bus: DynamixelBusEmulator, cfg: RobotConfig) -> WheelTrack:
    metres_per_tick = 2 * math.pi / DXL_TICKS_PER_REV * cfg.base.wheel_radius_m
    assert cfg.base.mirrored == "right"  # the right servo turns backwards to drive forward

    def read_m() -> tuple[float, float]:
        return (bus.read_register(cfg.base.left_id, "present_position") * metres_per_tick,
                -bus.read_register(cfg.base.right_id, "present_position") * metres_per_tick)

    return WheelTrack(read_m)


def create2_track(emu: Create2Emulator, cfg: RobotConfig) -> WheelTrack:
    metres_per_count = 2 * math.pi / OI_COUNTS_PER_REV * cfg.base.wheel_radius_m
    start = emu.encoder_counts

    def read_m() -> tuple[float, float]:
        # 16-bit counters; these moves stay far inside +-32767 counts of the start
        return tuple(((c - c0 + 32768) % 65536 - 32768) * metres_per_count
                     for c, c0 in zip(emu.encoder_counts, start))

    return WheelTrack(read_m)


def assert_path_matches_the_command(track: WheelTrack, cfg: RobotConfig, quantum_m: float) -> None:
    """The emulated wheels did what turn / drive / turn implies, within the executor's configured tolerances.

    The executor stops each primitive inside `heading_tolerance` / `position_tolerance` by odometry, and its
    odometry is these very encoder counts, so the emulator's truth may differ from the command by those
    tolerances plus the encoder quantisation (two readings per wheel).
    """
    b = cfg.base.wheel_separation_m
    yaw_tol = cfg.executor.heading_tolerance_rad + 4 * quantum_m / b
    pos_tol = cfg.executor.position_tolerance_m + 2 * quantum_m
    c = COMMAND
    total_turn = c.center_turn + c.turn1 + c.turn2
    drive_heading = c.center_turn + c.turn1

    # net travel: rotations in place move the wheels by -/+ (b/2) * angle, the drive moves both by D
    left, right = track.net_m
    assert 0.5 * (left + right) == pytest.approx(c.distance, abs=pos_tol)
    assert (right - left) / b == pytest.approx(total_turn, abs=yaw_tol)
    assert left == pytest.approx(c.distance - 0.5 * b * total_turn, abs=pos_tol + 0.5 * b * yaw_tol)
    assert right == pytest.approx(c.distance + 0.5 * b * total_turn, abs=pos_tol + 0.5 * b * yaw_tol)

    # rolled length: every turn separately (-0.4 then +0.3 is not a net -0.1), each wheel once along the drive.
    # Creeping back after an overshoot may add at most twice each primitive's tolerance.
    rolled = c.distance + 0.5 * b * (abs(c.center_turn) + abs(c.turn1) + abs(c.turn2))
    slack = 2 * (pos_tol + 3 * 0.5 * b * yaw_tol)
    for wheel_path in track.path_m():
        assert rolled - pos_tol <= wheel_path <= rolled + slack

    # the shape: first the centring turn, then the drive on the heading after turn1, then turn2
    poses = track.poses(b)
    assert min(p[2] for p in poses) == pytest.approx(c.center_turn, abs=yaw_tol)
    halfway = next(p for p in poses if math.hypot(p[0], p[1]) >= 0.5 * c.distance)
    assert halfway[2] == pytest.approx(drive_heading, abs=2 * yaw_tol)  # the drive holds its heading
    x, y, yaw = poses[-1]
    assert x == pytest.approx(c.distance * math.cos(drive_heading), abs=pos_tol + c.distance * yaw_tol)
    assert y == pytest.approx(c.distance * math.sin(drive_heading), abs=pos_tol + c.distance * yaw_tol)
    assert yaw == pytest.approx(total_turn, abs=yaw_tol)


def assert_report_is_whole(report, cfg: RobotConfig) -> None:
    assert report.ok
    assert [p.kind for p in report.primitives] == ["rotate", "rotate", "drive", "rotate"]
    assert [p.goal for p in report.primitives] == [COMMAND.center_turn, COMMAND.turn1, COMMAND.distance,
                                                   COMMAND.turn2]
    for p in report.primitives:
        tolerance = cfg.executor.position_tolerance_m if p.kind == "drive" else cfg.executor.heading_tolerance_rad
        assert abs(p.residual) <= tolerance


# --- Dynamixel: SimClock shared by the servos, the driver and the executor --------------------------------------

@pytest.fixture
def clock():
    return SimClock()


@pytest.fixture
def bus(clock):
    with DynamixelBusEmulator({1: "XL430-W250", 2: "XL430-W250"}, clock=clock) as emulator:
        for dxl_id in (1, 2):
            emulator.set_register(dxl_id, "baud_rate", DXL_BAUD_CODE_1M)
        yield emulator


def dxl_goals(bus, cfg) -> tuple[int, int]:
    return bus.read_register(cfg.base.left_id, "goal_velocity"), bus.read_register(cfg.base.right_id, "goal_velocity")


def dxl_torques(bus, cfg) -> tuple[int, int]:
    return (bus.read_register(cfg.base.left_id, "torque_enable"),
            bus.read_register(cfg.base.right_id, "torque_enable"))


def test_turn_drive_turn_on_the_dynamixel_bus(tmp_path, bus, clock):
    cfg = robot_config(tmp_path, "turtlebot3_burger", bus.device_path)
    track = dynamixel_track(bus, cfg)
    ticking = TickClock(clock, track.sample)
    with DynamixelBase.from_config(cfg.base, clock=ticking) as base:
        track.sample()
        report = Executor.from_config(base, ticking, cfg).execute(COMMAND)
        base.read_wheels()  # an acknowledged transaction: the stop's sync write has been processed
        assert dxl_goals(bus, cfg) == (0, 0)
        assert dxl_torques(bus, cfg) == (1, 1)
    assert dxl_goals(bus, cfg) == (0, 0) and dxl_torques(bus, cfg) == (0, 0)  # close: torque off
    assert_report_is_whole(report, cfg)
    assert report.loop_rate_hz == pytest.approx(cfg.executor.rate_hz) and report.overruns == 0
    assert_path_matches_the_command(track, cfg, 2 * math.pi / DXL_TICKS_PER_REV * cfg.base.wheel_radius_m)


def _run_into_a_dynamixel_fault(tmp_path, bus, clock, inject: Callable[[], None]):
    """Run the command; once the left wheel has turned ~0.2 rad (inside the centring turn), `inject` the fault."""
    cfg = robot_config(tmp_path, "turtlebot3_burger", bus.device_path)
    at_fault = []

    def on_tick() -> None:
        if not at_fault and bus.read_register(cfg.base.left_id, "present_position") > 128:
            at_fault.append(dxl_goals(bus, cfg))
            inject()

    ticking = TickClock(clock, on_tick)
    started = time.monotonic()
    with DynamixelBase.from_config(cfg.base, clock=ticking) as base:
        with pytest.raises(ExecutionFault) as fault:
            Executor.from_config(base, ticking, cfg).execute(COMMAND)
    assert time.monotonic() - started < 3.0  # bounded retries, no hang
    assert at_fault and at_fault[0][0] != 0 and at_fault[0][1] != 0  # the wheels were turning
    assert fault.value.kind == "comm"
    assert [p.kind for p in fault.value.report.primitives] == ["rotate"]  # stopped inside the centring turn
    return cfg, fault.value


def test_dynamixel_servo_falling_silent_mid_motion_is_a_comm_fault_and_the_wheels_stop(tmp_path, bus, clock):
    cfg, fault = _run_into_a_dynamixel_fault(tmp_path, bus, clock, lambda: bus.drop_replies(2, None))
    assert "no reply from id 2" in str(fault)
    # The silent servo still hears: the driver's zero-velocity sync write and torque-off reached both, at once
    # (no simulated time passed, so this is not the 100 ms bus watchdog).
    assert dxl_goals(bus, cfg) == (0, 0)
    assert dxl_torques(bus, cfg) == (0, 0)


def test_dynamixel_port_vanishing_mid_motion_is_a_comm_fault_and_the_watchdog_stops(tmp_path, bus, clock):
    cfg, fault = _run_into_a_dynamixel_fault(tmp_path, bus, clock, bus.vanish)
    assert "unplugged" in str(fault) and "watchdog" in str(fault)
    assert dxl_goals(bus, cfg) != (0, 0)  # nothing reaches the servos any more...
    clock.sleep(cfg.base.watchdog_ms / 1000.0 + 0.02)
    assert dxl_goals(bus, cfg) == (0, 0)  # ...until their bus watchdog stops them
    assert bus.read_register(cfg.base.left_id, "bus_watchdog") == -1


# --- Create 2: real time ------------------------------------------------------------------------------------------

@pytest.fixture
def robot():
    with Create2Emulator(RealClock()) as emulator:
        yield emulator


def test_turn_drive_turn_on_the_create2(tmp_path, robot):
    cfg = robot_config(tmp_path, "create2_oak", robot.port)
    track = create2_track(robot, cfg)
    track.sample()
    ticking = TickClock(RealClock(), track.sample)
    with Create2Base.from_config(cfg.base, clock=ticking) as base:
        report = Executor.from_config(base, ticking, cfg).execute(COMMAND)
        robot.wait_for(lambda e: e.received.endswith(OI_STOP))
        assert robot.wheel_velocities_mm_s == WheelCommand(0, 0)
        track.sample()
    assert_report_is_whole(report, cfg)
    assert report.loop_rate_hz > 0.8 * cfg.executor.rate_hz  # real time on a shared machine
    assert_path_matches_the_command(track, cfg, 2 * math.pi / OI_COUNTS_PER_REV * cfg.base.wheel_radius_m)
    robot.wait_for(lambda e: e.mode == "passive")  # close handed the robot back
    assert robot.wheel_velocities_mm_s == WheelCommand(0, 0)


@contextmanager
def _create2_fault(tmp_path, robot, inject: Callable[[], None]):
    """Run the command, `inject` the fault 0.3 s into the motion (inside the centring turn); yields the fault with
    the driver still open, so what reached the robot before close() can be checked."""
    cfg = robot_config(tmp_path, "create2_oak", robot.port)
    real = RealClock()
    at_fault = []
    inject_at = []

    def on_tick() -> None:
        if inject_at and not at_fault and real.now() >= inject_at[0]:
            at_fault.append(robot.wheel_velocities_mm_s)
            inject()

    ticking = TickClock(real, on_tick)
    with Create2Base.from_config(cfg.base, clock=ticking) as base:
        inject_at.append(real.now() + 0.3)
        started = time.monotonic()
        with pytest.raises(ExecutionFault) as fault:
            Executor.from_config(base, ticking, cfg).execute(COMMAND)
        assert time.monotonic() - started < 3.0  # the driver's 0.5 s reply timeout, no hang
        assert at_fault and at_fault[0].left_mm_s > 0 > at_fault[0].right_mm_s  # turning right when it struck
        assert fault.value.kind == "comm"
        assert [p.kind for p in fault.value.report.primitives] == ["rotate"]
        yield fault.value


def test_create2_falling_silent_mid_motion_is_a_comm_fault_and_the_wheels_stop(tmp_path, robot):
    with _create2_fault(tmp_path, robot, robot.mute) as fault:
        assert "no sensor data" in str(fault)
        robot.wait_for(lambda e: e.last_drive_direct == WheelCommand(0, 0))  # it still hears: zero arrived
        assert robot.wheel_velocities_mm_s == WheelCommand(0, 0)


def test_create2_port_vanishing_mid_motion_is_a_comm_fault_that_warns_it_may_still_move(tmp_path, robot):
    with _create2_fault(tmp_path, robot, robot.vanish) as fault:
        assert "unplugged" in str(fault) and "may still be moving" in str(fault)
    # The OI has no watchdog: the motors keep the last command that got through, which the message warned about.
    moving = robot.wheel_velocities_mm_s
    assert moving.left_mm_s > 0 > moving.right_mm_s
