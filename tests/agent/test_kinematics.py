"""Differential-drive kinematics and odometry against closed-form arcs computed here."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mocks.mock_base_config import MockBaseConfig
from agent.kernel.poses import integrate_arc, wrap_angle
from agent.kernel.wheel_base import DiffDrive
from agent.kinematics import Odometry
from agent.kernel.interfaces import WheelState
from tests.analytic import circle_pose

R, L = 0.05, 0.30          # wheel radius, separation
VMAX, WMAX = 0.6, 1.5


def make_drive() -> DiffDrive:
    return DiffDrive(R, L, VMAX, WMAX)


def readings(left_rad_s: float, right_rad_s: float, duration_s: float, steps: int) -> list[WheelState]:
    return [WheelState(k * duration_s / steps, left_rad_s * k * duration_s / steps,
                       right_rad_s * k * duration_s / steps, left_rad_s, right_rad_s) for k in range(steps + 1)]


def test_wheel_speeds_straight_and_spin() -> None:
    drive = make_drive()
    assert drive.wheel_speeds(0.5, 0.0) == pytest.approx((10.0, 10.0))
    assert drive.wheel_speeds(0.0, 1.0) == pytest.approx((-3.0, 3.0))           # 1 rad/s * 0.15 m / 0.05 m
    assert drive.wheel_speeds(-0.2, 0.0) == pytest.approx((-4.0, -4.0))
    assert drive.body_velocity(10.0, 10.0) == pytest.approx((0.5, 0.0))
    assert drive.body_velocity(-3.0, 3.0) == pytest.approx((0.0, 1.0))
    assert drive.max_wheel_rad_s == pytest.approx(VMAX / R)


@given(st.floats(-VMAX / 2, VMAX / 2), st.floats(-WMAX / 2, WMAX / 2))
def test_round_trip_inside_the_limits(v: float, w: float) -> None:
    drive = make_drive()  # at half the limits no wheel reaches its limit, so nothing is clamped
    assert drive.body_velocity(*drive.wheel_speeds(v, w)) == pytest.approx((v, w), abs=1e-12)


@pytest.mark.parametrize("v, w", [(1.2, 0.0), (0.0, -6.0), (0.6, 1.0), (-0.9, 0.7), (0.3, 4.0)])
def test_clamp_keeps_curvature_and_every_limit(v: float, w: float) -> None:
    drive = make_drive()
    left, right = drive.wheel_speeds(v, w)
    v_out, w_out = drive.body_velocity(left, right)
    assert max(abs(left), abs(right)) <= VMAX / R + 1e-9
    assert abs(v_out) <= VMAX + 1e-12 and abs(w_out) <= WMAX + 1e-12
    # one common factor: same direction, same curvature, and one limit reached exactly
    scale = v_out / v if v else w_out / w
    assert 0 < scale < 1
    assert (v_out, w_out) == pytest.approx((scale * v, scale * w), abs=1e-12)
    assert max(abs(v_out) / VMAX, abs(w_out) / WMAX, max(abs(left), abs(right)) / (VMAX / R)) == pytest.approx(1)


def test_wheel_limit_binds_on_a_fast_curve() -> None:
    # (0.6, 1.0): right wheel at (0.6 + 0.15) / 0.05 = 15 rad/s > 12 rad/s -> scaled by 12 / 15
    left, right = make_drive().wheel_speeds(0.6, 1.0)
    assert right == pytest.approx(12.0)
    assert left == pytest.approx((0.6 - 0.15) / R * 12 / 15)


def test_rejects_bad_numbers() -> None:
    drive = make_drive()
    with pytest.raises(ValueError, match="v_m_s"):
        drive.wheel_speeds(math.nan, 0.0)
    with pytest.raises(ValueError, match="right_rad_s"):
        drive.body_velocity(0.0, math.inf)
    with pytest.raises(ValueError, match="wheel_separation_m"):
        DiffDrive(R, 0.0, VMAX, WMAX)


def test_from_config() -> None:
    cfg = MockBaseConfig(driver="sim", wheel_radius_m=0.033, wheel_separation_m=0.16, max_linear_m_s=0.22,
                     max_angular_rad_s=2.84)
    drive = DiffDrive.from_config(cfg)
    assert (drive.wheel_radius_m, drive.wheel_separation_m, drive.max_linear_m_s, drive.max_angular_rad_s) == \
        (0.033, 0.16, 0.22, 2.84)


@pytest.mark.parametrize("left, right", [(6.0, 10.0), (10.0, 6.0), (5.0, 5.0), (-4.0, 4.0), (-8.0, -2.0)])
@pytest.mark.parametrize("steps", [1, 7, 200])
def test_odometry_follows_the_analytic_arc_at_any_step(left: float, right: float, steps: int) -> None:
    odo = Odometry(make_drive())
    for reading in readings(left, right, 2.0, steps):
        odo.update(reading)
    v, w = R * (left + right) / 2, R * (right - left) / L
    x, y, th = circle_pose((0.0, 0.0, 0.0), v, w, 2.0)
    assert odo.pose == pytest.approx((x, y, wrap_angle(th)), abs=1e-9)
    assert odo.total_yaw_rad == pytest.approx(th, abs=1e-9)


def test_circle_radius_and_centre() -> None:
    # left 6, right 10 rad/s: v = 0.4 m/s, w = 2/3 rad/s, radius 0.6 m, centre (0, 0.6): every pose on the circle
    odo = Odometry(make_drive())
    for reading in readings(6.0, 10.0, 5.0, 50):
        x, y, _ = odo.update(reading)
        assert math.hypot(x, y - 0.6) == pytest.approx(0.6, abs=1e-9)


def test_spin_in_place_accumulates_yaw() -> None:
    odo = Odometry(make_drive())
    for reading in readings(-3.0, 3.0, 4.0 * math.pi, 100):  # 1 rad/s for 4 pi s: two full turns
        odo.update(reading)
    x, y, yaw = odo.pose
    assert (x, y) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert odo.total_yaw_rad == pytest.approx(4 * math.pi)
    assert abs(yaw) < 1e-9


def test_reset_makes_a_new_origin() -> None:
    odo = Odometry(make_drive())
    odo.update(WheelState(0.0, 0.0, 0.0, 0.0, 0.0))
    odo.update(WheelState(1.0, 20.0, 20.0, 0.0, 0.0))
    assert odo.pose == pytest.approx((1.0, 0.0, 0.0))
    odo.reset()
    assert odo.pose == (0.0, 0.0, 0.0)
    odo.update(WheelState(2.0, 30.0, 30.0, 0.0, 0.0))   # only the reference: no jump from the old reading
    assert odo.pose == (0.0, 0.0, 0.0)
    odo.update(WheelState(3.0, 40.0, 40.0, 0.0, 0.0))
    assert odo.pose == pytest.approx((0.5, 0.0, 0.0))


def test_integrate_arc_straight_and_quarter_circle() -> None:
    assert integrate_arc((1.0, 2.0, math.pi / 2), 3.0, 0.0) == pytest.approx((1.0, 5.0, math.pi / 2))
    # a quarter circle of radius 2 turning left from the origin ends at (2, 2) facing +y
    assert integrate_arc((0.0, 0.0, 0.0), math.pi, math.pi / 2) == pytest.approx((2.0, 2.0, math.pi / 2))
