"""The Create 2 OI emulator against the manufacturer's document, over pyserial with a SimClock.

"iRobot Create 2 Open Interface (OI) Specification based on the iRobot Roomba 600" (July 19, 2018 edition): each
test names the section it checks. The expectations are written from that text, not from what our driver does, and
the packet table below is typed in from the specification separately from the emulator's.
"""

from __future__ import annotations

import math

import pytest
import serial

from agent.kernel.clock import SimClock
from mocks.create2_oi import Create2Emulator, WheelCommand

START, RESET, STOP, BAUD, SAFE, FULL, POWER, SPOT, CLEAN, MAX, SEEK_DOCK = 128, 7, 173, 129, 131, 132, 133, 134, \
    135, 136, 143
DRIVE, LEDS, SONG, SENSORS, BUTTONS, STREAM, QUERY_LIST, PAUSE_RESUME = 137, 139, 140, 142, 165, 148, 149, 150
COUNTS_PER_MM = 508.8 / (math.pi * 72.0)  # [Left Encoder Counts (43)]: N counts * (pi * 72.0 / 508.8) = mm
OFF_, PASSIVE_, SAFE_, FULL_ = 0, 1, 2, 3  # [OI Mode (35)]

# [Roomba Open Interface Sensor Packets, p. 23 ff.]: packet id -> (data bytes, signed)
SPEC_PACKETS = {
    7: (1, False), 8: (1, False), 9: (1, False), 10: (1, False), 11: (1, False), 12: (1, False), 13: (1, False),
    14: (1, False), 15: (1, False), 16: (1, False), 17: (1, False), 18: (1, False), 19: (2, True), 20: (2, True),
    21: (1, False), 22: (2, False), 23: (2, True), 24: (1, True), 25: (2, False), 26: (2, False), 27: (2, False),
    28: (2, False), 29: (2, False), 30: (2, False), 31: (2, False), 32: (1, False), 33: (2, False), 34: (1, False),
    35: (1, False), 36: (1, False), 37: (1, False), 38: (1, False), 39: (2, True), 40: (2, True), 41: (2, True),
    42: (2, True), 43: (2, True), 44: (2, True), 45: (1, False), 46: (2, False), 47: (2, False), 48: (2, False),
    49: (2, False), 50: (2, False), 51: (2, False), 52: (1, False), 53: (1, False), 54: (2, True), 55: (2, True),
    56: (2, True), 57: (2, True), 58: (1, False),
}
# group id -> (size in bytes, first and last packet it contains)
SPEC_GROUPS = {0: (26, 7, 26), 1: (10, 7, 16), 2: (6, 17, 20), 3: (10, 21, 26), 4: (14, 27, 34), 5: (12, 35, 42),
               6: (52, 7, 42), 100: (80, 7, 58), 101: (28, 43, 58), 106: (12, 46, 51), 107: (9, 54, 58)}


def drive_direct(left: int, right: int) -> bytes:
    """[Drive Direct (145)]: right wheel first, then left, signed 16-bit mm/s, high byte first."""
    return bytes([145]) + right.to_bytes(2, "big", signed=True) + left.to_bytes(2, "big", signed=True)


def drive(velocity: int, radius: int) -> bytes:
    """[Drive (137)]: velocity then radius, 16-bit, high byte first (radius given as its raw 16 bits)."""
    return bytes([DRIVE]) + velocity.to_bytes(2, "big", signed=True) + (radius & 0xFFFF).to_bytes(2, "big")


@pytest.fixture
def robot():
    clock = SimClock(100.0)
    with Create2Emulator(clock, encoder_counts=(1000, 2000)) as emu:
        link = serial.Serial(emu.port, 115200, timeout=0.5)
        yield clock, emu, link
        link.close()


def send(emu: Create2Emulator, link: serial.Serial, data: bytes) -> None:
    """Write, and wait until the robot has taken in every byte."""
    before = len(emu.received)
    link.write(data)
    emu.wait_for(lambda e: len(e.received) >= before + len(data))


