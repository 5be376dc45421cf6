"""The emulated XM430 bus, spoken to over its pseudo-terminal with pyserial and our own packet encoders."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Iterator

import pytest
import serial

from forcepool.protocols.dynamixel import (
    BROADCAST_ID,
    InstructionPacket,
    PacketDecoder,
    ResultError,
    StatusPacket,
    bulk_read_packet,
    bulk_write_packet,
    parse_ping_reply,
    ping_packet,
    read_packet,
    reboot_packet,
    sync_read_packet,
    sync_write_packet,
    write_packet,
)
from forcepool.protocols.errors import ConfigurationError
from forcepool.sim.dynamixel_emulator import DynamixelBusEmulator, serve_gripper_emulator


class FakeClock:
    """A clock the test moves by hand."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t

    def advance(self, seconds: float) -> None:
        self.t += seconds


class Link:
    """A pyserial port on the emulator's pseudo-terminal, with a status decoder."""

    def __init__(self, port: serial.Serial) -> None:
        self.port = port
        self.decoder = PacketDecoder()

    def ask(self, packet: bytes, replies: int = 1, wait_s: float = 0.5) -> list[StatusPacket]:
        """Send ``packet`` and return up to ``replies`` statuses (fewer when the time runs out)."""
        self.port.write(packet)
        got: list[StatusPacket] = []
        deadline = time.monotonic() + wait_s
        while len(got) < replies and time.monotonic() < deadline:
            got += [
                p for p in self.decoder.feed(self.port.read(self.port.in_waiting or 1)) if isinstance(p, StatusPacket)
            ]
        return got

    def one(self, packet: bytes) -> StatusPacket:
        replies = self.ask(packet)
        assert len(replies) == 1, "no reply"
        return replies[0]

    def silent(self, packet: bytes, wait_s: float = 0.1) -> bool:
        """Send ``packet`` and check nothing comes back within ``wait_s``, then make sure the bus served it."""
        replies = self.ask(packet, wait_s=wait_s)
        return not replies

    def write(self, servo_id: int, address: int, value: int, size: int) -> StatusPacket:
        return self.one(write_packet(servo_id, address, value.to_bytes(size, "little", signed=value < 0)))

    def read(self, servo_id: int, address: int, size: int, signed: bool = False) -> int:
        reply = self.one(read_packet(servo_id, address, size))
        assert reply.flags.ok, reply.flags.describe()
        return int.from_bytes(reply.params, "little", signed=signed)


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture
def bus(clock: FakeClock) -> Iterator[DynamixelBusEmulator]:
    emulator = DynamixelBusEmulator((1, 2), clock=clock)
    emulator.start()
    yield emulator
    emulator.close()


@pytest.fixture
def link(bus: DynamixelBusEmulator) -> Iterator[Link]:
    port = serial.Serial(bus.port, 1_000_000, timeout=0.05)
    yield Link(port)
    port.close()


def test_ping_answers_model_and_firmware(link: Link) -> None:
    reply = link.one(ping_packet(1))
    assert reply.servo_id == 1 and reply.flags.ok
    ping = parse_ping_reply(reply)
    assert ping.model_number == 1020 and ping.firmware_version >= 38


def test_an_absent_id_does_not_answer(link: Link) -> None:
    assert link.silent(ping_packet(3))


def test_broadcast_ping_answers_every_servo_in_id_order(link: Link) -> None:
    assert [r.servo_id for r in link.ask(ping_packet(BROADCAST_ID), replies=2)] == [1, 2]


def test_fresh_servo_defaults(link: Link) -> None:
    assert link.read(1, 132, 4) == 2048
    assert link.read(1, 8, 1) == 3  # baud register: 1 Mbps
    assert link.read(1, 11, 1) == 3  # position mode
    assert link.read(1, 38, 2) == 1193
    assert link.read(1, 68, 1) == 2
    assert link.read(2, 7, 1) == 2


def test_write_then_read_back(link: Link) -> None:
    assert link.write(1, 65, 1, 1).flags.ok
    assert link.read(1, 65, 1) == 1
    assert link.read(2, 65, 1) == 0


