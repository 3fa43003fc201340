"""Byte-level emulator of the iRobot Create 2 Open Interface on a pseudo-terminal, so the real driver runs in tests.

It implements the manufacturer's document, "iRobot Create 2 Open Interface (OI) Specification based on the iRobot
Roomba 600" (edition of July 19, 2018), not what our driver expects. Comments cite it as [Heading, p. N]: the heading
of the command, packet or section, and the first page of the chapter holding it in that edition's table of contents
(Modes 7, Getting Started Commands 8, Mode Commands 10, Cleaning Commands 11, Actuator Commands 13, Input Commands
21, Sensor Packets 23, Sensors Quick Reference 37); the page of each single command or packet was not checked, and
the 2015 editions number their pages differently (Modes on p. 5). Where the specification says nothing, the comment
says so and what was chosen.

What is emulated:
- the command parser, with each opcode's data length (variable for Song, Stream, Query List), at the OI's baud rate
  (115200 after power-up or Reset; Baud (129) changes it; bytes at another rate are unreadable);
- the OI modes Off / Passive / Safe / Full and everything that changes them: Start, Safe (and Control), Full, Stop,
  Reset, Power, the cleaning commands, and in Safe mode the safety conditions (a wheel drop, a cliff while moving
  forward or turning tightly, a charger plugged in) that stop all motors and revert to Passive; Full ignores them;
- the wheels: Drive Direct and Drive set them (±500 mm/s), outside Safe/Full actuator commands are ignored; each
  wheel integrates encoder counts over the emulator's clock (508.8 counts per revolution, 72 mm wheels, 16-bit
  wrap); `wheel_history()` is the ground truth of how they actually turned;
- the sensor packets 7-58 and the groups 0-6, 100, 101, 106, 107 with the specification's sizes and signedness;
  Sensors (142), Query List (149), the checksummed Stream (148), one frame per 15 ms of the clock, and
  Pause/Resume (150). With a SimClock the stream therefore advances only when the clock does. A stream frame
  longer than a 15 ms slot carries at the current baud rate is cut off where the next frame starts (corrupt);
- Buttons (165) show in packet 18 for 1/6 s; Distance / Angle (19, 20) are the travel since they were last read.

What is not emulated (parsed; the commands go to `ignored_commands`): LEDs, songs, Play, Motors / PWM Motors (brushes,
vacuum), Drive PWM, Schedule, Set Day/Time, and what the robot does by itself in Passive (the cleaning cycles the
cleaning commands start, docking, reacting to a pressed button). Not emulated at all: sound, sleeping after five
minutes in Passive [Power Saving, p. 4], the analog signals (packets 27-31, 46-51, 54-57 read 0), light bumper and
virtual wall detections (0), a draining battery (fixed healthy values). Impossible input goes to `protocol_errors`.

No communication watchdog: the robot keeps its last Drive Direct command forever if the cable is pulled. The
specification is silent on a watchdog (it describes none, and no command sets one); the robot as we know it has
none, and neither has the emulator.

Faults: `mute()` (the robot hears but never answers), `corrupt_checksums()`, `vanish()` (the USB adapter is pulled:
the port disappears, the motors keep their last command), `force_mode()` (set the OI mode directly).
World: `press_bumper()`, `lift_wheel()` (wheel drop), `set_cliff()`, `block_wheel()` (a stalled wheel: its encoder
stops, packet 14 flags it), `set_charging()`; each takes effect at the emulator clock's current time. `wake()`
wakes a robot that Power (133) put to sleep.

The tables here are written from the OI specification separately from the driver's, so a wrong constant in one of
them shows up as a failing test instead of agreeing with itself.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Callable

from agent.kernel.clock import Clock, RealClock
from mocks.pty_link import PtyLink

# [Serial Port Settings, p. 4]: 115200 baud, 8 data bits, no parity, 1 stop bit, no flow control.
BAUD = 115200
# [Baud, Getting Started Commands, p. 8]: baud code -> rate in bps.
BAUD_CODES = {0: 300, 1: 600, 2: 1200, 3: 2400, 4: 4800, 5: 9600, 6: 14400, 7: 19200, 8: 28800, 9: 38400,
              10: 57600, 11: 115200}
BITS_PER_BYTE = 10  # [Stream, p. 21]: "15 ms / 10 bits (8 data + start + stop) * 115200 = 172.8"

# [Left Encoder Counts (43), Sensor Packets, p. 23 ff.]: "N counts * (mm in 1 wheel revolution / counts in 1 wheel
# revolution) = mm", "N counts * (pi * 72.0 / 508.8) = mm".
COUNTS_PER_REV = 508.8
WHEEL_DIAMETER_MM = 72.0
# The distance between the wheels. The dimension drawing [Roomba Physical Dimensions, p. 5] was not available as
# text; 235 mm is libcreate's Create 2 axle length (and our robot config's). Used by Drive and packet 20.
WHEEL_BASE_MM = 235.0
# "one robot radius" of the Safe-mode cliff rule [Roomba Open Interface Modes, p. 7]. Not stated as a number there;
# the Roomba 600 is about 340 mm across.
ROBOT_RADIUS_MM = 170.0

STREAM_PERIOD_S = 0.015  # [Stream, p. 21]: "The list of packets requested is sent every 15 ms"
STREAM_HEADER = 19  # [Stream, p. 21]: [19][N-bytes][Packet ID 1][Packet 1 data...]...[Checksum]
MAX_VELOCITY_MM_S = 500  # [Drive / Drive Direct, Actuator Commands, p. 13 ff.]: -500 - 500 mm/s
MAX_RADIUS_MM = 2000  # [Drive, p. 13]: Radius (-2000 - 2000 mm), plus the special cases below
BUTTON_HOLD_S = 1.0 / 6.0  # [Buttons (165), Actuator Commands]: "The buttons will automatically release after 1/6th
#                            of a second."
TICK_POLL_S = 0.001  # how often the stream thread looks at the clock
# [Reset, p. 8] says nothing of output; the note under Distance (19) says that after a reset "The robot will print a
# long welcome message which will include the firmware version, for example: r3_robot/tags/release-3.3.0". The real
# message is longer; this one has the line a program might look for.
RESET_BANNER = b"\r\nbl-start\r\nr3_robot/tags/release-3.3.0\r\n(emulated Create 2)\r\n"

MODES = ("off", "passive", "safe", "full")  # [OI Mode (35)]: 0 Off, 1 Passive, 2 Safe, 3 Full
OFF, PASSIVE, SAFE, FULL = range(4)
ANY_MODE = frozenset({OFF, PASSIVE, SAFE, FULL})
OI_ON = frozenset({PASSIVE, SAFE, FULL})
DRIVING = frozenset({SAFE, FULL})


def _list_length(data: bytes) -> int | None:  # [n] [n ids]
    return 1 + data[0] if data else None


def _song_length(data: bytes) -> int | None:  # [song number] [n notes] [2n bytes]
    return 2 + 2 * data[1] if len(data) >= 2 else None


# opcode -> (name, number of data bytes, or a function of the data so far that tells it once it can; the modes in
# which the OI accepts it: "Available in modes" of each command in [Open Interface Command Reference, p. 8 ff.]).
# Off listens for Start only [Roomba Open Interface Modes, p. 7], and Reset is "Always available" [Reset, p. 8].
COMMANDS: dict[int, tuple[str, int | Callable[[bytes], int | None], frozenset[int]]] = {
    # [Getting Started Commands, p. 8]
    128: ("start", 0, ANY_MODE), 7: ("reset", 0, ANY_MODE), 173: ("stop", 0, OI_ON), 129: ("baud", 1, OI_ON),
    # [Mode Commands, p. 10]; Control (130) is the old name of Safe: "The effect and usage of the Control command
    # (130) are identical to the Safe command (131)".
    130: ("control", 0, OI_ON), 131: ("safe", 0, OI_ON), 132: ("full", 0, OI_ON),
    # [Cleaning Commands, p. 11]
    135: ("clean", 0, OI_ON), 136: ("max", 0, OI_ON), 134: ("spot", 0, OI_ON), 143: ("seek_dock", 0, OI_ON),
    133: ("power", 0, OI_ON), 167: ("schedule", 15, OI_ON), 168: ("set_day_time", 3, OI_ON),
    # [Actuator Commands, p. 13]: all "Safe or Full" except Song and Buttons ("Passive, Safe, or Full")
    137: ("drive", 4, DRIVING), 145: ("drive_direct", 4, DRIVING), 146: ("drive_pwm", 4, DRIVING),
    138: ("motors", 1, DRIVING), 144: ("pwm_motors", 3, DRIVING), 139: ("leds", 3, DRIVING),
    162: ("scheduling_leds", 2, DRIVING), 163: ("digit_leds_raw", 4, DRIVING), 164: ("digit_leds_ascii", 4, DRIVING),
    165: ("buttons", 1, OI_ON), 140: ("song", _song_length, OI_ON), 141: ("play", 1, DRIVING),
    # [Input Commands, p. 21]
    142: ("sensors", 1, OI_ON), 149: ("query_list", _list_length, OI_ON), 148: ("stream", _list_length, OI_ON),
    150: ("pause_resume_stream", 1, OI_ON),
}
# [Cleaning Commands, p. 11]: each "Changes mode to: Passive" and starts the robot's own behaviour (not emulated).
CLEANING = {"clean", "max", "spot", "seek_dock"}
NOT_EMULATED = {"drive_pwm", "motors", "pwm_motors", "leds", "scheduling_leds", "digit_leds_raw",
                "digit_leds_ascii", "song", "play", "schedule", "set_day_time"}

# [Roomba Open Interface Sensor Packets, p. 23 ff.; Sensors Quick Reference, p. 37]:
# packet id -> (data bytes, signed). Every size and signedness from the packet's own "Data Bytes" line.
PACKETS: dict[int, tuple[int, bool]] = {
    7: (1, False),  # Bumps and Wheel Drops
    8: (1, False), 9: (1, False), 10: (1, False), 11: (1, False), 12: (1, False),  # Wall, Cliff L / FL / FR / R
    13: (1, False), 14: (1, False), 15: (1, False), 16: (1, False),  # Virtual Wall, Wheel Overcurrents, Dirt, unused
    17: (1, False), 18: (1, False),  # Infrared Character Omni, Buttons
    19: (2, True), 20: (2, True),  # Distance (mm), Angle (degrees)
    21: (1, False), 22: (2, False), 23: (2, True), 24: (1, True),  # Charging State, Voltage, Current, Temperature
    25: (2, False), 26: (2, False),  # Battery Charge, Battery Capacity (mAh)
    27: (2, False), 28: (2, False), 29: (2, False), 30: (2, False), 31: (2, False),  # Wall / Cliff signals
    32: (1, False), 33: (2, False),  # unused on the Create 2 (1 byte, then 2)
    34: (1, False), 35: (1, False), 36: (1, False), 37: (1, False), 38: (1, False),  # Charging Sources, OI Mode,
    #                                                       Song Number, Song Playing, Number of Stream Packets
    39: (2, True), 40: (2, True), 41: (2, True), 42: (2, True),  # Requested Velocity / Radius / Right / Left Velocity
    # Left / Right Encoder Counts: "returned as a signed 16-bit number ... Range: -32768 - 32767" in this edition;
    # transcriptions of earlier ones say unsigned, 0 - 65535. The two's-complement bytes are the same either way.
    43: (2, True), 44: (2, True),
    45: (1, False), 46: (2, False), 47: (2, False), 48: (2, False), 49: (2, False), 50: (2, False), 51: (2, False),
    52: (1, False), 53: (1, False),  # Infrared Character Left / Right
    54: (2, True), 55: (2, True), 56: (2, True), 57: (2, True),  # Left / Right / Main Brush / Side Brush current
    58: (1, False),  # Stasis
}
# [Sensor Packets, p. 23]: group packet -> the packets it contains, in order (sizes 26, 10, 6, 10, 14, 12, 52, 80,
# 28, 12, 9 bytes).
GROUPS: dict[int, tuple[int, ...]] = {
    0: tuple(range(7, 27)), 1: tuple(range(7, 17)), 2: tuple(range(17, 21)), 3: tuple(range(21, 27)),
    4: tuple(range(27, 35)), 5: tuple(range(35, 43)), 6: tuple(range(7, 43)), 100: tuple(range(7, 59)),
    101: tuple(range(43, 59)), 106: tuple(range(46, 52)), 107: tuple(range(54, 59)),
}

# Bit layouts, [Sensor Packets, p. 23 ff.]:
# Bumps and Wheel Drops (7): bit 0 Bump Right, 1 Bump Left, 2 Wheel Drop Right, 3 Wheel Drop Left (range 0 - 15).
BUMP_RIGHT, BUMP_LEFT, WHEEL_DROP_RIGHT, WHEEL_DROP_LEFT = 0x01, 0x02, 0x04, 0x08
# Wheel Overcurrents (14): bit 0 Side Brush, 1 reserved, 2 Main Brush, 3 Right Wheel, 4 Left Wheel ("There is no
# overcurrent sensor for the vacuum on Roomba 600").
OVERCURRENT_SIDE_BRUSH, OVERCURRENT_MAIN_BRUSH = 0x01, 0x04
OVERCURRENT_RIGHT_WHEEL, OVERCURRENT_LEFT_WHEEL = 0x08, 0x10
# Charging Sources Available (34): bit 0 Internal Charger, bit 1 Home Base.
CHARGER_SOURCES = {"internal": 0x01, "home_base": 0x02}
# Charging State (21): 0 Not charging, 1 Reconditioning, 2 Full Charging, 3 Trickle, 4 Waiting, 5 Fault.
NOT_CHARGING, FULL_CHARGING = 0, 2
# Stasis (58): bit 0 Stasis Toggling ("1 when the robot is making forward progress ... 0 when the robot is turning,
# driving backward, or not driving"), bit 1 Stasis Disabled (a dirty stasis wheel; never set here).
STASIS_TOGGLING = 0x01
# Packet 18 and opcode 165 share a layout: bit 0 Clean, 1 Spot, 2 Dock, 3 Minute, 4 Hour, 5 Day, 6 Schedule, 7 Clock.

# A healthy battery (illustrative: the specification gives the units, not typical values).
VOLTAGE_MV, TEMPERATURE_C, CHARGE_MAH, CAPACITY_MAH = 15200, 25, 2400, 3000
CURRENT_MA, CHARGING_CURRENT_MA = -1200, 1500  # out of the battery is negative [Current (23)]


@dataclass(frozen=True)
class WheelCommand:
    left_mm_s: int
    right_mm_s: int


class Create2Emulator:
    """A Create 2 on a pseudo-terminal: open `port` with pyserial at 115200 baud. Use as a context manager."""

    def __init__(self, clock: Clock | None = None, encoder_counts: tuple[int, int] = (0, 0)) -> None:
        self._clock = clock or RealClock()
        self._lock = threading.Condition()
        self._mode = OFF  # [Roomba Open Interface Modes, p. 7]: "when power is first turned on, the OI is in off mode"
        self._asleep = False
        self._baud = BAUD
        self._pending = bytearray()
        self._received = bytearray()
        # the motors: what they are driven at (zero outside Safe/Full), and the world acting on the wheels
        self._setpoint_mm_s = [0, 0]  # left, right
        self._blocked = [False, False]
        self._dropped = [False, False]
        self._bumped = [False, False]
        self._cliff = {"left": False, "front_left": False, "front_right": False, "right": False}
        self._charging_sources = 0
        self._buttons, self._buttons_until_s = 0, -math.inf
        self._requested = {39: 0, 40: 0, 41: 0, 42: 0}  # what packets 39-42 echo
        now = self._clock.now()
        self._history: list[tuple[float, float, float]] = [(now, 0.0, 0.0)]
        self._travel_counts = [float(encoder_counts[0]), float(encoder_counts[1])]
        self._travel_mm = [0.0, 0.0]  # since creation, for Distance and Angle
        self._reported = {19: 0.0, 20: 0.0}  # distance (mm) and angle (degrees) already reported
        self._last_integrated_s = now
        self.last_drive_direct: WheelCommand | None = None
        self._stream_ids: tuple[int, ...] = ()
        self._stream_paused = False
        self._next_frame_s = 0.0
        self._muted = False
        self._corrupt_frames_left: float = 0
        self.ignored_commands: list[str] = []
        self.protocol_errors: list[str] = []
        self._link = PtyLink(self._on_bytes, name="create2-oi")
        self.port = self._link.device_path
        self._stopping = threading.Event()
        self._ticker = threading.Thread(target=self._tick, name="create2-oi-stream", daemon=True)

    # -- lifecycle -------------------------------------------------------------------------------------------------

    def start(self) -> "Create2Emulator":
        self._link.start()
        if self._ticker.ident is None:
            self._ticker.start()
        return self

    def close(self) -> None:
        """Stop the threads and the pty; re-raises an error the emulator hit, so an emulator bug fails the test."""
        self._stop_ticker()
        self._link.stop()

    def __enter__(self) -> "Create2Emulator":
        return self.start()

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    # -- what tests look at ----------------------------------------------------------------------------------------

    @property
    def mode(self) -> str:
        with self._lock:
            return MODES[self._mode]

    @property
    def asleep(self) -> bool:
        """Powered down by Power (133): hears nothing until `wake()`."""
        with self._lock:
            return self._asleep

    @property
    def received(self) -> bytes:
        """Every byte the robot has heard, in order."""
        with self._lock:
            return bytes(self._received)

    @property
    def wheel_velocities_mm_s(self) -> WheelCommand:
        """What the motors are driven at now: the last Drive / Drive Direct obeyed in Safe or Full, clamped to ±500;
        zero after any mode change or safety stop. A blocked wheel is driven but does not turn: `wheel_history()` has
        how the wheels actually turned."""
        with self._lock:
            return WheelCommand(*self._setpoint_mm_s)

    @property
    def encoder_counts(self) -> tuple[int, int]:
        """The raw 16-bit counts the robot would report now, as 0..65535 (packets 43/44 carry the same bytes)."""
        with self._lock:
            self._integrate()
            return self._raw_counts()

    def wheel_history(self) -> list[tuple[float, float, float]]:
        """Ground truth: (t_s, left_mm_s, right_mm_s) breakpoints, each the clock time from which the wheels actually
        turned at those speeds until the next entry (the last holds until now). The first is (creation time, 0, 0);
        one is added whenever the actual speed changes: a Drive / Drive Direct taking effect, a mode change or a
        safety stop halting the motors, a wheel blocked or freed. Its integral is what the encoders counted."""
        with self._lock:
            return list(self._history)

    def wait_for(self, condition: Callable[["Create2Emulator"], bool], timeout_s: float = 2.0) -> None:
        """Wait (real time) until the emulator's thread has processed enough for `condition` to hold."""
        with self._lock:
            if not self._lock.wait_for(lambda: condition(self), timeout_s):
                raise TimeoutError(f"Create 2 emulator: condition not met within {timeout_s} s; "
                                   f"received {bytes(self._received).hex(' ')}")

    # -- faults ------------------------------------------------------------------------------------------------------

    def mute(self, muted: bool = True) -> None:
        """The robot still hears and obeys but sends nothing (a broken receive wire)."""
        with self._lock:
            self._muted = muted

    def corrupt_checksums(self, frames: int | None = None) -> None:
        """The next `frames` stream frames (all from now on if None; 0 ends it) carry a wrong checksum."""
        with self._lock:
            self._corrupt_frames_left = math.inf if frames is None else frames

    @property
    def corrupt_frames_left(self) -> float:
        with self._lock:
            return self._corrupt_frames_left

    def vanish(self) -> None:
        """The USB adapter is pulled: the port disappears; the motors keep their last command, as on the robot (the
        specification describes no watchdog, and the robot has none)."""
        self._stop_ticker()
        self._link.hang_up()

    def force_mode(self, mode: str) -> None:
        """Set the OI mode as a mode command would, with no cause in the world: the motors stop, and Safe with a
        safety condition present reverts to Passive. For a cause, use `lift_wheel`, `set_cliff` or `set_charging`."""
        with self._lock:
            self._enter_mode(MODES.index(mode))
            self._lock.notify_all()

    # -- the world ---------------------------------------------------------------------------------------------------

    def press_bumper(self, left: bool = False, right: bool = False) -> None:
        """Hold the bumper pressed on those sides (both False releases it). Packet 7 shows it; nothing else changes:
        a bump is not a Safe-mode safety condition [Roomba Open Interface Modes, p. 7], so the robot pushes on."""
        with self._lock:
            self._bumped = [left, right]
            self._lock.notify_all()

    def lift_wheel(self, left: bool = False, right: bool = False) -> None:
        """Those wheels drop (the robot is lifted or a wheel is over an edge); both False sets it down. In Safe mode
        a wheel drop stops all motors and reverts the OI to Passive at once [Roomba Open Interface Modes, p. 7];
        in Full mode the motors run on and a dropped wheel spins in the air (its encoder keeps counting)."""
        with self._lock:
            self._dropped = [left, right]
            self._after_world_change()

    def set_cliff(self, left: bool = False, front_left: bool = False, front_right: bool = False,
                  right: bool = False) -> None:
        """The cliff sensors that see a drop (packets 9-12). In Safe mode a cliff stops all motors and reverts to
        Passive if it is detected "while moving forward (or moving backward with a small turning radius, less than one
        robot radius)" [Roomba Open Interface Modes, p. 7]: at once if the robot is so moving, else as soon as it is
        commanded to. Backing away from it straight or in a wide arc is allowed. Full mode ignores cliffs."""
        with self._lock:
            self._cliff = {"left": left, "front_left": front_left, "front_right": front_right, "right": right}
            self._after_world_change()

    def block_wheel(self, side: str, blocked: bool = True) -> None:
        """'left' or 'right': that wheel cannot turn. Its encoder stops and, while its motor is commanded to move,
        packet 14 sets the wheel's overcurrent bit. The specification does not say that the robot reacts to a wheel
        overcurrent in Safe or Full mode; the emulator keeps driving the motor (no mode change)."""
        if side not in ("left", "right"):
            raise ValueError(f"block_wheel: side must be 'left' or 'right', got {side!r}")
        with self._lock:
            self._blocked[0 if side == "left" else 1] = blocked
            self._after_world_change()

    def set_charging(self, source_present: bool, source: str = "home_base") -> None:
        """A powered charging source ('home_base', the dock, or 'internal', the charger socket) is connected or not
        (packet 34). In Safe mode "Charger plugged in and powered" stops all motors and reverts to Passive
        [Roomba Open Interface Modes, p. 7]; Full mode ignores it. The battery charges only outside Safe and Full
        ("charging terminates when you enter Safe Mode", and Full): packet 21 reads Full Charging in Passive."""
        if source not in CHARGER_SOURCES:
            raise ValueError(f"set_charging: source must be one of {sorted(CHARGER_SOURCES)}, got {source!r}")
        with self._lock:
            bit = CHARGER_SOURCES[source]
            self._charging_sources = (self._charging_sources | bit) if source_present else \
                (self._charging_sources & ~bit)
            self._after_world_change()

    def wake(self) -> None:
        """Wake a robot that Power (133) put to sleep (pulsing the BRC pin low, or pressing Clean). [Power, p. 11]
        says Power "Changes mode to: Passive"; the robot wakes in Passive, with no stream running."""
        with self._lock:
            self._asleep = False
            self._lock.notify_all()

    def _after_world_change(self) -> None:
        self._integrate()
        self._check_safety()
        self._update_motion()
        self._lock.notify_all()

    # -- the robot ---------------------------------------------------------------------------------------------------

    def _on_bytes(self, data: bytes) -> bytes:
        with self._lock:
            self._received += data
            if self._asleep:  # [Power, p. 11]: "This command powers down Roomba."
                self._lock.notify_all()
                return b""
            baud = self._link.line_baud()
            if baud != self._baud:
                self.protocol_errors.append(f"{len(data)} bytes at {baud} baud, not {self._baud}: unreadable")
                self._lock.notify_all()
                return b""
            self._pending += data
            reply = self._run_commands()
            self._lock.notify_all()
            return b"" if self._muted else reply

    def _run_commands(self) -> bytes:
        reply = bytearray()
        while self._pending and not self._asleep:
            opcode = self._pending[0]
            if self._mode == OFF and opcode not in (128, 7):  # off: the OI listens for Start (and Reset) only
                del self._pending[0]
                continue
            if opcode not in COMMANDS:  # the specification does not say; the emulator skips the byte and reports it
                self.protocol_errors.append(f"unknown opcode {opcode}")
                del self._pending[0]
                continue
            name, length, modes = COMMANDS[opcode]
            n = length if isinstance(length, int) else length(bytes(self._pending[1:]))
            if n is None or len(self._pending) < 1 + n:
                break  # the rest of the command has not arrived yet
            args = bytes(self._pending[1:1 + n])
            del self._pending[:1 + n]
            if self._mode in modes:
                reply += self._execute(name, args)
        return bytes(reply)

    def _execute(self, name: str, args: bytes) -> bytes:
        if name == "start":  # [Start, p. 8]: "Changes mode to: Passive"
            self._enter_mode(PASSIVE)
        elif name == "reset":  # [Reset, p. 8]: "as if you had removed and reinserted the battery"; mode Off
            return self._reset()
        elif name == "stop":  # [Stop, p. 8]: "All streams will stop and the robot will no longer respond"; mode Off
            self._enter_mode(OFF)
        elif name == "baud":
            self._set_baud(args[0])
        elif name in ("safe", "control"):  # [Safe, p. 10]: "If a safety condition occurs ... reverts to Passive"
            self._enter_mode(SAFE)
        elif name == "full":  # [Full, p. 10]: "turning off the cliff, wheel-drop and internal charger safety features"
            self._enter_mode(FULL)
        elif name == "power":  # [Power, p. 11]: "powers down Roomba"; "Changes mode to: Passive"
            self._enter_mode(PASSIVE)
            self._asleep, self._stream_ids = True, ()
            self._pending.clear()  # what follows it in the same write reaches a robot that is switched off
        elif name in CLEANING:  # [Cleaning Commands, p. 11]: "Changes mode to: Passive"
            self._enter_mode(PASSIVE)
            self.ignored_commands.append(name)  # the mode is emulated, the cleaning behaviour is not
        elif name == "drive_direct":  # [Drive Direct, p. 13 ff.]: [right hi][right lo][left hi][left lo], signed
            right = int.from_bytes(args[0:2], "big", signed=True)
            left = int.from_bytes(args[2:4], "big", signed=True)
            self.last_drive_direct = WheelCommand(left, right)
            self._requested[41], self._requested[42] = _clamp(right), _clamp(left)
            self._command_wheels(_clamp(left), _clamp(right))
        elif name == "drive":
            self._drive(args)
        elif name == "buttons":
            self._buttons, self._buttons_until_s = args[0], self._clock.now() + BUTTON_HOLD_S
        elif name == "sensors":  # [Sensors, p. 21]: one packet's data, no framing
            return self._packet_data(args[0]) or b""
        elif name == "query_list":  # [Query List, p. 21]: the packets' data "in the order you specify", once
            return self._query(args[1:])
        elif name == "stream":
            return self._begin_stream(args[1:])
        elif name == "pause_resume_stream":  # [Pause/Resume Stream, p. 21]: 0 stops without clearing the list,
            self._stream_paused = args[0] == 0  # 1 restarts it "using the list of packets last requested"
            self._next_frame_s = self._clock.now()
        else:
            assert name in NOT_EMULATED, name
            self.ignored_commands.append(name)
        return b""

    def _enter_mode(self, mode: int) -> None:
        """Every mode command stops the motors: outside Safe/Full the OI cannot drive them, and a new Safe/Full mode
        "waits with all motors and LEDs off" until commanded [Roomba Open Interface Modes, p. 7]."""
        self._integrate()
        self._setpoint_mm_s = [0, 0]
        if mode == OFF:
            self._stream_ids = ()
        self._mode = mode
        self._check_safety()  # e.g. Safe sent while a wheel is dropped reverts to Passive at once
        self._update_motion()

    def _reset(self) -> bytes:
        self._enter_mode(OFF)
        self._baud = BAUD  # [Baud, p. 8]: the rate "persists until Roomba is power cycled ... or removing the battery"
        self._stream_paused = False
        self._pending.clear()  # the reset drops whatever was still being received
        # The specification does not say whether the encoder counts survive a reset; they are kept, so the counts
        # stay the integral of `wheel_history()`.
        return RESET_BANNER

    def _set_baud(self, code: int) -> None:
        if code not in BAUD_CODES:
            self.protocol_errors.append(f"baud code {code} is not 0-11")
            return
        self._baud = BAUD_CODES[code]
        # [Baud, p. 8]: "You must wait 100ms after sending this command before sending additional commands at the new
        # baud rate." Bytes that came in with it were sent at the old rate: unreadable now.
        if self._pending:
            self.protocol_errors.append(f"{len(self._pending)} bytes right after Baud, at the old rate: unreadable")
            self._pending.clear()

    def _drive(self, args: bytes) -> None:
        """[Drive, p. 13]: [velocity hi lo][radius hi lo]; a positive radius turns left; 32768 / 32767 drive straight,
        -1 turns in place clockwise, 1 counter-clockwise. The radius is measured to the robot's centre."""
        velocity = _clamp(int.from_bytes(args[0:2], "big", signed=True))
        raw_radius = int.from_bytes(args[2:4], "big")
        radius = int.from_bytes(args[2:4], "big", signed=True)
        self._requested[39], self._requested[40] = velocity, radius
        if raw_radius in (0x8000, 0x7FFF) or radius == 0:  # radius 0 is not specified: taken as straight
            left, right = velocity, velocity
        elif radius == -1:
            left, right = velocity, -velocity
        elif radius == 1:
            left, right = -velocity, velocity
        else:  # outside -2000 - 2000 the specification is silent: held to the range
            r = max(-MAX_RADIUS_MM, min(MAX_RADIUS_MM, radius))
            left, right = velocity * (r - WHEEL_BASE_MM / 2) / r, velocity * (r + WHEEL_BASE_MM / 2) / r
            # the outer wheel cannot exceed 500 mm/s; not specified: both are scaled down, keeping the arc
            scale = min(1.0, MAX_VELOCITY_MM_S / max(abs(left), abs(right), 1e-9))
            left, right = left * scale, right * scale
        self._command_wheels(round(left), round(right))

    def _command_wheels(self, left_mm_s: int, right_mm_s: int) -> None:
        self._integrate()
        self._setpoint_mm_s = [left_mm_s, right_mm_s]
        self._check_safety()  # a motion into a cliff in Safe mode is stopped before it starts
        self._update_motion()

    # -- Safe-mode safety [Roomba Open Interface Modes, p. 7] ------------------------------------------------------

    def _check_safety(self) -> None:
        """"Should one of the above safety-related conditions occur while the OI is in Safe mode, Roomba stops all
        motors and reverts to the Passive mode." Checked whenever the world or the motion changes; a condition that
        already holds when Safe is sent counts as occurring then (the specification does not single that case out)."""
        if self._mode == SAFE and self._safety_condition():
            self._setpoint_mm_s = [0, 0]
            self._mode = PASSIVE

    def _safety_condition(self) -> bool:
        if any(self._dropped):  # "Detection of a wheel drop (on any wheel)."
            return True
        if self._charging_sources:  # "Charger plugged in and powered."
            return True
        # "Detection of a cliff while moving forward (or moving backward with a small turning radius, less than one
        # robot radius)."
        return any(self._cliff.values()) and _cliff_motion(*self._setpoint_mm_s)

    # -- the wheels --------------------------------------------------------------------------------------------------

    def _actual_mm_s(self) -> tuple[float, float]:
        return tuple(0.0 if self._blocked[i] else float(self._setpoint_mm_s[i]) for i in (0, 1))

    def _update_motion(self) -> None:
        """Append a `wheel_history` breakpoint if the wheels now turn at other speeds (call after `_integrate`)."""
        left, right = self._actual_mm_s()
        if (left, right) != self._history[-1][1:]:
            self._history.append((self._clock.now(), left, right))

    def _integrate(self) -> None:
        now = self._clock.now()
        dt = now - self._last_integrated_s
        self._last_integrated_s = now
        for side in (0, 1):
            mm = self._history[-1][1 + side] * dt
            self._travel_mm[side] += mm
            self._travel_counts[side] += mm / (math.pi * WHEEL_DIAMETER_MM) * COUNTS_PER_REV

    def _raw_counts(self) -> tuple[int, int]:
        return math.floor(self._travel_counts[0]) % 65536, math.floor(self._travel_counts[1]) % 65536

    # -- sensor packets ----------------------------------------------------------------------------------------------

    def _packet_data(self, packet_id: int) -> bytes | None:
        if packet_id in GROUPS:  # a group's data is its packets' data end to end, no ids in between
            return b"".join(self._packet_data(i) for i in GROUPS[packet_id])
        if packet_id not in PACKETS:  # the specification does not say; the emulator answers nothing and reports it
            self.protocol_errors.append(f"packet id {packet_id} does not exist")
            return None
        size, signed = PACKETS[packet_id]
        self._integrate()
        value = self._packet_value(packet_id)
        if signed and value >= 1 << (8 * size - 1):
            value -= 1 << (8 * size)
        return value.to_bytes(size, "big", signed=signed)

    def _packet_value(self, packet_id: int) -> int:
        if packet_id == 7:
            return (BUMP_RIGHT * self._bumped[1] | BUMP_LEFT * self._bumped[0]
                    | WHEEL_DROP_RIGHT * self._dropped[1] | WHEEL_DROP_LEFT * self._dropped[0])
        if 9 <= packet_id <= 12:  # Cliff Left, Front Left, Front Right, Right: 0 = no cliff, 1 = cliff
            return int(self._cliff[("left", "front_left", "front_right", "right")[packet_id - 9]])
        if packet_id == 14:  # a wheel that is driven but cannot turn draws too much current
            return (OVERCURRENT_LEFT_WHEEL * (self._blocked[0] and self._setpoint_mm_s[0] != 0)
                    | OVERCURRENT_RIGHT_WHEEL * (self._blocked[1] and self._setpoint_mm_s[1] != 0))
        if packet_id == 18:
            return self._buttons if self._clock.now() < self._buttons_until_s else 0
        if packet_id in (19, 20):
            return self._since_last_read(packet_id)
        if packet_id == 21:
            return FULL_CHARGING if self._charging_sources and self._mode not in DRIVING else NOT_CHARGING
        if packet_id == 23:
            return CHARGING_CURRENT_MA if self._packet_value(21) == FULL_CHARGING else CURRENT_MA
        if packet_id in (39, 40, 41, 42):  # "most recently requested with a Drive (39, 40) / Drive Direct (41, 42)
            return self._requested[packet_id]  # command"; held to -500..500 mm/s, their documented range
        if packet_id in (43, 44):
            return self._raw_counts()[packet_id - 43]
        if packet_id == 58:
            return STASIS_TOGGLING * self._making_forward_progress()
        return {22: VOLTAGE_MV, 24: TEMPERATURE_C, 25: CHARGE_MAH, 26: CAPACITY_MAH, 34: self._charging_sources,
                35: self._mode, 38: len(self._stream_ids)}.get(packet_id, 0)

    def _since_last_read(self, packet_id: int) -> int:
        """[Distance (19)]: mm "since the distance it was last requested", the mean of the wheels' travel;
        [Angle (20)]: degrees since last requested, counter-clockwise positive. "If the value is not polled frequently
        enough, it is capped at its minimum or maximum." The fraction below one unit is kept for the next read (not
        specified)."""
        left, right = self._travel_mm
        total = (left + right) / 2.0 if packet_id == 19 else math.degrees((right - left) / WHEEL_BASE_MM)
        value = math.trunc(total - self._reported[packet_id])
        capped = max(-32768, min(32767, value))
        self._reported[packet_id] = total if capped != value else self._reported[packet_id] + value
        return capped

    def _making_forward_progress(self) -> bool:
        """Stasis: both wheels turning forward on the floor and the bumper free (pushing against an obstacle makes
        no progress). Which arcs count as "turning" is not specified: any forward motion of both wheels counts."""
        left, right = self._actual_mm_s()
        return left > 0 and right > 0 and not any(self._bumped) and not any(self._dropped)

    def _query(self, ids: bytes) -> bytes:
        parts = [self._packet_data(i) for i in ids]
        return b"" if None in parts else b"".join(parts)

    # -- the stream [Stream, p. 21] -----------------------------------------------------------------------------------

    def _slot_bytes(self) -> int:
        """Bytes one 15 ms slot carries at the current baud rate: "at 115200 baud, a maximum of 172 bytes"."""
        return int(STREAM_PERIOD_S * self._baud / BITS_PER_BYTE)

    def _begin_stream(self, ids: bytes) -> bytes:
        unknown = [i for i in ids if i not in PACKETS and i not in GROUPS]
        if unknown:
            self.protocol_errors.append(f"stream of packet ids that do not exist: {unknown}")
            return b""
        # An empty list is not specified: nothing is requested, so nothing is sent.
        self._stream_ids, self._stream_paused = tuple(ids), False
        length = 3 + sum(1 + _data_size(i) for i in ids)
        if length > self._slot_bytes():
            # "It is up to you not to request more data than can be sent at the current baud rate in the 15 ms time
            # slot ... If more data is requested, the data stream will eventually become corrupted."
            self.protocol_errors.append(f"stream frame of {length} bytes: more than the {self._slot_bytes()} bytes a "
                                        f"15 ms slot carries at {self._baud} baud; the frames will be corrupt")
        self._next_frame_s = self._clock.now() + STREAM_PERIOD_S
        return self._stream_frame()  # not specified when the first frame goes: at once

    def _stream_frame(self) -> bytes:
        body = bytearray()
        for i in self._stream_ids:
            body += bytes([i]) + self._packet_data(i)
        frame = bytearray([STREAM_HEADER, len(body)]) + body  # N-bytes: the bytes between itself and the checksum
        frame.append(-sum(frame) & 0xFF)  # all the frame's bytes, checksum included, sum to 0 mod 256
        if self._corrupt_frames_left > 0:
            self._corrupt_frames_left -= 1
            frame[-1] ^= 0x01
        # An oversized frame is still going out when the next one starts every 15 ms: the rest of it is lost.
        return bytes(frame[:self._slot_bytes()])

    def _tick(self) -> None:
        while not self._stopping.wait(TICK_POLL_S):
            with self._lock:  # built and sent under the lock, so what a test sees has been sent
                now = self._clock.now()
                if (self._stream_ids and not self._stream_paused and self._mode != OFF and not self._asleep
                        and now >= self._next_frame_s):
                    self._next_frame_s = now + STREAM_PERIOD_S  # after a long clock jump: one frame, no burst
                    frame = self._stream_frame()
                    if not self._muted:
                        self._link.send(frame)
                    self._lock.notify_all()

    def _stop_ticker(self) -> None:
        self._stopping.set()
        if self._ticker.is_alive():
            self._ticker.join()


def _data_size(packet_id: int) -> int:
    """Data bytes of a packet or a group [Sensor Packets, p. 23]."""
    if packet_id in GROUPS:
        return sum(PACKETS[i][0] for i in GROUPS[packet_id])
    return PACKETS[packet_id][0]


def _cliff_motion(left_mm_s: float, right_mm_s: float) -> bool:
    """Whether a cliff stops this motion in Safe mode: "while moving forward (or moving backward with a small turning
    radius, less than one robot radius)". Not moving: no. Turning in place (radius 0): yes (taken as the tightest
    turn; the specification names only forward and backward)."""
    if left_mm_s == 0 and right_mm_s == 0:
        return False
    mean = (left_mm_s + right_mm_s) / 2.0
    if mean >= 0:
        return True
    if left_mm_s == right_mm_s:
        return False  # straight back: an infinite radius
    radius_mm = WHEEL_BASE_MM / 2.0 * abs((right_mm_s + left_mm_s) / (right_mm_s - left_mm_s))
    return radius_mm < ROBOT_RADIUS_MM


def _clamp(velocity_mm_s: int) -> int:
    return max(-MAX_VELOCITY_MM_S, min(MAX_VELOCITY_MM_S, velocity_mm_s))