def query(emu: Create2Emulator, link: serial.Serial, *ids: int) -> list[int]:
    """[Query List (149)] the packets and decode each by the specification's table (no stream may be running)."""
    link.reset_input_buffer()
    send(emu, link, bytes([QUERY_LIST, len(ids), *ids]))
    reply = link.read(sum(SPEC_PACKETS[i][0] for i in ids))
    values, offset = [], 0
    for i in ids:
        size, signed = SPEC_PACKETS[i]
        assert len(reply) >= offset + size, f"short reply {reply.hex(' ')} to packets {ids}"
        values.append(int.from_bytes(reply[offset:offset + size], "big", signed=signed))
        offset += size
    return values


def mode(emu, link) -> int:
    return query(emu, link, 35)[0]


def frame(link: serial.Serial, length: int) -> bytes:
    data = link.read(length)
    assert len(data) == length, f"only {data.hex(' ')}"
    return data


def nothing_arrives(link: serial.Serial) -> bool:
    link.timeout, before = 0.05, link.timeout
    try:
        return link.read(1) == b""
    finally:
        link.timeout = before


def unwrapped(counts: tuple[int, int], start: tuple[int, int]) -> tuple[int, int]:
    return tuple((c - s + 32768) % 65536 - 32768 for c, s in zip(counts, start))


def history_counts(history: list[tuple[float, float, float]], until_s: float) -> tuple[float, float]:
    """Encoder counts the ground truth implies: the integral of the piecewise-constant wheel speeds."""
    total = [0.0, 0.0]
    for (t, left, right), end in zip(history, [h[0] for h in history[1:]] + [until_s]):
        total[0] += left * (end - t) * COUNTS_PER_MM
        total[1] += right * (end - t) * COUNTS_PER_MM
    return tuple(total)


# --- [Roomba Open Interface Modes, p. 7] and the mode changes of each command ----------------------------------

def test_off_mode_hears_start_and_reset_only(robot):
    clock, emu, link = robot
    send(emu, link, bytes([SAFE, FULL, STREAM, 1, 35]) + drive_direct(100, 100))
    assert emu.mode == "off" and emu.last_drive_direct is None and nothing_arrives(link)
    send(emu, link, bytes([START]))
    assert emu.mode == "passive" and mode(emu, link) == PASSIVE_


def test_safe_and_full_are_entered_from_passive_and_from_each_other(robot):
    clock, emu, link = robot
    send(emu, link, bytes([START, SAFE]))
    assert mode(emu, link) == SAFE_
    send(emu, link, bytes([FULL]))
    assert mode(emu, link) == FULL_
    send(emu, link, bytes([SAFE]))
    assert mode(emu, link) == SAFE_


def test_actuator_commands_are_ignored_in_passive(robot):
    """[Roomba Open Interface Modes]: in Passive "you cannot change the current command parameters for the
    actuators"; Drive / Drive Direct / LEDs are "Available in modes: Safe or Full", Song in Passive too."""
    clock, emu, link = robot
    send(emu, link, bytes([START]) + drive_direct(100, 100) + drive(100, 0x8000) + bytes([LEDS, 1, 2, 3])
         + bytes([SONG, 0, 1, 60, 32]))
    assert emu.last_drive_direct is None and emu.wheel_velocities_mm_s == WheelCommand(0, 0)
    assert emu.ignored_commands == ["song"]  # songs are parsed in Passive (not emulated); the LEDs were refused
    assert query(emu, link, 39, 40, 41, 42) == [0, 0, 0, 0]


@pytest.mark.parametrize("command", [START, CLEAN, SPOT, MAX, SEEK_DOCK])
def test_start_and_the_cleaning_commands_go_passive_and_stop_the_motors(robot, command):
    """[Start, p. 8] and [Cleaning Commands, p. 11]: "Changes mode to: Passive"."""
    clock, emu, link = robot
    send(emu, link, bytes([START, FULL]) + drive_direct(200, 200))
    clock.sleep(1.0)
    send(emu, link, bytes([command]))
    assert mode(emu, link) == PASSIVE_ and emu.wheel_velocities_mm_s == WheelCommand(0, 0)
    assert emu.wheel_history()[-1] == (clock.now(), 0.0, 0.0)