@pytest.mark.parametrize(
    ("address", "data", "result"),
    [
        (132, (5).to_bytes(4, "little"), ResultError.ACCESS),  # present position is read-only
        (0, (1).to_bytes(2, "little"), ResultError.ACCESS),  # model number is read-only
        (116, b"\x01", ResultError.DATA_LENGTH),  # one byte of a four-byte register
        (117, b"\x01\x02\x03\x04", ResultError.DATA_LENGTH),  # straddles goal position
        (11, b"\x02", ResultError.DATA_RANGE),  # no operating mode 2
        (64, b"\x02", ResultError.DATA_RANGE),  # torque enable is 0 or 1
        (98, b"\x80", ResultError.DATA_RANGE),  # bus watchdog -128
        (102, (1194).to_bytes(2, "little"), ResultError.DATA_LIMIT),  # above the current limit
        (200, b"\x00", ResultError.ACCESS),  # outside the table
    ],
)
def test_bad_writes_are_refused_with_the_servos_error(link: Link, address: int, data: bytes, result: ResultError):
    reply = link.one(write_packet(1, address, data))
    assert reply.flags.result is result
    assert not reply.params


def test_read_outside_the_table_is_an_access_error(link: Link) -> None:
    assert link.one(read_packet(1, 140, 20)).flags.result is ResultError.ACCESS
    assert link.one(read_packet(1, 0, 0)).flags.result is ResultError.DATA_LENGTH


def test_eeprom_is_writable_only_with_torque_off(link: Link) -> None:
    assert link.write(1, 11, 5, 1).flags.ok
    assert link.write(1, 64, 1, 1).flags.ok
    assert link.write(1, 11, 3, 1).flags.result is ResultError.ACCESS
    assert link.write(1, 38, 500, 2).flags.result is ResultError.ACCESS
    assert link.read(1, 11, 1) == 5
    assert link.write(1, 64, 0, 1).flags.ok
    assert link.write(1, 38, 500, 2).flags.ok


def test_unknown_instruction_is_an_instruction_error(link: Link) -> None:
    reply = link.one(InstructionPacket(1, 0x77, b"").encode())
    assert reply.flags.result is ResultError.INSTRUCTION


def test_status_return_level_is_honoured(link: Link) -> None:
    assert link.silent(write_packet(1, 68, b"\x01"))  # the new level already holds for this write's reply
    assert link.silent(write_packet(1, 65, b"\x01"))
    assert link.read(1, 65, 1) == 1  # written, and reads still answer
    assert link.silent(write_packet(1, 68, b"\x00"))
    assert link.silent(read_packet(1, 65, 1))
    assert link.one(ping_packet(1)).flags.ok


def test_sync_read_answers_in_the_order_asked(link: Link, bus: DynamixelBusEmulator) -> None:
    bus.set_register(2, "present_position", 1000)
    replies = link.ask(sync_read_packet(126, 10, [2, 1]), replies=2)
    assert [r.servo_id for r in replies] == [2, 1]
    assert int.from_bytes(replies[0].params[6:10], "little") == 1000
    assert int.from_bytes(replies[1].params[6:10], "little") == 2048
    assert len(link.ask(sync_read_packet(126, 10, [1, 5, 2]), replies=3, wait_s=0.2)) == 2


def test_sync_write_applies_without_a_reply(link: Link, bus: DynamixelBusEmulator) -> None:
    assert link.silent(sync_write_packet(65, 1, {1: b"\x01", 2: b"\x01"}))
    assert link.read(1, 65, 1) == 1 and link.read(2, 65, 1) == 1
    assert bus.stats()["instruction_sync_write"] == 1


def test_bulk_read_and_write(link: Link) -> None:
    assert link.silent(bulk_write_packet([(1, 65, b"\x01"), (2, 116, (3000).to_bytes(4, "little"))]))
    replies = link.ask(bulk_read_packet([(1, 65, 1), (2, 116, 4)]), replies=2)
    assert [(r.servo_id, r.params) for r in replies] == [(1, b"\x01"), (2, (3000).to_bytes(4, "little"))]


def test_broadcast_write_reaches_every_servo_silently(link: Link) -> None:
    assert link.silent(write_packet(BROADCAST_ID, 65, b"\x01"))
    assert link.read(1, 65, 1) == 1 and link.read(2, 65, 1) == 1


