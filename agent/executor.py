"""Motion primitives on a differential base, shaped like Nav2's timed behaviours (Spin, DriveOnHeading).

Each primitive runs a fixed-rate loop on the clock: read the encoders, update odometry, check the watchdogs, and
command the next speed of a trapezoidal profile computed against the distance left *by odometry*, so the motion
closes on odometry and ends with a slow creep and a settle inside the tolerance. A primitive fails with
`ExecutionFault` when it runs out of its time allowance ("timeout"), when a commanded wheel shows no encoder progress
("stall"), when a wheel's measured speed stays far from what was commanded ("slip"), when `cancel()` says so
("cancelled"), when the base's own sensors report a hazard such as a bump ("hazard") or when the base raises
("comm"). A drive longer than the config's `executor.max_drive_m` is refused
before anything moves ("limit"). On every fault or exception, and at every normal end, the base is commanded to zero.

Within one `execute()` the headings are planned ahead: each turn aims at the heading the whole command intends and
the drive holds it, so a residual left by one primitive is corrected by the next instead of adding up.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass
from typing import Any, Callable, Literal

from agent.geometry import PathCommand
from agent.kernel.clock import Clock
from agent.config import ExecutorConfig, RobotConfig
from agent.kernel.poses import Pose
from agent.kernel.wheel_base import DiffDrive
from agent.kinematics import Odometry
from agent.kernel.interfaces import DifferentialBase, HazardStop, WheelState

FaultKind = Literal["timeout", "stall", "slip", "cancelled", "comm", "limit", "hazard"]
PrimitiveKind = Literal["rotate", "drive"]

DECEL_SHARE = 0.8        # the profile brakes at this share of the acceleration limit, leaving room to correct
BRAKE_LAG_S = 0.1        # braking allows for this much delay between a command and the wheels following it
CREEP_SHARE = 0.1        # creep speed as a share of the speed limit ...
CREEP_TOLERANCE_PER_CYCLE = 0.25  # ... and at most this share of the tolerance per cycle
CREEP_HALVINGS = 3       # each overshoot halves the creep speed, at most this many times
HEADING_GAIN_PER_S = 3.0  # drive: angular speed per radian of heading error
HEADING_SHARE = 0.5       # drive: the correction uses at most this share of the angular speed limit
STALL_SHARE = 0.02        # a wheel counts as commanded to move above this share of the wheel speed limit
STOPPED_SHARE = 0.02      # and as stopped below it
OVERRUN_SLACK_S = 1e-6    # clock rounding that does not count as a missed tick
MAX_RAMP_PERIODS = 3      # a late cycle ramps the speed by at most this many periods' worth of acceleration


@dataclass(frozen=True)
class PrimitiveReport:
    """One rotate (radians) or drive (metres): asked, done by odometry, left to the target, time and loop cycles."""

    kind: PrimitiveKind
    goal: float
    achieved: float
    residual: float
    duration_s: float
    cycles: int

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Fault:
    kind: FaultKind
    message: str


@dataclass(frozen=True)
class ExecutionReport:
    """The primitives run (the last one partial when a fault stopped it), loop timing and the odometry pose."""

    primitives: tuple[PrimitiveReport, ...]
    duration_s: float
    cycles: int
    overruns: int
    odometry_pose: Pose
    fault: Fault | None = None
    worst_cycle_s: float = 0.0  # the longest time from one cycle's start to the next's

    @property
    def ok(self) -> bool:
        return self.fault is None

    @property
    def loop_rate_hz(self) -> float:
        """Cycles per second actually achieved."""
        return self.cycles / self.duration_s if self.duration_s > 0 else 0.0

    def as_dict(self) -> dict[str, Any]:
        return {"ok": self.ok, "fault": asdict(self.fault) if self.fault else None,
                "primitives": [p.as_dict() for p in self.primitives], "duration_s": self.duration_s,
                "cycles": self.cycles, "loop_rate_hz": self.loop_rate_hz, "overruns": self.overruns,
                "worst_cycle_s": self.worst_cycle_s, "odometry_pose": list(self.odometry_pose)}


@dataclass
class LoopStats:
    """The control loop's timing over every call of one executor: what a run on real hardware achieved."""

    cycles: int = 0
    duration_s: float = 0.0
    overruns: int = 0
    worst_cycle_s: float = 0.0

    def add(self, report: ExecutionReport) -> None:
        self.cycles += report.cycles
        self.duration_s += report.duration_s
        self.overruns += report.overruns
        self.worst_cycle_s = max(self.worst_cycle_s, report.worst_cycle_s)

    def as_dict(self) -> dict[str, Any]:
        rate = self.cycles / self.duration_s if self.duration_s > 0 else 0.0
        return {**asdict(self), "loop_rate_hz": rate}