def test_stop_turns_the_oi_off_ends_the_stream_and_then_only_start_is_heard(robot):
    """[Stop, p. 8]: "All streams will stop and the robot will no longer respond to commands"; mode Off."""
    clock, emu, link = robot
    send(emu, link, bytes([START, SAFE]) + drive_direct(100, 100) + bytes([STREAM, 1, 35]))
    frame(link, 5)
    send(emu, link, bytes([STOP]))
    assert emu.mode == "off" and emu.wheel_velocities_mm_s == WheelCommand(0, 0)
    clock.sleep(0.1)
    assert nothing_arrives(link)
    send(emu, link, bytes([SENSORS, 35]))
    assert nothing_arrives(link)
    send(emu, link, bytes([START]))
    clock.sleep(0.1)
    assert nothing_arrives(link)  # the stream list was cleared, not paused


def test_reset_is_always_heard_turns_the_oi_off_and_prints_the_firmware_version(robot):
    """[Reset, p. 8]: "Available in modes: Always available", "Changes mode to: Off"; the note under Distance (19)
    says the robot then prints a welcome message with the firmware version."""
    clock, emu, link = robot
    link.timeout = 0.1  # the message is shorter than the read: it ends on the timeout
    send(emu, link, bytes([RESET]))  # in Off too
    assert emu.mode == "off" and b"r3_robot/tags/release-" in link.read(200)
    send(emu, link, bytes([START, FULL]) + drive_direct(300, 300))
    link.reset_input_buffer()
    send(emu, link, bytes([RESET]))
    assert emu.mode == "off" and emu.wheel_velocities_mm_s == WheelCommand(0, 0)
    assert b"release-" in link.read(200)


def test_power_puts_the_robot_to_sleep_in_passive(robot):
    """[Power, p. 11]: "powers down Roomba", "Changes mode to: Passive". Asleep, it answers nothing."""
    clock, emu, link = robot
    send(emu, link, bytes([START, SAFE]) + drive_direct(100, 100) + bytes([STREAM, 1, 35]))
    frame(link, 5)
    send(emu, link, bytes([POWER, SENSORS, 35]))
    assert emu.mode == "passive" and emu.asleep and emu.wheel_velocities_mm_s == WheelCommand(0, 0)
    clock.sleep(0.1)
    assert nothing_arrives(link)
    emu.wake()
    assert mode(emu, link) == PASSIVE_ and not emu.asleep


# --- the Safe-mode safety conditions [Roomba Open Interface Modes, p. 7] -----------------------------------------

@pytest.mark.parametrize("side", ["left", "right"])
def test_a_wheel_drop_in_safe_mode_stops_all_motors_and_reverts_to_passive_at_once(robot, side):
    clock, emu, link = robot
    send(emu, link, bytes([START, SAFE]) + drive_direct(200, 150))
    clock.sleep(1.0)
    emu.lift_wheel(**{side: True})
    dropped_at, counts = clock.now(), emu.encoder_counts
    assert emu.mode == "passive" and emu.wheel_velocities_mm_s == WheelCommand(0, 0)
    assert emu.wheel_history()[-1] == (dropped_at, 0.0, 0.0)
    clock.sleep(1.0)
    assert emu.encoder_counts == counts  # the wheels stopped at the drop
    assert query(emu, link, 35, 7) == [PASSIVE_, 0x08 if side == "left" else 0x04]
    emu.lift_wheel()  # set down again: the OI stays passive until told otherwise
    send(emu, link, drive_direct(100, 100))
    assert mode(emu, link) == PASSIVE_ and emu.wheel_velocities_mm_s == WheelCommand(0, 0)


def test_a_wheel_drop_in_full_mode_changes_neither_mode_nor_motors(robot):
    """[Full, p. 10]: Full mode turns off "the cliff, wheel-drop and internal charger safety features"."""
    clock, emu, link = robot
    send(emu, link, bytes([START, FULL]) + drive_direct(200, 150))
    emu.lift_wheel(left=True, right=True)
    before = emu.encoder_counts
    clock.sleep(1.0)
    assert mode(emu, link) == FULL_ and emu.wheel_velocities_mm_s == WheelCommand(200, 150)
    assert query(emu, link, 7) == [0x0C]
    # a dropped wheel spins in the air: the encoders go on counting
    for counted, expected in zip(unwrapped(emu.encoder_counts, before), (200 * COUNTS_PER_MM, 150 * COUNTS_PER_MM)):
        assert abs(counted - expected) <= 1


