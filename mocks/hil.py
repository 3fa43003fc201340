"""Emulated robots for hardware-in-the-loop dry-runs: the real base driver talks, byte for byte and in real time, to
a protocol emulator on a pseudo-terminal, and the robot's true pose is what the emulated wheels actually did.

`EmulatedDynamixelBase` serves two X-series servos (mocks/dynamixel_bus.py) and `EmulatedCreate2` an iRobot Create 2
(mocks/create2_oi.py). Each gives the driver its config section with the emulator's port, and `true_pose()` /
`trajectory` for the simulated camera, the score and the map: the emulators record every change of the wheels'
actual speed (a goal taking effect, a tripped watchdog, a safety stop, a blocked wheel), and `WheelTrack`
integrates those piecewise-constant speeds exactly. The wheels have the config's nominal geometry: odometry differs
from the truth only by what the driver's encoder readings and timing lose.
"""

from __future__ import annotations

import abc
import math
import os
import signal
import sys
import threading
import time
from dataclasses import replace
from typing import Callable

from agent.kernel.clock import Clock
from agent.kernel.poses import Pose, integrate_arc, wrap_angle
from drivers.bases.create2_config import Create2BaseConfig
from drivers.bases.dynamixel_config import DynamixelBaseConfig
from drivers.bases.dynamixel_table import BAUD_RATE_CODES
from mocks.create2_oi import Create2Emulator
from mocks.dynamixel_bus import DynamixelBusEmulator

Speeds = list[tuple[float, float]]  # (t_s, wheel surface speed m/s) breakpoints, each holding until the next
TRAJECTORY_STEP_M = 0.05  # the trajectory keeps a sample at least this often along a long segment
TRAJECTORY_STEP_RAD = 0.1
EMULATOR_SWITCH_INTERVAL_S = 0.0002  # lets the emulator's threads answer within a fraction of a millisecond


class WheelTrack:
    """The true base pose from each wheel's speed breakpoints, integrated as exact arcs, plus a sampled trajectory
    of (t, x, y, yaw) in the format `MockBase.trajectory` has."""

    def __init__(self, start_pose: Pose, wheel_separation_m: float, start_s: float) -> None:
        self.wheel_separation_m = wheel_separation_m
        self._t = start_s
        self._pose = tuple(float(v) for v in start_pose)
        self._speeds = (0.0, 0.0)
        self._seen = (0, 0)  # breakpoints of each wheel already integrated
        self.trajectory: list[tuple[float, float, float, float]] = [(start_s, *self._pose)]

    def pose_at(self, left: Speeds, right: Speeds, now_s: float) -> Pose:
        """Integrate every breakpoint up to `now_s` (kept), then on to `now_s` itself (not kept)."""
        while True:
            upcoming = [(hist[i][0], side) for side, (hist, i) in enumerate(((left, self._seen[0]),
                                                                             (right, self._seen[1])))
                        if i < len(hist) and hist[i][0] <= now_s]
            if not upcoming:
                break
            t_next, side = min(upcoming)
            self._integrate_to(t_next, keep=True)
            seen = list(self._seen)
            speeds = list(self._speeds)
            speeds[side] = (left, right)[side][seen[side]][1]
            seen[side] += 1
            self._seen, self._speeds = (seen[0], seen[1]), (speeds[0], speeds[1])
        return self._arc(self._pose, now_s - self._t)

    def _arc(self, pose: Pose, dt_s: float) -> Pose:
        left, right = self._speeds
        return integrate_arc(pose, 0.5 * (left + right) * dt_s, (right - left) / self.wheel_separation_m * dt_s)

    def _integrate_to(self, t_s: float, keep: bool) -> None:
        dt_s = t_s - self._t
        if dt_s <= 0:
            return
        left, right = self._speeds
        length = max(abs(left + right) / 2.0 * dt_s / TRAJECTORY_STEP_M,
                     abs(right - left) / self.wheel_separation_m * dt_s / TRAJECTORY_STEP_RAD)
        pieces = max(1, math.ceil(length))
        for k in range(1, pieces + 1):
            pose = self._arc(self._pose, dt_s * k / pieces)
            if keep:
                self.trajectory.append((self._t + dt_s * k / pieces, *pose))
        self._pose, self._t = pose, t_s


