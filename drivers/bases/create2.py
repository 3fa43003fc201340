"""iRobot Create 2 base over its Open Interface (OI) serial cable.

Start, then Safe mode (the robot itself stops on a cliff, a wheel drop or the charger, and drops to Passive);
wheel setpoints with Drive Direct; encoder counts, the OI mode, bumpers, wheel drops, cliffs and wheel overcurrents
from a sensor stream, one checksummed frame every 15 ms. The counts are 16-bit and wrap, so they are unwrapped into
a continuous count. Wheel speed is measured from count differences over time: the OI's "requested velocity"
packets only echo the command.

Safe mode does not stop for a bump (the robot pushes on), so the driver does: any frame reporting a bump, a wheel
drop, a cliff or a wheel overcurrent commands zero at once and raises `HazardStop`. The robot has no communication
watchdog: once the cable is gone it keeps its last Drive Direct command, so every error path here commands zero
first, and an error that makes that impossible says so. The port is opened exclusively.
"""

from __future__ import annotations

import math
import struct
from collections import deque
from dataclasses import dataclass
from enum import IntEnum

import serial
from serial.serialutil import Timeout

from agent.kernel.clock import Clock, RealClock
from drivers.bases.create2_config import (COUNTS_PER_REV, DEFAULT_BAUD, MAX_WHEEL_SPEED_MM_S, WHEEL_BASE_M,
                                          WHEEL_DIAMETER_M, Create2BaseConfig)
from agent.kernel.interfaces import DeviceContext, DeviceError, HazardStop, WheelState
from drivers.serial_port import open_exclusive


class Op(IntEnum):
    """OI opcodes the driver sends."""

    START = 128  # -> Passive
    SAFE = 131  # -> Safe
    DRIVE_DIRECT = 145  # [right mm/s hi lo] [left mm/s hi lo], signed
    STREAM = 148  # [n] [packet ids...]
    QUERY_LIST = 149  # [n] [packet ids...]; the reply is the packets' data, no framing, no checksum
    PAUSE_RESUME_STREAM = 150  # [0 pause | 1 resume]


@dataclass(frozen=True)
class Packet:
    id: int
    size: int
    signed: bool = False


CHARGING_STATE = Packet(21, 1)
VOLTAGE_MV = Packet(22, 2)
BATTERY_CHARGE_MAH = Packet(25, 2)
BATTERY_CAPACITY_MAH = Packet(26, 2)
OI_MODE = Packet(35, 1)
LEFT_ENCODER_COUNTS = Packet(43, 2)
RIGHT_ENCODER_COUNTS = Packet(44, 2)
BUMPS_AND_WHEEL_DROPS = Packet(7, 1)
CLIFFS = (Packet(9, 1), Packet(10, 1), Packet(11, 1), Packet(12, 1))  # left, front left, front right, right
WHEEL_OVERCURRENTS = Packet(14, 1)

OI_MODE_NAMES = {0: "off", 1: "passive", 2: "safe", 3: "full"}
DRIVING_MODES = {2, 3}
CHARGING_STATE_NAMES = {0: "not charging", 1: "reconditioning", 2: "full charging", 3: "trickle charging",
                        4: "waiting", 5: "charging fault"}

# Packet 7's bits, and packet 14's wheel bits (OI spec, "Bumps and Wheel Drops", "Wheel Overcurrents").
HAZARD_BITS = {BUMPS_AND_WHEEL_DROPS.id: {0x01: "the right bumper is pressed", 0x02: "the left bumper is pressed",
                                         0x04: "the right wheel dropped", 0x08: "the left wheel dropped"},
               WHEEL_OVERCURRENTS.id: {0x10: "the left wheel motor is over current (blocked?)",
                                       0x08: "the right wheel motor is over current (blocked?)"},
               **{c.id: {0x01: f"cliff sensor {name} sees a drop"} for c, name in
                  zip(CLIFFS, ("left", "front left", "front right", "right"))}}

