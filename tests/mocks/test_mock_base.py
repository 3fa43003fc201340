"""The simulated base against closed-form motion, its limits, seeded imperfections and injected faults."""

from __future__ import annotations

import math

import pytest

from agent.kernel.clock import SimClock
from mocks.mock_base_config import MockBaseConfig, SimBaseConfig
from agent.kernel.interfaces import DeviceError
from mocks.mock_base import MockBase
from tests.analytic import circle_pose

R, L, TICKS = 0.05, 0.30, 4096


def ideal_base(clock: SimClock, **overrides) -> MockBase:
    """No imperfections, instant motors: the wheels do exactly what they are told."""
    params = dict(wheel_radius_m=R, wheel_separation_m=L, max_wheel_rad_s=20.0, max_wheel_accel_rad_s2=1e9,
                  ticks_per_rev=TICKS, motor_time_constant_s=0.0, wheel_radius_error=0.0, slip_sigma=0.0)
    params.update(overrides)
    return MockBase(clock, **params)


def assert_pose(actual, expected, pos_m=1e-9, yaw_rad=1e-9):
    assert math.hypot(actual[0] - expected[0], actual[1] - expected[1]) <= pos_m
    assert abs(math.remainder(actual[2] - expected[2], math.tau)) <= yaw_rad


@pytest.mark.parametrize("left, right", [(6.0, 10.0), (10.0, 6.0), (8.0, 8.0), (-5.0, 5.0), (-9.0, -3.0)])
def test_ideal_base_follows_the_commanded_arc(left: float, right: float) -> None:
    clock = SimClock()
    start = (1.0, -2.0, 0.7)
    base = ideal_base(clock, start_pose=start)
    with base:
        base.set_wheel_velocities(left, right)
        clock.sleep(3.0)
        pose = base.true_pose()
    v, w = R * (left + right) / 2, R * (right - left) / L
    assert_pose(pose, circle_pose(start, v, w, 3.0))


def test_steady_motion_with_lag_and_acceleration_limit_is_the_same_arc() -> None:
    clock = SimClock()
    base = ideal_base(clock, motor_time_constant_s=0.05, max_wheel_accel_rad_s2=30.0)
    with base:
        base.set_wheel_velocities(6.0, 10.0)
        clock.sleep(1.0)                         # 20 time constants: at speed
        start = base.true_pose()
        clock.sleep(2.0)
        pose = base.true_pose()
    assert_pose(pose, circle_pose(start, 0.4, 2.0 / 3.0, 2.0), pos_m=1e-6, yaw_rad=1e-6)


def test_acceleration_speed_limits_and_lag() -> None:
    clock = SimClock()
    base = ideal_base(clock, max_wheel_rad_s=10.0, max_wheel_accel_rad_s2=20.0, motor_time_constant_s=0.0)
    with base:
        base.set_wheel_velocities(15.0, -15.0)
        clock.sleep(0.2)
        early = base.read_wheels()
        clock.sleep(1.0)
        late = base.read_wheels()
    assert early.left_rad_s == pytest.approx(4.0) and early.right_rad_s == pytest.approx(-4.0)  # 20 rad/s^2 * 0.2 s
    assert late.left_rad_s == pytest.approx(10.0) and late.right_rad_s == pytest.approx(-10.0)  # speed limit

    clock = SimClock()
    lagging = ideal_base(clock, motor_time_constant_s=0.1)
    with lagging:
        lagging.set_wheel_velocities(5.0, 5.0)
        clock.sleep(0.1)                         # one time constant: 1 - 1/e of the step
        assert lagging.read_wheels().left_rad_s == pytest.approx(5.0 * (1 - math.exp(-1)), rel=1e-6)


def test_encoder_readings_are_whole_ticks() -> None:
    clock = SimClock()
    base = ideal_base(clock)
    tick = 2 * math.pi / TICKS
    with base:
        base.set_wheel_velocities(1.2345, -0.777)
        for _ in range(20):
            clock.sleep(0.0173)
            reading = base.read_wheels()
            for angle in (reading.left_rad, reading.right_rad):
                assert angle / tick == pytest.approx(round(angle / tick), abs=1e-6)
        assert reading.left_rad == pytest.approx(1.2345 * reading.stamp_s, abs=tick / 2 + 1e-12)
        assert reading.right_rad == pytest.approx(-0.777 * reading.stamp_s, abs=tick / 2 + 1e-12)


