"""A byte-level emulator of a DYNAMIXEL Protocol 2.0 bus of X-series servos, on a pseudo-terminal.

The real dynamixel_sdk opens `emulator.device_path` as if it were /dev/ttyUSB0 and exchanges real packets (header,
id, length, instruction, parameters, CRC-16, byte stuffing) with servos that keep a control table
(drivers/bases/dynamixel_table.py). The behaviour follows the ROBOTIS e-manual (emanual.robotis.com): the X-series
control table pages (XL430-W250, XM430-W210/W350) and the Protocol 2.0 page. Each behaviour below carries a comment
naming its section; where the manual is silent the comment says so and what was chosen.

Emulated:
- Instructions Ping (also broadcast, replies in id order), Read, Write, Sync Read, Sync Write and Reboot (0x08);
  any other instruction gets an Instruction Error (none for a broadcast). Status packets carry the error number and
  the alert bit; Status Return Level(68) decides which instructions are answered; broadcast reads/writes never are.
- Access rules: read-only and undefined addresses, EEPROM locked while Torque Enable(64) is 1 (Access Error), goal
  values beyond their Limit register (Data Limit Error, value not taken), out-of-range settings (Data Range Error),
  partial writes of a register (Data Length Error). A refused value in a Sync Write is dropped silently.
- Velocity Control Mode: the shaft turns at Goal Velocity(104) (0.229 rpm a unit) while torque is on, and Present
  Position(132) integrates it over `clock` time; Present Velocity(128), Moving(122), Realtime Tick(120). Motion is
  instantaneous: Profile Acceleration(108) and Profile Velocity(112) are stored but NOT applied (no acceleration
  model). Present Position = actual position + Homing Offset(20); it is reset into one turn on power-up, Reboot,
  switching to Position Control Mode and torque-on in Position Control Mode.
- Bus Watchdog(98): unit 20 ms, 0 off, 1..127 armed while torque is on; any valid instruction packet addressed to
  the servo (its id or broadcast) restarts it. On expiry, at the deadline itself: the servo stops (Goal Velocity 0),
  Profile Acceleration/Velocity 0, the register reads -1 and goal values are refused with a Data Range Error until
  0 is written.
- Hardware Error Status(70) with Shutdown(63): alert bit in every status packet, torque off for the Shutdown bits,
  torque enable refused (Result Fail) until a Reboot, which resets the RAM area and clears the error.
- Return Delay Time(9), 2 us a unit: with a real clock each status packet leaves that long after its instruction (the
  next servo of a sync read after the previous one's reply), from a sender thread, in order. With a SimClock replies
  are immediate.
- Servos only hear the line when its baud rate matches their Baud Rate(8) register, as on a real bus.
- Physics is evaluated lazily at each packet and each query, event by event (watchdog deadline, overload), so a
  SimClock drives it exactly. `shaft_history` gives the ground truth of the shaft's speed over time.

Faults to inject: lost replies (`drop_replies`), replies with a corrupted CRC (`corrupt_replies`), late replies
(`delay_replies`, real time whatever the clock, so a reply can land after the host's timeout), a hardware error
(`set_hardware_error`), a blocked shaft (`block_wheel`: frozen, then an Overload error after OVERLOAD_AFTER_S of
pushing) and the whole port vanishing (`vanish`, the USB adapter unplugged).

Not emulated: position, extended-position, current and PWM control (the goal registers are kept, the shaft does not
move), acceleration profiles, Drive Mode(10), Reg Write/Action, Factory Reset, Clear, Bulk Read/Write, Fast Sync
Read, indirect addresses and everything above address 146 (Backup Ready, Indirect Address/Data), Protocol 1.0, the
boot time after a Reboot (the servo answers again at once), byte transmission time at the line's baud rate, bus
collisions, and load, current, PWM, voltage and temperature physics (Present Input Voltage and Present Temperature
read constant nominal values, and no voltage or temperature error arises by itself).
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass
from typing import Callable

from agent.kernel.clock import Clock, RealClock
from drivers.bases.dynamixel_table import (
    BAUD_RATE_CODES, BROADCAST_ID, BUS_WATCHDOG_MAX, BUS_WATCHDOG_TRIPPED, BUS_WATCHDOG_UNIT_MS, CONTROL_TABLE_SIZE,
    CRC16_POLYNOMIAL, ERR_ACCESS, ERR_CRC, ERR_DATA_LENGTH, ERR_DATA_LIMIT, ERR_DATA_RANGE, ERR_INSTRUCTION,
    ERR_RESULT_FAIL, GOAL_REGISTERS, HEADER, INST_PING, INST_READ, INST_STATUS, INST_SYNC_READ, INST_SYNC_WRITE,
    INST_WRITE, INSTRUCTION_NAMES, MAX_ID, MODELS, OPERATING_MODE_VELOCITY, OPERATING_MODES, STATUS_ALERT,
    STUFFING_TRIGGER, TICKS_PER_REV, VELOCITY_LIMIT_MAX, VELOCITY_UNIT_RPM, Register, ServoModel,
)
from mocks.pty_link import PtyLink, PtyLinkError

# e-manual, Protocol 2.0 > Instruction Packet > Instruction: 0x08 Reboot (not in dynamixel_table).
INST_REBOOT = 0x08
# e-manual, XL430-W250, Control Table > Return Delay Time(9): unit 2 [usec], 0 ~ 254, default 250 (500 usec).
RETURN_DELAY_UNIT_S = 2e-6
# e-manual, XL430-W250, Control Table > Shutdown(63): Bit 5 Overload Error, "persistent load that exceeds maximum
# output". The manual gives no duration: a shaft held still while the motor drives it trips it after this long.
HARDWARE_ERROR_OVERLOAD = 0x20
OVERLOAD_AFTER_S = 1.0
# e-manual, XL430-W250, Control Table > Realtime Tick(120): 1 ms, 0 ~ 32,767, back to 0 above 32,767.
REALTIME_TICK_PERIOD = 32768

_MAX_PACKET_LENGTH = 1024  # the length field's largest sane value; anything above is noise, resynchronise
_TICKS_PER_S_PER_UNIT = VELOCITY_UNIT_RPM / 60.0 * TICKS_PER_REV
_RAD_S_PER_UNIT = VELOCITY_UNIT_RPM * 2.0 * math.pi / 60.0
_NAMES = {**INSTRUCTION_NAMES, INST_REBOOT: "reboot"}

# e-manual, XL430-W250 / XM430-W350, Control Table > Operating Mode(11): 0 current, 1 velocity, 3 position,
# 4 extended position, 5 current-based position, 16 PWM. The XL430 has no current sensing: 1, 3, 4, 16 only.
_POSITION_MODE = 3
_CURRENT_MODES = frozenset({0, 5})
_PWM_MODE = 16
_CURRENT_MODE = 0
# e-manual, Control Table > Profile Acceleration(108) / Profile Velocity(112): range 0 ~ 32,767.
_PROFILE_MAX = 32767
# e-manual, Control Table > Homing Offset(20): -1,044,479 ~ 1,044,479.
_HOMING_OFFSET_MAX = 1_044_479
# e-manual, Specifications > Input Voltage "Recommended": 11.1 V (XL430-W250), 12.0 V (XM430). Manual silent on a
# room-temperature reading; 25 degC is used. Both are constants here (no voltage or thermal model).
_NOMINAL_VOLTAGE_DV = {"XL": 111, "XM": 120}
_NOMINAL_TEMPERATURE_C = 25

_READ, _OTHER, _ALWAYS = "read", "other", "always"  # what a status answers, for Status Return Level(68)


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ CRC16_POLYNOMIAL) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16(data: bytes) -> int:
    """The Protocol 2.0 CRC over header..parameters (of the stuffed packet)."""
    crc = 0
    for byte in data:
        crc = ((crc << 8) ^ _CRC_TABLE[((crc >> 8) ^ byte) & 0xFF]) & 0xFFFF
    return crc


def stuff(body: bytes) -> bytes:
    """Insert 0xFD after every FF FF FD in instruction+parameters, so a payload never looks like a header."""
    out = bytearray()
    for byte in body:
        out.append(byte)
        if out[-3:] == STUFFING_TRIGGER:
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    out = bytearray()
    for i, byte in enumerate(body):
        if byte == 0xFD and body[max(0, i - 3):i] == STUFFING_TRIGGER:
            continue
        out.append(byte)
    return bytes(out)


def encode_packet(dxl_id: int, instruction: int, params: bytes = b"") -> bytes:
    """A complete packet: header, id, length, stuffed instruction+parameters, CRC (little-endian)."""
    body = stuff(bytes([instruction]) + bytes(params))
    head = HEADER + bytes([dxl_id]) + (len(body) + 2).to_bytes(2, "little")
    crc = crc16(head + body)
    return head + body + crc.to_bytes(2, "little")


def encode_status(dxl_id: int, error: int, params: bytes = b"") -> bytes:
    return encode_packet(dxl_id, INST_STATUS, bytes([error]) + bytes(params))


@dataclass(frozen=True)
class Packet:
    dxl_id: int
    instruction: int
    params: bytes  # unstuffed
    crc_ok: bool


class PacketReader:
    """Splits a byte stream into packets, resynchronising on noise."""

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[Packet]:
        self._buf += data
        packets = []
        while True:
            start = self._buf.find(HEADER)
            if start < 0:
                del self._buf[:max(0, len(self._buf) - (len(HEADER) - 1))]  # keep a possible partial header
                return packets
            del self._buf[:start]
            if len(self._buf) < 7:
                return packets
            length = int.from_bytes(self._buf[5:7], "little")
            if not 3 <= length <= _MAX_PACKET_LENGTH:
                del self._buf[:1]
                continue
            if len(self._buf) < 7 + length:
                return packets
            raw = bytes(self._buf[:7 + length])
            del self._buf[:7 + length]
            body = unstuff(raw[7:-2])
            crc_ok = crc16(raw[:-2]) == int.from_bytes(raw[-2:], "little")
            packets.append(Packet(raw[4], body[0], body[1:], crc_ok))


class _AccessError(Exception):
    """A write or read the servo refuses; `code` is the status error number."""

    def __init__(self, code: int) -> None:
        super().__init__(code)
        self.code = code


class _Servo:
    """One servo: control table bytes plus the motion state behind the present registers.

    The shaft's angle is `shaft_ticks` (its integral of motion since creation); Present Position(132) is
    round(shaft_ticks + offset_ticks) + Homing Offset(20), `offset_ticks` absorbing the one-turn resets and the
    positions a test sets. `speed` is the speed the shaft actually turns at (velocity units), piecewise constant
    between the times recorded in `history`.
    """

    def __init__(self, dxl_id: int, model: ServoModel, now_s: float) -> None:
        self.model = model
        self.table = bytearray(CONTROL_TABLE_SIZE)
        for name, value in model.factory_values.items():
            self.poke(name, value)
        self.poke("id", dxl_id)
        # Operating Mode(11): the XL430 (no current sensing) lacks the current modes.
        self.operating_modes = OPERATING_MODES - (set() if "goal_current" in model.registers else _CURRENT_MODES)
        self.shaft_ticks = 0.0
        self.offset_ticks = 0.0
        self.updated_s = now_s
        self.speed = 0
        self.history: list[tuple[float, float]] = [(now_s, 0.0)]
        self.blocked = False
        self.load_since_s: float | None = None  # since when a blocked shaft is driven (towards an Overload Error)
        self.replies_to_drop: int | None = 0  # None: never reply again
        self.replies_to_corrupt = 0
        self.replies_to_delay = 0
        self.reply_delay_s = 0.0
        self._power_on(now_s)

    # --- registers ----------------------------------------------------------------------------------------------
    @property
    def dxl_id(self) -> int:
        return self.peek("id")

    def reg(self, name: str) -> Register:
        return self.model.registers[name]

    def has(self, name: str) -> bool:
        return name in self.model.registers

    def peek(self, name: str) -> int:
        r = self.reg(name)
        return r.decode(self.table[r.address:r.address + r.size])

    def poke(self, name: str, value: int) -> None:
        r = self.reg(name)
        self.table[r.address:r.address + r.size] = r.encode(value)

    def _power_on(self, now_s: float) -> None:
        """Power-up, and the Reboot instruction: the RAM area back to its initial values, EEPROM kept."""
        # e-manual, XL430-W250, Control Table of RAM Area: initial values (Torque Enable 0, Status Return Level 2,
        # Bus Watchdog 0, Hardware Error Status 0, the gains...). Goal values' initial value is "-": manual silent.
        # Chosen: Goal PWM = PWM Limit(36) (as after a mode change, Operating Mode(11) NOTE; at 0 no mode could move),
        # Goal Current = Current Limit(38), Goal Velocity 0, Goal Position = Present Position (nothing moves).
        for name, r in self.model.registers.items():
            if not r.eeprom and r.writable:
                self.poke(name, self.model.factory_values.get(name, 0))
        self.poke("hardware_error_status", 0)
        self.poke("goal_pwm", self.peek("pwm_limit"))
        if self.has("goal_current"):
            self.poke("goal_current", self.peek("current_limit"))
        self.poke("present_input_voltage", _NOMINAL_VOLTAGE_DV[self.model.name[:2]])
        self.poke("present_temperature", _NOMINAL_TEMPERATURE_C)
        self.boot_s = now_s
        self.watch_since_s = now_s
        # e-manual, XL430-W250, Control Table > Present Position(132) NOTE: reset to an absolute position within one
        # full rotation when the power is turned on or on a Reboot Instruction.
        self._reset_into_one_turn()
        self.poke("goal_position", _wrap_int32(self._raw_position() + self.peek("homing_offset")))
        self.refresh(now_s)

    # --- motion -------------------------------------------------------------------------------------------------
    def _raw_position(self) -> int:
        return round(self.shaft_ticks + self.offset_ticks)

    def _reset_into_one_turn(self) -> None:
        raw = self._raw_position()
        self.offset_ticks += raw % TICKS_PER_REV - raw

    def set_present_position(self, value: int) -> None:
        """Make Present Position(132) read `value` now (a test placing the shaft), keeping its motion history."""
        self.offset_ticks = value - self.peek("homing_offset") - self.shaft_ticks
        self.poke("present_position", _wrap_int32(value))

    def _commanded(self) -> int:
        """What the motor drives the shaft at. Only Velocity Control Mode moves the emulated shaft."""
        # e-manual, XL430-W250, Control Table > Goal Velocity(104): the target velocity in Velocity Control Mode.
        # e-manual, XL430-W250, Control Table > Torque Enable(64): 0 Torque Off.
        if self.peek("torque_enable") != 1 or self.peek("operating_mode") != OPERATING_MODE_VELOCITY:
            return 0
        return self.peek("goal_velocity")

    def refresh(self, now_s: float) -> None:
        """Re-derive the shaft's speed after any change; record it in the history when it changed."""
        commanded = self._commanded()
        speed = 0 if self.blocked else commanded
        if speed != self.speed:
            self.speed = speed
            self._record(now_s, speed * _RAD_S_PER_UNIT)
        pushing = self.blocked and commanded != 0
        if not pushing:
            self.load_since_s = None
        elif self.load_since_s is None:
            self.load_since_s = now_s
        self._update_present(now_s)

    def _record(self, t_s: float, rad_s: float) -> None:
        if len(self.history) > 1 and self.history[-1][0] == t_s:
            self.history.pop()  # two changes at one instant: only the last one lasted
        if self.history[-1][1] != rad_s:
            self.history.append((t_s, rad_s))

    def _next_event(self) -> tuple[float, Callable[[float], None]] | None:
        events = []
        watchdog = self.peek("bus_watchdog")
        # e-manual, XL430-W250, Control Table > Bus Watchdog(98): monitors the communication interval while Torque
        # Enable(64) is '1'; 1 ~ 127 arms it in units of 20 [msec].
        if self.peek("torque_enable") == 1 and 1 <= watchdog <= BUS_WATCHDOG_MAX:
            events.append((self.watch_since_s + watchdog * BUS_WATCHDOG_UNIT_MS / 1000.0, self._trip_watchdog))
        if self.load_since_s is not None and not self.peek("hardware_error_status") & HARDWARE_ERROR_OVERLOAD:
            events.append((self.load_since_s + OVERLOAD_AFTER_S, self._overload))
        return min(events, key=lambda event: event[0]) if events else None

    def advance(self, now_s: float) -> None:
        """Bring motion up to `now_s`, handling each event (watchdog expiry, overload) at its own time."""
        while True:
            event = self._next_event()
            # Bus Watchdog(98): "larger than the configured value" -> an interval equal to it does not trip.
            if event is None or not now_s > event[0]:
                break
            at_s = max(event[0], self.updated_s)
            self._integrate(at_s)
            event[1](at_s)
        self._integrate(now_s)
        self._update_present(now_s)

    def _integrate(self, t_s: float) -> None:
        if t_s > self.updated_s:
            self.shaft_ticks += self.speed * _TICKS_PER_S_PER_UNIT * (t_s - self.updated_s)
            self.updated_s = t_s

    def _update_present(self, now_s: float) -> None:
        self.poke("present_velocity", self.speed)
        # e-manual, XL430-W250, Control Table > Homing Offset(20): Present Position = Actual Position + Homing Offset.
        self.poke("present_position", _wrap_int32(self._raw_position() + self.peek("homing_offset")))
        # e-manual, XL430-W250, Control Table > Realtime Tick(120): ms since power-on, back to 0 above 32,767.
        self.poke("realtime_tick", int((now_s - self.boot_s) * 1000.0 + 1e-6) % REALTIME_TICK_PERIOD)
        # e-manual, XL430-W250, Control Table > Moving(122): 1 while |Present Velocity| > Moving Threshold(24).
        self.poke("moving", int(abs(self.speed) > self.peek("moving_threshold")))

    def _trip_watchdog(self, at_s: float) -> None:
        # e-manual, XL430-W250, Control Table > Bus Watchdog(98): "the DYNAMIXEL will stop", Bus Watchdog(98)
        # changes to '-1'; example step 4: Profile Acceleration(108) and Profile Velocity(112) are set to '0'.
        # Manual silent on the goal registers' values: "stop" is taken as the goal of the current mode becoming a
        # standstill (Goal Velocity 0 in Velocity Control Mode; Goal Position = Present Position in the position
        # modes, as DynamixelSDK issue #584 reports of the firmware; Goal PWM / Goal Current 0 in those modes).
        self.poke("bus_watchdog", BUS_WATCHDOG_TRIPPED)
        self.poke("profile_acceleration", 0)
        self.poke("profile_velocity", 0)
        mode = self.peek("operating_mode")
        if mode == OPERATING_MODE_VELOCITY:
            self.poke("goal_velocity", 0)
        elif mode == _PWM_MODE:
            self.poke("goal_pwm", 0)
        elif mode == _CURRENT_MODE and self.has("goal_current"):
            self.poke("goal_current", 0)
        else:
            self.poke("goal_position", _wrap_int32(self._raw_position() + self.peek("homing_offset")))
        self.refresh(at_s)

    def _overload(self, at_s: float) -> None:
        self.raise_hardware_error(HARDWARE_ERROR_OVERLOAD, at_s)

    def raise_hardware_error(self, bits: int, now_s: float) -> None:
        # e-manual, XL430-W250, Control Table > Shutdown(63): for the error bits set in Shutdown(63), Torque
        # Enable(64) is cleared to '0' and the motor output is 0 [%]; Hardware Error Status(70) keeps the bits.
        self.poke("hardware_error_status", self.peek("hardware_error_status") | bits)
        if bits & self.peek("shutdown"):
            self.poke("torque_enable", 0)
        self.refresh(now_s)

    def block(self, blocked: bool, now_s: float) -> None:
        self.blocked = blocked
        self.refresh(now_s)

    def reboot(self, now_s: float) -> None:
        # e-manual, Protocol 2.0 > Reboot; Control Table > Shutdown(63): "A REBOOT is the only method to reset Torque
        # Enable(64) to '1' after a shutdown". A blocked shaft stays blocked (the world, not the servo).
        self._power_on(now_s)

    def heard_instruction(self, now_s: float) -> None:
        # e-manual, XL430-W250, Control Table > Bus Watchdog(98): it watches "the communication between the
        # controller and DYNAMIXEL"; example step 4: "no instruction packet is received" (the older text: "all the
        # Instruction Packet in the DYNAMIXEL Protocol"). So every instruction counts, not only writes. Manual
        # silent on packets for other ids and on corrupted packets: only a valid packet addressed to this servo
        # (its id or the broadcast id) restarts the interval, as a servo discards the others unprocessed.
        self.watch_since_s = now_s

    def status_error(self) -> int:
        # e-manual, Protocol 2.0 > Status Packet > Error: Bit 7 Alert, set while there is a hardware problem;
        # Hardware Error Status(70) tells which.
        return STATUS_ALERT if self.peek("hardware_error_status") else 0

    # --- the bus's view -----------------------------------------------------------------------------------------
    def read(self, address: int, length: int) -> bytes:
        # e-manual, Protocol 2.0 > Status Packet > Error: 0x07 Access Error for an address not defined. Addresses
        # above the emulated table (146) are refused, though the real servo has more (see the module docstring).
        if length < 1 or address + length > CONTROL_TABLE_SIZE:
            raise _AccessError(ERR_ACCESS)
        return bytes(self.table[address:address + length])

    def write(self, address: int, data: bytes, now_s: float) -> None:
        """Check every register the bytes cover, then commit them all, as the firmware does."""
        end = address + len(data)
        covered = sorted(((name, r) for name, r in self.model.registers.items() if address <= r.address < end),
                         key=lambda item: item[1].address)
        # e-manual, Protocol 2.0 > Status Packet > Error: 0x07 Access Error for an address not defined; 0x05 Data
        # Length Error for data shorter than the item ("2 bytes of an item defined as 4 bytes").
        if not covered or covered[0][1].address != address \
                or any(a.address + a.size != b.address for (_, a), (_, b) in zip(covered, covered[1:])):
            raise _AccessError(ERR_ACCESS)  # starts inside a register or spans an undefined address
        last = covered[-1][1]
        if last.address + last.size != end:
            raise _AccessError(ERR_DATA_LENGTH if last.address + last.size > end else ERR_ACCESS)
        values = {name: r.decode(data[r.address - address:]) for name, r in covered}
        for name, value in values.items():
            self._check_write(name, value, values)
        for name, value in values.items():
            self._commit(name, value, now_s)
        self.refresh(now_s)

    def _limit(self, name: str, values: dict[str, int]) -> int:
        return values.get(name, self.peek(name))  # a limit written in the same packet counts

    def _check_write(self, name: str, value: int, values: dict[str, int]) -> None:
        r = self.reg(name)
        torque = self.peek("torque_enable") == 1
        # e-manual, Protocol 2.0 > Status Packet > Error: 0x07 Access Error for a read-only address, and for the ROM
        # (EEPROM) area while Torque Enable is on. e-manual, XL430-W250, Control Table Description CAUTION: EEPROM
        # data can only be modified while Torque Enable(64) is '0'.
        if not r.writable or (r.eeprom and torque):
            raise _AccessError(ERR_ACCESS)
        # e-manual, XL430-W250, Control Table > Bus Watchdog(98): after a Bus Watchdog Error the goal values are
        # read-only, a write gets the Data Range Error (example step 6; "Range Error" in the 2018 text, number 0x04).
        if name in GOAL_REGISTERS and self.peek("bus_watchdog") == BUS_WATCHDOG_TRIPPED:
            raise _AccessError(ERR_DATA_RANGE)
        # e-manual, Protocol 2.0 > Status Packet > Error: 0x06 Data Limit Error, "outside of the Limit value". Goal
        # Velocity(104) "can not exceed the configured Velocity Limit(44)" (Control Table > Goal Velocity / Velocity
        # Limit); ROBOTIS support confirms a Data Limit Error, value not applied (community.robotis.us "Sync Write
        # Command Not Moving Two Motors in Velocity Mode"). Same for Goal PWM/PWM Limit, Goal Current/Current
        # Limit, Goal Position/Min-Max Position Limit (Position Control Mode only, Control Table > Min/Max
        # Position Limit).
        limits = {"goal_velocity": "velocity_limit", "goal_pwm": "pwm_limit", "goal_current": "current_limit"}
        if name in limits and abs(value) > self._limit(limits[name], values):
            raise _AccessError(ERR_DATA_LIMIT)
        if name == "goal_position" and self._limit("operating_mode", values) == _POSITION_MODE \
                and not self._limit("min_position_limit", values) <= value <= self._limit("max_position_limit", values):
            raise _AccessError(ERR_DATA_LIMIT)
        # e-manual, Protocol 2.0 > Status Packet > Error: 0x04 Data Range Error, "outside the range of the
        # minimum/maximum value"; ranges from the XL430-W250 / XM430-W350 control table pages.
        ranges = {"torque_enable": range(0, 2), "led": range(0, 2), "status_return_level": range(0, 3),
                  "return_delay_time": range(0, 255), "id": range(0, MAX_ID + 1), "baud_rate": BAUD_RATE_CODES,
                  "operating_mode": self.operating_modes, "velocity_limit": range(0, VELOCITY_LIMIT_MAX + 1),
                  "bus_watchdog": range(0, BUS_WATCHDOG_MAX + 1), "profile_acceleration": range(0, _PROFILE_MAX + 1),
                  "profile_velocity": range(0, _PROFILE_MAX + 1),
                  "homing_offset": range(-_HOMING_OFFSET_MAX, _HOMING_OFFSET_MAX + 1)}
        if name in ranges and value not in ranges[name]:
            raise _AccessError(ERR_DATA_RANGE)
        if name == "torque_enable" and value == 1 and self.peek("hardware_error_status") & self.peek("shutdown"):
            # e-manual, Control Table > Shutdown(63): only a REBOOT resets Torque Enable to '1' after a shutdown.
            # Manual silent on the error number: Result Fail (0x01, "failed to process the Instruction Packet").
            raise _AccessError(ERR_RESULT_FAIL)
        if name == "bus_watchdog" and value != 0 and self.peek("bus_watchdog") == BUS_WATCHDOG_TRIPPED:
            # e-manual, Control Table > Bus Watchdog(98): the error is cleared by changing the value to '0'. Manual
            # silent on arming it over an active error: refused with Result Fail, the error stays.
            raise _AccessError(ERR_RESULT_FAIL)

    def _commit(self, name: str, value: int, now_s: float) -> None:
        before = self.peek(name)
        self.poke(name, value)
        if name == "operating_mode" and value != before:
            # e-manual, XL430-W250, Control Table > Operating Mode(11) NOTE: on a change Profile Velocity(112) and
            # Profile Acceleration(108) are set to '0' and Goal PWM(100) is reset to PWM Limit(36) (the gains are
            # reset too: not emulated). Present Position(132) NOTE: switching to Position Control Mode resets it
            # into one full rotation.
            self.poke("profile_velocity", 0)
            self.poke("profile_acceleration", 0)
            self.poke("goal_pwm", self.peek("pwm_limit"))
            if value == _POSITION_MODE:
                self._reset_into_one_turn()
        if name == "torque_enable" and value == 1 and before == 0:
            self.torque_switched_on(now_s)
            # e-manual, Control Table > Present Position(132) NOTE: torque on in Position Control Mode resets it
            # into one full rotation.
            if self.peek("operating_mode") == _POSITION_MODE:
                self._reset_into_one_turn()

    def torque_switched_on(self, now_s: float) -> None:
        # e-manual, Control Table > Bus Watchdog(98): the interval is monitored while torque is on. Manual silent
        # on when it starts: here at the moment torque goes on (any earlier silence does not count).
        self.watch_since_s = now_s


