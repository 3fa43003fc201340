"""DYNAMIXEL Protocol 2.0 and the X-series control table (XL430-W250, XM430-W210, XM430-W350), as plain data.

Shared by the driver (drivers/bases/dynamixel.py) and the byte-level emulator (mocks/dynamixel_bus.py): this module
is the spec both follow. Values are those of the ROBOTIS e-manual for these models. Note that the Bus Watchdog is
address 98 on the X-series; address 546 is the Bus Watchdog of the DYNAMIXEL-P series table, which is not used here.
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Mapping, NamedTuple

# --- Protocol 2.0 framing -----------------------------------------------------------------------------------------
HEADER = bytes((0xFF, 0xFF, 0xFD, 0x00))
STUFFING_TRIGGER = bytes((0xFF, 0xFF, 0xFD))  # followed by an extra 0xFD inside instruction/parameters
BROADCAST_ID = 0xFE
MAX_ID = 0xFC
CRC16_POLYNOMIAL = 0x8005  # CRC-16 (IBM polynomial), MSB first, initial value 0, no final XOR

INST_PING = 0x01
INST_READ = 0x02
INST_WRITE = 0x03
INST_STATUS = 0x55
INST_SYNC_READ = 0x82
INST_SYNC_WRITE = 0x83
INSTRUCTION_NAMES = MappingProxyType({INST_PING: "ping", INST_READ: "read", INST_WRITE: "write",
                                      INST_STATUS: "status", INST_SYNC_READ: "sync_read",
                                      INST_SYNC_WRITE: "sync_write"})

# Status packet error byte: bit 7 is the alert flag, the low 7 bits one error number.
STATUS_ALERT = 0x80
ERR_RESULT_FAIL = 1
ERR_INSTRUCTION = 2
ERR_CRC = 3
ERR_DATA_RANGE = 4
ERR_DATA_LENGTH = 5
ERR_DATA_LIMIT = 6
ERR_ACCESS = 7

# Hardware Error Status (70) bits; the same layout as Shutdown (63), which selects the bits that turn torque off.
HARDWARE_ERROR_BITS = MappingProxyType({0x01: "input voltage", 0x04: "overheating", 0x08: "motor encoder",
                                        0x10: "electrical shock", 0x20: "overload"})

# --- Units --------------------------------------------------------------------------------------------------------
VELOCITY_UNIT_RPM = 0.229
TICKS_PER_REV = 4096
BUS_WATCHDOG_UNIT_MS = 20
BUS_WATCHDOG_MAX = 127
BUS_WATCHDOG_TRIPPED = -1  # the servo writes this when it stopped for lack of traffic; 0 clears it
VELOCITY_LIMIT_MAX = 1023
OPERATING_MODE_VELOCITY = 1
OPERATING_MODES = frozenset({0, 1, 3, 4, 5, 16})  # current, velocity, position, extended, current-based, PWM
BAUD_RATE_CODES = MappingProxyType({0: 9600, 1: 57600, 2: 115200, 3: 1_000_000, 4: 2_000_000, 5: 3_000_000,
                                    6: 4_000_000, 7: 4_500_000})
RAM_START = 64  # addresses below are EEPROM: writable only while Torque Enable is 0
CONTROL_TABLE_SIZE = 147


class Register(NamedTuple):  # (records, not dataclasses: `gope config check` reads this table)
    address: int
    size: int  # bytes, little-endian
    writable: bool
    signed: bool = False

    @property
    def eeprom(self) -> bool:
        return self.address < RAM_START

    def encode(self, value: int) -> bytes:
        """The register's wire bytes; raises OverflowError for a value that does not fit."""
        return int(value).to_bytes(self.size, "little", signed=self.signed)

    def decode(self, data: bytes | bytearray | list[int]) -> int:
        return int.from_bytes(bytes(data[:self.size]), "little", signed=self.signed)


def _r(address: int, size: int, signed: bool = False) -> Register:
    return Register(address, size, writable=True, signed=signed)


def _ro(address: int, size: int, signed: bool = False) -> Register:
    return Register(address, size, writable=False, signed=signed)


