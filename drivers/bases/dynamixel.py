"""Two DYNAMIXEL X-series servos (XL430-W250, XM430-W210/W350) in velocity mode as a differential base.

Protocol 2.0 through dynamixel_sdk. Each control cycle is one sync write (Goal Velocity of both wheels) and one sync
read (Present Velocity + Present Position, one contiguous block). The servos' bus watchdog is armed, so the wheels
stop by themselves if this process dies or pauses. A tripped watchdog makes a servo ignore goal writes (and a sync
write has no status packet to say so), so whenever the bus was quiet for longer than half the watchdog time the
driver reads Bus Watchdog back from the servos and re-arms it before the next goal. Failed transactions are
retried with backoff, the input flushed first so a late reply is never taken for the next answer; a servo's
hardware alert is decoded and raised. The port is opened exclusively. On close and on any error both wheels get
zero velocity, then torque off, which is read back.
"""

from __future__ import annotations

import logging
import math
import termios
from dataclasses import dataclass
from typing import Any, Callable, Iterable, NoReturn

import serial
from dynamixel_sdk import COMM_RX_TIMEOUT, COMM_SUCCESS, GroupSyncRead, GroupSyncWrite, PacketHandler, PortHandler

from agent.kernel.clock import Clock, RealClock
from drivers.bases.dynamixel_config import DynamixelBaseConfig
from drivers.bases.dynamixel_table import (
    BAUD_RATE_CODES, BUS_WATCHDOG_MAX, BUS_WATCHDOG_TRIPPED, BUS_WATCHDOG_UNIT_MS, MAX_ID, MODEL_NAMES_BY_NUMBER,
    MODELS, OPERATING_MODE_VELOCITY, STATUS_ALERT, TICKS_PER_REV, VELOCITY_UNIT_RPM, WHEEL_BLOCK_ADDRESS,
    WHEEL_BLOCK_SIZE, decode_hardware_error,
)
from agent.kernel.interfaces import DeviceContext, DeviceError, WheelState
from drivers.serial_port import open_exclusive

log = logging.getLogger(__name__)

PROTOCOL_VERSION = 2.0
RAD_PER_TICK = 2.0 * math.pi / TICKS_PER_REV
RAD_S_PER_VELOCITY_UNIT = VELOCITY_UNIT_RPM * 2.0 * math.pi / 60.0
# pyserial raises SerialException (an OSError); the SDK's flush before each packet raises termios.error.
_PORT_ERRORS = (OSError, termios.error)
# Re-check the watchdog when the bus was quiet for this share of its time: the servo may have tripped it.
_WATCHDOG_RECHECK_SHARE = 0.5
_BACKOFF_FIRST_S = 0.005  # wait before the first re-send, doubling each time: a late reply arrives meanwhile
DEVICE = "Dynamixel base"


@dataclass(frozen=True)
class _Wheel:
    """One wheel's servo; the only place where wheel units and servo units meet (mirroring included)."""

    dxl_id: int
    sign: int  # -1 for the servo mounted mirror-image

    def velocity_units(self, rad_s: float, limit: int) -> int:
        return max(-limit, min(limit, round(self.sign * rad_s / RAD_S_PER_VELOCITY_UNIT)))

    def angle_rad(self, ticks: int) -> float:
        return self.sign * ticks * RAD_PER_TICK

    def speed_rad_s(self, units: int) -> float:
        return self.sign * units * RAD_S_PER_VELOCITY_UNIT


class _ExclusivePortHandler(PortHandler):
    """The SDK's port handler on a port opened exclusively (drivers/serial_port.py), configured as the SDK does."""

    def setupPort(self, cflag_baud: int) -> bool:  # noqa: N802 (the SDK's name)
        if self.is_open:
            self.closePort()
        self.ser = open_exclusive(self.port_name, self.baudrate, timeout_s=0, device=DEVICE)
        self.is_open = True
        self.tx_time_per_byte = (1000.0 / self.baudrate) * 10.0
        return True


def _open_port(port: str, baud: int) -> PortHandler:
    handler = _ExclusivePortHandler(port)
    handler.baudrate = baud
    try:
        opened = handler.setBaudRate(baud)
    except (serial.SerialException, *_PORT_ERRORS) as exc:
        raise DeviceError(f"cannot open the Dynamixel port {port}: {exc} — is the adapter plugged in, and may this "
                          "user open it (dialout group)?") from exc
    if not opened:
        raise DeviceError(f"{port}: the serial driver refused {baud} baud")
    return handler


def _close_quietly(handler: PortHandler) -> None:
    try:
        if handler.is_open:
            handler.closePort()
    except _PORT_ERRORS:
        pass  # the port is already gone