@pytest.mark.parametrize("oi_mode", [SAFE, FULL])
def test_a_bump_changes_neither_mode_nor_motors(robot, oi_mode):
    """A bump is not among the safety-related conditions: in Safe and Full alike the robot pushes on."""
    clock, emu, link = robot
    send(emu, link, bytes([START, oi_mode]) + drive_direct(150, 150))
    emu.press_bumper(left=True, right=True)
    before = emu.encoder_counts
    clock.sleep(1.0)
    expected_mode = SAFE_ if oi_mode == SAFE else FULL_
    assert query(emu, link, 35, 7) == [expected_mode, 0x03]
    assert emu.wheel_velocities_mm_s == WheelCommand(150, 150)
    assert all(abs(d - 150 * COUNTS_PER_MM) <= 1 for d in unwrapped(emu.encoder_counts, before))
    emu.press_bumper()
    assert query(emu, link, 7) == [0]


@pytest.mark.parametrize("sensor", ["left", "front_left", "front_right", "right"])
def test_a_cliff_while_moving_forward_in_safe_mode_stops_the_motors_and_reverts_to_passive(robot, sensor):
    clock, emu, link = robot
    send(emu, link, bytes([START, SAFE]) + drive_direct(100, 100))
    clock.sleep(0.5)
    emu.set_cliff(**{sensor: True})
    assert emu.mode == "passive" and emu.wheel_velocities_mm_s == WheelCommand(0, 0)
    assert emu.wheel_history()[-1] == (clock.now(), 0.0, 0.0)
    cliffs = [int(s == sensor) for s in ("left", "front_left", "front_right", "right")]
    assert query(emu, link, 35, 9, 10, 11, 12) == [PASSIVE_, *cliffs]


def test_a_cliff_in_safe_mode_stops_a_motion_towards_it_but_not_backing_away(robot):
    """"Detection of a cliff while moving forward (or moving backward with a small turning radius, less than one
    robot radius)": a cliff seen while standing still stops nothing; backing away straight is allowed; driving
    forward, turning in place, or backing in a tight turn is stopped before it starts."""
    clock, emu, link = robot
    send(emu, link, bytes([START, SAFE]))
    emu.set_cliff(front_left=True, front_right=True)
    assert mode(emu, link) == SAFE_  # not moving: no safety stop
    send(emu, link, drive_direct(-100, -100))  # straight back, away from the edge
    clock.sleep(0.5)
    assert mode(emu, link) == SAFE_ and emu.wheel_velocities_mm_s == WheelCommand(-100, -100)
    send(emu, link, drive_direct(-100, -120))  # a wide backward arc: radius 117.5 * 220 / 20 mm, about 1.3 m
    assert mode(emu, link) == SAFE_
    history_before = emu.wheel_history()
    send(emu, link, drive_direct(-20, -200))  # a tight backward turn: radius about 144 mm, under one robot radius
    assert mode(emu, link) == PASSIVE_ and emu.wheel_velocities_mm_s == WheelCommand(0, 0)
    assert emu.wheel_history()[len(history_before):] == [(clock.now(), 0.0, 0.0)]  # it never turned that way
    for motion in (drive_direct(100, 100), drive_direct(-100, 100), drive(100, 1)):
        send(emu, link, bytes([SAFE]) + motion)
        assert mode(emu, link) == PASSIVE_ and emu.wheel_velocities_mm_s == WheelCommand(0, 0)
    emu.set_cliff()
    send(emu, link, bytes([SAFE]) + drive_direct(100, 100))
    assert mode(emu, link) == SAFE_ and emu.wheel_velocities_mm_s == WheelCommand(100, 100)


def test_full_mode_ignores_cliffs(robot):
    clock, emu, link = robot
    send(emu, link, bytes([START, FULL]) + drive_direct(100, 100))
    emu.set_cliff(left=True, front_left=True, front_right=True, right=True)
    assert query(emu, link, 35, 9, 10, 11, 12) == [FULL_, 1, 1, 1, 1]
    assert emu.wheel_velocities_mm_s == WheelCommand(100, 100)