def _wrap_int32(value: int) -> int:
    return (value + 2**31) % 2**32 - 2**31


@dataclass(frozen=True)
class _Reply:
    data: bytes
    delay_s: float  # after the instruction (or after the previous reply to the same instruction)


class _ReplyScheduler:
    """Writes status packets at their due time (time.monotonic()), strictly in the order queued, on its own thread.

    The emulator's link thread queues and returns at once, so it keeps hearing the line while replies wait.
    """

    def __init__(self, send: Callable[[bytes], None]) -> None:
        self._send = send
        self._cv = threading.Condition()
        self._queue: deque[tuple[float, bytes]] = deque()
        self._busy = 0  # queued or being written
        self._stopping = False
        self._thread: threading.Thread | None = None
        self.last_due_s = -math.inf
        self.error: BaseException | None = None

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="dynamixel-replies", daemon=True)
            self._thread.start()

    def idle(self) -> bool:
        with self._cv:
            return self._busy == 0

    def put(self, due_s: float, data: bytes) -> None:
        with self._cv:
            self._queue.append((due_s, data))
            self._busy += 1
            self.last_due_s = max(self.last_due_s, due_s)
            self._cv.notify()

    def cancel(self) -> None:
        with self._cv:
            self._busy -= len(self._queue)
            self._queue.clear()
            self._cv.notify()

    def stop(self) -> None:
        with self._cv:
            self._stopping = True
            self._cv.notify()
        if self._thread is not None and self._thread.is_alive():
            self._thread.join()
        self.cancel()

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._stopping and not self._queue:
                    self._cv.wait()
                if self._stopping:
                    return
                due_s, data = self._queue[0]
                wait_s = due_s - time.monotonic()
                if wait_s > 0:
                    self._cv.wait(wait_s)
                    continue  # re-check: the queue may have been cancelled meanwhile
                self._queue.popleft()
            try:
                self._send(data)
            except BaseException as exc:  # kept for stop() to re-raise in the test's thread
                self.error = exc
                return
            finally:
                with self._cv:
                    self._busy -= 1


