"""Cycle time of DynamixelBase on the emulated bus: one GroupSyncWrite (goal velocity) + one GroupSyncRead.

    python -m agent.app.eval.measure_dynamixel [--cycles N] [--baud B]

The emulator answers at once over a pseudo-terminal, so this measures the host side (SDK, driver, emulator, the
kernel's pty); real servos add the wire time printed for reference, their Return Delay Time and USB latency.
"""

from __future__ import annotations

import argparse
import statistics
import time

from agent.kernel.clock import RealClock
from drivers.bases.dynamixel import DynamixelBase
from drivers.bases.dynamixel_table import BAUD_RATE_CODES
from mocks.dynamixel_bus import DynamixelBusEmulator

# Bytes on the wire per cycle for two servos: sync write 14 + 2 x (1 id + 4 data); sync read 14 + 2 ids;
# two status packets of 11 + 8 data bytes. Ten bits per byte (start, 8 data, stop).
_BYTES_PER_CYCLE = (14 + 2 * 5) + (14 + 2) + 2 * (11 + 8)


def measure(cycles: int, baud: int, warmup: int = 50) -> list[float]:
    """Seconds per cycle, one sample per cycle after `warmup` unmeasured ones."""
    baud_code = next(code for code, rate in BAUD_RATE_CODES.items() if rate == baud)
    clock = RealClock()
    with DynamixelBusEmulator({1: "XL430-W250", 2: "XL430-W250"}, clock=clock) as bus:
        for dxl_id in (1, 2):
            bus.set_register(dxl_id, "baud_rate", baud_code)
        with DynamixelBase(bus.device_path, baud, 1, 2, clock=clock) as base:
            samples = []
            for i in range(warmup + cycles):
                start = time.perf_counter()
                base.set_wheel_velocities(0.5, 0.5)
                base.read_wheels()
                if i >= warmup:
                    samples.append(time.perf_counter() - start)
            base.stop()
    return samples


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=2000)
    parser.add_argument("--baud", type=int, default=1_000_000, choices=sorted(BAUD_RATE_CODES.values()))
    args = parser.parse_args()
    samples_ms = sorted(s * 1000.0 for s in measure(args.cycles, args.baud))
    p95 = samples_ms[min(len(samples_ms) - 1, int(0.95 * len(samples_ms)))]
    wire_ms = _BYTES_PER_CYCLE * 10 / args.baud * 1000.0
    print(f"sync write + sync read on the emulated bus, {len(samples_ms)} cycles at {args.baud} baud: "
          f"median {statistics.median(samples_ms):.3f} ms, p95 {p95:.3f} ms, max {samples_ms[-1]:.3f} ms")
    print(f"(real servos add {_BYTES_PER_CYCLE} bytes on the wire = {wire_ms:.3f} ms at this baud, plus their "
          "Return Delay Time and the USB adapter's latency)")


if __name__ == "__main__":
    main()
