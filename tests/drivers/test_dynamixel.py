"""DynamixelBase with the real dynamixel_sdk against the byte-level bus emulator on a pseudo-terminal."""

from __future__ import annotations

import math

import pytest

from agent.kernel.clock import SimClock
from drivers.bases.dynamixel_config import DynamixelBaseConfig
from drivers.bases.dynamixel import DynamixelBase, probe
from agent.kernel.interfaces import DeviceError
from mocks.dynamixel_bus import DynamixelBusEmulator

# Independent of the driver's constants: the e-manual's units.
RAD_S_PER_UNIT = 0.229 * 2 * math.pi / 60  # one Goal/Present Velocity unit is 0.229 rpm
RAD_PER_TICK = 2 * math.pi / 4096
BAUD = 57600
LEFT, RIGHT = 1, 2


@pytest.fixture
def clock():
    return SimClock()


@pytest.fixture
def bus(clock):
    with DynamixelBusEmulator({LEFT: "XL430-W250", RIGHT: "XL430-W250"}, clock=clock) as emulator:
        yield emulator


def make_base(bus, clock, **kwargs) -> DynamixelBase:
    return DynamixelBase(bus.device_path, BAUD, LEFT, RIGHT, clock=clock, **kwargs)


@pytest.fixture
def base(bus, clock):
    with make_base(bus, clock) as connected:
        yield connected


def cycle(base, left_rad_s: float, right_rad_s: float):
    """One control cycle. A sync write has no reply; the sync read after it proves the servos have processed it."""
    base.set_wheel_velocities(left_rad_s, right_rad_s)
    return base.read_wheels()


def goals(bus) -> tuple[int, int]:
    return bus.read_register(LEFT, "goal_velocity"), bus.read_register(RIGHT, "goal_velocity")


def torques(bus) -> tuple[int, int]:
    return bus.read_register(LEFT, "torque_enable"), bus.read_register(RIGHT, "torque_enable")


def assert_stopped(bus, *, torque_off: bool = True) -> None:
    assert goals(bus) == (0, 0)
    if torque_off:
        assert torques(bus) == (0, 0)


# --- connect ------------------------------------------------------------------------------------------------------
def test_connect_sets_velocity_mode_arms_the_watchdog_and_enables_torque(bus, clock):
    for dxl_id in (LEFT, RIGHT):
        bus.set_register(dxl_id, "torque_enable", 1)  # left on by a previous run: EEPROM is locked
        bus.set_register(dxl_id, "bus_watchdog", -1)  # tripped by a previous run: goals are locked
    with make_base(bus, clock, watchdog_ms=100):
        for dxl_id in (LEFT, RIGHT):
            assert bus.read_register(dxl_id, "operating_mode") == 1
            assert bus.read_register(dxl_id, "bus_watchdog") == 5  # 100 ms in 20 ms units
            assert bus.read_register(dxl_id, "torque_enable") == 1
            assert bus.read_register(dxl_id, "goal_velocity") == 0


def test_wrong_model_is_named(bus, clock):
    base = make_base(bus, clock, model="XM430-W350")
    with pytest.raises(DeviceError) as err:
        base.connect()
    message = str(err.value)
    assert bus.device_path in message and "id 1" in message
    assert "1060" in message and "XL430-W250" in message and "1020" in message and "XM430-W350" in message
    assert torques(bus) == (0, 0)  # nothing was switched on


def test_missing_id_is_named_with_what_to_check(bus, clock):
    base = DynamixelBase(bus.device_path, BAUD, LEFT, 7, clock=clock)
    with pytest.raises(DeviceError, match=rf"no reply from id 7 on {bus.device_path} at {BAUD} baud.*"
                                          r"check power, id, baud"):
        base.connect()


def test_wrong_baud_gets_no_reply(bus, clock):
    base = DynamixelBase(bus.device_path, 1_000_000, LEFT, RIGHT, clock=clock)
    with pytest.raises(DeviceError, match="no reply from id 1 .* at 1000000 baud"):
        base.connect()