class ExecutionFault(RuntimeError):
    """A primitive stopped on a fault; the base has been commanded to zero. `str()` is the message."""

    def __init__(self, kind: FaultKind, message: str, report: ExecutionReport) -> None:
        super().__init__(message)
        self.kind, self.message, self.report = kind, message, report


class _Abort(Exception):
    """Internal: a watchdog fired inside the loop."""

    def __init__(self, kind: FaultKind, message: str) -> None:
        super().__init__(message)
        self.kind, self.message = kind, message


@dataclass(frozen=True)
class _Motion:
    """One primitive as the loop sees it: a scalar progress (yaw or distance along the heading) to bring to target."""

    kind: PrimitiveKind
    goal: float
    target: float
    progress: Callable[[], float]
    speed_limit: float
    accel_limit: float
    creep: float
    tolerance: float
    heading_rad: float  # drive: the heading to hold (total yaw, unwrapped)


class _Profile:
    """The speed goal along one primitive's axis, from what odometry says is left.

    A trapezoid (accelerate, cruise, brake so as to stop at the target) up to the first arrival within half the
    tolerance; then zero until the wheels are at rest; then done if inside the tolerance, or a creep back that
    halves its speed at every overshoot, so a lagging base still converges.
    """

    def __init__(self, m: _Motion) -> None:
        self.m = m
        self.decel = DECEL_SHARE * m.accel_limit
        self.lag = self.decel * BRAKE_LAG_S
        self.creep = m.creep
        self.reached = self.settling = False
        self.direction = 0.0

    def goal(self, remaining: float, at_rest: bool) -> float | None:
        """The axis speed to aim at, or None when the primitive is done."""
        tolerance = self.m.tolerance
        if self.settling:
            if not at_rest:
                return 0.0
            if abs(remaining) <= tolerance:
                return None
            self.settling = False
        elif abs(remaining) <= 0.5 * tolerance:
            self.settling = self.reached = True
            return 0.0
        direction = math.copysign(1.0, remaining)
        if self.reached and direction != self.direction:
            self.creep = max(0.5 * self.creep, self.m.creep / 2 ** CREEP_HALVINGS)
        self.direction = direction
        braking = math.sqrt(self.lag * self.lag + 2.0 * self.decel * abs(remaining)) - self.lag
        ceiling = self.creep if self.reached else self.m.speed_limit
        return direction * min(max(braking, self.creep), ceiling)


class _Run:
    """Fixed-rate timing and the primitives of one call: ticks on the clock's grid, overruns, reports."""

    def __init__(self, clock: Clock, period_s: float) -> None:
        self.clock, self.period_s = clock, period_s
        self.start_s = self._anchor_s = self._cycle_start_s = clock.now()
        self._ticks = 0
        self.cycles = self.overruns = 0
        self.worst_cycle_s = 0.0
        self.primitives: list[PrimitiveReport] = []

    def wait_next_tick(self) -> None:
        """End a cycle: sleep until the next tick, or count an overrun and start the next cycle at once."""
        self.cycles += 1
        self._ticks += 1
        due_s = self._anchor_s + self._ticks * self.period_s
        now = self.clock.now()
        if now > due_s + OVERRUN_SLACK_S:
            self.overruns += 1
            self._anchor_s, self._ticks = now, 0
        else:
            self.clock.sleep(due_s - now)
        now = self.clock.now()
        self.worst_cycle_s = max(self.worst_cycle_s, now - self._cycle_start_s)
        self._cycle_start_s = now

    def report(self, pose: Pose, fault: Fault | None = None) -> ExecutionReport:
        return ExecutionReport(tuple(self.primitives), self.clock.now() - self.start_s, self.cycles, self.overruns,
                               pose, fault, self.worst_cycle_s)