STREAM_HEADER = 19
STREAM_PACKETS = (LEFT_ENCODER_COUNTS, RIGHT_ENCODER_COUNTS, OI_MODE, BUMPS_AND_WHEEL_DROPS, *CLIFFS,
                  WHEEL_OVERCURRENTS)
PROBE_PACKETS = (OI_MODE, CHARGING_STATE, VOLTAGE_MV, BATTERY_CHARGE_MAH, BATTERY_CAPACITY_MAH,
                 LEFT_ENCODER_COUNTS, RIGHT_ENCODER_COUNTS)
ENCODER_MODULO = 1 << 16
MODE_CHANGE_SETTLE_S = 0.02  # the OI needs a moment after a mode change before it acts on the next command
MAX_BAD_FRAMES = 5  # consecutive stream frames failing their checksum before the link counts as broken
STREAM_TIMEOUT_S = 0.1  # once streaming: this long (6 frames) without a valid frame and the link counts as dead
DEVICE = "Create 2"


def checksum(data: bytes) -> int:
    """The byte that makes the sum of `data` plus itself 0 mod 256 (the OI stream checksum)."""
    return -sum(data) & 0xFF


def unwrap_delta(previous: int, current: int) -> int:
    """Signed count change between two 16-bit readings, taking the shorter way round the wrap."""
    delta = (current - previous) % ENCODER_MODULO
    return delta - ENCODER_MODULO if delta >= ENCODER_MODULO // 2 else delta


def decode_packets(data: bytes, packets: tuple[Packet, ...]) -> dict[int, int]:
    """Packet id -> value from the packets' data bytes laid end to end (big-endian)."""
    values, offset = {}, 0
    for p in packets:
        values[p.id] = int.from_bytes(data[offset:offset + p.size], "big", signed=p.signed)
        offset += p.size
    return values


class StreamParser:
    """Cuts stream frames `[19][n][id][data..]..[checksum]` out of the byte stream, resynchronising after noise."""

    def __init__(self, packets: tuple[Packet, ...]) -> None:
        self._packets = packets
        self._n_bytes = sum(1 + p.size for p in packets)
        self._buffer = bytearray()
        self.bad_frames = 0  # consecutive frames that failed the checksum or carried other packets

    def feed(self, data: bytes) -> list[dict[int, int]]:
        """Add received bytes; return the complete, valid frames among them, oldest first."""
        self._buffer += data
        frames, length = [], self._n_bytes + 3
        while True:
            start = self._buffer.find(STREAM_HEADER)
            if start < 0:
                self._buffer.clear()
                return frames
            del self._buffer[:start]
            if len(self._buffer) < 2:
                return frames
            if self._buffer[1] != self._n_bytes:  # a data byte that looked like a header
                del self._buffer[0]
                continue
            if len(self._buffer) < length:
                return frames
            frame = bytes(self._buffer[:length])
            values = self._decode(frame)
            if values is None:
                self.bad_frames += 1
                del self._buffer[0]
                continue
            del self._buffer[:length]
            self.bad_frames = 0
            frames.append(values)

    def _decode(self, frame: bytes) -> dict[int, int] | None:
        if sum(frame) & 0xFF:
            return None
        data, offset = bytearray(), 2
        for p in self._packets:
            if frame[offset] != p.id:
                return None
            data += frame[offset + 1:offset + 1 + p.size]
            offset += 1 + p.size
        return decode_packets(bytes(data), self._packets)


def _packet_list_command(op: Op, packets: tuple[Packet, ...]) -> bytes:
    return bytes([op, len(packets), *(p.id for p in packets)])


def hazards(frame: dict[int, int]) -> list[str]:
    """What a stream frame reports that must stop the robot: bumps, wheel drops, cliffs, wheel overcurrents."""
    return [text for packet_id, bits in HAZARD_BITS.items() for bit, text in bits.items()
            if frame.get(packet_id, 0) & bit]