class _EmulatedBase(abc.ABC):
    """What both emulated bases share: the emulator's lifetime, the true pose, the trajectory."""

    emulator: DynamixelBusEmulator | Create2Emulator

    def __init__(self, clock: Clock, start_pose: Pose, wheel_separation_m: float) -> None:
        self.clock = clock
        self.track = WheelTrack(start_pose, wheel_separation_m, clock.now())

    @abc.abstractmethod
    def wheel_speeds(self) -> tuple[Speeds, Speeds]:
        """Each wheel's surface-speed breakpoints, from its emulator's record."""

    def true_pose(self) -> Pose:
        left, right = self.wheel_speeds()
        x, y, yaw = self.track.pose_at(left, right, self.clock.now())
        return x, y, wrap_angle(yaw)

    @property
    def trajectory(self) -> list[tuple[float, float, float, float]]:
        self.true_pose()
        return self.track.trajectory

    def __enter__(self):
        # The emulator runs in this interpreter, beside the driver; the SDK polls for replies in a Python loop, so
        # with the default 5 ms GIL switch interval a reply the servo sends after 0.5 ms would arrive ~5 ms late.
        self._switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(EMULATOR_SWITCH_INTERVAL_S)
        self.emulator.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        try:
            self.emulator.__exit__(*exc)
        finally:
            sys.setswitchinterval(self._switch_interval)


class EmulatedDynamixelBase(_EmulatedBase):
    """Two X-series servos at the config's ids, model and baud rate, factory-fresh otherwise."""

    def __init__(self, base_cfg: DynamixelBaseConfig, clock: Clock, start_pose: Pose) -> None:
        super().__init__(clock, start_pose, base_cfg.wheel_separation_m)
        self.emulator = DynamixelBusEmulator({base_cfg.left_id: base_cfg.model, base_cfg.right_id: base_cfg.model},
                                             clock)
        baud_code = next(code for code, baud in BAUD_RATE_CODES.items() if baud == base_cfg.baud)
        for dxl_id in (base_cfg.left_id, base_cfg.right_id):
            self.emulator.set_register(dxl_id, "baud_rate", baud_code)
        self.config = replace(base_cfg, port=self.emulator.device_path)
        # wheel surface speed per shaft rad/s: the mirrored servo turns backwards to drive forward
        r = base_cfg.wheel_radius_m
        self._wheels = ((base_cfg.left_id, -r if base_cfg.mirrored == "left" else r),
                        (base_cfg.right_id, -r if base_cfg.mirrored == "right" else r))

    def wheel_speeds(self) -> tuple[Speeds, Speeds]:
        left, right = ([(t, metres_per_rad * w) for t, w in self.emulator.shaft_history(dxl_id)]
                       for dxl_id, metres_per_rad in self._wheels)
        return left, right


class EmulatedCreate2(_EmulatedBase):
    """A Create 2 whose encoders and speeds are the OI specification's (72 mm wheels, 508.8 counts per turn)."""

    def __init__(self, base_cfg: Create2BaseConfig, clock: Clock, start_pose: Pose) -> None:
        super().__init__(clock, start_pose, base_cfg.wheel_separation_m)
        self.emulator = Create2Emulator(clock)
        self.config = replace(base_cfg, port=self.emulator.port)

    def wheel_speeds(self) -> tuple[Speeds, Speeds]:
        history = self.emulator.wheel_history()
        return [(t, mm_s / 1000.0) for t, mm_s, _ in history], [(t, mm_s / 1000.0) for t, _, mm_s in history]



# --- faults a dry-run can inject mid-drive ------------------------------------------------------------------------
HOST_PAUSE_S = 0.15
DRIVING_BEFORE_FAULT_S = 0.3  # the fault comes once both wheels have driven forward this long
ZERO_WAIT_S = 1.0  # how long after the fault the report waits for the wheels to stand still