class _Watchdog:
    """Stall and slip checks for one primitive, fed once per cycle."""

    def __init__(self, cfg: ExecutorConfig, period_s: float, response_cycles: int, moving_rad_s: float,
                 divergence_floor_rad_s: float) -> None:
        self.cfg, self.period_s = cfg, period_s
        self.stall_cycles = max(2, math.ceil(cfg.stall_time_s / period_s - 1e-9))
        self.moving_rad_s = moving_rad_s
        self.floor_rad_s = divergence_floor_rad_s
        self.recent: deque[tuple[float, float]] = deque(maxlen=response_cycles)  # wheel setpoints sent
        self.response_cycles = response_cycles
        self._stall = [0, 0]
        self._turning = [False, False]  # the wheel has moved since it was last commanded from rest
        self._slip = 0
        self._armed_in: int | None = None  # cycles until the slip check starts, once the first acceleration ended

    def sent(self, setpoint: tuple[float, float], accelerating: bool) -> None:
        self.recent.append(setpoint)
        if self._armed_in is None and not accelerating:
            self._armed_in = self.response_cycles
        elif self._armed_in:
            self._armed_in -= 1

    def check(self, before: WheelState, now: WheelState) -> None:
        if not self.recent:
            return
        setpoint = self.recent[-1]
        angles = ((before.left_rad, now.left_rad), (before.right_rad, now.right_rad))
        progressed = [a1 != a0 for a0, a1 in angles]
        # A turning wheel that stops dead while commanded is blocked: stall after stall_time_s. A wheel commanded
        # from rest first gets the base's response time to start (a late start is the slip check's business).
        for i, name in enumerate(("left", "right")):
            commanded = abs(setpoint[i]) >= self.moving_rad_s
            self._turning[i] = commanded and (self._turning[i] or progressed[i])
            self._stall[i] = self._stall[i] + 1 if commanded and not progressed[i] else 0
            if self._stall[i] >= self.stall_cycles + (0 if self._turning[i] else self.response_cycles):
                raise _Abort("stall", f"{name} wheel commanded {setpoint[i]:+.2f} rad/s but its encoder did not "
                                      f"move for {self._stall[i]} cycles ({self._stall[i] * self.period_s:.2f} s)")
        # Once the first acceleration is over and the motors had a response window to follow, each moving wheel's
        # speed must lie near the range of setpoints sent within that window (which covers the motors' lag).
        if self._armed_in is None or self._armed_in > 0:
            return
        measured = (now.left_rad_s, now.right_rad_s)
        worst, worst_wheel = 0.0, 0
        for i in range(2):
            if not progressed[i]:
                continue  # no encoder progress is the stall check's business
            low = min(s[i] for s in self.recent)
            high = max(s[i] for s in self.recent)
            off = max(low - measured[i], measured[i] - high, 0.0) / max(abs(setpoint[i]), self.floor_rad_s)
            if off > worst:
                worst, worst_wheel = off, i
        self._slip = self._slip + 1 if worst > self.cfg.slip_tolerance else 0
        if self._slip >= self.cfg.slip_cycles:
            name = ("left", "right")[worst_wheel]
            raise _Abort("slip", f"{name} wheel turns at {measured[worst_wheel]:+.2f} rad/s against a setpoint of "
                                 f"{setpoint[worst_wheel]:+.2f} rad/s (off by {worst:.0%}) for {self._slip} cycles")