class DynamixelBase(DeviceContext):
    """Differential base on two X-series servos. Wheel angles/speeds are positive when driving forward."""

    def __init__(self, port: str, baud: int, left_id: int, right_id: int, model: str = "XL430-W250",
                 mirrored: str = "right", watchdog_ms: int = 100, retries: int = 2, clock: Clock | None = None,
                 max_wheel_rad_s: float | None = None) -> None:
        if model not in MODELS:
            raise ValueError(f"Dynamixel model {model!r} is not supported; use one of {sorted(MODELS)}")
        if mirrored not in ("none", "left", "right"):
            raise ValueError(f"mirrored = {mirrored!r}: expected 'none', 'left' or 'right'")
        if left_id == right_id or not all(0 <= i <= MAX_ID for i in (left_id, right_id)):
            raise ValueError(f"left_id = {left_id}, right_id = {right_id}: need two different ids in 0..{MAX_ID}")
        if baud not in BAUD_RATE_CODES.values():
            raise ValueError(f"baud = {baud}: X-series servos support {sorted(BAUD_RATE_CODES.values())}")
        if not 0 <= watchdog_ms <= BUS_WATCHDOG_MAX * BUS_WATCHDOG_UNIT_MS:
            raise ValueError(f"watchdog_ms = {watchdog_ms}: the bus watchdog takes 0 (off) to "
                             f"{BUS_WATCHDOG_MAX * BUS_WATCHDOG_UNIT_MS} ms")
        if retries < 0:
            raise ValueError(f"retries = {retries}: must be >= 0")
        self._port = port
        self._baud = baud
        self._model = MODELS[model]
        self._registers = self._model.registers
        self._wheels = (_Wheel(left_id, -1 if mirrored == "left" else 1),
                        _Wheel(right_id, -1 if mirrored == "right" else 1))
        self._watchdog_units = math.ceil(watchdog_ms / BUS_WATCHDOG_UNIT_MS)
        self._retries = retries
        self._max_wheel_rad_s = max_wheel_rad_s
        self._clock = clock or RealClock()
        self._handler: PortHandler | None = None
        self._packets = PacketHandler(PROTOCOL_VERSION)
        self._sync_write: GroupSyncWrite | None = None
        self._sync_read: GroupSyncRead | None = None
        self._velocity_limit = 0
        self._last_traffic_s = 0.0
        self._watchdog_unverified = False  # the bus was quiet long enough for the watchdog to have tripped
        self._port_gone = False
        self._fault: str | None = None

    @classmethod
    def from_config(cls, base_cfg: DynamixelBaseConfig, clock: Clock | None = None) -> "DynamixelBase":
        return cls(base_cfg.port, base_cfg.baud, base_cfg.left_id, base_cfg.right_id, model=base_cfg.model,
                   mirrored=base_cfg.mirrored, watchdog_ms=base_cfg.watchdog_ms, retries=base_cfg.retries,
                   clock=clock, max_wheel_rad_s=base_cfg.max_wheel_rad_s)

    # --- DifferentialBase -----------------------------------------------------------------------------------------
    def connect(self) -> None:
        """Open the port, check both servos' models, set velocity mode, arm the watchdog, torque on."""
        if self._handler is not None:
            return
        self._fault = None
        self._port_gone = False
        self._handler = _open_port(self._port, self._baud)
        try:
            for wheel in self._wheels:
                self._check_model(wheel.dxl_id)
        except DeviceError:
            self._close_port()  # nothing was changed on the servos yet
            raise
        try:
            self._configure()
        except DeviceError as exc:
            self._fail(exc)

    def set_wheel_velocities(self, left_rad_s: float, right_rad_s: float) -> None:
        self._require_connected()
        for name, value in (("left_rad_s", left_rad_s), ("right_rad_s", right_rad_s)):
            if not math.isfinite(value):
                raise ValueError(f"Dynamixel base on {self._port}: {name} = {value!r} is not a finite speed")
        try:
            self._rearm_watchdog_if_tripped()
            self._send_goal_velocities((left_rad_s, right_rad_s))
        except DeviceError as exc:
            self._fail(exc)

    def read_wheels(self) -> WheelState:
        self._require_connected()
        try:
            blocks, _ = self._retry("sync read of present velocity and position", self._sync_read_once)
            for wheel in self._wheels:
                self._check_status(wheel.dxl_id, blocks[wheel.dxl_id][1], "sync read")
        except DeviceError as exc:
            self._fail(exc)
        velocity = self._registers["present_velocity"]
        position = self._registers["present_position"]
        offset = position.address - WHEEL_BLOCK_ADDRESS
        left, right = self._wheels
        left_data, right_data = blocks[left.dxl_id][0], blocks[right.dxl_id][0]
        return WheelState(stamp_s=self._clock.now(),
                          left_rad=left.angle_rad(position.decode(left_data[offset:])),
                          right_rad=right.angle_rad(position.decode(right_data[offset:])),
                          left_rad_s=left.speed_rad_s(velocity.decode(left_data)),
                          right_rad_s=right.speed_rad_s(velocity.decode(right_data)))

    def stop(self) -> None:
        if self._handler is None and self._fault:
            if self._port_gone:  # nothing can be sent: say what stops the wheels instead
                raise DeviceError(f"the Dynamixel port {self._port} is gone, zero cannot be sent"
                                  + self._watchdog_note())
            return  # a fault already halted the wheels and released the port (see _fail); nothing left to stop
        self.set_wheel_velocities(0.0, 0.0)

    def close(self) -> None:
        """Zero velocity, torque off, release the port. Raises DeviceError if the wheels could not be stopped."""
        if self._handler is None:
            return
        problem = self._halt()
        self._close_port()
        if problem:
            raise DeviceError(f"closing the Dynamixel base on {self._port} could not stop the wheels: {problem}"
                              + self._watchdog_note())

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            self.close()
        except DeviceError:
            if exc_type is None:
                raise
            log.warning("while handling %s, closing the Dynamixel base failed too", type(exc).__name__)

    # --- connect ------------------------------------------------------------------------------------------------
    def _check_model(self, dxl_id: int) -> None:
        model_number, error = self._retry("ping", lambda: (*self._packets.ping(self._handler, dxl_id), f"id {dxl_id}"))
        if model_number != self._model.model_number:
            found = MODEL_NAMES_BY_NUMBER.get(model_number, "an unknown model")
            raise DeviceError(f"{self._port}: id {dxl_id} is model number {model_number} ({found}), expected "
                              f"{self._model.model_number} ({self._model.name}) — check base.model and the ids")
        self._check_status(dxl_id, error, "ping")

    def _configure(self) -> None:
        for wheel in self._wheels:
            self._write(wheel.dxl_id, "torque_enable", 0)
            if self._read(wheel.dxl_id, "operating_mode") != OPERATING_MODE_VELOCITY:
                self._write(wheel.dxl_id, "operating_mode", OPERATING_MODE_VELOCITY)  # EEPROM: written only if needed
            self._write(wheel.dxl_id, "bus_watchdog", 0)  # clears a tripped watchdog, which locks the goal registers
            self._write(wheel.dxl_id, "goal_velocity", 0)
        limits = {w.dxl_id: self._read(w.dxl_id, "velocity_limit") for w in self._wheels}
        self._velocity_limit = min(limits.values())
        if self._velocity_limit <= 0:
            raise DeviceError(f"{self._port}: Velocity Limit (44) is {limits} — a wheel with limit 0 cannot turn")
        limit_rad_s = self._velocity_limit * RAD_S_PER_VELOCITY_UNIT
        if self._max_wheel_rad_s is not None and self._max_wheel_rad_s > limit_rad_s * (1 + 1e-9):
            raise DeviceError(f"{self._port}: the config lets a wheel turn at {self._max_wheel_rad_s:.2f} rad/s "
                              f"(base.max_linear_m_s / base.wheel_radius_m), but the servos' Velocity Limit (44) "
                              f"is {self._velocity_limit} units = {limit_rad_s:.2f} rad/s; lower "
                              "base.max_linear_m_s, or raise Velocity Limit with the servo tool")
        goal = self._registers["goal_velocity"]
        self._sync_write = GroupSyncWrite(self._handler, self._packets, goal.address, goal.size)
        self._sync_read = GroupSyncRead(self._handler, self._packets, WHEEL_BLOCK_ADDRESS, WHEEL_BLOCK_SIZE)
        for wheel in self._wheels:
            self._sync_write.addParam(wheel.dxl_id, list(goal.encode(0)))
            self._sync_read.addParam(wheel.dxl_id)
        for wheel in self._wheels:
            if self._watchdog_units:
                self._write(wheel.dxl_id, "bus_watchdog", self._watchdog_units)
            self._write(wheel.dxl_id, "torque_enable", 1)

    # --- each cycle ---------------------------------------------------------------------------------------------
    def _send_goal_velocities(self, rad_s: tuple[float, float]) -> None:
        goal = self._registers["goal_velocity"]
        for wheel, speed in zip(self._wheels, rad_s):
            units = wheel.velocity_units(speed, self._velocity_limit)
            self._sync_write.changeParam(wheel.dxl_id, list(goal.encode(units)))
        self._retry("sync write of goal velocity", lambda: (None, self._sync_write.txPacket(), 0, self._ids_label()))

    def _sync_read_once(self) -> tuple[dict[int, tuple[list[int], int]], int, int, str]:
        """One sync read. The group's own receive drops each status' error byte, so the replies are read here."""
        result = self._sync_read.txPacket()
        if result != COMM_SUCCESS:
            return {}, result, 0, self._ids_label()
        blocks = {}
        for wheel in self._wheels:
            data, result, error = self._packets.readRx(self._handler, wheel.dxl_id, WHEEL_BLOCK_SIZE)
            if result != COMM_SUCCESS:
                return {}, result, 0, f"id {wheel.dxl_id}"
            blocks[wheel.dxl_id] = (data, error)
        return blocks, COMM_SUCCESS, 0, self._ids_label()

    def _note_silence(self) -> None:
        """Before each packet: a bus quiet for long enough may have let the servos' watchdog trip."""
        period_s = self._watchdog_units * BUS_WATCHDOG_UNIT_MS / 1000.0
        if period_s and self._clock.now() - self._last_traffic_s > _WATCHDOG_RECHECK_SHARE * period_s:
            self._watchdog_unverified = True

    def _rearm_watchdog_if_tripped(self) -> None:
        """A tripped watchdog makes the servo refuse goals (silently, for a sync write): read it back and re-arm.
        Whatever came between the silence and this goal (e.g. the executor's sync read) does not clear the trip."""
        self._note_silence()
        if not self._watchdog_unverified:
            return
        self._watchdog_unverified = False
        for wheel in self._wheels:
            if self._read(wheel.dxl_id, "bus_watchdog") == BUS_WATCHDOG_TRIPPED:
                log.info("%s: the bus watchdog had stopped id %d after a quiet spell (expected while idle); "
                         "re-arming it", self._port, wheel.dxl_id)
                self._write(wheel.dxl_id, "bus_watchdog", 0)
                self._write(wheel.dxl_id, "bus_watchdog", self._watchdog_units)

    # --- transactions -------------------------------------------------------------------------------------------
    def _retry(self, what: str, attempt: Callable[[], tuple[Any, int, int, str]]) -> tuple[Any, int]:
        """Run `attempt` (-> value, comm result, status error byte, who) until it succeeds, 1 + retries times.

        Between attempts: a doubling backoff, then the input is flushed, so a reply that comes late is dropped
        instead of being read as the answer to the next packet."""
        if self._port_gone:
            raise DeviceError(f"the Dynamixel port {self._port} is gone (unplugged?); {what} was not sent")
        for attempt_index in range(1 + self._retries):
            if attempt_index:
                self._clock.sleep(_BACKOFF_FIRST_S * 2 ** (attempt_index - 1))
            self._note_silence()
            try:
                if attempt_index:
                    self._handler.clearPort()
                value, result, error, who = attempt()
            except _PORT_ERRORS as exc:
                self._handler.is_using = False  # the SDK leaves its busy flag set when a packet is cut short
                self._port_gone = True
                raise DeviceError(f"the Dynamixel port {self._port} failed during {what}: {exc} — was the adapter "
                                  "unplugged?") from exc
            except BaseException:  # e.g. Ctrl-C mid-packet: the stop that follows must not find the port "busy"
                self._handler.is_using = False
                raise
            if result == COMM_SUCCESS:
                self._last_traffic_s = self._clock.now()
                return value, error
            log.debug("%s: %s (%s) failed: %s", self._port, what, who, self._packets.getTxRxResult(result))
        text = self._packets.getTxRxResult(result)
        tries = f"{1 + self._retries} attempt(s)"
        if result == COMM_RX_TIMEOUT:
            raise DeviceError(f"no reply from {who} on {self._port} at {self._baud} baud to {what} ({tries}: "
                              f"{text}) — check power, id, baud")
        raise DeviceError(f"{who} on {self._port} at {self._baud} baud: {what} failed ({tries}: {text}) — check "
                          "cabling and noise")

    def _write(self, dxl_id: int, name: str, value: int, *, alert_expected: bool = False) -> None:
        reg = self._registers[name]
        what = f"writing {name} = {value}"
        _, error = self._retry(what, lambda: (None, *self._packets.writeTxRx(
            self._handler, dxl_id, reg.address, reg.size, list(reg.encode(value))), f"id {dxl_id}"))
        self._check_status(dxl_id, error & ~STATUS_ALERT if alert_expected else error, what)

    def _read(self, dxl_id: int, name: str, *, alert_expected: bool = False) -> int:
        reg = self._registers[name]
        what = f"reading {name}"
        data, error = self._retry(what, lambda: (
            *self._packets.readTxRx(self._handler, dxl_id, reg.address, reg.size), f"id {dxl_id}"))
        self._check_status(dxl_id, error & ~STATUS_ALERT if alert_expected else error, what)
        return reg.decode(data)

    def _check_status(self, dxl_id: int, error: int, what: str) -> None:
        if error & STATUS_ALERT:
            bits = self._read(dxl_id, "hardware_error_status", alert_expected=True)
            names = ", ".join(decode_hardware_error(bits)) or "no bits set"
            raise DeviceError(f"id {dxl_id} on {self._port} reports a hardware error: {names} (Hardware Error "
                              f"Status 0x{bits:02X}) — remove the cause, then power-cycle or reboot the servo")
        if error:
            raise DeviceError(f"id {dxl_id} on {self._port} refused {what}: {self._packets.getRxPacketError(error)}")

    # --- stopping -----------------------------------------------------------------------------------------------
    def _halt(self) -> str | None:
        """Zero velocity for both wheels in one packet, then torque off on each, read back; says what failed."""
        if self._port_gone:
            return "the port is gone"
        problems = []
        try:
            if self._sync_write is not None:
                for wheel in self._wheels:
                    self._sync_write.changeParam(wheel.dxl_id, list(self._registers["goal_velocity"].encode(0)))
                result = self._sync_write.txPacket()
                if result != COMM_SUCCESS:
                    problems.append(f"zero velocity not sent ({self._packets.getTxRxResult(result)})")
        except _PORT_ERRORS as exc:
            self._port_gone = True
            return f"the port failed ({exc})"
        for wheel in self._wheels:
            try:
                self._write(wheel.dxl_id, "torque_enable", 0, alert_expected=True)
                if self._read(wheel.dxl_id, "torque_enable", alert_expected=True) != 0:
                    problems.append(f"id {wheel.dxl_id} still has its torque on")
            except DeviceError as exc:
                problems.append(str(exc))
                if self._port_gone:
                    break
        return "; ".join(problems) or None

    def _fail(self, exc: DeviceError) -> NoReturn:
        problem = self._halt()
        self._close_port()
        self._fault = str(exc)
        if problem:
            raise DeviceError(f"{exc}; stopping the wheels failed too: {problem}" + self._watchdog_note()) from exc
        raise exc

    def _close_port(self) -> None:
        if self._handler is not None:
            _close_quietly(self._handler)
        self._handler = self._sync_write = self._sync_read = None

    def _require_connected(self) -> None:
        if self._handler is None:
            after = f" (it stopped after a fault: {self._fault})" if self._fault else ""
            raise DeviceError(f"the Dynamixel base on {self._port} is not connected{after}: call connect() or use "
                              "it in a with-block")

    def _ids_label(self) -> str:
        return f"ids {self._wheels[0].dxl_id} and {self._wheels[1].dxl_id}"

    def _watchdog_note(self) -> str:
        if not self._watchdog_units:
            return "; the bus watchdog is off, so the wheels may keep turning — cut the motor power"
        period_ms = self._watchdog_units * BUS_WATCHDOG_UNIT_MS
        return f"; the servos' bus watchdog stops them {period_ms} ms after the last packet"


def probe(port: str, baud: int, ids: Iterable[int] | None = range(0, 10)) -> list[tuple[int, int, str]]:
    """The servos answering on `port` at `baud` as (id, model number, model name). Only pings: nothing moves.

    `ids=None` sends one broadcast ping instead, which finds any id but always waits the SDK's whole reply window.
    """
    handler = _open_port(port, baud)
    packets = PacketHandler(PROTOCOL_VERSION)
    try:
        if ids is None:
            found, _ = packets.broadcastPing(handler)
            numbers = {dxl_id: info[0] for dxl_id, info in found.items()}
        else:
            numbers = {}
            for dxl_id in ids:
                model_number, result, _ = packets.ping(handler, dxl_id)
                if result == COMM_SUCCESS:
                    numbers[dxl_id] = model_number
    except _PORT_ERRORS as exc:
        raise DeviceError(f"the Dynamixel port {port} failed while probing: {exc}") from exc
    finally:
        _close_quietly(handler)
    return [(i, n, MODEL_NAMES_BY_NUMBER.get(n, "unknown model")) for i, n in sorted(numbers.items())]