def test_missing_port_is_a_clear_error(clock):
    with pytest.raises(DeviceError, match="Dynamixel base: cannot open the serial port /dev/does-not-exist"):
        DynamixelBase("/dev/does-not-exist", BAUD, LEFT, RIGHT, clock=clock).connect()


def test_use_before_connect_is_refused(bus, clock):
    base = make_base(bus, clock)
    with pytest.raises(DeviceError, match="not connected"):
        base.read_wheels()
    with pytest.raises(DeviceError, match="not connected"):
        base.set_wheel_velocities(0.1, 0.1)


@pytest.mark.parametrize("kwargs, complaint", [
    ({"model": "AX-12"}, "AX-12"), ({"right_id": LEFT}, "different ids"), ({"watchdog_ms": 3000}, "2540"),
    ({"mirrored": "both"}, "both"), ({"retries": -1}, "retries"), ({"baud": 12345}, "12345"),
])
def test_bad_arguments_are_named(kwargs, complaint):
    args = {"port": "/dev/ttyUSB0", "baud": BAUD, "left_id": LEFT, "right_id": RIGHT, **kwargs}
    with pytest.raises(ValueError, match=complaint):
        DynamixelBase(**args)


def test_from_config(bus, clock):
    cfg = DynamixelBaseConfig(driver="dynamixel", port=bus.device_path, baud=BAUD, left_id=LEFT, right_id=RIGHT,
                              wheel_radius_m=0.033, wheel_separation_m=0.16, max_linear_m_s=0.2,
                              max_angular_rad_s=2.84, mirrored="left", watchdog_ms=200)
    with DynamixelBase.from_config(cfg, clock=clock) as base:
        cycle(base, 1.0, 1.0)
        assert goals(bus) == (-42, 42)
        assert bus.read_register(LEFT, "bus_watchdog") == 10


def test_a_config_faster_than_the_servos_velocity_limit_refuses_to_connect(bus, clock):
    # XL430-W250 factory Velocity Limit 265 x 0.229 rpm = 6.35 rad/s; 0.22 m/s on 33 mm wheels needs 6.67 rad/s,
    # which the servo would clip per wheel (bending the path) instead of the limits scaling both wheels.
    cfg = DynamixelBaseConfig(driver="dynamixel", port=bus.device_path, baud=BAUD, left_id=LEFT, right_id=RIGHT,
                              wheel_radius_m=0.033, wheel_separation_m=0.16, max_linear_m_s=0.22,
                              max_angular_rad_s=2.84)
    with pytest.raises(DeviceError, match=r"6\.67 rad/s .* Velocity Limit \(44\) is 265 units = 6\.35 rad/s"):
        DynamixelBase.from_config(cfg, clock=clock).connect()
    assert bus.read_register(LEFT, "torque_enable") == 0


# --- each cycle ---------------------------------------------------------------------------------------------------
def test_goal_velocity_registers_hold_raw_units_mirrored_wheel_negative(base, bus):
    cycle(base, 1.0, 0.5)
    assert goals(bus) == (round(1.0 / RAD_S_PER_UNIT), -round(0.5 / RAD_S_PER_UNIT))  # (42, -21)


def test_velocity_is_clamped_to_the_servos_limit(bus, clock):
    bus.set_register(RIGHT, "velocity_limit", 100)
    with make_base(bus, clock) as base:
        cycle(base, 50.0, -50.0)
        assert goals(bus) == (100, 100)  # the smaller limit for both, so the base turns as commanded


def test_non_finite_velocity_is_refused(base, bus):
    with pytest.raises(ValueError, match="left_rad_s = nan"):
        base.set_wheel_velocities(float("nan"), 0.0)
    assert goals(bus) == (0, 0)


def test_one_cycle_is_one_sync_write_and_one_sync_read(base, bus):
    before = bus.instruction_counts.copy()
    base.set_wheel_velocities(0.3, 0.3)
    base.read_wheels()
    assert bus.instruction_counts - before == {"sync_write": 1, "sync_read": 1}