class _SpeedWindow:
    """Wheel speeds from angle differences over at least `window_s`, so one-count steps do not dominate."""

    def __init__(self, window_s: float) -> None:
        self._window_s = window_s
        self._samples: deque[tuple[float, float, float]] = deque()
        self._speeds = (0.0, 0.0)

    def add(self, stamp_s: float, left_rad: float, right_rad: float) -> tuple[float, float]:
        self._samples.append((stamp_s, left_rad, right_rad))
        while len(self._samples) > 2 and stamp_s - self._samples[1][0] >= self._window_s:
            self._samples.popleft()
        t0, l0, r0 = self._samples[0]
        if stamp_s > t0:
            self._speeds = ((left_rad - l0) / (stamp_s - t0), (right_rad - r0) / (stamp_s - t0))
        return self._speeds


class Create2Base(DeviceContext):
    """DifferentialBase for the iRobot Create 2. Wheel angles are accumulated since `connect()`.

    `read_wheels()` returns the newest stream frame received since the last call (waiting up to `reply_timeout_s`
    of real time, the serial line's time, for one); call it at least every 25 s or so, or a 16-bit count can wrap
    past half its range at full speed and the unwrap would take the wrong way round.
    """

    def __init__(self, port: str, baud: int = DEFAULT_BAUD, wheel_diameter_m: float = WHEEL_DIAMETER_M,
                 wheel_base_m: float = WHEEL_BASE_M, clock: Clock | None = None, *,
                 reply_timeout_s: float = 0.5, speed_window_s: float = 0.1) -> None:
        for name, value in (("wheel_diameter_m", wheel_diameter_m), ("wheel_base_m", wheel_base_m),
                            ("reply_timeout_s", reply_timeout_s)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"Create2Base: {name} must be a positive number, got {value!r}")
        self.port = port
        self.baud = baud
        self.wheel_base_m = wheel_base_m  # for odometry users; Drive Direct itself needs no geometry
        self._mm_s_per_rad_s = wheel_diameter_m / 2.0 * 1000.0
        self._rad_per_count = 2.0 * math.pi / COUNTS_PER_REV
        self._clock = clock or RealClock()
        self._reply_timeout_s = reply_timeout_s
        self._speed_window_s = speed_window_s
        self._serial: serial.Serial | None = None
        self._failed = False
        self._reset_state()

    @classmethod
    def from_config(cls, base_cfg: Create2BaseConfig, clock: Clock | None = None) -> "Create2Base":
        return cls(base_cfg.port, base_cfg.baud, wheel_diameter_m=2.0 * base_cfg.wheel_radius_m,
                   wheel_base_m=base_cfg.wheel_separation_m, clock=clock)

    # -- unit conversions, the one place wheel rad/s meets OI mm/s and counts meet radians -------------------------

    def wheel_mm_s(self, left_rad_s: float, right_rad_s: float) -> tuple[int, int]:
        """Drive Direct velocities for wheel speeds; both scaled by one factor into ±500 mm/s so the arc is kept."""
        left, right = left_rad_s * self._mm_s_per_rad_s, right_rad_s * self._mm_s_per_rad_s
        scale = min(1.0, MAX_WHEEL_SPEED_MM_S / max(abs(left), abs(right), 1e-12))
        return round(left * scale), round(right * scale)

    def _counts_to_rad(self, counts: int) -> float:
        return counts * self._rad_per_count

    # -- DifferentialBase ----------------------------------------------------------------------------------------

    def connect(self) -> None:
        if self._serial is not None:
            return
        self._serial = open_exclusive(self.port, self.baud, timeout_s=self._reply_timeout_s,
                                      write_timeout_s=self._reply_timeout_s, device=DEVICE)
        self._failed = False
        self._reset_state()
        try:
            self._io(self._serial.reset_input_buffer)
            self._write(bytes([Op.START]))
            self._clock.sleep(MODE_CHANGE_SETTLE_S)
            self._write(bytes([Op.SAFE]))
            self._clock.sleep(MODE_CHANGE_SETTLE_S)
            self._write(_packet_list_command(Op.STREAM, STREAM_PACKETS))
            self._read_state("connect", self._reply_timeout_s, settling=True)
            self._serial.timeout = STREAM_TIMEOUT_S
        except DeviceError:
            self._release()
            raise
        self._speed.add(self._clock.now(), 0.0, 0.0)

    def set_wheel_velocities(self, left_rad_s: float, right_rad_s: float) -> None:
        self._require_connected()
        for name, value in (("left_rad_s", left_rad_s), ("right_rad_s", right_rad_s)):
            if not math.isfinite(value):
                self.stop()
                raise ValueError(f"Create 2 on {self.port}: {name} must be finite, got {value!r}; stopped")
        self._drive_direct(*self.wheel_mm_s(left_rad_s, right_rad_s))

    def read_wheels(self) -> WheelState:
        self._require_connected()
        self._read_state("read_wheels", STREAM_TIMEOUT_S)
        stamp_s = self._clock.now()
        left_rad, right_rad = self._counts_to_rad(self._counts[0]), self._counts_to_rad(self._counts[1])
        left_rad_s, right_rad_s = self._speed.add(stamp_s, left_rad, right_rad)
        return WheelState(stamp_s, left_rad, right_rad, left_rad_s, right_rad_s)

    def stop(self) -> None:
        self._require_connected()
        self._drive_direct(0, 0)

    def close(self) -> None:
        """Zero the wheels, end the stream and leave the OI in Passive (charging and buttons work), then release."""
        if self._serial is None:
            return
        failed_before = self._failed
        try:
            self._drive_direct(0, 0)
            self._write(bytes([Op.PAUSE_RESUME_STREAM, 0]))
            self._write(bytes([Op.START]))
            self._io(self._serial.flush)
        except DeviceError:
            if not failed_before:  # an earlier error already told the user; do not bury it under a second one
                self._release()
                raise
        self._release()

    # -- the link ------------------------------------------------------------------------------------------------

    def _reset_state(self) -> None:
        self._parser = StreamParser(STREAM_PACKETS)
        self._raw_counts: tuple[int, int] | None = None
        self._counts = [0, 0]
        self._speed = _SpeedWindow(self._speed_window_s)

    def _require_connected(self) -> None:
        if self._serial is None:
            raise DeviceError(f"Create 2 on {self.port}: not connected; call connect() or use it in a `with` block")

    def _release(self) -> None:
        try:
            self._serial.close()
        except (serial.SerialException, OSError):
            pass  # the port is gone already
        self._serial = None

    def _drive_direct(self, left_mm_s: int, right_mm_s: int) -> None:
        self._write(struct.pack(">Bhh", Op.DRIVE_DIRECT, right_mm_s, left_mm_s))

    def _write(self, data: bytes) -> None:
        self._io(self._serial.write, data)

    def _io(self, operation, *args):
        try:
            return operation(*args)
        except (serial.SerialException, OSError) as exc:
            raise self._fail(f"the serial port {self.port} failed ({exc}): was the USB cable unplugged? The robot "
                             "could not be told to stop and may still be moving: lift it or press its Clean "
                             "button") from None

    def _fail(self, problem: str) -> DeviceError:
        """Command zero (best effort: the link may be what failed) and build the error to raise."""
        self._failed = True
        try:
            self._serial.write(struct.pack(">Bhh", Op.DRIVE_DIRECT, 0, 0))
        except (serial.SerialException, OSError):
            pass
        return DeviceError(f"Create 2 on {self.port}: {problem}")

    def _read_state(self, during: str, timeout_s: float, settling: bool = False) -> None:
        """Take in every stream frame received so far, waiting up to `timeout_s` for one if none is new; check the
        OI mode. `settling` (just after Start and Safe): frames sent before the robot took the mode change may still
        be arriving, so wait for one in a driving mode."""
        deadline = Timeout(timeout_s)
        received, newest = 0, None
        while True:
            waiting = self._io(lambda: self._serial.in_waiting)
            settled = newest is not None and (not settling or newest[OI_MODE.id] in DRIVING_MODES)
            if (settled and waiting == 0) or (newest is not None and deadline.expired()):
                break
            if deadline.expired():
                raise self._no_reply(during, received, timeout_s)
            data = self._io(self._serial.read, waiting or 1)
            received += len(data)
            for frame in self._parser.feed(data):
                self._take(frame)
                newest = frame
            if self._parser.bad_frames >= MAX_BAD_FRAMES:
                raise self._fail(f"{self._parser.bad_frames} sensor frames in a row failed their checksum during "
                                 f"{during}: electrical noise on the cable, or a baud rate other than {self.baud}; "
                                 "stopped")
        mode = newest[OI_MODE.id]
        if mode not in DRIVING_MODES:
            name = OI_MODE_NAMES.get(mode, f"unknown ({mode})")
            raise self._fail(f"the Open Interface is in {name} mode, not safe mode, so it ignores wheel commands: "
                             "a wheel lifted, a cliff sensor fired, the robot is on its charger, or another program "
                             "sent it a mode command; set it down clear of edges and reconnect")

    def _no_reply(self, during: str, received: int, timeout_s: float) -> DeviceError:
        if received:
            return self._fail(f"{received} bytes arrived during {during} but no valid sensor frame within "
                              f"{timeout_s:g} s: check the baud rate (the Create 2 talks at "
                              f"{DEFAULT_BAUD}); stopped")
        return self._fail(f"no sensor data within {timeout_s:g} s during {during}: check that the "
                          "robot is switched on (press Clean to wake it), the cable is in its serial port, and the "
                          "battery is charged; stopped")

    def _take(self, frame: dict[int, int]) -> None:
        raw = (frame[LEFT_ENCODER_COUNTS.id], frame[RIGHT_ENCODER_COUNTS.id])
        if self._raw_counts is not None:
            for side in (0, 1):
                self._counts[side] += unwrap_delta(self._raw_counts[side], raw[side])
        self._raw_counts = raw
        found = hazards(frame)
        if found:
            self._drive_direct(0, 0)
            raise HazardStop(f"Create 2 on {self.port}: {', '.join(found)}; stopped")


