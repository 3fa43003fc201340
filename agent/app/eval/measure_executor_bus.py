"""The control-loop rate the executor sustains on each emulated base, in real time, and what one cycle's bus I/O costs.

    python -m agent.app.eval.measure_executor_bus [--rates 50,100,200] [--repeats N]

For each base (TurtleBot3 Burger on the emulated Dynamixel bus at 1 Mbps, Create 2 on the emulated OI) and each
loop rate asked for, the executor runs the turn / drive / turn of the bus tests on a RealClock; the report gives the
rate achieved (cycles / duration), the overruns (cycles that ended after their tick was due), and the time spent per
cycle in the base's I/O: for the Dynamixel that is the one sync write (goal velocity) plus the one sync read
(present velocity and position); for the Create 2 the Drive Direct write plus taking in the sensor stream, which
waits for a frame when none is new (the robot sends one per 15 ms, so it caps the loop near 66 Hz).

The emulators answer at once over pseudo-terminals: real servos add wire time, Return Delay Time and USB latency.
On a loaded host the emulator's thread is now and then scheduled late: the driver retries (a slow cycle), and past
100 ms the emulated bus watchdog trips although the host kept sending, which then shows as a stall fault.
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import dataclass, replace

from agent.kernel.clock import RealClock
from agent.config import RobotConfig
from agent.app.robot_config import CREATE2_MAX_RATE_HZ, ROBOT_CONFIG_DIR, load_robot_config
from agent.geometry import PathCommand
from agent.executor import ExecutionFault, ExecutionReport, Executor
from drivers.bases.create2 import Create2Base
from drivers.bases.dynamixel import DynamixelBase
from agent.kernel.interfaces import WheelState
from mocks.create2_oi import Create2Emulator
from mocks.dynamixel_bus import DynamixelBusEmulator

COMMAND = PathCommand(center_turn=-0.4, turn1=0.3, distance=0.5, turn2=0.6, method="exact")
DXL_BAUD_CODE_1M = 3  # Baud Rate (8) = 3 is 1 Mbps, as on a TurtleBot3


def robot_config(name: str, port: str) -> RobotConfig:
    """The shipped robot config `name` with its base port pointing at the emulator."""
    cfg = load_robot_config(ROBOT_CONFIG_DIR / f"{name}.yaml")
    return cfg.with_overrides(base=replace(cfg.base, port=port))


class TimedBase:
    """Passes everything to the driver; times each cycle's write + read (the executor writes, sleeps, reads)."""

    def __init__(self, base) -> None:
        self.base = base
        self.cycle_s: list[float] = []
        self._write_s: float | None = None

    def set_wheel_velocities(self, left_rad_s: float, right_rad_s: float) -> None:
        start = time.perf_counter()
        self.base.set_wheel_velocities(left_rad_s, right_rad_s)
        self._write_s = time.perf_counter() - start

    def read_wheels(self) -> WheelState:
        start = time.perf_counter()
        state = self.base.read_wheels()
        if self._write_s is not None:
            self.cycle_s.append(self._write_s + time.perf_counter() - start)
            self._write_s = None
        return state

    def stop(self) -> None:
        self.base.stop()


@dataclass(frozen=True)
class Result:
    base: str
    rate_hz: float
    report: ExecutionReport
    fault: str | None
    cycle_ms: list[float]


def _run(name: str, cfg: RobotConfig, base, rate_hz: float) -> Result:
    cfg = replace(cfg, executor=replace(cfg.executor, rate_hz=rate_hz))
    timed = TimedBase(base)
    try:
        report, fault = Executor.from_config(timed, RealClock(), cfg).execute(COMMAND), None
    except ExecutionFault as exc:
        report, fault = exc.report, f"{exc.kind}: {exc}"
    return Result(name, rate_hz, report, fault, sorted(s * 1000.0 for s in timed.cycle_s))


def _dynamixel_rig(clock: RealClock):
    bus = DynamixelBusEmulator({1: "XL430-W250", 2: "XL430-W250"}, clock=clock)
    for dxl_id in (1, 2):
        bus.set_register(dxl_id, "baud_rate", DXL_BAUD_CODE_1M)
    return bus, robot_config("turtlebot3_burger", bus.device_path), DynamixelBase


def _create2_rig(clock: RealClock):
    robot = Create2Emulator(clock)
    return robot, robot_config("create2_oak", robot.port), Create2Base


def measure(rates_hz: list[float], repeats: int) -> list[Result]:
    """One emulator at a time: emulator threads in one process compete for the GIL, and one that is starved for
    over 100 ms answers late and trips the emulated servos' bus watchdog, which says nothing about the loop."""
    results = []
    clock = RealClock()
    for name, rig in (("dynamixel", _dynamixel_rig), ("create2", _create2_rig)):
        emulator, cfg, driver = rig(clock)
        with emulator:
            for rate_hz in rates_hz:
                if name == "create2" and rate_hz > CREATE2_MAX_RATE_HZ:
                    continue  # its stream brings a new reading only every 15 ms: the config refuses faster loops
                for _ in range(repeats):  # a fresh connection each time, so runs are independent
                    with driver.from_config(cfg.base, clock=clock) as base:
                        results.append(_run(name, cfg, base, rate_hz))
    return results


def _percentile(sorted_values: list[float], share: float) -> float:
    return sorted_values[min(len(sorted_values) - 1, int(share * len(sorted_values)))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rates", default="50,100,200", help="loop rates to ask for, Hz, comma-separated")
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    rates = [float(r) for r in args.rates.split(",") if r]
    print(f"command: center_turn {COMMAND.center_turn:+}, turn1 {COMMAND.turn1:+}, distance {COMMAND.distance} m, "
          f"turn2 {COMMAND.turn2:+} rad; RealClock")
    print(f"{'base':<10} {'asked Hz':>8} {'achieved Hz':>11} {'cycles':>6} {'overruns':>8} {'run s':>6}   "
          "bus I/O per cycle, ms: median / p95 / max")
    for r in measure(rates, args.repeats):
        rep = r.report
        io = (f"{statistics.median(r.cycle_ms):.3f} / {_percentile(r.cycle_ms, 0.95):.3f} / {r.cycle_ms[-1]:.3f}"
              if r.cycle_ms else "-")
        print(f"{r.base:<10} {r.rate_hz:>8.0f} {rep.loop_rate_hz:>11.1f} {rep.cycles:>6} {rep.overruns:>8} "
              f"{rep.duration_s:>6.2f}   {io}" + (f"   FAULT {r.fault}" if r.fault else ""))


if __name__ == "__main__":
    main()
