"""The vendor's dynamixel_sdk against the servo emulator: if ROBOTIS's own code gets the answers it expects, the
emulator speaks Protocol 2.0 the way the servos do (and the driver is not only tested against itself)."""

from __future__ import annotations

import sys
from typing import Any, Iterator

import pytest

from forcepool.sim.dynamixel_emulator import DynamixelBusEmulator

sdk = pytest.importorskip("dynamixel_sdk")


@pytest.fixture
def bus() -> Iterator[DynamixelBusEmulator]:
    # The SDK waits for a reply by polling the port without blocking, holding the GIL; the emulator thread in this
    # process then gets it back only every switch interval (5 ms), a few times per reply, which can outlast the
    # SDK's 34 ms packet timeout. A shorter interval lets both run as they would in two processes.
    interval = sys.getswitchinterval()
    sys.setswitchinterval(0.0002)
    emulator = DynamixelBusEmulator((1, 2), physics="external")  # present values stay as the tests set them
    emulator.start()
    try:
        yield emulator
    finally:
        emulator.close()
        sys.setswitchinterval(interval)


@pytest.fixture
def vendor(bus: DynamixelBusEmulator) -> Iterator[tuple[Any, Any]]:
    """An opened PortHandler on the emulator's pseudo-terminal and a Protocol 2.0 PacketHandler."""
    port = sdk.PortHandler(bus.port)
    assert port.openPort()
    assert port.setBaudRate(1_000_000)
    yield port, sdk.PacketHandler(2.0)
    port.closePort()


def test_ping_and_read_present_position(vendor, bus: DynamixelBusEmulator) -> None:
    port, handler = vendor
    model, result, error = handler.ping(port, 1)
    assert (model, result, error) == (1020, sdk.COMM_SUCCESS, 0)
    bus.set_register(1, "present_position", 2600)
    position, result, error = handler.read4ByteTxRx(port, 1, 132)
    assert (position, result, error) == (2600, sdk.COMM_SUCCESS, 0)
    _, result, _ = handler.ping(port, 7)
    assert result == sdk.COMM_RX_TIMEOUT


def test_group_sync_read_of_present_state(vendor, bus: DynamixelBusEmulator) -> None:
    port, handler = vendor
    bus.set_register(1, "present_position", 2300)
    bus.set_register(2, "present_position", 1800)
    bus.set_register(2, "present_current", 77)
    group = sdk.GroupSyncRead(port, handler, 126, 10)
    assert group.addParam(1) and group.addParam(2)
    assert group.txRxPacket() == sdk.COMM_SUCCESS
    assert group.isAvailable(1, 132, 4) and group.isAvailable(2, 126, 2)
    assert group.getData(1, 132, 4) == 2300
    assert group.getData(2, 132, 4) == 1800
    assert group.getData(2, 126, 2) == 77


def test_group_sync_write_of_goals(vendor, bus: DynamixelBusEmulator) -> None:
    port, handler = vendor
    for servo_id in (1, 2):
        assert handler.write1ByteTxRx(port, servo_id, 64, 1) == (sdk.COMM_SUCCESS, 0)
    group = sdk.GroupSyncWrite(port, handler, 116, 4)
    assert group.addParam(1, list((2500).to_bytes(4, "little")))
    assert group.addParam(2, list((1600).to_bytes(4, "little")))
    assert group.txPacket() == sdk.COMM_SUCCESS
    goal, result, _ = handler.read4ByteTxRx(port, 2, 116)  # served after the sync write
    assert (goal, result) == (1600, sdk.COMM_SUCCESS)
    assert bus.register(1, "goal_position") == 2500


def test_sdk_sees_the_servo_errors(vendor, bus: DynamixelBusEmulator) -> None:
    port, handler = vendor
    assert handler.write1ByteTxRx(port, 1, 64, 1) == (sdk.COMM_SUCCESS, 0)
    result, error = handler.write1ByteTxRx(port, 1, 11, 5)  # EEPROM with torque on
    assert result == sdk.COMM_SUCCESS and error == 7
    assert "not available" in handler.getRxPacketError(error)
    bus.hardware_fault(2, ["overload"])
    _, result, error = handler.read1ByteTxRx(port, 2, 70)
    assert result == sdk.COMM_SUCCESS and error & 0x80
    value, _, _ = handler.read1ByteTxRx(port, 2, 70)
    assert value == 0b100000
    assert handler.reboot(port, 2)[0] == sdk.COMM_SUCCESS
    assert handler.read1ByteTxRx(port, 2, 70) == (0, sdk.COMM_SUCCESS, 0)