class DynamixelBusEmulator:
    """X-series servos on one emulated bus. `servos` maps id -> model name (see dynamixel_table.MODELS)."""

    def __init__(self, servos: dict[int, str], clock: Clock | None = None) -> None:
        unknown = sorted(set(servos.values()) - set(MODELS))
        if unknown:
            raise ValueError(f"unknown servo model(s) {unknown}; known: {sorted(MODELS)}")
        bad_ids = sorted(i for i in servos if not 0 <= i <= MAX_ID)
        if bad_ids:
            raise ValueError(f"servo ids must be 0..{MAX_ID}, got {bad_ids}")
        self._clock = clock or RealClock()
        # Return Delay Time(9) is real time: applied only when the servos live on a real clock.
        self._real_time = isinstance(self._clock, RealClock)
        now_s = self._clock.now()
        self._servos = [_Servo(i, MODELS[m], now_s) for i, m in sorted(servos.items())]
        self._lock = threading.Lock()
        self._reader = PacketReader()
        self._link = PtyLink(self._on_bytes, name="dynamixel-bus")
        self._replies = _ReplyScheduler(self._link.send)
        self.instruction_counts: Counter[str] = Counter()  # valid instruction packets heard, by name

    @property
    def device_path(self) -> str:
        return self._link.device_path

    def start(self) -> "DynamixelBusEmulator":
        self._replies.start()
        self._link.start()
        return self

    def stop(self) -> None:
        self._replies.stop()
        self._link.stop()
        if self._replies.error is not None:
            error, self._replies.error = self._replies.error, None
            raise PtyLinkError(f"dynamixel-bus: sending a delayed reply failed: {error!r}") from error

    def __enter__(self) -> "DynamixelBusEmulator":
        return self.start()

    def __exit__(self, exc_type, exc, tb) -> None:
        self.stop()

    # --- what a test looks at and sets --------------------------------------------------------------------------
    def read_register(self, dxl_id: int, name: str) -> int:
        """A register's value now (motion and watchdog brought up to the clock's time). Not a bus transaction."""
        with self._lock:
            servo = self._advanced(dxl_id)
            return servo.peek(name)

    def set_register(self, dxl_id: int, name: str, value: int) -> None:
        """Set a register directly, bypassing access rules (the world or the factory, not the bus)."""
        with self._lock:
            now_s = self._clock.now()
            servo = self._advanced(dxl_id)
            if name == "present_position":
                servo.set_present_position(value)
                return
            torque_on = name == "torque_enable" and value == 1 and servo.peek(name) == 0
            servo.poke(name, value)
            if torque_on:
                servo.torque_switched_on(now_s)
            servo.refresh(now_s)

    def shaft_history(self, dxl_id: int) -> list[tuple[float, float]]:
        """Ground truth of the shaft's motion: (t_s, rad_s) breakpoints, physics brought up to the clock's now.

        Each entry is the time from which the shaft turned at that speed (the servo's own positive direction, rad/s),
        starting with (creation time, 0.0); one is added whenever the actual speed changes (a goal taking effect,
        torque off, the watchdog tripping at its deadline, a block). Its integral is the change of Present Position.
        """
        with self._lock:
            return list(self._advanced(dxl_id).history)

    # --- faults -------------------------------------------------------------------------------------------------
    def drop_replies(self, dxl_id: int, count: int | None = 1) -> None:
        """The next `count` status packets of this servo are lost (None: it never answers again)."""
        with self._lock:
            self._servo(dxl_id).replies_to_drop = count

    def corrupt_replies(self, dxl_id: int, count: int = 1) -> None:
        """The next `count` status packets of this servo arrive with a wrong CRC."""
        with self._lock:
            self._servo(dxl_id).replies_to_corrupt = count

    def delay_replies(self, dxl_id: int, delay_s: float, count: int = 1) -> None:
        """The next `count` status packets of this servo leave `delay_s` later, in real time whatever the clock.

        Later replies on the bus queue behind them (one line, in order). Beyond the host's reply timeout a late reply
        lands in the host's next transaction, where a host that does not discard it reads it as that answer.
        """
        if delay_s < 0 or count < 0:
            raise ValueError(f"delay_s = {delay_s}, count = {count}: both must be >= 0")
        with self._lock:
            servo = self._servo(dxl_id)
            servo.reply_delay_s, servo.replies_to_delay = float(delay_s), count

    def set_hardware_error(self, dxl_id: int, bits: int) -> None:
        """Raise Hardware Error Status bits: the alert flag in every status; torque off for the Shutdown bits."""
        with self._lock:
            servo = self._advanced(dxl_id)
            servo.raise_hardware_error(bits, self._clock.now())

    def block_wheel(self, dxl_id: int, blocked: bool = True) -> None:
        """The shaft cannot turn (True) or is free again (False).

        Blocked: Present Velocity 0 and Present Position frozen whatever the goal. While torque is on and the goal
        velocity is not 0, the motor pushes against the block; after OVERLOAD_AFTER_S of that the servo sets the
        Overload bit (0x20) of Hardware Error Status(70) and, as it is a default Shutdown(63) bit, turns torque off.
        """
        with self._lock:
            servo = self._advanced(dxl_id)
            servo.block(blocked, self._clock.now())

    def vanish(self) -> None:
        """The port disappears (USB adapter unplugged); the servos stay powered, so their watchdogs run on."""
        self._replies.cancel()
        self._link.hang_up()

    # --- the bus ------------------------------------------------------------------------------------------------
    def _servo(self, dxl_id: int) -> _Servo:
        for servo in self._servos:
            if servo.dxl_id == dxl_id:
                return servo
        raise KeyError(f"no emulated servo with id {dxl_id}")

    def _advanced(self, dxl_id: int) -> _Servo:
        servo = self._servo(dxl_id)
        servo.advance(self._clock.now())
        return servo

    def _on_bytes(self, data: bytes) -> bytes:
        baud = self._link.line_baud()
        with self._lock:
            now_s = self._clock.now()
            for servo in self._servos:
                servo.advance(now_s)
            groups = []
            for packet in self._reader.feed(data):
                if packet.instruction == INST_STATUS:
                    continue  # another device's answer (or an echo): servos ignore it
                for servo in self._servos:
                    servo.advance(now_s)  # the packets of one chunk see each other's effects
                # e-manual, XL430-W250, Control Table > Baud Rate(8): a servo only understands the line at its rate.
                listening = [s for s in self._servos if BAUD_RATE_CODES.get(s.peek("baud_rate")) == baud]
                groups.append([r for r in self._execute(packet, listening, now_s) if r is not None])
            return self._transmit(groups)

    def _transmit(self, groups: list[list[_Reply]]) -> bytes:
        """Replies at once when none waits and none is delayed; otherwise through the scheduler, in order."""
        replies = [r for group in groups for r in group]
        if not replies:
            return b""
        if self._replies.idle() and not any(r.delay_s for r in replies):
            return b"".join(r.data for r in replies)
        t0_s = time.monotonic()
        for group in groups:
            start_s = t0_s
            for reply in group:
                # e-manual, Protocol 2.0 > Sync Read: a status packet from each device, in the order of the ids;
                # each waits its Return Delay Time after the previous one (manual silent on the exact chaining).
                due_s = max(start_s + reply.delay_s, self._replies.last_due_s)
                self._replies.put(due_s, reply.data)
                start_s = due_s
        return b""

    def _execute(self, packet: Packet, listening: list[_Servo], now_s: float) -> list[_Reply | None]:
        by_id = {s.dxl_id: s for s in listening}
        if not packet.crc_ok:
            # e-manual, Protocol 2.0 > Status Packet > Error: 0x03 CRC Error. Manual silent on whether a corrupted
            # packet feeds the Bus Watchdog: it does not here (see _Servo.heard_instruction).
            servo = by_id.get(packet.dxl_id)
            return [self._status(servo, ERR_CRC, kind=_OTHER)] if servo else []
        broadcast = packet.dxl_id == BROADCAST_ID
        # e-manual, Protocol 2.0 > Instruction Packet > Packet ID: 0xFE makes all connected devices execute it.
        targets = listening if broadcast else [by_id[packet.dxl_id]] if packet.dxl_id in by_id else []
        if not targets:
            return []  # for nobody on this line (or a broadcast nobody at this baud rate could hear)
        name = _NAMES.get(packet.instruction)
        if name is not None:
            self.instruction_counts[name] += 1
        for servo in targets:
            servo.heard_instruction(now_s)
        p = packet.params
        if packet.instruction == INST_PING:
            # e-manual, Protocol 2.0 > Ping: model number and firmware version, whatever the Status Return Level;
            # to the broadcast id every device answers, in order.
            return [self._status(s, 0, s.read(0, 2) + s.read(6, 1), kind=_ALWAYS) for s in targets]
        if packet.instruction == INST_READ and len(p) == 4 and not broadcast:
            # e-manual, Protocol 2.0 > Packet ID NOTE: no status to a broadcast READ or WRITE.
            return [self._read_reply(targets[0], int.from_bytes(p[0:2], "little"), int.from_bytes(p[2:4], "little"))]
        if packet.instruction == INST_WRITE and len(p) >= 3:
            replies = []
            for servo in targets:
                try:
                    servo.write(int.from_bytes(p[0:2], "little"), p[2:], now_s)
                    error = 0
                except _AccessError as exc:
                    error = exc.code
                if not broadcast:
                    # Manual silent on the status of a write that changes ID(7): it answers as the id addressed.
                    replies.append(self._status(servo, error, kind=_OTHER, as_id=packet.dxl_id))
            return replies
        if packet.instruction == INST_SYNC_READ and len(p) >= 4 and broadcast:
            address, length = int.from_bytes(p[0:2], "little"), int.from_bytes(p[2:4], "little")
            return [self._read_reply(by_id[i], address, length) for i in p[4:] if i in by_id]
        if packet.instruction == INST_SYNC_WRITE and len(p) >= 4 and broadcast:
            address, length = int.from_bytes(p[0:2], "little"), int.from_bytes(p[2:4], "little")
            blocks = p[4:]
            for start in range(0, len(blocks) - length, 1 + length):
                servo = by_id.get(blocks[start])
                if servo is not None:
                    try:
                        servo.write(address, blocks[start + 1:start + 1 + length], now_s)
                    except _AccessError:
                        # e-manual, Protocol 2.0 > Sync Write: sent to the broadcast id, so no Status Packet
                        # (Packet ID NOTE): a refused value is not applied and nobody is told.
                        pass
            return []
        if packet.instruction == INST_REBOOT and not p:
            # e-manual, Protocol 2.0 > Reboot: the status packet (error 0 in the example) answers, then the device
            # reboots. The status is built before the reboot, so it still carries the alert bit of a shut-down
            # servo (manual silent). None to the broadcast id (manual silent; as for the other broadcasts).
            replies = [] if broadcast else [self._status(targets[0], 0, kind=_OTHER)]
            for servo in targets:
                servo.reboot(now_s)
            return replies
        # e-manual, Protocol 2.0 > Status Packet > Error: 0x02 Instruction Error, an undefined instruction (here
        # also those not emulated, and malformed parameters).
        return [] if broadcast else [self._status(targets[0], ERR_INSTRUCTION, kind=_OTHER)]

    def _read_reply(self, servo: _Servo, address: int, length: int) -> _Reply | None:
        try:
            return self._status(servo, 0, servo.read(address, length), kind=_READ)
        except _AccessError as exc:
            return self._status(servo, exc.code, kind=_READ)

    def _status(self, servo: _Servo, error: int, params: bytes = b"", *, kind: str,
                as_id: int | None = None) -> _Reply | None:
        # e-manual, XL430-W250, Control Table > Status Return Level(68): 0 answers PING only, 1 PING and READ,
        # 2 all instructions.
        level = servo.peek("status_return_level")
        if (kind == _READ and level < 1) or (kind == _OTHER and level < 2):
            return None
        if servo.replies_to_drop is None:
            return None
        if servo.replies_to_drop > 0:
            servo.replies_to_drop -= 1
            return None
        packet = encode_status(servo.dxl_id if as_id is None else as_id, error | servo.status_error(), params)
        if servo.replies_to_corrupt > 0:
            servo.replies_to_corrupt -= 1
            packet = packet[:-1] + bytes([packet[-1] ^ 0xFF])
        delay_s = 0.0
        if self._real_time:
            # e-manual, XL430-W250, Control Table > Return Delay Time(9): the Status Packet is returned after the
            # configured time has passed, 2 [usec] a unit (default 250: 500 [usec]).
            delay_s = servo.peek("return_delay_time") * RETURN_DELAY_UNIT_S
        if servo.replies_to_delay > 0:
            servo.replies_to_delay -= 1
            delay_s += servo.reply_delay_s
        return _Reply(packet, delay_s)