def test_read_wheels_integrates_position_in_radians(base, bus, clock):
    units = round(1.0 / RAD_S_PER_UNIT)
    for _ in range(50):  # a 50 Hz loop for one second of simulated time
        state = cycle(base, 1.0, 1.0)
        clock.sleep(0.02)
    elapsed_s = 49 * 0.02  # from the first goal to the last read
    expected_rad = units * RAD_S_PER_UNIT * elapsed_s
    assert state.stamp_s == pytest.approx(elapsed_s)
    assert state.left_rad == pytest.approx(expected_rad, abs=RAD_PER_TICK)
    assert state.right_rad == pytest.approx(expected_rad, abs=RAD_PER_TICK)  # mirrored, yet forward is positive
    assert bus.read_register(RIGHT, "present_position") < 0
    assert state.left_rad_s == pytest.approx(units * RAD_S_PER_UNIT)
    assert state.right_rad_s == pytest.approx(units * RAD_S_PER_UNIT)


def test_status_with_the_header_pattern_is_destuffed(base, bus):
    # Present Velocity -1 and Present Position -3 make the status bytes FF FF FF FF FD FF FF FF: stuffed on the wire.
    bus.set_register(LEFT, "present_position", -3)
    state = cycle(base, -RAD_S_PER_UNIT, 0.0)
    assert state.left_rad_s == pytest.approx(-RAD_S_PER_UNIT)
    assert state.left_rad == pytest.approx(-3 * RAD_PER_TICK)


def test_goal_velocity_packets_never_need_stuffing():
    # Why the SDK's missing stuffing on send cannot hurt this driver: no sync write it makes contains FF FF FD.
    for left in range(-1023, 1024):
        for right in (left, -left, 0, 1023, -1023):
            params = (bytes([0x68, 0x00, 0x04, 0x00, LEFT]) + left.to_bytes(4, "little", signed=True)
                      + bytes([RIGHT]) + right.to_bytes(4, "little", signed=True))
            assert b"\xff\xff\xfd" not in params


def test_a_tripped_watchdog_is_rearmed_even_when_a_read_came_first(base, bus, clock):
    """The executor reads the wheels before it writes: that read must not hide the trip from the next goal."""
    cycle(base, 1.0, 1.0)
    clock.sleep(0.15)  # e.g. perception between two motions: longer than the 100 ms watchdog
    assert bus.read_register(LEFT, "bus_watchdog") == -1
    base.read_wheels()
    base.set_wheel_velocities(0.5, 0.5)
    base.read_wheels()
    assert goals(bus) == (21, -21)
    assert bus.read_register(RIGHT, "bus_watchdog") == 5


def test_a_second_opener_of_a_running_base_gets_port_in_use_and_the_first_runs_on(base, bus, clock):
    cycle(base, 1.0, 1.0)
    with pytest.raises(DeviceError, match="in use by another process"):
        make_base(bus, clock).connect()
    with pytest.raises(DeviceError, match="in use by another process"):
        probe(bus.device_path, BAUD, ids=[LEFT])
    cycle(base, 0.5, 0.5)
    assert goals(bus) == (21, -21)


def test_watchdog_stops_the_wheels_after_silence_and_is_rearmed(base, bus, clock):
    cycle(base, 1.0, 1.0)
    clock.sleep(1.0)  # the host goes quiet for longer than the 100 ms watchdog
    assert goals(bus) == (0, 0)
    assert bus.read_register(LEFT, "bus_watchdog") == -1
    cycle(base, 0.5, 0.5)
    assert goals(bus) == (21, -21)
    assert bus.read_register(LEFT, "bus_watchdog") == 5