def _trapezoid_duration_s(distance: float, speed: float, accel: float) -> float:
    """Time for a rest-to-rest move of `distance` under the speed and acceleration limits."""
    distance = abs(distance)
    if distance <= speed * speed / accel:
        return 2.0 * math.sqrt(distance / accel)
    return distance / speed + speed / accel


def _finite(name: str, value: Any) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"executor: {name} must be a number, got {value!r}") from None
    if not math.isfinite(number):
        raise ValueError(f"executor: {name} must be finite, got {number!r}")
    return number


def _step_towards(current: float, goal: float, max_step: float) -> float:
    return current + min(max(goal - current, -max_step), max_step)


class Executor:
    """Runs rotate / drive primitives and turn-drive-turn commands on a base, closing on wheel odometry.

    `response_time_s` is how long the base may take to follow a setpoint (loop, bus and motor lag together):
    wheels lagging more than that count as slip.
    """

    def __init__(self, base: DifferentialBase, clock: Clock, drive: DiffDrive, cfg: ExecutorConfig,
                 max_linear_accel_m_s2: float, max_angular_accel_rad_s2: float,
                 cancel: Callable[[], bool] | None = None, *, response_time_s: float = 0.2) -> None:
        self.base, self.clock, self.kinematics, self.cfg = base, clock, drive, cfg
        self.max_linear_accel_m_s2 = _finite("max_linear_accel_m_s2", max_linear_accel_m_s2)
        self.max_angular_accel_rad_s2 = _finite("max_angular_accel_rad_s2", max_angular_accel_rad_s2)
        if self.max_linear_accel_m_s2 <= 0 or self.max_angular_accel_rad_s2 <= 0:
            raise ValueError("executor: acceleration limits must be positive")
        if _finite("response_time_s", response_time_s) <= 0:
            raise ValueError(f"executor: response_time_s must be positive, got {response_time_s!r}")
        self.cancel = cancel
        self.period_s = 1.0 / cfg.rate_hz
        self.response_cycles = max(1, math.ceil(response_time_s * cfg.rate_hz))
        self.odometry = Odometry(drive)
        self.loop_stats = LoopStats()

    @classmethod
    def from_config(cls, base: DifferentialBase, clock: Clock, robot_cfg: RobotConfig,
                    cancel: Callable[[], bool] | None = None) -> "Executor":
        return cls(base, clock, DiffDrive.from_config(robot_cfg.base), robot_cfg.executor,
                   robot_cfg.base.max_linear_accel_m_s2, robot_cfg.base.max_angular_accel_rad_s2, cancel)

    # --- public primitives ----------------------------------------------------------------------------------------

    def rotate(self, angle_rad: float) -> PrimitiveReport:
        """Turn in place by `angle_rad` (CCW positive)."""
        return self._run([("rotate", _finite("angle_rad", angle_rad))]).primitives[0]

    def drive(self, distance_m: float) -> PrimitiveReport:
        """Drive straight on the present heading by `distance_m` (negative: backwards)."""
        return self._run([("drive", _finite("distance_m", distance_m))]).primitives[0]

    def execute(self, cmd: PathCommand, *, include_center: bool = True) -> ExecutionReport:
        """Run a path command: [centring turn,] turn1, drive, turn2 (cmd.center_turn, .turn1, .distance, .turn2)."""
        amounts = {name: _finite(f"command.{name}", getattr(cmd, name))
                   for name in ("center_turn", "turn1", "distance", "turn2")}
        steps: list[tuple[PrimitiveKind, float]] = [("rotate", amounts["center_turn"])] if include_center else []
        steps += [("rotate", amounts["turn1"]), ("drive", amounts["distance"]), ("rotate", amounts["turn2"])]
        return self._run(steps)

    # --- the loop -------------------------------------------------------------------------------------------------

    def _run(self, steps: list[tuple[PrimitiveKind, float]]) -> ExecutionReport:
        run = _Run(self.clock, self.period_s)
        try:
            self._check_drive_limit(steps)
            self._read()
            run.wait_next_tick()  # the first cycle reads again; a base with a sensor stream needs a new frame
            heading = self.odometry.total_yaw_rad
            for kind, amount in steps:
                if kind == "rotate":
                    heading += amount
                    motion = self._rotation(amount, heading)
                else:
                    motion = self._translation(amount, heading)
                self._follow(motion, run)
            self._stop()
        except _Abort as abort:
            message = abort.message + self._stop_after_fault()
            report = run.report(self.odometry.pose, Fault(abort.kind, message))
            self.loop_stats.add(report)
            raise ExecutionFault(abort.kind, message, report) from abort.__cause__
        except BaseException as exc:
            failure = self._stop_after_fault()
            if failure:
                exc.add_note(failure.strip("; "))
            raise
        report = run.report(self.odometry.pose)
        self.loop_stats.add(report)
        return report

    def _check_drive_limit(self, steps: list[tuple[PrimitiveKind, float]]) -> None:
        """The whole command is checked before its first primitive: a refused drive must not follow a turn."""
        limit = self.cfg.max_drive_m
        longest = max((abs(amount) for kind, amount in steps if kind == "drive"), default=0.0)
        if limit is not None and longest > limit:
            raise _Abort("limit", f"a drive of {longest:.2f} m is longer than the config's executor.max_drive_m "
                                  f"({limit:g} m); nothing was moved")

    def _rotation(self, goal_rad: float, target_heading_rad: float) -> _Motion:
        tolerance = self.cfg.heading_tolerance_rad
        speed = self.kinematics.max_angular_rad_s
        return _Motion("rotate", goal_rad, target_heading_rad, lambda: self.odometry.total_yaw_rad, speed,
                       self.max_angular_accel_rad_s2, self._creep(speed, tolerance), tolerance, target_heading_rad)

    def _translation(self, goal_m: float, heading_rad: float) -> _Motion:
        x0, y0, _ = self.odometry.pose
        ux, uy = math.cos(heading_rad), math.sin(heading_rad)

        def along_m() -> float:
            x, y, _ = self.odometry.pose
            return (x - x0) * ux + (y - y0) * uy

        tolerance = self.cfg.position_tolerance_m
        speed = self.kinematics.max_linear_m_s
        return _Motion("drive", goal_m, goal_m, along_m, speed, self.max_linear_accel_m_s2,
                       self._creep(speed, tolerance), tolerance, heading_rad)

    def _creep(self, speed_limit: float, tolerance: float) -> float:
        return min(CREEP_SHARE * speed_limit, CREEP_TOLERANCE_PER_CYCLE * tolerance * self.cfg.rate_hz)

    def _body(self, m: _Motion, speed: float, correction: float) -> tuple[float, float]:
        return (speed, correction) if m.kind == "drive" else (0.0, speed)

    def _follow(self, m: _Motion, run: _Run) -> None:
        dt = self.period_s
        t0 = self.clock.now()
        start = m.progress()
        allowance_s = (_trapezoid_duration_s(m.target - start, m.speed_limit, m.accel_limit) * self.cfg.time_factor
                       + self.cfg.time_margin_s)
        creep_wheel = max(abs(s) for s in self.kinematics.wheel_speeds(*self._body(m, m.creep, 0.0)))
        max_wheel = self.kinematics.max_wheel_rad_s
        watch = _Watchdog(self.cfg, dt, self.response_cycles, STALL_SHARE * max_wheel, creep_wheel)
        profile = _Profile(m)
        speed = correction = 0.0
        cycles = 0
        last_command_s = self.clock.now() - dt
        try:
            while True:
                cycles += 1
                if self.cancel is not None and self.cancel():
                    raise _Abort("cancelled", f"{m.kind} {m.goal:+.3f} cancelled")
                before = self.odometry.last_reading
                wheels = self._read()
                elapsed_s = self.clock.now() - t0
                if elapsed_s > allowance_s:
                    raise _Abort("timeout", f"{m.kind} {m.goal:+.3f} not done after {elapsed_s:.2f} s "
                                            f"(allowance {allowance_s:.2f} s, {m.target - m.progress():+.3f} left)")
                watch.check(before, wheels)

                at_rest = (speed == 0.0 and correction == 0.0
                           and max(abs(wheels.left_rad_s), abs(wheels.right_rad_s)) <= STOPPED_SHARE * max_wheel)
                goal_speed = profile.goal(m.target - m.progress(), at_rest)
                if goal_speed is None:  # at rest inside the tolerance: zero is what was commanded last
                    run.wait_next_tick()
                    break
                goal_correction = 0.0
                if m.kind == "drive" and goal_speed != 0.0:
                    limit = HEADING_SHARE * self.kinematics.max_angular_rad_s
                    heading_error = m.heading_rad - self.odometry.total_yaw_rad
                    goal_correction = min(max(HEADING_GAIN_PER_S * heading_error, -limit), limit)
                # Ramp by the time since the last command, so a loop slower than its rate keeps the acceleration.
                now_s = self.clock.now()
                step_s = min(max(now_s - last_command_s, dt), MAX_RAMP_PERIODS * dt)
                last_command_s = now_s
                new_speed = _step_towards(speed, goal_speed, m.accel_limit * step_s)
                new_correction = _step_towards(correction, goal_correction, self.max_angular_accel_rad_s2 * step_s)
                setpoint = self.kinematics.wheel_speeds(*self._body(m, new_speed, new_correction))
                v, w = self.kinematics.body_velocity(*setpoint)  # what the limits let through
                new_speed, new_correction = (v, w) if m.kind == "drive" else (w, 0.0)
                accelerating = abs(new_speed) > abs(speed) or new_speed * speed < 0
                speed, correction = new_speed, new_correction
                self._command(*setpoint)
                watch.sent(setpoint, accelerating)
                run.wait_next_tick()
        except _Abort:
            run.primitives.append(self._report(m, start, t0, cycles))
            raise
        run.primitives.append(self._report(m, start, t0, cycles))

    def _report(self, m: _Motion, start: float, t0: float, cycles: int) -> PrimitiveReport:
        now = m.progress()
        return PrimitiveReport(m.kind, m.goal, now - start, m.target - now, self.clock.now() - t0, cycles)

    # --- the base -------------------------------------------------------------------------------------------------

    def _read(self) -> WheelState:
        try:
            wheels = self.base.read_wheels()
        except HazardStop as exc:
            raise _Abort("hazard", str(exc)) from exc
        except Exception as exc:
            raise _Abort("comm", f"reading the wheels failed: {type(exc).__name__}: {exc}") from exc
        values = (wheels.left_rad, wheels.right_rad, wheels.left_rad_s, wheels.right_rad_s)
        if not all(math.isfinite(v) for v in values):
            raise _Abort("comm", f"the base reported a non-finite wheel state {wheels}")
        self.odometry.update(wheels)
        return wheels

    def _command(self, left_rad_s: float, right_rad_s: float) -> None:
        try:
            self.base.set_wheel_velocities(left_rad_s, right_rad_s)
        except Exception as exc:
            raise _Abort("comm", f"commanding the wheels failed: {type(exc).__name__}: {exc}") from exc

    def _stop(self) -> None:
        try:
            self.base.stop()
        except Exception as exc:
            raise _Abort("comm", f"stopping the base failed: {type(exc).__name__}: {exc}") from exc

    def _stop_after_fault(self) -> str:
        """Command zero at once; '' when that worked, else a note to add to the fault."""
        try:
            self.base.stop()
        except Exception as exc:
            return f"; stopping the base also failed: {type(exc).__name__}: {exc}"
        return ""
