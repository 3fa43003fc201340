"""Fixtures the emulator tests share: a simulated clock, an emulated Dynamixel bus (an XL430-W250 at id 1 and an
XM430-W350 at id 2, factory settings) and the real SDK's port on it at the factory baud rate."""

from __future__ import annotations

import pytest
from dynamixel_sdk import PacketHandler, PortHandler

from agent.kernel.clock import SimClock
from mocks.dynamixel_bus import DynamixelBusEmulator

FACTORY_BAUD = 57600  # e-manual, Baud Rate(8): 1 (default) = 57,600 bps


@pytest.fixture
def clock():
    return SimClock()


@pytest.fixture
def bus(clock):
    with DynamixelBusEmulator({1: "XL430-W250", 2: "XM430-W350"}, clock=clock) as emulator:
        yield emulator


@pytest.fixture
def sdk(bus):
    port = PortHandler(bus.device_path)
    assert port.openPort() and port.setBaudRate(FACTORY_BAUD)
    yield port, PacketHandler(2.0)
    port.closePort()