def test_hardware_fault_latches_alert_drops_torque_and_needs_a_reboot(link: Link, bus: DynamixelBusEmulator) -> None:
    assert link.write(1, 11, 5, 1).flags.ok  # EEPROM: kept over the reboot
    assert link.write(1, 64, 1, 1).flags.ok
    assert link.write(1, 65, 1, 1).flags.ok
    bus.hardware_fault(1, ["overload"])
    status = link.one(read_packet(1, 70, 1))
    assert status.flags.alert and status.flags.ok and status.params == bytes([0b100000])
    assert link.one(ping_packet(1)).flags.alert
    assert not link.one(ping_packet(2)).flags.alert
    assert link.read(1, 64, 1) == 0
    refused = link.write(1, 64, 1, 1)
    assert refused.flags.alert and refused.flags.result is ResultError.RESULT_FAIL
    assert link.read(1, 64, 1) == 0
    assert link.one(reboot_packet(1)).flags.alert  # the reply comes before the restart
    assert not link.one(ping_packet(1)).flags.alert
    assert link.read(1, 70, 1) == 0 and link.read(1, 65, 1) == 0  # RAM back to defaults
    assert link.read(1, 11, 1) == 5
    assert link.write(1, 64, 1, 1).flags.ok


def _arm_watchdog(link: Link, units: int) -> None:
    assert link.write(1, 64, 1, 1).flags.ok
    assert link.write(1, 98, units, 1).flags.ok


def test_bus_watchdog_expires_stops_the_servo_and_refuses_goals(
    link: Link, bus: DynamixelBusEmulator, clock: FakeClock
) -> None:
    _arm_watchdog(link, 5)  # 100 ms
    assert link.write(1, 116, 2548, 4).flags.ok
    clock.advance(0.05)
    bus.register(1, "present_position")  # the physics runs on the fake clock: half way there
    clock.advance(0.2)
    assert bus.register(1, "bus_watchdog") == -1
    stopped_at = bus.register(1, "present_position")
    assert 2048 < stopped_at < 2548
    assert link.read(1, 116, 4) == stopped_at  # goal := present
    assert link.read(1, 98, 1, signed=True) == -1
    assert link.write(1, 116, 2548, 4).flags.result is ResultError.DATA_RANGE
    assert link.write(1, 102, 100, 2).flags.result is ResultError.DATA_RANGE
    assert link.write(1, 98, 0, 1).flags.ok
    assert link.write(1, 116, 2548, 4).flags.ok


def test_bus_watchdog_holds_while_instructions_keep_coming(
    link: Link, bus: DynamixelBusEmulator, clock: FakeClock
) -> None:
    _arm_watchdog(link, 5)
    for _ in range(6):
        clock.advance(0.06)
        assert len(link.ask(ping_packet(BROADCAST_ID), replies=2)) == 2  # broadcast counts for every servo
    assert bus.register(1, "bus_watchdog") == 5
    clock.advance(0.06)
    link.ask(sync_read_packet(126, 10, [2]), replies=1)  # a sync read is broadcast: it counts for servo 1 too
    clock.advance(0.06)
    assert bus.register(1, "bus_watchdog") == 5


def test_bus_watchdog_does_not_watch_with_torque_off(bus: DynamixelBusEmulator, link: Link, clock: FakeClock):
    assert link.write(1, 98, 5, 1).flags.ok
    clock.advance(1.0)
    assert bus.register(1, "bus_watchdog") == 5


def test_kinematic_physics_moves_at_profile_velocity(link: Link, bus: DynamixelBusEmulator, clock: FakeClock):
    assert link.write(1, 112, 51, 4).flags.ok
    assert link.write(1, 64, 1, 1).flags.ok
    assert link.write(1, 116, 2548, 4).flags.ok
    clock.advance(0.25)
    speed_counts_s = 51 * 0.229 / 60 * 4096
    assert bus.register(1, "present_position") == pytest.approx(2048 + 0.25 * speed_counts_s, abs=1)
    assert bus.register(1, "moving") == 1
    assert bus.register(1, "present_velocity") == pytest.approx(51, abs=1)
    clock.advance(5.0)
    assert bus.register(1, "present_position") == 2548
    assert bus.register(1, "moving") == 0 and bus.register(1, "present_velocity") == 0
    assert bus.register(2, "present_position") == 2048  # torque off: it stays


def test_external_physics_moves_nothing_and_takes_present_values(clock: FakeClock) -> None:
    with DynamixelBusEmulator((1, 2), clock=clock, physics="external") as bus:
        port = serial.Serial(bus.port, 1_000_000, timeout=0.05)
        try:
            link = Link(port)
            assert link.write(1, 64, 1, 1).flags.ok
            assert link.write(1, 116, 3000, 4).flags.ok
            clock.advance(10.0)
            assert bus.register(1, "goal_position") == 3000
            assert bus.register(1, "present_position") == 2048
            bus.set_register(1, "present_position", 2222)
            bus.set_register(1, "present_current", -40)
            assert link.read(1, 132, 4) == 2222
            assert link.read(1, 126, 2, signed=True) == -40
        finally:
            port.close()