def test_the_charger_reverts_safe_mode_to_passive_full_mode_drives_on_and_only_passive_charges(robot):
    """"Charger plugged in and powered" is a Safe-mode condition; Full turns the charger safety off; "charging
    terminates when you enter Safe Mode" (and Full). [Charging Sources Available (34)]: bit 0 Internal Charger,
    bit 1 Home Base; [Charging State (21)]: 0 Not Charging, 2 Full Charging."""
    clock, emu, link = robot
    send(emu, link, bytes([START, SAFE]) + drive_direct(100, 100))
    emu.set_charging(True)
    assert emu.mode == "passive" and emu.wheel_velocities_mm_s == WheelCommand(0, 0)
    charging_state, current, sources = query(emu, link, 21, 23, 34)
    assert (charging_state, sources) == (2, 0x02) and current > 0  # current flows into the battery
    send(emu, link, bytes([SAFE]))  # the condition still holds: straight back to passive
    assert mode(emu, link) == PASSIVE_
    send(emu, link, bytes([FULL]) + drive_direct(100, 100))
    assert query(emu, link, 35, 21, 34) == [FULL_, 0, 0x02] and emu.wheel_velocities_mm_s == WheelCommand(100, 100)
    emu.set_charging(True, source="internal")
    emu.set_charging(False, source="home_base")
    assert query(emu, link, 34) == [0x01]
    emu.set_charging(False, source="internal")
    current, = query(emu, link, 23)
    assert current < 0


def test_safe_sent_while_a_wheel_is_dropped_reverts_to_passive_at_once(robot):
    clock, emu, link = robot
    send(emu, link, bytes([START]))
    emu.lift_wheel(right=True)
    send(emu, link, bytes([SAFE]) + drive_direct(100, 100))
    assert mode(emu, link) == PASSIVE_ and emu.wheel_velocities_mm_s == WheelCommand(0, 0)


# --- sensor packets [Roomba Open Interface Sensor Packets, p. 23 ff.] -------------------------------------------

@pytest.mark.parametrize("bump, drop, expected", [
    ((False, True), (False, False), 0x01),  # bit 0 Bump Right
    ((True, False), (False, False), 0x02),  # bit 1 Bump Left
    ((False, False), (False, True), 0x04),  # bit 2 Wheel Drop Right
    ((False, False), (True, False), 0x08),  # bit 3 Wheel Drop Left
    ((True, True), (True, True), 0x0F),
])
def test_packet_7_bumps_and_wheel_drops_bit_layout(robot, bump, drop, expected):
    clock, emu, link = robot
    send(emu, link, bytes([START]))
    emu.press_bumper(*bump)
    emu.lift_wheel(*drop)
    assert query(emu, link, 7) == [expected]


def test_packet_14_flags_a_blocked_wheel_only_while_it_is_commanded_to_move(robot):
    """[Wheel Overcurrents (14)]: bit 4 Left Wheel, bit 3 Right Wheel, bit 2 Main Brush, bit 0 Side Brush."""
    clock, emu, link = robot
    send(emu, link, bytes([START, SAFE]))
    emu.block_wheel("left")
    assert query(emu, link, 14) == [0]  # blocked but not driven
    send(emu, link, drive_direct(100, 100))
    assert query(emu, link, 14, 35) == [0x10, SAFE_]  # no mode change: the robot keeps trying
    emu.block_wheel("right")
    assert query(emu, link, 14) == [0x18]
    emu.block_wheel("left", blocked=False)
    assert query(emu, link, 14) == [0x08]
    send(emu, link, drive_direct(100, 0))  # the blocked right wheel is no longer driven
    assert query(emu, link, 14) == [0]
    with pytest.raises(ValueError, match="side"):
        emu.block_wheel("middle")


def test_a_blocked_wheel_stops_its_encoder_and_the_other_goes_on(robot):
    clock, emu, link = robot
    send(emu, link, bytes([START, FULL]) + drive_direct(200, 200))
    clock.sleep(1.0)
    emu.block_wheel("right")
    assert emu.wheel_history()[-1] == (clock.now(), 200.0, 0.0)
    before = emu.encoder_counts
    clock.sleep(1.0)
    left, right = unwrapped(emu.encoder_counts, before)
    assert abs(left - 200 * COUNTS_PER_MM) <= 1 and right == 0
    assert emu.wheel_velocities_mm_s == WheelCommand(200, 200)  # the motor is still driven


