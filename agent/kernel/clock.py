"""One clock abstraction for everything that waits, so dry-runs run faster than real time and tests are deterministic."""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float:
        """Seconds on a monotonic time base."""

    def sleep(self, duration_s: float) -> None:
        """Wait for `duration_s` seconds of this clock's time."""


class RealClock:
    """Wall-clock time for real hardware."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, duration_s: float) -> None:
        if duration_s > 0:
            time.sleep(duration_s)


class SimClock:
    """Simulated time: `sleep` advances time instantly. Mocks read `now()` and integrate their physics lazily."""

    def __init__(self, start_s: float = 0.0) -> None:
        self._t = float(start_s)

    def now(self) -> float:
        return self._t

    def sleep(self, duration_s: float) -> None:
        if duration_s > 0:
            self._t += float(duration_s)