# --- faults -------------------------------------------------------------------------------------------------------
def test_a_corrupted_or_a_lost_reply_is_retried(base, bus):
    cycle(base, 0.5, 0.5)
    for spoil in (bus.corrupt_replies, bus.drop_replies):
        spoil(RIGHT)
        before = bus.instruction_counts["sync_read"]
        state = base.read_wheels()
        assert bus.instruction_counts["sync_read"] - before == 2  # the spoiled attempt, then a good one
        assert state.right_rad_s == pytest.approx(21 * RAD_S_PER_UNIT)
    assert goals(bus) == (21, -21)  # still driving


def test_persistent_silence_raises_and_stops(base, bus):
    cycle(base, 0.5, 0.5)
    bus.drop_replies(RIGHT, None)
    with pytest.raises(DeviceError, match=r"id 2 .*There is no status packet!") as err:
        base.read_wheels()
    assert "3 attempt" in str(err.value)  # 1 + the default 2 retries
    assert_stopped(bus)  # the servo still hears: zero velocity and torque off arrived
    with pytest.raises(DeviceError, match="not connected .*fault"):
        base.set_wheel_velocities(0.5, 0.5)


def test_hardware_error_is_decoded_and_stops(base, bus):
    cycle(base, 0.5, 0.5)
    bus.set_hardware_error(LEFT, 0x24)
    with pytest.raises(DeviceError, match=r"id 1 .*hardware error: overheating, overload \(Hardware Error Status "
                                          r"0x24\)"):
        base.read_wheels()
    assert_stopped(bus)


def test_vanished_port_raises_and_the_watchdog_stops_the_wheels(base, bus, clock):
    cycle(base, 0.5, 0.5)
    bus.vanish()
    with pytest.raises(DeviceError, match=rf"{bus.device_path} failed.*unplugged"):
        base.set_wheel_velocities(0.5, 0.5)
    assert goals(bus) == (21, -21)  # nothing can reach the servos now...
    clock.sleep(0.2)
    assert_stopped(bus, torque_off=False)  # ...until their watchdog stops them
    assert bus.read_register(LEFT, "bus_watchdog") == -1


def test_close_stops_and_turns_torque_off(bus, clock):
    base = make_base(bus, clock)
    base.connect()
    cycle(base, 0.5, -0.5)
    assert goals(bus) == (21, 21)
    base.close()
    assert_stopped(bus)
    base.close()  # idempotent


def test_exit_with_an_exception_stops_and_lets_it_propagate(bus, clock):
    with pytest.raises(KeyError, match="planner bug"):
        with make_base(bus, clock) as base:
            cycle(base, 0.5, 0.5)
            assert goals(bus) == (21, -21)
            raise KeyError("planner bug")
    assert_stopped(bus)


def test_exit_keeps_the_original_exception_when_stopping_fails(bus, clock):
    with pytest.raises(KeyError, match="planner bug"):
        with make_base(bus, clock) as base:
            base.set_wheel_velocities(0.5, 0.5)
            bus.vanish()
            raise KeyError("planner bug")


def test_close_reports_wheels_it_could_not_stop(bus, clock):
    base = make_base(bus, clock)
    base.connect()
    bus.vanish()
    with pytest.raises(DeviceError, match="could not stop the wheels.*bus watchdog stops them 100 ms"):
        base.close()


# --- probe --------------------------------------------------------------------------------------------------------
def test_probe_lists_servos_and_moves_nothing(bus):
    assert probe(bus.device_path, BAUD, ids=range(0, 4)) == [(1, 1060, "XL430-W250"), (2, 1060, "XL430-W250")]
    assert torques(bus) == (0, 0)
    assert bus.instruction_counts.keys() == {"ping"}


def test_probe_by_broadcast_ping(clock):
    with DynamixelBusEmulator({3: "XM430-W210", 9: "XL430-W250"}, clock=clock) as bus:
        for dxl_id in (3, 9):
            bus.set_register(dxl_id, "baud_rate", 3)  # 1 Mbps keeps the SDK's broadcast window short
        assert probe(bus.device_path, 1_000_000, ids=None) == [(3, 1030, "XM430-W210"), (9, 1060, "XL430-W250")]
