"""The `base:` section of a robot config for two DYNAMIXEL X-series wheel servos (`driver: dynamixel`).

Only what a Dynamixel base has: the port, baud rate, ids, model, mirroring and the bus watchdog. The encoder
resolution is the servo's (4096 ticks per turn) and not a key.
"""

from __future__ import annotations

from typing import Literal

from agent.kernel.validation import invalid, section, spec
from drivers.bases.dynamixel_table import BAUD_RATE_CODES, BUS_WATCHDOG_MAX, BUS_WATCHDOG_UNIT_MS, MAX_ID, MODELS
from agent.kernel.wheel_base import WheelBaseConfig

# The X-series baud rates the SDK can set on a serial line (4.5 Mbaud is not a standard termios rate).
SUPPORTED_BAUDS = tuple(b for b in BAUD_RATE_CODES.values() if b <= 4_000_000)
DynamixelBaud = Literal[SUPPORTED_BAUDS]  # type: ignore[valid-type]
DynamixelModel = Literal[tuple(MODELS)]  # type: ignore[valid-type]


@section(kw_only=True)
class DynamixelBaseConfig(WheelBaseConfig):
    driver: Literal["dynamixel"]
    port: str = spec(doc="serial device of the U2D2 / OpenCR, e.g. /dev/ttyUSB0")
    baud: DynamixelBaud = 57600
    left_id: int = spec(1, ge=0, le=MAX_ID)
    right_id: int = spec(2, ge=0, le=MAX_ID)
    # Which wheel turns backwards for forward motion (servos mounted mirror-image).
    mirrored: Literal["none", "left", "right"] = "none"
    model: DynamixelModel = "XL430-W250"
    watchdog_ms: int = spec(100, ge=BUS_WATCHDOG_UNIT_MS, le=BUS_WATCHDOG_MAX * BUS_WATCHDOG_UNIT_MS,
                            doc="servo bus watchdog, in its 20 ms units: the wheels stop this long after the "
                                "last packet, also when this process dies")
    retries: int = spec(2, ge=0, le=10, doc="re-sends of a failed transaction, with backoff; each waits out the "
                                          "SDK's ~34 ms reply timeout, and a dead bus must stop the wheels in 200 ms")

    def __post_init__(self) -> None:
        if self.left_id == self.right_id:
            raise invalid("right_id", self.right_id, "must differ from base.left_id (one servo per wheel)")
        if self.watchdog_ms % BUS_WATCHDOG_UNIT_MS:
            raise invalid("watchdog_ms", self.watchdog_ms, f"the bus watchdog counts in {BUS_WATCHDOG_UNIT_MS} ms "
                                                          f"units; use a multiple of {BUS_WATCHDOG_UNIT_MS}")
