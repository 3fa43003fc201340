"""The executor on the simulated base: where it lands, the limits it keeps, the faults it catches, the stops it makes."""

from __future__ import annotations

import json
import math
import time
from dataclasses import replace
from types import SimpleNamespace

import pytest

from agent.kernel.clock import SimClock
from agent.app.robot_config import DEFAULT_ROBOT_CONFIG, load_robot_config
from mocks.mock_base_config import SimBaseConfig
from agent.executor import ExecutionFault, Executor
from agent.kernel.interfaces import DeviceError
from mocks.mock_base import MockBase

CFG = load_robot_config(DEFAULT_ROBOT_CONFIG)
IDEAL = replace(CFG, base=replace(CFG.base, sim=SimBaseConfig(wheel_radius_error=0.0, slip_sigma=0.0)))
POS_TOL = CFG.executor.position_tolerance_m
YAW_TOL = CFG.executor.heading_tolerance_rad
COMMAND = SimpleNamespace(center_turn=-0.5, turn1=0.3, distance=3.0, turn2=1.2)


def rig(cfg=IDEAL, base_cls=MockBase, seed=0, **executor_kw):
    clock = SimClock()
    base = base_cls.from_config(cfg.base, clock, seed=seed)
    base.connect()
    return clock, base, Executor.from_config(base, clock, cfg, **executor_kw)


def angle_diff(a: float, b: float) -> float:
    return abs(math.remainder(a - b, math.tau))


def test_turn_drive_turn_lands_at_the_analytic_pose() -> None:
    clock, base, executor = rig()
    report = executor.execute(COMMAND)
    # independent of the executor: turn -0.5 then 0.3 gives heading -0.2; 3 m along it; then +1.2
    heading = -0.5 + 0.3
    x, y, yaw = base.true_pose()
    assert math.hypot(x - 3.0 * math.cos(heading), y - 3.0 * math.sin(heading)) < 0.02
    assert angle_diff(yaw, heading + 1.2) < YAW_TOL
    assert report.ok and report.fault is None
    assert [p.kind for p in report.primitives] == ["rotate", "rotate", "drive", "rotate"]
    assert [p.goal for p in report.primitives] == [-0.5, 0.3, 3.0, 1.2]
    for p in report.primitives:
        assert abs(p.residual) <= (POS_TOL if p.kind == "drive" else YAW_TOL)
        assert p.achieved == pytest.approx(p.goal, abs=2 * (POS_TOL if p.kind == "drive" else YAW_TOL))
        assert p.cycles > 10 and p.duration_s == pytest.approx(p.cycles / CFG.executor.rate_hz)
    assert report.loop_rate_hz == pytest.approx(CFG.executor.rate_hz)
    assert report.overruns == 0
    assert report.duration_s == pytest.approx(clock.now())
    assert base.commands[-1][1:] == (0.0, 0.0)
    json.dumps(report.as_dict())


def test_without_the_centring_turn() -> None:
    _, base, executor = rig()
    report = executor.execute(COMMAND, include_center=False)
    assert [p.goal for p in report.primitives] == [0.3, 3.0, 1.2]
    x, y, yaw = base.true_pose()
    assert math.hypot(x - 3.0 * math.cos(0.3), y - 3.0 * math.sin(0.3)) < 0.02
    assert angle_diff(yaw, 1.5) < YAW_TOL


def test_odometry_matches_the_truth_on_a_noise_free_base() -> None:
    _, base, executor = rig()
    report = executor.execute(COMMAND)
    x, y, yaw = base.true_pose()
    ox, oy, oyaw = executor.odometry.pose
    assert math.hypot(x - ox, y - oy) < 0.003
    assert angle_diff(yaw, oyaw) < math.radians(0.2)
    assert report.odometry_pose == executor.odometry.pose


def test_backwards_and_more_than_half_a_turn() -> None:
    _, base, executor = rig()
    back = executor.drive(-1.0)
    assert back.kind == "drive" and abs(back.residual) <= POS_TOL
    assert base.true_pose()[0] == pytest.approx(-1.0, abs=POS_TOL)
    spin = executor.rotate(4.0)
    assert abs(spin.residual) <= YAW_TOL and spin.achieved == pytest.approx(4.0, abs=2 * YAW_TOL)
    assert executor.odometry.total_yaw_rad == pytest.approx(4.0, abs=YAW_TOL)
    assert angle_diff(base.true_pose()[2], 4.0) < YAW_TOL
    assert base.true_pose()[0] == pytest.approx(-1.0, abs=POS_TOL)


