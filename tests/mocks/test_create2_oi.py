"""The Create 2 OI emulator on raw bytes, checked against the Open Interface specification by hand-built messages.

The parser, encoders and the emulator's faults; test_create2_oi_spec.py checks the behaviour the specification
describes section by section (modes, Safe-mode safety, the packet table, the stream, the injected world).
"""

from __future__ import annotations

import math
import os

import pytest
import serial

from agent.kernel.clock import SimClock
from mocks.create2_oi import Create2Emulator, WheelCommand

START, SAFE, STOP, RESET, CLEAN = 128, 131, 173, 7, 135
COUNTS_PER_MM = 508.8 / (math.pi * 72.0)


def drive_direct(left: int, right: int) -> bytes:
    return bytes([145]) + right.to_bytes(2, "big", signed=True) + left.to_bytes(2, "big", signed=True)


@pytest.fixture
def robot():
    clock = SimClock()
    with Create2Emulator(clock, encoder_counts=(1000, 2000)) as emu:
        link = serial.Serial(emu.port, 115200, timeout=0.5)
        yield clock, emu, link
        link.close()


def _sent(emu: Create2Emulator, link: serial.Serial, data: bytes) -> None:
    """Write, and wait until the robot has taken in every byte."""
    before = len(emu.received)
    link.write(data)
    emu.wait_for(lambda e: len(e.received) >= before + len(data))


def test_off_mode_listens_only_for_start(robot):
    clock, emu, link = robot
    _sent(emu, link, bytes([SAFE]) + drive_direct(100, 100))
    assert emu.mode == "off" and emu.last_drive_direct is None
    _sent(emu, link, bytes([START]))
    assert emu.mode == "passive"


def test_drive_direct_is_ignored_in_passive_and_obeyed_in_safe(robot):
    clock, emu, link = robot
    _sent(emu, link, bytes([START]) + drive_direct(100, 100))
    assert emu.last_drive_direct is None
    _sent(emu, link, bytes([SAFE]) + drive_direct(-70, 120))
    assert emu.last_drive_direct == WheelCommand(-70, 120)
    assert emu.wheel_velocities_mm_s == WheelCommand(-70, 120)


def test_leaving_safe_mode_stops_the_motors(robot):
    clock, emu, link = robot
    _sent(emu, link, bytes([START, SAFE]) + drive_direct(100, 100))
    _sent(emu, link, bytes([CLEAN]))
    assert emu.mode == "passive" and emu.wheel_velocities_mm_s == WheelCommand(0, 0)
    _sent(emu, link, bytes([SAFE]) + drive_direct(100, 100) + bytes([STOP]))
    assert emu.mode == "off" and emu.wheel_velocities_mm_s == WheelCommand(0, 0)


def test_the_robot_limits_wheel_speed_to_500_mm_s(robot):
    clock, emu, link = robot
    _sent(emu, link, bytes([START, SAFE]) + drive_direct(-900, 700))
    assert emu.last_drive_direct == WheelCommand(-900, 700)
    assert emu.wheel_velocities_mm_s == WheelCommand(-500, 500)


def test_argument_lengths_keep_the_parser_in_step(robot):
    clock, emu, link = robot
    # a song whose notes are the bytes of a Drive Direct and a Start: they are data, not commands
    song = bytes([140, 0, 3, 145, 1, 0, 1, 128, 16])
    leds = bytes([139, 145, 128, 255])
    _sent(emu, link, bytes([START, SAFE]) + song + leds)
    assert emu.last_drive_direct is None and emu.ignored_commands == ["song", "leds"]
    command = drive_direct(-200, 300)
    _sent(emu, link, command[:2])  # a command split over two writes
    assert emu.last_drive_direct is None
    _sent(emu, link, command[2:])
    assert emu.last_drive_direct == WheelCommand(-200, 300)


def test_unknown_opcodes_are_reported(robot):
    clock, emu, link = robot
    _sent(emu, link, bytes([START, 200]))
    assert emu.protocol_errors == ["unknown opcode 200"]


def test_encoders_integrate_the_wheel_speed_over_the_clock(robot):
    clock, emu, link = robot
    _sent(emu, link, bytes([START, SAFE]) + drive_direct(150, -80))
    clock.sleep(3.0)
    # 3 s at 150 mm/s and -80 mm/s on 72 mm wheels with 508.8 counts per turn
    assert emu.encoder_counts == (1000 + math.floor(450 * COUNTS_PER_MM), 2000 + math.floor(-240 * COUNTS_PER_MM))