def test_every_packet_has_the_size_the_specification_gives(robot):
    clock, emu, link = robot
    send(emu, link, bytes([START]))
    for packet_id, (size, _) in SPEC_PACKETS.items():
        link.reset_input_buffer()
        send(emu, link, bytes([SENSORS, packet_id]))
        assert len(link.read(size)) == size, f"packet {packet_id}"
    assert nothing_arrives(link) and emu.protocol_errors == []


def test_group_packets_are_their_members_end_to_end(robot):
    clock, emu, link = robot
    send(emu, link, bytes([START, FULL]) + drive_direct(-120, 250))
    emu.press_bumper(left=True)
    for group, (size, first, last) in SPEC_GROUPS.items():
        assert size == sum(SPEC_PACKETS[i][0] for i in range(first, last + 1)), f"group {group}"
        link.reset_input_buffer()
        send(emu, link, bytes([SENSORS, group]))
        group_data = link.read(size)
        link.reset_input_buffer()
        ids = list(range(first, last + 1))
        send(emu, link, bytes([QUERY_LIST, len(ids), *ids]))
        assert group_data == link.read(size), f"group {group}"  # the clock stood still: the same readings
    assert nothing_arrives(link)


def test_signed_packets_are_twos_complement_and_the_requests_are_echoed(robot):
    """[Requested Velocity (39), Radius (40), Right (41) / Left (42) Velocity]: "most recently requested with a
    Drive / Drive Direct command", signed; their range is -500 - 500 mm/s. [Current (23)]: negative out of the
    battery. [Encoder Counts (43, 44)]: signed 16-bit, rolling over."""
    clock, emu, link = robot
    send(emu, link, bytes([START, SAFE]) + drive(-200, 500))
    assert query(emu, link, 39, 40) == [-200, 500]
    send(emu, link, drive_direct(-900, 250))
    assert query(emu, link, 41, 42, 39, 40) == [250, -500, -200, 500]
    assert query(emu, link, 23)[0] < 0
    left, right = emu.encoder_counts
    assert query(emu, link, 43, 44) == [left - 65536 * (left >= 32768), right - 65536 * (right >= 32768)]


def test_encoder_counts_roll_over_as_signed_16_bit_numbers():
    clock = SimClock()
    with Create2Emulator(clock, encoder_counts=(32_760, 5)) as emu:
        link = serial.Serial(emu.port, 115200, timeout=0.5)
        send(emu, link, bytes([START, FULL]) + drive_direct(100, -100))
        clock.sleep(0.1)  # 22.5 counts
        assert query(emu, link, 43, 44) == [32_760 + 22 - 65_536, 5 - 23]
        assert emu.encoder_counts == (32_782, 65_518)
        link.close()


def test_distance_and_angle_are_the_travel_since_they_were_last_read(robot):
    """[Distance (19)]: mm since last requested, the mean of both wheels, forward positive; [Angle (20)]: degrees
    since last requested, counter-clockwise positive."""
    clock, emu, link = robot
    send(emu, link, bytes([START, FULL]) + drive_direct(100, 100))
    clock.sleep(2.0)
    assert query(emu, link, 19) == [200]
    assert query(emu, link, 19) == [0]
    send(emu, link, drive_direct(-100, 100))  # counter-clockwise in place
    clock.sleep(1.0)
    distance, angle = query(emu, link, 19, 20)
    assert distance == 0 and angle == pytest.approx(math.degrees(200 / 235), abs=1)
    assert query(emu, link, 20) == [0]


def test_the_buttons_command_shows_in_packet_18_for_a_sixth_of_a_second(robot):
    """[Buttons (165)]: "The buttons will automatically release after 1/6th of a second"; [Buttons (18)]:
    bit 0 Clean, 1 Spot, 2 Dock, ... 7 Clock. Pressing one does not change the OI mode."""
    clock, emu, link = robot
    send(emu, link, bytes([START, SAFE, BUTTONS, 0x05]))
    assert query(emu, link, 18, 35) == [0x05, SAFE_]
    clock.sleep(0.17)
    assert query(emu, link, 18) == [0]