def test_physics_does_not_depend_on_how_often_it_is_read() -> None:
    def run(reads_per_second: int) -> tuple[float, float, float]:
        clock = SimClock()
        base = MockBase(clock, wheel_radius_m=R, wheel_separation_m=L, max_wheel_rad_s=12.0,
                        max_wheel_accel_rad_s2=30.0, ticks_per_rev=TICKS, seed=7)
        with base:
            base.set_wheel_velocities(5.0, 9.0)
            for _ in range(3 * reads_per_second):
                clock.sleep(1.0 / reads_per_second)
                base.read_wheels()
            return base.true_pose()

    assert run(3) == run(200)


def noisy_straight_run(seed: int) -> tuple[tuple[float, float, float], float]:
    """Both wheels at 10 rad/s for 10 s: true pose, and the distance the encoders claim."""
    clock = SimClock()
    base = MockBase(clock, wheel_radius_m=R, wheel_separation_m=L, max_wheel_rad_s=12.0,
                    max_wheel_accel_rad_s2=30.0, ticks_per_rev=TICKS, wheel_radius_error=0.01, slip_sigma=0.01,
                    seed=seed)
    with base:
        base.set_wheel_velocities(10.0, 10.0)
        clock.sleep(10.0)
        reading = base.read_wheels()
        return base.true_pose(), R * (reading.left_rad + reading.right_rad) / 2


def test_imperfections_make_truth_drift_from_the_encoders_reproducibly() -> None:
    pose_a, claimed_a = noisy_straight_run(seed=3)
    pose_b, claimed_b = noisy_straight_run(seed=3)
    pose_c, _ = noisy_straight_run(seed=4)
    assert pose_a == pose_b and claimed_a == claimed_b      # same seed, same world
    assert pose_a != pose_c                                  # another seed, another robot
    # the encoders say almost 5 m straight ahead (less the spin-up); the robot went somewhere else
    assert 4.8 < claimed_a < 5.0
    assert math.hypot(pose_a[0] - claimed_a, pose_a[1]) > 0.005
    assert abs(pose_a[2]) > 1e-3


def test_true_wheel_radii_are_seeded_around_nominal() -> None:
    clock = SimClock()
    radii = [MockBase(clock, wheel_radius_m=R, wheel_separation_m=L, max_wheel_rad_s=12.0,
                      max_wheel_accel_rad_s2=30.0, ticks_per_rev=TICKS, wheel_radius_error=0.01,
                      seed=s).true_wheel_radius_m for s in range(50)]
    errors = [r / R - 1 for pair in radii for r in pair]
    assert all(abs(e) < 0.05 for e in errors)
    assert 0.005 < (sum(e * e for e in errors) / len(errors)) ** 0.5 < 0.015


def test_stalled_wheel_pivots_the_robot_about_it() -> None:
    clock = SimClock()
    base = ideal_base(clock)
    with base:
        base.set_wheel_velocities(8.0, 8.0)
        base.inject_fault("stalled_wheel", wheel="left", after_s=1.0)
        clock.sleep(1.0)
        x, y, yaw = base.true_pose()
        left_wheel = (x - L / 2 * math.sin(yaw), y + L / 2 * math.cos(yaw))
        angle_at_stall = base.read_wheels().left_rad
        clock.sleep(0.5)
        reading = base.read_wheels()
        x, y, yaw = base.true_pose()
    assert reading.left_rad == angle_at_stall and reading.left_rad_s == 0.0
    assert yaw == pytest.approx(R * 8.0 * 0.5 / L)          # the right wheel swings round the left one
    assert (x - L / 2 * math.sin(yaw), y + L / 2 * math.cos(yaw)) == pytest.approx(left_wheel, abs=1e-9)


def test_encoder_dropout_freezes_the_reading_not_the_wheel() -> None:
    clock = SimClock()
    base = ideal_base(clock)
    with base:
        base.set_wheel_velocities(8.0, 8.0)
        base.inject_fault("encoder_dropout", wheel="right", after_s=0.5)
        clock.sleep(0.5)
        frozen = base.read_wheels().right_rad
        clock.sleep(1.0)
        reading = base.read_wheels()
        assert reading.right_rad == frozen and reading.right_rad_s == 0.0
        assert reading.left_rad == pytest.approx(12.0, abs=1e-3)
        assert base.true_pose()[0] == pytest.approx(R * 8.0 * 1.5)  # the robot drove on
        base.clear_faults()
        assert base.read_wheels().right_rad == pytest.approx(12.0, abs=1e-3)