def test_commands_stay_inside_the_limits_at_the_loop_rate() -> None:
    _, base, executor = rig()
    executor.execute(COMMAND)
    b = CFG.base
    dt = 1.0 / CFG.executor.rate_hz
    body = []
    for t, left, right in base.commands:
        assert max(abs(left), abs(right)) <= b.max_linear_m_s / b.wheel_radius_m + 1e-9
        v = b.wheel_radius_m * (left + right) / 2
        w = b.wheel_radius_m * (right - left) / b.wheel_separation_m
        assert abs(v) <= b.max_linear_m_s + 1e-9 and abs(w) <= b.max_angular_rad_s + 1e-9
        body.append((t, v, w))
    for (t0, v0, w0), (t1, v1, w1) in zip(body, body[1:]):
        assert (t1 - t0) / dt == pytest.approx(round((t1 - t0) / dt)) and t1 > t0  # on the loop's tick grid
        assert abs(v1 - v0) <= b.max_linear_accel_m_s2 * dt + 1e-9
        assert abs(w1 - w0) <= b.max_angular_accel_rad_s2 * dt + 1e-9
    assert max(abs(v) for _, v, _ in body) == pytest.approx(b.max_linear_m_s, rel=1e-3)  # it uses the speed it may


@pytest.mark.parametrize("fault, params, after_s, expected", [
    ("stalled_wheel", {}, 1.5, "stall"),
    ("encoder_dropout", {}, 1.5, "stall"),
    ("stuck_setpoint", {}, 2.0, "slip"),     # stuck at cruise: the wheels do not slow down when told
    ("stuck_setpoint", {}, 0.0, "stall"),    # stuck at zero: commanded but not moving
    ("latency", {"delay_s": 0.3}, 0.0, "stall"),  # dead time beyond response time + stall window: never starts
    ("latency", {"delay_s": 0.3}, 2.0, "slip"),   # the same lag from cruise: the wheels lag every change
])
def test_each_injected_fault_is_caught_as_its_kind(fault, params, after_s, expected) -> None:
    clock, base, executor = rig()
    base.inject_fault(fault, wheel="right", after_s=after_s, **params)
    with pytest.raises(ExecutionFault) as caught:
        executor.drive(3.0)
    assert caught.value.kind == expected
    report = caught.value.report
    assert not report.ok and report.fault.kind == expected and report.fault.message == str(caught.value)
    partial = report.primitives[-1]
    assert partial.kind == "drive" and partial.goal == 3.0
    assert base.commands[-1][1:] == (0.0, 0.0)
    assert base.commands[-1][0] == clock.now()              # commanded to zero at once, in the faulting cycle
    json.dumps(report.as_dict())


def test_a_stall_during_a_turn_stops_within_the_stall_window() -> None:
    clock, base, executor = rig()
    base.inject_fault("stalled_wheel", wheel="left", after_s=0.3)
    with pytest.raises(ExecutionFault) as caught:
        executor.execute(COMMAND)
    assert caught.value.kind == "stall" and "left wheel" in str(caught.value)
    assert [p.kind for p in caught.value.report.primitives] == ["rotate"]
    window_s = CFG.executor.stall_time_s
    assert 0.3 + window_s <= clock.now() <= 0.3 + window_s + 0.1
    assert base.commands[-1][1:] == (0.0, 0.0)


def test_moderate_latency_is_tolerated() -> None:
    _, base, executor = rig()
    base.inject_fault("latency", delay_s=0.1)
    report = executor.execute(COMMAND)
    assert report.ok
    heading = -0.2
    x, y, yaw = base.true_pose()
    assert math.hypot(x - 3.0 * math.cos(heading), y - 3.0 * math.sin(heading)) < 0.03
    assert angle_diff(yaw, 1.0) < YAW_TOL


def test_timeout_when_the_allowance_is_the_bare_profile() -> None:
    tight = replace(IDEAL, executor=replace(IDEAL.executor, time_factor=1.0, time_margin_s=0.0))
    clock, base, executor = rig(tight)
    with pytest.raises(ExecutionFault) as caught:
        executor.rotate(1.0)
    assert caught.value.kind == "timeout" and "allowance" in str(caught.value)
    assert base.commands[-1][1:] == (0.0, 0.0)


def test_cancel_stops_at_the_next_cycle() -> None:
    clock = SimClock()
    base = MockBase.from_config(IDEAL.base, clock)
    base.connect()
    executor = Executor.from_config(base, clock, IDEAL, cancel=lambda: clock.now() >= 1.0)
    with pytest.raises(ExecutionFault) as caught:
        executor.drive(3.0)
    assert caught.value.kind == "cancelled"
    assert clock.now() == pytest.approx(1.0)
    assert base.commands[-1] == (clock.now(), 0.0, 0.0)