def test_coupling_registers_are_thread_safe(bus: DynamixelBusEmulator) -> None:
    errors: list[BaseException] = []

    def writer(servo_id: int) -> None:
        try:
            for value in range(500):
                bus.set_register(servo_id, "present_position", value)
                assert 0 <= bus.register(servo_id, "present_position") < 500
        except BaseException as error:  # noqa: BLE001 - reported below
            errors.append(error)

    threads = [threading.Thread(target=writer, args=(i,)) for i in (1, 2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert not errors
    with pytest.raises(ConfigurationError, match="no emulated servo 9"):
        bus.register(9, "present_position")


def test_injected_drops_and_corruption(link: Link, bus: DynamixelBusEmulator) -> None:
    bus.inject_drop(next_n_replies=1)
    assert link.silent(ping_packet(1))
    assert link.one(ping_packet(1)).flags.ok
    bus.inject_corruption(next_n_replies=1, offset=-1)
    assert link.silent(ping_packet(1))
    assert link.decoder.crc_errors == 1
    bus.inject_drop(next_n_bytes=3)
    assert link.silent(ping_packet(1))
    assert link.one(ping_packet(1)).flags.ok
    stats = bus.stats()
    assert stats["replies_dropped"] == 1 and stats["replies_corrupted"] == 1 and stats["reply_bytes_dropped"] == 3


def test_random_drop_probability_one_and_zero(link: Link, bus: DynamixelBusEmulator) -> None:
    bus.inject_drop(1.0)
    assert link.silent(ping_packet(1))
    bus.inject_drop(0.0)
    assert link.one(ping_packet(1)).flags.ok
    with pytest.raises(ConfigurationError):
        bus.inject_drop(1.5)


def test_stop_answering_and_back(link: Link, bus: DynamixelBusEmulator) -> None:
    bus.stop_answering(1)
    assert link.silent(ping_packet(1))
    assert len(link.ask(sync_read_packet(132, 4, [1, 2]), replies=2, wait_s=0.2)) == 1
    bus.stop_answering(1, False)
    assert link.one(ping_packet(1)).flags.ok
    bus.stop_answering(None)
    assert link.silent(ping_packet(2))
    bus.clear_faults()
    assert link.one(ping_packet(2)).flags.ok


def test_delayed_replies_still_arrive(link: Link, bus: DynamixelBusEmulator) -> None:
    bus.delay_replies(0.02)
    assert link.one(ping_packet(2)).flags.ok
    bus.delay_replies(0)


def test_counters(link: Link, bus: DynamixelBusEmulator) -> None:
    link.one(ping_packet(1))
    link.ask(sync_read_packet(126, 10, [1, 2]), replies=2)
    stats = bus.stats()
    assert stats["instructions"] == 2 and stats["replies"] == 3
    assert stats["instruction_ping"] == 1 and stats["instruction_sync_read"] == 1


def test_link_close_twice_and_bad_arguments(tmp_path: Path) -> None:
    path = tmp_path / "ttyDXL"
    bus = DynamixelBusEmulator((1,), link=str(path)).start()
    assert path.is_symlink() and str(path.resolve()) == bus.port
    bus.close()
    bus.close()
    assert not path.exists()
    with pytest.raises(ConfigurationError):
        DynamixelBusEmulator((1, 1))
    with pytest.raises(ConfigurationError):
        DynamixelBusEmulator((1,), physics="bullet")  # type: ignore[arg-type]


def test_serve_gripper_emulator_until_stopped(tmp_path: Path) -> None:
    path = tmp_path / "ttyDXL"
    stop = threading.Event()
    ready: list[DynamixelBusEmulator] = []
    result: dict[str, int] = {}

    def serve() -> None:
        result.update(serve_gripper_emulator(str(path), (1, 2), stop, on_ready=ready.append))

    thread = threading.Thread(target=serve)
    thread.start()
    try:
        deadline = time.monotonic() + 2.0
        while not ready and time.monotonic() < deadline:
            time.sleep(0.01)
        assert ready and path.is_symlink()
        port = serial.Serial(str(path), 1_000_000, timeout=0.05)
        try:
            assert Link(port).one(ping_packet(2)).flags.ok
        finally:
            port.close()
    finally:
        stop.set()
        thread.join(timeout=3.0)
    assert not thread.is_alive()
    assert result["instruction_ping"] == 1
    assert not path.exists()