@pytest.mark.parametrize("velocity, radius, wheels", [
    (200, 0x8000, (200, 200)),  # straight
    (200, 0x7FFF, (200, 200)),  # straight
    (150, -1, (150, -150)),  # turn in place clockwise
    (150, 1, (-150, 150)),  # turn in place counter-clockwise
    (200, 500, (153, 247)),  # positive radius: forward while turning left, radius to the robot's centre
    (-200, -500, (-247, -153)),
])
def test_drive_with_a_radius(robot, velocity, radius, wheels):
    """[Drive (137), p. 13]: special cases 32768 / 32767 straight, -1 clockwise, 1 counter-clockwise."""
    clock, emu, link = robot
    send(emu, link, bytes([START, FULL]) + drive(velocity, radius))
    assert emu.wheel_velocities_mm_s == WheelCommand(*wheels)


def test_stasis_reports_forward_progress_only(robot):
    """[Stasis (58)]: 1 "when the robot is making forward progress", 0 "when the robot is turning, driving backward,
    or not driving"."""
    clock, emu, link = robot
    send(emu, link, bytes([START, FULL]))
    assert query(emu, link, 58) == [0]
    send(emu, link, drive_direct(200, 200))
    assert query(emu, link, 58) == [1]
    for motion in (drive_direct(-200, -200), drive_direct(-200, 200)):
        send(emu, link, motion)
        assert query(emu, link, 58) == [0]


# --- Stream, Pause/Resume [Input Commands, p. 21] ----------------------------------------------------------------

def test_the_stream_sends_one_frame_every_15_ms(robot):
    clock, emu, link = robot
    send(emu, link, bytes([START, STREAM, 1, 35]))
    assert frame(link, 5) == bytes([19, 2, 35, 1, (-(19 + 2 + 35 + 1)) & 0xFF])
    clock.sleep(0.0149)
    assert nothing_arrives(link)
    clock.sleep(0.0002)
    frame(link, 5)
    for _ in range(10):
        clock.sleep(0.015)
        frame(link, 5)
    assert nothing_arrives(link)


def test_a_stream_frame_carries_each_packet_id_and_data_and_the_n_bytes_between(robot):
    """[Stream (148)]: [19][N-bytes][Packet ID 1][Packet 1 data...]...[Checksum]; N-bytes counts the bytes between
    itself and the checksum; all bytes sum to 0 mod 256. A group packet's data is its 26 bytes."""
    clock, emu, link = robot
    send(emu, link, bytes([START, STREAM, 3, 0, 43, 38]))
    data = frame(link, 3 + (1 + 26) + (1 + 2) + (1 + 1))
    assert data[:3] == bytes([19, 32, 0]) and data[29] == 43 and data[30:32] == (1000).to_bytes(2, "big")
    assert data[32:34] == bytes([38, 3])  # packet 38, Number of Stream Packets
    assert sum(data) % 256 == 0


def test_pause_keeps_the_list_and_resume_restarts_it(robot):
    """[Pause/Resume Stream (150)]: 0 "stops the stream without clearing the list of requested packets"; 1 "starts
    the stream using the list of packets last requested"."""
    clock, emu, link = robot
    send(emu, link, bytes([START, STREAM, 1, 35]))
    frame(link, 5)
    send(emu, link, bytes([PAUSE_RESUME, 0]))
    clock.sleep(0.1)
    assert nothing_arrives(link)
    assert query(emu, link, 38) == [1]
    send(emu, link, bytes([SAFE, PAUSE_RESUME, 1]))
    clock.sleep(0.015)
    assert frame(link, 5)[:4] == bytes([19, 2, 35, SAFE_])


def test_a_stream_longer_than_one_15_ms_slot_at_the_baud_rate_is_corrupt(robot):
    """[Stream (148)]: "It is up to you not to request more data than can be sent at the current baud rate in the
    15 ms time slot. For example, at 115200 baud, a maximum of 172 bytes can be sent in 15 ms ... If more data is
    requested, the data stream will eventually become corrupted. This can be confirmed by checking the checksum.\""""
    clock, emu, link = robot
    send(emu, link, bytes([START, STREAM, 2, 100, 100]))  # 3 + 2 * 81 = 165 bytes: fits
    assert sum(frame(link, 165)) % 256 == 0 and emu.protocol_errors == []
    send(emu, link, bytes([STREAM, 3, 100, 100, 100]))  # 246 bytes: does not
    assert "172 bytes" in emu.protocol_errors[-1]
    for _ in range(3):
        data = frame(link, 172)  # each frame is cut off where the next one starts
        assert data[:2] == bytes([19, 243]) and sum(data) % 256 != 0
        clock.sleep(0.015)


