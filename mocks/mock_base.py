"""A simulated differential base on a simulated clock: wheel setpoints in, quantised encoder readings out.

The physics advances lazily to `clock.now()` in fixed substeps on a grid anchored at construction, whenever the
base is touched, so a run depends only on the commands and their times, not on how often anyone looks.
Motors follow their setpoints with a first-order lag inside speed and acceleration limits; each wheel's true
radius differs from nominal by a seeded error and every substep adds seeded slip, so odometry drifts from the true
pose as it does on a real robot. Faults can be injected to exercise the executor's checks.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from agent.kernel.clock import Clock
from mocks.mock_base_config import MockBaseConfig
from agent.kernel.poses import Pose, integrate_arc, wrap_angle
from agent.kernel.interfaces import DeviceContext, DeviceError, WheelState

DEVICE = "mock base"
WHEELS = ("left", "right")
# Fault kinds -> the parameters each one takes (beyond wheel and after_s).
FAULT_PARAMS: dict[str, tuple[str, ...]] = {
    "stalled_wheel": (),      # the wheel stops turning (blocked): its encoder stops and the robot pivots on it
    "encoder_dropout": (),    # the wheel's encoder reading freezes (reported speed 0) while the wheel turns on
    "stuck_setpoint": (),     # the base ignores new setpoints (zero included) and keeps the last one
    "latency": ("delay_s",),  # every command takes effect delay_s after it was sent
}
PER_WHEEL_FAULTS = ("stalled_wheel", "encoder_dropout")
# The simulated motors can do a little more than the limits the config lets the executor use.
SPEED_HEADROOM = 1.25
ACCEL_HEADROOM = 2.0
_GRID_EPS = 1e-9  # relative slack so a clock reading exactly on a substep boundary counts as reaching it


@dataclass
class _Fault:
    kind: str
    wheels: tuple[int, ...]
    active_from_s: float
    delay_s: float = 0.0
    frozen_rad: dict[int, float] = field(default_factory=dict)  # encoder_dropout: reading at activation


class MockBase(DeviceContext):
    """Implements agent.kernel.interfaces.DifferentialBase. `true_pose()` is the world-frame ground truth."""

    def __init__(self, clock: Clock, *, wheel_radius_m: float, wheel_separation_m: float, max_wheel_rad_s: float,
                 max_wheel_accel_rad_s2: float, ticks_per_rev: float, motor_time_constant_s: float = 0.05,
                 wheel_radius_error: float = 0.01, slip_sigma: float = 0.01, seed: int = 0,
                 start_pose: Pose = (0.0, 0.0, 0.0), physics_dt_s: float = 0.005) -> None:
        positive = {"wheel_radius_m": wheel_radius_m, "wheel_separation_m": wheel_separation_m,
                    "max_wheel_rad_s": max_wheel_rad_s, "max_wheel_accel_rad_s2": max_wheel_accel_rad_s2,
                    "ticks_per_rev": ticks_per_rev, "physics_dt_s": physics_dt_s}
        non_negative = {"motor_time_constant_s": motor_time_constant_s, "wheel_radius_error": wheel_radius_error,
                        "slip_sigma": slip_sigma}
        for name, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{DEVICE}: {name} must be a positive finite number, got {value!r}")
        for name, value in non_negative.items():
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{DEVICE}: {name} must be a finite number >= 0, got {value!r}")
        if len(start_pose) != 3 or not all(math.isfinite(v) for v in start_pose):
            raise ValueError(f"{DEVICE}: start_pose must be three finite numbers (x_m, y_m, yaw_rad), "
                             f"got {start_pose!r}")
        self._clock = clock
        self.wheel_radius_m = float(wheel_radius_m)
        self.wheel_separation_m = float(wheel_separation_m)
        self.max_wheel_rad_s = float(max_wheel_rad_s)
        self.max_wheel_accel_rad_s2 = float(max_wheel_accel_rad_s2)
        self.tick_rad = math.tau / float(ticks_per_rev)
        self.motor_time_constant_s = float(motor_time_constant_s)
        self.physics_dt_s = float(physics_dt_s)
        self._rng = np.random.default_rng(seed)
        self.true_wheel_radius_m = tuple(
            self.wheel_radius_m * (1.0 + wheel_radius_error * float(e)) for e in self._rng.standard_normal(2))
        self._slip_sigma = float(slip_sigma)
        self._lag_keep = math.exp(-self.physics_dt_s / self.motor_time_constant_s) if motor_time_constant_s > 0 else 0.0
        self._t0 = clock.now()
        self._steps = 0
        self._pose: Pose = tuple(float(v) for v in start_pose)
        self._angle = [0.0, 0.0]       # true wheel angles, rad
        self._speed = [0.0, 0.0]       # true wheel speeds, rad/s
        self._setpoint = [0.0, 0.0]    # what the motors are trying to reach
        self._pending: deque[tuple[float, float, float]] = deque()  # (effective time, left, right)
        self._faults: list[_Fault] = []
        self._connected = False
        self.commands: list[tuple[float, float, float]] = []  # every command received: (clock time, left, right)
        self.trajectory: list[tuple[float, float, float, float]] = []  # true (t, x, y, yaw) at each encoder read

    @classmethod
    def from_config(cls, base_cfg: MockBaseConfig, clock: Clock, seed: int = 0,
                    start_pose: Pose = (0.0, 0.0, 0.0)) -> "MockBase":
        r, half_track = base_cfg.wheel_radius_m, 0.5 * base_cfg.wheel_separation_m
        wheel_accel = max(base_cfg.max_linear_accel_m_s2, base_cfg.max_angular_accel_rad_s2 * half_track) / r
        return cls(clock, wheel_radius_m=r, wheel_separation_m=base_cfg.wheel_separation_m,
                   max_wheel_rad_s=SPEED_HEADROOM * base_cfg.max_linear_m_s / r,
                   max_wheel_accel_rad_s2=ACCEL_HEADROOM * wheel_accel, ticks_per_rev=base_cfg.ticks_per_rev,
                   motor_time_constant_s=base_cfg.sim.motor_time_constant_s,
                   wheel_radius_error=base_cfg.sim.wheel_radius_error, slip_sigma=base_cfg.sim.slip_sigma,
                   seed=seed, start_pose=start_pose)

    # --- DifferentialBase -----------------------------------------------------------------------------------------

    def connect(self) -> None:
        self._connected = True

    def close(self) -> None:
        if self._connected:
            self.stop()
            self._connected = False

    def stop(self) -> None:
        self.set_wheel_velocities(0.0, 0.0)

    def set_wheel_velocities(self, left_rad_s: float, right_rad_s: float) -> None:
        self._require_connection("set_wheel_velocities()")
        for name, value in (("left", left_rad_s), ("right", right_rad_s)):
            if not math.isfinite(value):
                raise DeviceError(f"{DEVICE}: {name} wheel setpoint {value!r} rad/s is not a finite number")
        self._advance()
        now = self._clock.now()
        self.commands.append((now, float(left_rad_s), float(right_rad_s)))
        delay_s = max((f.delay_s for f in self._faults if f.kind == "latency" and now >= f.active_from_s),
                      default=0.0)
        self._pending.append((now + delay_s, float(left_rad_s), float(right_rad_s)))

    def read_wheels(self) -> WheelState:
        self._require_connection("read_wheels()")
        self._advance()
        angles, speeds = [], []
        for i in range(2):
            frozen = next((f.frozen_rad[i] for f in self._faults if i in f.frozen_rad), None)
            if frozen is None:
                angles.append(round(self._angle[i] / self.tick_rad) * self.tick_rad)
                speeds.append(self._speed[i])
            else:
                angles.append(frozen)
                speeds.append(0.0)
        self.trajectory.append((self._physics_time(), *self._pose))
        return WheelState(self._physics_time(), angles[0], angles[1], speeds[0], speeds[1])

    # --- simulation -----------------------------------------------------------------------------------------------

    def true_pose(self) -> Pose:
        """(x_m, y_m, yaw_rad) of the base in the world frame, yaw in (-pi, pi]."""
        self._advance()
        x, y, yaw = self._pose
        return x, y, wrap_angle(yaw)

    def inject_fault(self, kind: str, wheel: str = "left", after_s: float = 0.0, **params: float) -> None:
        """Start a fault `after_s` seconds from now. `wheel` ("left", "right" or "both") is for the per-wheel kinds."""
        if kind not in FAULT_PARAMS:
            raise ValueError(f"{DEVICE}: unknown fault kind {kind!r}; known: {', '.join(FAULT_PARAMS)}")
        expected = set(FAULT_PARAMS[kind])
        if set(params) != expected:
            raise ValueError(f"{DEVICE}: fault {kind!r} takes parameters {sorted(expected) or 'none'}, "
                             f"got {sorted(params) or 'none'}")
        if not (math.isfinite(after_s) and after_s >= 0):
            raise ValueError(f"{DEVICE}: after_s must be a finite number >= 0, got {after_s!r}")
        delay_s = float(params.get("delay_s", 0.0))
        if kind == "latency" and not (math.isfinite(delay_s) and delay_s > 0):
            raise ValueError(f"{DEVICE}: latency delay_s must be a positive finite number, got {delay_s!r}")
        if wheel not in (*WHEELS, "both"):
            raise ValueError(f"{DEVICE}: wheel must be 'left', 'right' or 'both', got {wheel!r}")
        wheels = (0, 1) if wheel == "both" else (WHEELS.index(wheel),)
        self._advance()
        self._faults.append(_Fault(kind, wheels if kind in PER_WHEEL_FAULTS else (),
                                   self._clock.now() + after_s, delay_s))

    def clear_faults(self) -> None:
        """End every fault: wheels turn again, encoders report the true angle, commands take effect at once."""
        self._advance()
        self._faults.clear()

    def _require_connection(self, what: str) -> None:
        if not self._connected:
            raise DeviceError(f"{DEVICE}: {what} while not connected; call connect() or use it as a context manager")

    def _physics_time(self) -> float:
        return self._t0 + self._steps * self.physics_dt_s

    def _advance(self) -> None:
        """Integrate whole substeps up to the clock's present time."""
        target = math.floor((self._clock.now() - self._t0) / self.physics_dt_s + _GRID_EPS)
        while self._steps < target:
            self._step()

    def _active(self, kind: str, t: float) -> list[_Fault]:
        return [f for f in self._faults if f.kind == kind and t >= f.active_from_s]

    def _step(self) -> None:
        t = self._physics_time()
        dt = self.physics_dt_s
        stuck = bool(self._active("stuck_setpoint", t))
        while self._pending and self._pending[0][0] <= t + _GRID_EPS * dt:
            _, left, right = self._pending.popleft()
            if not stuck:
                self._setpoint = [left, right]
        for f in self._active("encoder_dropout", t):
            for i in f.wheels:
                f.frozen_rad.setdefault(i, round(self._angle[i] / self.tick_rad) * self.tick_rad)
        stalled = {i for f in self._active("stalled_wheel", t) for i in f.wheels}
        slip = self._rng.normal(0.0, self._slip_sigma, 2) if self._slip_sigma > 0 else (0.0, 0.0)
        ground_m = [0.0, 0.0]
        max_change = self.max_wheel_accel_rad_s2 * dt
        for i in range(2):
            speed = self._speed[i]
            if i in stalled:
                new_speed, turned = 0.0, 0.0
            else:
                target = min(max(self._setpoint[i], -self.max_wheel_rad_s), self.max_wheel_rad_s)
                lagged = target + (speed - target) * self._lag_keep
                if abs(lagged - speed) > max_change:  # torque-limited: a linear ramp
                    new_speed = speed + math.copysign(max_change, lagged - speed)
                    turned = 0.5 * (speed + new_speed) * dt
                else:                                 # the exact integral of the first-order response
                    new_speed = lagged
                    turned = target * dt + (speed - target) * self.motor_time_constant_s * (1.0 - self._lag_keep)
            self._angle[i] += turned
            self._speed[i] = new_speed
            ground_m[i] = turned * self.true_wheel_radius_m[i] * (1.0 + float(slip[i]))
        distance_m = 0.5 * (ground_m[0] + ground_m[1])
        turn_rad = (ground_m[1] - ground_m[0]) / self.wheel_separation_m
        self._pose = integrate_arc(self._pose, distance_m, turn_rad)
        self._steps += 1