def probe(port: str, baud: int = DEFAULT_BAUD, clock: Clock | None = None,
          reply_timeout_s: float = 0.5) -> dict[str, object]:
    """Wake the OI into Passive (never moves) and read mode, battery and encoders with one Query List."""
    clock = clock or RealClock()
    link = open_exclusive(port, baud, timeout_s=reply_timeout_s, write_timeout_s=reply_timeout_s, device=DEVICE)
    try:
        link.write(bytes([Op.START, Op.PAUSE_RESUME_STREAM, 0]))  # a stream left running would garble the reply
        clock.sleep(MODE_CHANGE_SETTLE_S)
        link.reset_input_buffer()
        link.write(_packet_list_command(Op.QUERY_LIST, PROBE_PACKETS))
        expected = sum(p.size for p in PROBE_PACKETS)
        reply = link.read(expected)
    except (serial.SerialException, OSError) as exc:
        raise DeviceError(f"Create 2 on {port}: the serial port failed during the probe ({exc})") from None
    finally:
        try:
            link.close()
        except (serial.SerialException, OSError):
            pass
    if len(reply) != expected:
        raise DeviceError(f"Create 2 on {port}: {len(reply)} of {expected} reply bytes within {reply_timeout_s:g} s: "
                          "check that the robot is on (press Clean to wake it), the cable and the baud rate")
    values = decode_packets(reply, PROBE_PACKETS)
    mode = values[OI_MODE.id]
    if mode not in OI_MODE_NAMES:  # the Query List reply has no checksum; an impossible mode means garbage
        raise DeviceError(f"Create 2 on {port}: implausible reply (OI mode {mode}); check the baud rate")
    capacity = values[BATTERY_CAPACITY_MAH.id]
    return {"baud": baud, "oi_mode": OI_MODE_NAMES[mode],
            "charging": CHARGING_STATE_NAMES.get(values[CHARGING_STATE.id], "unknown"),
            "battery_V": values[VOLTAGE_MV.id] / 1000.0,
            "battery_percent": round(100.0 * values[BATTERY_CHARGE_MAH.id] / capacity) if capacity else None,
            "left_encoder_counts": values[LEFT_ENCODER_COUNTS.id],
            "right_encoder_counts": values[RIGHT_ENCODER_COUNTS.id]}