def test_stuck_setpoint_ignores_new_commands_even_zero() -> None:
    clock = SimClock()
    base = ideal_base(clock)
    with base:
        base.set_wheel_velocities(4.0, 4.0)
        clock.sleep(0.1)
        base.inject_fault("stuck_setpoint")
        base.set_wheel_velocities(9.0, 1.0)
        clock.sleep(0.1)
        base.stop()
        clock.sleep(0.1)
        assert base.read_wheels().left_rad_s == 4.0
        base.clear_faults()
        base.stop()
        clock.sleep(0.1)
        assert base.read_wheels().left_rad_s == 0.0
    assert base.commands[-1][1:] == (0.0, 0.0)


def test_latency_delays_every_command() -> None:
    clock = SimClock()
    base = ideal_base(clock)
    with base:
        base.inject_fault("latency", delay_s=0.3)
        base.set_wheel_velocities(5.0, 5.0)
        clock.sleep(0.29)
        assert base.read_wheels().left_rad_s == 0.0
        clock.sleep(0.02)
        assert base.read_wheels().left_rad_s == 5.0
        base.stop()
        clock.sleep(0.2)
        assert base.read_wheels().left_rad_s == 5.0
        clock.sleep(0.11)
        assert base.read_wheels().left_rad_s == 0.0


@pytest.mark.parametrize("kind, params, message", [
    ("wheel_on_fire", {}, "unknown fault kind"),
    ("latency", {}, "delay_s"),
    ("latency", {"delay_s": -1.0}, "positive"),
    ("stalled_wheel", {"delay_s": 1.0}, "takes parameters"),
])
def test_bad_faults_are_refused(kind: str, params: dict, message: str) -> None:
    base = ideal_base(SimClock())
    with pytest.raises(ValueError, match=message):
        base.inject_fault(kind, **params)
    with pytest.raises(ValueError, match="wheel"):
        base.inject_fault("stalled_wheel", wheel="middle")


def test_connect_guard_and_stop_on_close_and_on_error() -> None:
    clock = SimClock()
    base = ideal_base(clock)
    with pytest.raises(DeviceError, match="not connected"):
        base.read_wheels()
    with pytest.raises(DeviceError, match="not connected"):
        base.set_wheel_velocities(1.0, 1.0)
    with pytest.raises(RuntimeError, match="boom"):
        with base:
            base.set_wheel_velocities(3.0, 3.0)
            raise RuntimeError("boom")
    assert base.commands[-1][1:] == (0.0, 0.0)
    with pytest.raises(DeviceError, match="not connected"):
        base.read_wheels()
    base.close()                                             # closing twice is harmless
    with base:
        with pytest.raises(DeviceError, match="not a finite number"):
            base.set_wheel_velocities(math.nan, 0.0)


def test_from_config_uses_the_robot_and_its_imperfections() -> None:
    cfg = MockBaseConfig(driver="sim", wheel_radius_m=0.05, wheel_separation_m=0.3, max_linear_m_s=0.6,
                     max_angular_rad_s=1.5, ticks_per_rev=1024,
                     sim=SimBaseConfig(wheel_radius_error=0.0, slip_sigma=0.0, motor_time_constant_s=0.0))
    clock = SimClock()
    base = MockBase.from_config(cfg, clock, seed=1, start_pose=(2.0, 1.0, math.pi / 2))
    assert base.true_wheel_radius_m == (0.05, 0.05)
    assert base.tick_rad == pytest.approx(2 * math.pi / 1024)
    assert base.max_wheel_rad_s >= 0.6 / 0.05                 # the motors can reach the config's top speed
    with base:
        base.set_wheel_velocities(10.0, 10.0)
        clock.sleep(2.0)
        x, y, yaw = base.true_pose()
    accel_time = 10.0 / base.max_wheel_accel_rad_s2
    assert (x, y, yaw) == pytest.approx((2.0, 1.0 + 0.5 * (2.0 - accel_time / 2), math.pi / 2), abs=1e-3)
