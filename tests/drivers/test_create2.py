"""The Create 2 driver through pyserial against the byte-level OI emulator on a pseudo-terminal."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from agent.kernel.clock import RealClock, SimClock
from agent.app.robot_config import load_robot_config
from drivers.bases.create2 import Create2Base, Packet, StreamParser, probe, unwrap_delta
from agent.kernel.interfaces import DeviceError, HazardStop
from mocks.create2_oi import Create2Emulator, WheelCommand

REPO = Path(__file__).resolve().parents[2]
WHEEL_RADIUS_MM = 36.0
RAD_PER_COUNT = 2 * math.pi / 508.8
STOP_BYTES = bytes([145, 0, 0, 0, 0])


@pytest.fixture
def sim():
    clock = SimClock()
    with Create2Emulator(clock) as emu:
        yield clock, emu


def _commanded(emu: Create2Emulator, left: int, right: int) -> None:
    emu.wait_for(lambda e: e.last_drive_direct == WheelCommand(left, right))


def test_connect_sends_start_safe_and_the_stream_request(sim):
    clock, emu = sim
    with Create2Base(emu.port, clock=clock):
        # Start, Safe, then a stream of the encoders, the mode, bumps / wheel drops, the four cliffs, overcurrents
        assert emu.received == bytes([128, 131, 148, 9, 43, 44, 35, 7, 9, 10, 11, 12, 14])
        assert emu.mode == "safe"


def test_drive_direct_bytes_are_right_wheel_first_signed_big_endian(sim):
    clock, emu = sim
    with Create2Base(emu.port, clock=clock) as base:
        before = len(emu.received)
        base.set_wheel_velocities(left_rad_s=2.0, right_rad_s=-3.0)  # 72 mm/s and -108 mm/s
        _commanded(emu, 72, -108)
        assert emu.received[before:] == bytes([145, 0xFF, 0x94, 0x00, 0x48])


def test_drive_direct_is_scaled_into_the_500_mm_s_limit_keeping_the_arc(sim):
    clock, emu = sim
    with Create2Base(emu.port, clock=clock) as base:
        before = len(emu.received)
        base.set_wheel_velocities(left_rad_s=-20.0, right_rad_s=10.0)  # -720 and 360 mm/s asked for
        _commanded(emu, -500, 250)
        assert emu.received[before:] == bytes([145, 0x00, 0xFA, 0xFE, 0x0C])


def test_wheel_travel_and_speed_are_measured_from_the_encoders_over_simulated_time(sim):
    clock, emu = sim
    with Create2Base(emu.port, clock=clock) as base:
        base.set_wheel_velocities(left_rad_s=100 / WHEEL_RADIUS_MM, right_rad_s=-250 / WHEEL_RADIUS_MM)
        _commanded(emu, 100, -250)
        t0 = clock.now()
        clock.sleep(2.0)
        state = base.read_wheels()
        assert state.stamp_s == pytest.approx(t0 + 2.0)
        # 2 s at 100 mm/s on a 36 mm wheel, and -250 mm/s; one count of quantisation
        assert state.left_rad == pytest.approx(200 / 36, abs=RAD_PER_COUNT)
        assert state.right_rad == pytest.approx(-500 / 36, abs=RAD_PER_COUNT)
        assert state.left_rad_s == pytest.approx(100 / 36, rel=0.02)
        assert state.right_rad_s == pytest.approx(-250 / 36, rel=0.02)
        # the OI reports what it was told; the driver's speed comes from the counts: a stalled wheel reads 0
        base.stop()
        _commanded(emu, 0, 0)
        for _ in range(3):
            clock.sleep(0.05)
            state = base.read_wheels()
        assert state.left_rad_s == 0.0 and state.right_rad_s == 0.0
        assert state.left_rad == pytest.approx(200 / 36, abs=RAD_PER_COUNT)


def test_encoder_counts_are_unwrapped_across_the_16_bit_boundary_both_ways():
    clock = SimClock()
    with Create2Emulator(clock, encoder_counts=(65_500, 40)) as emu, Create2Base(emu.port, clock=clock) as base:
        base.set_wheel_velocities(left_rad_s=300 / WHEEL_RADIUS_MM, right_rad_s=-300 / WHEEL_RADIUS_MM)
        _commanded(emu, 300, -300)
        for _ in range(10):  # 0.1 s steps: ~67 counts each, crossing 65535 -> 0 and 0 -> 65535 on the way
            clock.sleep(0.1)
            state = base.read_wheels()
        left_raw, right_raw = emu.encoder_counts
        assert left_raw < 65_500 and right_raw > 40  # both really wrapped
        assert state.left_rad == pytest.approx(300 / 36, abs=RAD_PER_COUNT)
        assert state.right_rad == pytest.approx(-300 / 36, abs=RAD_PER_COUNT)


def test_close_commands_zero_pauses_the_stream_and_leaves_passive(sim):
    clock, emu = sim
    with Create2Base(emu.port, clock=clock) as base:
        base.set_wheel_velocities(3.0, 3.0)
        _commanded(emu, 108, 108)
    emu.wait_for(lambda e: e.mode == "passive")
    assert emu.received.endswith(STOP_BYTES + bytes([150, 0, 128]))
    assert emu.wheel_velocities_mm_s == WheelCommand(0, 0)


def test_an_exception_in_the_with_block_still_stops_the_robot(sim):
    clock, emu = sim
    with pytest.raises(KeyError):
        with Create2Base(emu.port, clock=clock) as base:
            base.set_wheel_velocities(3.0, 3.0)
            _commanded(emu, 108, 108)
            raise KeyError("the executor's own bug")
    emu.wait_for(lambda e: e.mode == "passive")
    assert emu.last_drive_direct == WheelCommand(0, 0)


def test_one_or_two_corrupted_frames_are_skipped():
    with Create2Emulator(RealClock()) as emu, Create2Base(emu.port) as base:
        base.read_wheels()
        emu.corrupt_checksums(frames=2)
        emu.wait_for(lambda e: e.corrupt_frames_left == 0)
        base.read_wheels()  # the bad frames are in the buffer ahead of good ones
        base.read_wheels()


def test_persistent_checksum_errors_stop_the_robot_and_raise_naming_the_port():
    with Create2Emulator(RealClock()) as emu, Create2Base(emu.port) as base:
        base.set_wheel_velocities(3.0, 3.0)
        _commanded(emu, 108, 108)
        emu.corrupt_checksums()
        with pytest.raises(DeviceError, match=rf"{emu.port}.*checksum"):
            for _ in range(20):
                base.read_wheels()
        _commanded(emu, 0, 0)
        assert emu.wheel_velocities_mm_s == WheelCommand(0, 0)


def test_no_reply_stops_the_robot_and_raises_naming_the_port(sim):
    clock, emu = sim
    with Create2Base(emu.port, clock=clock, reply_timeout_s=0.2) as base:
        base.set_wheel_velocities(3.0, 3.0)
        _commanded(emu, 108, 108)
        emu.mute()
        clock.sleep(0.1)
        with pytest.raises(DeviceError, match=rf"{emu.port}: no sensor data within 0.1 s.*switched on"):
            base.read_wheels()
        _commanded(emu, 0, 0)  # the robot still hears: the error path commanded zero
        assert emu.wheel_velocities_mm_s == WheelCommand(0, 0)


def test_a_silent_robot_fails_connect_and_releases_the_port(sim):
    clock, emu = sim
    emu.mute()
    base = Create2Base(emu.port, clock=clock, reply_timeout_s=0.2)
    with pytest.raises(DeviceError, match="no sensor data"):
        base.connect()
    emu.mute(False)
    with base:  # the port was released, so it opens again
        assert emu.mode == "safe"


def test_a_vanishing_port_raises_and_warns_that_the_robot_may_still_move(sim):
    clock, emu = sim
    base = Create2Base(emu.port, clock=clock, reply_timeout_s=0.2)
    with base:
        base.set_wheel_velocities(3.0, 3.0)
        _commanded(emu, 108, 108)
        emu.vanish()
        with pytest.raises(DeviceError, match=rf"{emu.port} failed.*unplugged.*may still be moving"):
            base.read_wheels()
        with pytest.raises(DeviceError, match="may still be moving"):
            base.set_wheel_velocities(0.0, 0.0)
    # close() after the fault did not raise a second error; the cable is gone, so the robot kept its last command
    assert emu.wheel_velocities_mm_s == WheelCommand(108, 108)


def test_leaving_safe_mode_is_an_error_that_names_the_mode(sim):
    clock, emu = sim
    with Create2Base(emu.port, clock=clock) as base:
        base.set_wheel_velocities(3.0, 3.0)
        _commanded(emu, 108, 108)
        emu.force_mode("passive")  # a wheel drop
        clock.sleep(0.02)
        with pytest.raises(DeviceError, match="passive mode.*a wheel lifted"):
            base.read_wheels()
    assert emu.wheel_velocities_mm_s == WheelCommand(0, 0)


def test_a_port_that_does_not_exist_is_a_clear_error(tmp_path):
    missing = str(tmp_path / "ttyUSB9")
    with pytest.raises(DeviceError, match=rf"Create 2: cannot open the serial port {missing}"):
        Create2Base(missing).connect()


def test_commands_before_connect_are_refused():
    base = Create2Base("/dev/ttyUSB0")
    with pytest.raises(DeviceError, match="not connected"):
        base.set_wheel_velocities(1.0, 1.0)
    with pytest.raises(DeviceError, match="not connected"):
        base.read_wheels()


def test_non_finite_setpoints_are_refused_and_stop_the_robot(sim):
    clock, emu = sim
    with Create2Base(emu.port, clock=clock) as base:
        base.set_wheel_velocities(3.0, 3.0)
        _commanded(emu, 108, 108)
        with pytest.raises(ValueError, match="left_rad_s must be finite"):
            base.set_wheel_velocities(math.nan, 1.0)
        _commanded(emu, 0, 0)


@pytest.mark.parametrize("hazard, words", [
    (lambda emu: emu.press_bumper(left=True), "the left bumper is pressed"),
    (lambda emu: emu.lift_wheel(right=True), "the right wheel dropped"),
    (lambda emu: emu.set_cliff(front_left=True), "cliff sensor front left sees a drop"),
    (lambda emu: emu.block_wheel("left"), "the left wheel motor is over current"),
])
def test_a_hazard_in_the_stream_commands_zero_at_once_and_raises(sim, hazard, words):
    """Safe mode pushes on after a bump (OI spec, Modes): the driver stops on the first frame that reports one."""
    clock, emu = sim
    with Create2Base(emu.port, clock=clock) as base:
        base.set_wheel_velocities(3.0, 3.0)
        _commanded(emu, 108, 108)
        hazard(emu)
        clock.sleep(0.015)  # the next stream frame
        with pytest.raises(HazardStop, match=words):
            base.read_wheels()
        emu.wait_for(lambda e: e.wheel_velocities_mm_s == WheelCommand(0, 0))


def test_a_second_opener_of_a_running_create2_gets_port_in_use_and_the_first_runs_on(sim):
    clock, emu = sim
    with Create2Base(emu.port, clock=clock) as base:
        base.set_wheel_velocities(3.0, 3.0)
        with pytest.raises(DeviceError, match="in use by another process"):
            probe(emu.port)
        with pytest.raises(DeviceError, match="in use by another process"):
            Create2Base(emu.port, clock=clock).connect()
        assert emu.mode == "safe"
        _commanded(emu, 108, 108)


def test_from_config_uses_the_robot_config_wheel_geometry():
    cfg = load_robot_config(REPO / "configs" / "robots" / "create2_oak.yaml").base
    base = Create2Base.from_config(cfg)
    assert base.port == cfg.port and base.baud == 115200
    assert base.wheel_mm_s(1.0, -1.0) == (36, -36)  # wheel_radius_m 0.036, the OI spec's default


def test_probe_reads_the_robot_without_entering_safe_mode():
    with Create2Emulator(RealClock(), encoder_counts=(1234, 60_000)) as emu:
        info = probe(emu.port)
        assert info["oi_mode"] == "passive"
        assert info["left_encoder_counts"] == 1234 and info["right_encoder_counts"] == 60_000
        assert 10.0 < info["battery_V"] < 20.0 and 0 <= info["battery_percent"] <= 100
        assert emu.mode == "passive" and emu.last_drive_direct is None


def test_the_stream_parser_reads_the_specification_example_and_resynchronises():
    parser = StreamParser((Packet(29, 2), Packet(13, 1)))
    example = bytes([19, 5, 29, 2, 25, 13, 0, 163])  # the OI manual's example: its bytes sum to 256
    assert parser.feed(b"\x07\x13\x02" + example[:4]) == []  # noise, then half a frame
    assert parser.feed(example[4:]) == [{29: 2 * 256 + 25, 13: 0}]
    broken = example[:-1] + bytes([164])
    assert parser.feed(broken) == [] and parser.bad_frames == 1
    assert parser.feed(example + example) == [{29: 537, 13: 0}] * 2 and parser.bad_frames == 0


def test_unwrap_takes_the_short_way_round():
    assert unwrap_delta(65_530, 4) == 10
    assert unwrap_delta(4, 65_530) == -10
    assert unwrap_delta(100, 32_000) == 31_900