# Device faults: what the emulated hardware does wrong, on the left wheel where a wheel is meant.
DYNAMIXEL_FAULTS: dict[str, Callable[["EmulatedDynamixelBase"], None]] = {
    "drop-replies": lambda b: b.emulator.drop_replies(b.config.left_id, None),  # the servo never answers again
    "bad-crc": lambda b: b.emulator.corrupt_replies(b.config.left_id, 1 << 30),  # every reply fails its CRC
    "vanish": lambda b: b.emulator.vanish(),  # the USB adapter is pulled
    "stall": lambda b: b.emulator.block_wheel(b.config.left_id),
    "hardware-error": lambda b: b.emulator.set_hardware_error(b.config.left_id, 0x04),  # overheating: shuts down
}
CREATE2_FAULTS: dict[str, Callable[["EmulatedCreate2"], None]] = {
    "drop-replies": lambda b: b.emulator.mute(),  # the robot hears but its stream stops
    "bad-crc": lambda b: b.emulator.corrupt_checksums(),  # every stream frame fails its checksum
    "vanish": lambda b: b.emulator.vanish(),
    "stall": lambda b: b.emulator.block_wheel("left"),
    "mode-change": lambda b: b.emulator.force_mode("passive"),  # e.g. another program sent Start
    "bump": lambda b: b.emulator.press_bumper(left=True),
    "wheel-drop": lambda b: b.emulator.lift_wheel(left=True),
}
# Host faults, the same on every base: a signal to this process (as from `kill`), or its main thread stalling.
HOST_FAULTS = ("sigint", "sigterm", "pause")
DEVICE_FAULTS = {"dynamixel": DYNAMIXEL_FAULTS, "create2": CREATE2_FAULTS}
FAULTS = {driver: (*faults, *HOST_FAULTS) for driver, faults in DEVICE_FAULTS.items()}


class FaultInjector:
    """Injects one fault once the robot is driving forward, then reports when both wheels really stood still.

    `arm()` (at EXECUTE) starts a watcher thread on the emulator's record of the wheels. Signals go to this
    process (the main thread takes them, as from `kill`); a pause is a SIGUSR1 whose handler blocks the main thread.
    """

    def __init__(self, base: EmulatedDynamixelBase | EmulatedCreate2, kind: str) -> None:
        driver = base.config.driver
        if kind not in FAULTS[driver]:
            raise ValueError(f"fault {kind!r} does not exist on a {driver} base; it has {', '.join(FAULTS[driver])}")
        self.base, self.kind = base, kind
        device = DEVICE_FAULTS[driver]
        self._inject = (lambda: device[kind](base)) if kind in device else self._host_fault(kind)
        self.injected_s: float | None = None
        self._thread: threading.Thread | None = None
        self._done = threading.Event()

    @staticmethod
    def _host_fault(kind: str) -> Callable[[], None]:
        if kind == "pause":
            signal.signal(signal.SIGUSR1, lambda *_: time.sleep(HOST_PAUSE_S))
            return lambda: os.kill(os.getpid(), signal.SIGUSR1)
        signum = signal.SIGINT if kind == "sigint" else signal.SIGTERM
        return lambda: os.kill(os.getpid(), signum)

    def arm(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._watch, name="fault-injector", daemon=True)
            self._thread.start()

    def _watch(self) -> None:
        driving_since = None
        while not self._done.wait(0.002):
            left, right = self.base.wheel_speeds()
            forward = left[-1][1] > 0 and right[-1][1] > 0 and abs(left[-1][1] - right[-1][1]) < 0.2 * left[-1][1]
            now = self.base.clock.now()
            driving_since = (driving_since or now) if forward else None
            if driving_since is not None and now - driving_since >= DRIVING_BEFORE_FAULT_S:
                self.injected_s = self.base.clock.now()
                self._inject()
                return

    def report(self) -> dict[str, object]:
        """When the wheels stood still after the fault (from the emulator's record), waiting up to a second."""
        self._done.set()
        if self.injected_s is None:
            return {"kind": self.kind, "injected": False, "note": "the robot never drove forward long enough"}
        deadline = self.injected_s + ZERO_WAIT_S
        stopped_s = self._first_standstill()
        while stopped_s is None and self.base.clock.now() < deadline:
            time.sleep(0.005)
            stopped_s = self._first_standstill()
        result: dict[str, object] = {"kind": self.kind, "injected": True, "injected_s": self.injected_s}
        if stopped_s is None:
            result["note"] = f"the wheels were still turning {ZERO_WAIT_S:g} s after the fault"
        else:
            result["fault_to_zero_ms"] = round(1000.0 * max(0.0, stopped_s - self.injected_s), 1)
        return result

    def _first_standstill(self) -> float | None:
        """The first time at or after the fault when both wheels stood still, or None if they have not yet."""
        histories = self.base.wheel_speeds()
        times = sorted({self.injected_s, *(t for h in histories for t, _ in h if t >= self.injected_s)})
        for t in times:
            if all(_speed_at(h, t) == 0.0 for h in histories):
                return t
        return None


def _speed_at(history: Speeds, t_s: float) -> float:
    return next((speed for t, speed in reversed(history) if t <= t_s), 0.0)