def test_encoder_counts_wrap_at_16_bits():
    clock = SimClock()
    with Create2Emulator(clock, encoder_counts=(65_530, 5)) as emu:
        link = serial.Serial(emu.port, 115200, timeout=0.5)
        _sent(emu, link, bytes([START, SAFE]) + drive_direct(100, -100))
        clock.sleep(0.1)  # 22.5 counts
        assert emu.encoder_counts == ((65_530 + 22) % 65_536, (5 - 23) % 65_536)
        link.close()


def test_query_list_replies_with_the_packets_data_in_order(robot):
    clock, emu, link = robot
    _sent(emu, link, bytes([START, SAFE]) + drive_direct(-120, 250))
    link.reset_input_buffer()
    link.write(bytes([149, 5, 35, 43, 44, 41, 42]))
    assert link.read(9) == bytes([2, 0x03, 0xE8, 0x07, 0xD0, 0x00, 0xFA, 0xFF, 0x88])


def test_sensors_replies_with_one_packet(robot):
    clock, emu, link = robot
    link.write(bytes([START, 142, 35]))
    assert link.read(1) == bytes([1])


def _frame(link: serial.Serial, length: int) -> bytes:
    data = link.read(length)
    assert len(data) == length, f"only {data.hex(' ')}"
    return data


def test_stream_frames_carry_a_zero_sum_checksum_every_15_ms_of_the_clock(robot):
    clock, emu, link = robot
    link.write(bytes([START, 148, 2, 43, 35]))
    first = _frame(link, 8)
    assert first[:3] == bytes([19, 5, 43]) and first[3:5] == (1000).to_bytes(2, "big") and first[5:7] == bytes([35, 1])
    assert sum(first) % 256 == 0
    link.timeout = 0.1
    assert link.read(1) == b""  # the clock has not moved: no frame is due
    clock.sleep(0.015)
    assert sum(_frame(link, 8)) % 256 == 0
    clock.sleep(5.0)  # a long jump gives one frame, not a burst
    _frame(link, 8)
    assert link.read(1) == b""


def test_pause_resume_and_stop_end_the_stream(robot):
    clock, emu, link = robot
    link.write(bytes([START, 148, 1, 35]))
    _frame(link, 5)
    link.timeout = 0.1
    _sent(emu, link, bytes([150, 0]))
    clock.sleep(0.1)
    assert link.read(1) == b""
    _sent(emu, link, bytes([150, 1]))
    clock.sleep(0.02)
    _frame(link, 5)
    _sent(emu, link, bytes([STOP]))
    # a frame already on the wire when the robot took STOP in is not a stream after it (seen once under load)
    emu.wait_for(lambda e: e.mode == "off")
    link.reset_input_buffer()
    clock.sleep(0.1)
    assert link.read(1) == b"" and emu.mode == "off"


def test_corrupt_checksums_fault(robot):
    clock, emu, link = robot
    emu.corrupt_checksums(frames=1)
    link.write(bytes([START, 148, 1, 35]))
    assert sum(_frame(link, 5)) % 256 != 0
    clock.sleep(0.015)
    assert sum(_frame(link, 5)) % 256 == 0


def test_mute_fault_obeys_but_never_answers(robot):
    clock, emu, link = robot
    emu.mute()
    link.timeout = 0.1
    _sent(emu, link, bytes([START, SAFE, 148, 1, 35]) + drive_direct(50, 50))
    clock.sleep(0.1)
    assert link.read(1) == b""
    assert emu.wheel_velocities_mm_s == WheelCommand(50, 50)


def test_vanish_fault_removes_the_port(robot):
    clock, emu, link = robot
    emu.vanish()
    assert not os.path.exists(emu.port)
    with pytest.raises(serial.SerialException):
        link.read(1)


def test_a_line_at_the_wrong_baud_rate_is_not_understood():
    with Create2Emulator(SimClock()) as emu:
        link = serial.Serial(emu.port, 57600, timeout=0.1)
        _sent(emu, link, bytes([START, SAFE]))
        assert emu.mode == "off" and "57600 baud" in emu.protocol_errors[0]
        link.close()