class FlakyBus(MockBase):
    """A base whose bus fails after 1 s: reads raise, or non-zero commands raise."""

    fail = "read"

    def read_wheels(self):
        if self.fail == "read" and self._clock.now() > 1.0:
            raise DeviceError("mock base: no status packet from servo 1")
        return super().read_wheels()

    def set_wheel_velocities(self, left_rad_s, right_rad_s):
        if self.fail == "command" and self._clock.now() > 1.0 and (left_rad_s or right_rad_s):
            raise DeviceError("mock base: write failed")
        super().set_wheel_velocities(left_rad_s, right_rad_s)


@pytest.mark.parametrize("fail", ["read", "command"])
def test_an_exception_from_the_base_is_a_comm_fault_and_the_base_is_stopped(fail: str) -> None:
    FlakyBus.fail = fail
    clock, base, executor = rig(base_cls=FlakyBus)
    with pytest.raises(ExecutionFault) as caught:
        executor.execute(COMMAND)
    assert caught.value.kind == "comm"
    assert isinstance(caught.value.__cause__, DeviceError)
    assert base.commands[-1][1:] == (0.0, 0.0)


def test_an_error_outside_the_base_still_stops_it_and_propagates_unchanged() -> None:
    clock = SimClock()
    base = MockBase.from_config(IDEAL.base, clock)
    base.connect()

    def cancel() -> bool:
        if clock.now() > 0.5:
            raise KeyboardInterrupt
        return False

    executor = Executor.from_config(base, clock, IDEAL, cancel=cancel)
    with pytest.raises(KeyboardInterrupt):
        executor.drive(2.0)
    assert base.commands[-1][1:] == (0.0, 0.0)


class SlowBus(MockBase):
    """Each read takes 30 ms of (simulated) time: longer than a 20 ms cycle."""

    def read_wheels(self):
        self._clock.sleep(0.03)
        return super().read_wheels()


def test_overruns_are_counted_and_the_achieved_rate_reported() -> None:
    _, _, executor = rig(base_cls=SlowBus)
    report = executor.execute(COMMAND)
    assert report.overruns == report.cycles
    assert report.loop_rate_hz == pytest.approx(1 / 0.03, rel=0.01)


def test_runs_faster_than_real_time() -> None:
    clock, _, executor = rig()
    start = time.perf_counter()
    executor.execute(COMMAND)
    wall_s = time.perf_counter() - start
    assert clock.now() > 5.0
    assert wall_s < clock.now() / 10


def test_imperfect_base_odometry_closes_but_truth_drifts_reproducibly() -> None:
    def run(seed: int):
        _, base, executor = rig(CFG, seed=seed)
        report = executor.execute(COMMAND)
        return report, base.true_pose(), executor.odometry.pose

    report, truth, odometry = run(seed=5)
    assert report.ok
    assert all(abs(p.residual) <= (POS_TOL if p.kind == "drive" else YAW_TOL) for p in report.primitives)
    assert math.hypot(truth[0] - odometry[0], truth[1] - odometry[1]) > 0.005   # odometry is not the truth
    _, truth_again, odometry_again = run(seed=5)
    assert (truth_again, odometry_again) == (truth, odometry)
    assert run(seed=6)[1] != truth


def test_bad_command_is_refused_before_moving() -> None:
    _, base, executor = rig()
    with pytest.raises(ValueError, match="command.distance"):
        executor.execute(SimpleNamespace(center_turn=0.0, turn1=0.1, distance=math.nan, turn2=0.0))
    with pytest.raises(ValueError, match="angle_rad"):
        executor.rotate(math.inf)
    assert base.commands == []


def test_a_drive_longer_than_the_config_allows_is_refused_before_anything_moves() -> None:
    capped = replace(IDEAL, executor=replace(IDEAL.executor, max_drive_m=2.5))
    _, base, executor = rig(capped)
    with pytest.raises(ExecutionFault, match=r"3\.00 m is longer than the config's executor.max_drive_m \(2\.5 m\)") \
            as info:
        executor.execute(COMMAND)  # its turns come first, but the whole command is refused
    assert info.value.kind == "limit" and not info.value.report.primitives
    assert base.true_pose() == (0.0, 0.0, 0.0)
    assert all(cmd[1:] == (0.0, 0.0) for cmd in base.commands)
    with pytest.raises(ExecutionFault, match="max_drive_m"):
        executor.drive(-2.6)  # backwards counts too
    assert executor.drive(2.5).residual <= POS_TOL  # up to the limit is allowed
