"""The `base:` section of a robot config for an iRobot Create 2 (`driver: create2`), and the robot's fixed numbers.

The Open Interface fixes the encoder resolution, the wheel speed range and the baud rates, so they are constants
here, not keys: a Create 2 config cannot carry another base's values. The wheel geometry defaults to the OI
specification's and may be calibrated.
"""

from __future__ import annotations

from typing import Literal

from agent.kernel.validation import invalid, section, spec
from agent.kernel.wheel_base import WheelBaseConfig

# iRobot Create 2 Open Interface Specification (based on the Roomba 600), packets 43/44 "Left/Right Encoder
# Counts": 508.8 counts per wheel revolution, 72.0 mm wheel diameter, 235.0 mm between the wheels.
COUNTS_PER_REV = 508.8
WHEEL_DIAMETER_M = 0.072
WHEEL_BASE_M = 0.235
# Opcode 145 "Drive Direct": each wheel -500 .. 500 mm/s.
MAX_WHEEL_SPEED_MM_S = 500
# "Serial Port Settings": 115200 baud by default, 19200 after the baud-rate-change button sequence.
DEFAULT_BAUD = 115200
Create2Baud = Literal[115200, 19200]
# Opcode 148 "Stream": a sensor frame every 15 ms, so a control loop faster than this reads a frame twice.
MAX_RATE_HZ = 66.0


@section(kw_only=True)
class Create2BaseConfig(WheelBaseConfig):
    driver: Literal["create2"]
    port: str = spec(doc="serial device of the Create 2 cable, e.g. /dev/ttyUSB0")
    baud: Create2Baud = DEFAULT_BAUD
    wheel_radius_m: float = spec(WHEEL_DIAMETER_M / 2.0, gt=0.005, lt=1.0)
    wheel_separation_m: float = spec(WHEEL_BASE_M, gt=0.02, lt=3.0)

    def __post_init__(self) -> None:
        top_m_s = MAX_WHEEL_SPEED_MM_S / 1000.0
        if self.max_linear_m_s > top_m_s:
            raise invalid("max_linear_m_s", self.max_linear_m_s,
                          f"the Create 2 drives its wheels at most {top_m_s:g} m/s (Drive Direct)")