X_SERIES_REGISTERS: Mapping[str, Register] = MappingProxyType({
    # EEPROM
    "model_number": _ro(0, 2), "model_information": _ro(2, 4), "firmware_version": _ro(6, 1),
    "id": _r(7, 1), "baud_rate": _r(8, 1), "return_delay_time": _r(9, 1), "drive_mode": _r(10, 1),
    "operating_mode": _r(11, 1), "secondary_id": _r(12, 1), "protocol_type": _r(13, 1),
    "homing_offset": _r(20, 4, signed=True), "moving_threshold": _r(24, 4), "temperature_limit": _r(31, 1),
    "max_voltage_limit": _r(32, 2), "min_voltage_limit": _r(34, 2), "pwm_limit": _r(36, 2),
    "velocity_limit": _r(44, 4), "max_position_limit": _r(48, 4), "min_position_limit": _r(52, 4),
    "shutdown": _r(63, 1),
    # RAM
    "torque_enable": _r(64, 1), "led": _r(65, 1), "status_return_level": _r(68, 1),
    "registered_instruction": _ro(69, 1), "hardware_error_status": _ro(70, 1),
    "velocity_i_gain": _r(76, 2), "velocity_p_gain": _r(78, 2), "position_d_gain": _r(80, 2),
    "position_i_gain": _r(82, 2), "position_p_gain": _r(84, 2), "feedforward_2nd_gain": _r(88, 2),
    "feedforward_1st_gain": _r(90, 2), "bus_watchdog": _r(98, 1, signed=True), "goal_pwm": _r(100, 2, signed=True),
    "goal_velocity": _r(104, 4, signed=True), "profile_acceleration": _r(108, 4), "profile_velocity": _r(112, 4),
    "goal_position": _r(116, 4, signed=True), "realtime_tick": _ro(120, 2), "moving": _ro(122, 1),
    "moving_status": _ro(123, 1), "present_pwm": _ro(124, 2, signed=True),
    "present_velocity": _ro(128, 4, signed=True), "present_position": _ro(132, 4, signed=True),
    "velocity_trajectory": _ro(136, 4, signed=True), "position_trajectory": _ro(140, 4, signed=True),
    "present_input_voltage": _ro(144, 2), "present_temperature": _ro(146, 1),
})

# The XL430 has no current sensing: Present Load at 126 instead of Current Limit / Goal / Present Current.
_XL430_REGISTERS = {"present_load": _ro(126, 2, signed=True)}
_XM430_REGISTERS = {"current_limit": _r(38, 2), "goal_current": _r(102, 2, signed=True),
                    "present_current": _ro(126, 2, signed=True)}

# The goal registers the bus watchdog makes read-only after it tripped.
GOAL_REGISTERS = frozenset({"goal_pwm", "goal_current", "goal_velocity", "goal_position"})

# Present Velocity then Present Position: one contiguous block, read each control cycle in one sync read.
WHEEL_BLOCK_ADDRESS = 128
WHEEL_BLOCK_SIZE = 8


class ServoModel(NamedTuple):
    name: str
    model_number: int
    registers: Mapping[str, Register]
    factory_values: Mapping[str, int] = MappingProxyType({})  # registers that are not 0 out of the box

    @property
    def velocity_limit(self) -> int:
        return self.factory_values["velocity_limit"]


def _factory(model_number: int, velocity_limit: int, *, xm: bool) -> dict[str, int]:
    values = {"model_number": model_number, "firmware_version": 46, "id": 1, "baud_rate": 1,
              "return_delay_time": 250, "operating_mode": 3, "secondary_id": 255, "protocol_type": 2,
              "moving_threshold": 10, "pwm_limit": 885, "velocity_limit": velocity_limit,
              "max_position_limit": 4095, "shutdown": 0x34, "status_return_level": 2, "velocity_p_gain": 100}
    if xm:
        values.update(temperature_limit=80, max_voltage_limit=160, min_voltage_limit=95, current_limit=1193,
                      velocity_i_gain=1920, position_p_gain=800)
    else:
        values.update(temperature_limit=72, max_voltage_limit=140, min_voltage_limit=60, velocity_i_gain=1000,
                      position_d_gain=4000, position_p_gain=640)
    return values


MODELS: Mapping[str, ServoModel] = MappingProxyType({
    "XL430-W250": ServoModel("XL430-W250", 1060, MappingProxyType({**X_SERIES_REGISTERS, **_XL430_REGISTERS}),
                             MappingProxyType(_factory(1060, 265, xm=False))),
    "XM430-W210": ServoModel("XM430-W210", 1030, MappingProxyType({**X_SERIES_REGISTERS, **_XM430_REGISTERS}),
                             MappingProxyType(_factory(1030, 330, xm=True))),
    "XM430-W350": ServoModel("XM430-W350", 1020, MappingProxyType({**X_SERIES_REGISTERS, **_XM430_REGISTERS}),
                             MappingProxyType(_factory(1020, 200, xm=True))),
})
MODEL_NAMES_BY_NUMBER: Mapping[int, str] = MappingProxyType({m.model_number: m.name for m in MODELS.values()})


def decode_hardware_error(bits: int) -> list[str]:
    """Names of the set Hardware Error Status bits (unknown bits as hex), e.g. ['overheating', 'overload']."""
    names = [name for bit, name in HARDWARE_ERROR_BITS.items() if bits & bit]
    unknown = bits & ~sum(HARDWARE_ERROR_BITS) & 0xFF
    return names + ([f"bits 0x{unknown:02X}"] if unknown else [])