def test_the_baud_command_changes_the_rate_and_reset_restores_115200(robot):
    """[Baud (129), p. 8]: code 7 = 19200, 10 = 57600; the rate "persists until Roomba is power cycled"; Reset acts
    "as if you had removed and reinserted the battery". At 57600 a 15 ms slot carries 86 bytes."""
    clock, emu, link = robot
    send(emu, link, bytes([START, BAUD, 10]))
    send(emu, link, bytes([SAFE]))  # still at 115200: unreadable now
    assert emu.mode == "passive" and "115200 baud, not 57600" in emu.protocol_errors[-1]
    link.baudrate = 57600
    send(emu, link, bytes([SAFE]))
    assert emu.mode == "safe"
    send(emu, link, bytes([STREAM, 2, 100, 7]))  # 3 + 81 + 2 = 86 bytes: just fits
    assert sum(frame(link, 86)) % 256 == 0
    send(emu, link, bytes([STREAM, 2, 100, 19]))  # 87 bytes: one too many
    assert sum(frame(link, 86)) % 256 != 0 and "86 bytes" in emu.protocol_errors[-1]
    send(emu, link, bytes([RESET]))
    link.baudrate = 115200
    send(emu, link, bytes([START]))
    assert emu.mode == "passive"


# --- ground truth and the missing watchdog ----------------------------------------------------------------------

def test_wheel_history_starts_at_creation_and_integrates_to_the_encoder_counts():
    clock = SimClock(50.0)
    with Create2Emulator(clock, encoder_counts=(65_000, 300)) as emu:
        link = serial.Serial(emu.port, 115200, timeout=0.5)
        start = emu.encoder_counts
        assert emu.wheel_history() == [(50.0, 0.0, 0.0)]
        send(emu, link, bytes([START, SAFE]) + drive_direct(150, -80))  # t = 50
        clock.sleep(1.3)
        send(emu, link, drive_direct(-900, 700))  # clamped to -500, 500
        clock.sleep(0.7)
        emu.block_wheel("left")
        clock.sleep(0.45)
        emu.block_wheel("left", blocked=False)
        send(emu, link, drive_direct(123, 321))
        send(emu, link, drive_direct(123, 321))  # the same speeds again: no new entry
        clock.sleep(1.1)
        emu.press_bumper(right=True)  # no change of speed
        clock.sleep(0.2)
        emu.lift_wheel(left=True)  # safe mode: stop
        clock.sleep(2.0)
        send(emu, link, bytes([FULL]) + drive(200, -1))
        clock.sleep(0.33)
        history = emu.wheel_history()
        assert history == [(50.0, 0.0, 0.0), (50.0, 150.0, -80.0), (pytest.approx(51.3), -500.0, 500.0),
                           (pytest.approx(52.0), 0.0, 500.0), (pytest.approx(52.45), -500.0, 500.0),
                           (pytest.approx(52.45), 123.0, 321.0), (pytest.approx(53.75), 0.0, 0.0),
                           (pytest.approx(55.75), 200.0, -200.0)]  # the last: Full ignores the dropped wheel
        truth = history_counts(history, clock.now())
        for counted, integral in zip(unwrapped(emu.encoder_counts, start), truth):
            assert abs(counted - integral) <= 1
        link.close()


def test_the_robot_keeps_its_last_drive_direct_forever_without_commands(robot):
    """No watchdog: the specification describes none, and the robot has none."""
    clock, emu, link = robot
    send(emu, link, bytes([START, SAFE]) + drive_direct(120, -60))
    entries = len(emu.wheel_history())
    clock.sleep(600.0)
    assert emu.wheel_velocities_mm_s == WheelCommand(120, -60) and len(emu.wheel_history()) == entries
    emu.vanish()  # the cable is pulled
    clock.sleep(600.0)
    assert emu.wheel_velocities_mm_s == WheelCommand(120, -60) and len(emu.wheel_history()) == entries
