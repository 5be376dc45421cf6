"""The LEGATO driver end to end: real pyserial on the emulated servo bus's pseudo-terminal, with injected faults."""

from __future__ import annotations

import logging
import math
import time
from typing import Any, Callable, Iterator

import pytest

from forcepool.drivers.legato import LegatoGripper, LegatoSettings, open_legato_gripper
from forcepool.protocols import xm430
from forcepool.protocols.errors import ConfigurationError, DeviceError, DeviceFaultError, DeviceTimeoutError
from forcepool.sim.dynamixel_emulator import DynamixelBusEmulator


class FakeClock:
    """One clock for the emulator and the driver, moved by hand: the physics and the watchdog run on it."""

    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t

    def advance(self, seconds: float) -> None:
        self.t += seconds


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
def make_gripper(bus: DynamixelBusEmulator, clock: FakeClock) -> Iterator[Callable[..., LegatoGripper]]:
    """``make_gripper(force_limit_n=10.0, **settings)``: a gripper on the emulated bus, shut down at teardown."""
    grippers: list[LegatoGripper] = []

    def factory(force_limit_n: float | None = 10.0, **settings: Any) -> LegatoGripper:
        values = {"port": bus.port, "timeout_s": 0.03, **settings}
        gripper = LegatoGripper(LegatoSettings.from_settings(values), force_limit_n=force_limit_n, clock=clock)
        grippers.append(gripper)
        return gripper

    yield factory
    for gripper in grippers:
        gripper.shutdown()


def _settle(gripper: LegatoGripper, clock: FakeClock, seconds: float = 3.0, period_s: float = 0.05) -> float:
    """Run a control loop for ``seconds`` of fake time, reading every ``period_s``; the last gap read.

    The first read also makes sure the emulator has served a fire-and-forget goal write before time moves on.
    """
    gap = gripper.read_gap_mm()
    for _ in range(round(seconds / period_s)):
        clock.advance(period_s)
        gap = gripper.read_gap_mm()
    return gap


def _eventually(condition: Callable[[], bool], timeout_s: float = 1.0) -> bool:
    """For a fire-and-forget sync write: wait until the emulator thread has served it."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.002)
    return condition()


# ------------------------------------------------------------------------------------------------- settings


def test_unknown_setting_is_named_with_the_known_ones() -> None:
    with pytest.raises(ConfigurationError) as caught:
        LegatoSettings.from_settings({"port": "loop://", "left_idd": 1})
    assert "'left_idd'" in str(caught.value) and "left_id" in str(caught.value) and "watchdog_ms" in str(caught.value)


@pytest.mark.parametrize(
    "settings",
    [
        {},
        {"port": "loop://", "left_id": "one"},
        {"port": "loop://", "left_id": 1.5},
        {"port": "loop://", "left_open_sign": 2},
        {"port": "loop://", "left_id": 2, "right_id": 2},
        {"port": "loop://", "gap_a_mm": -1.0},
        {"port": "loop://", "open_angle_deg": 120},
        {"port": "loop://", "min_angle_deg": 50},
        {"port": "loop://", "reboot_on_fault": "yes"},
        {"port": "loop://", "watchdog_ms": 5000},
        {"port": "loop://", "retries": -1},
    ],
)
def test_bad_settings_are_configuration_errors(settings: dict[str, Any]) -> None:
    with pytest.raises(ConfigurationError):
        LegatoSettings.from_settings(settings)


def test_settings_defaults_and_coercion() -> None:
    settings = LegatoSettings.from_settings({"port": "/dev/ttyUSB0", "baud": 4_000_000, "gap_a_mm": 150})
    assert settings.gap_a_mm == 150.0 and isinstance(settings.gap_a_mm, float)
    assert (settings.left_id, settings.right_id, settings.left_open_sign, settings.right_open_sign) == (1, 2, 1, -1)
    assert settings.baud == 4_000_000 and settings.reboot_on_fault is False


# ----------------------------------------------------------------------------------------------------- open


def test_open_configures_current_based_position_mode(make_gripper, bus: DynamixelBusEmulator) -> None:
    gripper = make_gripper(force_limit_n=10.0)
    for servo_id in (1, 2):
        assert bus.register(servo_id, "operating_mode") == 5
        assert bus.register(servo_id, "torque_enable") == 1
        assert bus.register(servo_id, "profile_velocity") == 51
        assert bus.register(servo_id, "bus_watchdog") == 0
        # 10 N over two fingers at 0.02 N/mA is 250 mA, below the 320 mA ceiling
        assert bus.register(servo_id, "goal_current") == int(250 / 2.69)
    assert gripper.goal_current_ma == pytest.approx(92 * 2.69)
    info = gripper.info()
    assert (info.kind, info.backend) == ("gripper", "legato")
    assert "XM430-W350" in info.model and info.details["firmware"] == "52, 52"


def test_goal_current_never_exceeds_the_ceiling_or_the_current_limit(make_gripper, bus: DynamixelBusEmulator):
    make_gripper(force_limit_n=100.0).shutdown()
    assert bus.register(1, "goal_current") == int(320 / 2.69)
    bus.set_register(2, "current_limit", 40)
    make_gripper(force_limit_n=100.0)
    assert bus.register(1, "goal_current") == 40 and bus.register(2, "goal_current") == 40


def test_a_missing_servo_is_a_timeout_naming_it(clock: FakeClock) -> None:
    with DynamixelBusEmulator((1,), clock=clock) as bus:
        with pytest.raises(DeviceTimeoutError) as caught:
            LegatoGripper(LegatoSettings(port=bus.port, timeout_s=0.02, retries=1), clock=clock)
    assert "servo 2" in str(caught.value) and "right" in str(caught.value)
    assert "12 V" in caught.value.hint and "1 Mbps" in caught.value.hint and "4 Mbps" in caught.value.hint
    assert isinstance(caught.value, TimeoutError)


def test_a_servo_without_goal_current_is_refused(make_gripper, bus: DynamixelBusEmulator) -> None:
    bus.set_register(2, "model_number", 1060)  # XL430-W250
    with pytest.raises(DeviceError, match="XL430") as caught:
        make_gripper()
    assert "XM" in caught.value.hint


def test_a_bad_port_is_a_device_error() -> None:
    with pytest.raises(DeviceError):
        open_legato_gripper(port="/dev/does-not-exist-dxl", force_limit_n=10.0)


def test_factory_opens_with_rig_file_settings(bus: DynamixelBusEmulator) -> None:
    gripper = open_legato_gripper(force_limit_n=8.0, port=bus.port, left_id=1, right_id=2, timeout_s=0.05)
    try:
        assert gripper.goal_current_ma == pytest.approx(int(200 / 2.69) * 2.69)
        assert gripper.read_gap_mm() == pytest.approx(-9.5)
    finally:
        gripper.shutdown()


# -------------------------------------------------------------------------------------------------- control


def test_command_gap_moves_both_fingers_the_right_way(make_gripper, bus: DynamixelBusEmulator, clock: FakeClock):
    gripper = make_gripper()
    assert gripper.open_gap_mm == pytest.approx(160 * math.sin(math.radians(45)) - 9.5)
    assert gripper.min_gap_mm == pytest.approx(160 * math.sin(math.radians(-35)) - 9.5)
    gripper.command_gap(50.0)
    gap = _settle(gripper, clock)
    assert gap == pytest.approx(50.0, abs=0.3)
    theta = math.asin((50.0 + 9.5) / 160.0)
    assert bus.register(1, "goal_position") == xm430.counts_from_radians(theta)
    assert bus.register(2, "goal_position") == xm430.counts_from_radians(-theta)
    left, right = gripper.finger_gaps_mm()
    assert left == pytest.approx(50.0, abs=0.3) and right == pytest.approx(50.0, abs=0.3)


def test_commands_are_clamped(make_gripper, clock: FakeClock) -> None:
    gripper = make_gripper()
    gripper.command_gap(500.0)
    assert _settle(gripper, clock) == pytest.approx(gripper.open_gap_mm, abs=0.3)
    gripper.command_gap(-500.0)
    assert _settle(gripper, clock) == pytest.approx(gripper.min_gap_mm, abs=0.3)
    with pytest.raises(ConfigurationError):
        gripper.command_gap(float("nan"))


def test_one_control_step_is_one_sync_write_and_one_sync_read(make_gripper, bus: DynamixelBusEmulator, clock):
    gripper = make_gripper()
    gripper.command_gap(40.0)  # the first move also arms the watchdog
    gripper.read_gap_mm()
    before = bus.stats()
    gripper.command_gap(30.0)
    gripper.read_gap_mm()
    after = bus.stats()
    assert after["instructions"] - before["instructions"] == 2
    assert after["instruction_sync_write"] - before["instruction_sync_write"] == 1
    assert after["instruction_sync_read"] - before["instruction_sync_read"] == 1
    gripper.read_gap_mm()
    assert bus.stats()["instructions"] - after["instructions"] == 1


def test_stats_report_present_current_and_counters(make_gripper, clock: FakeClock) -> None:
    gripper = make_gripper()
    gripper.command_gap(80.0)
    gripper.read_gap_mm()
    clock.advance(0.05)
    gripper.read_gap_mm()
    stats = gripper.stats()
    for key in ("retries", "timeouts", "crc_errors", "dropped_bytes", "last_error", "transactions"):
        assert key in stats
    assert stats["present_current_ma_left"] != 0 and stats["present_velocity_rpm_left"] > 0
    assert stats["present_velocity_rpm_right"] < 0  # the right servo opens toward lower counts
    assert stats["retries"] == 0 and stats["watchdog_armed"] == 1


# ----------------------------------------------------------------------------------------- faults, retries


def test_a_dropped_reply_is_retried_and_counted(make_gripper, bus: DynamixelBusEmulator) -> None:
    gripper = make_gripper()
    bus.inject_drop(next_n_replies=1)
    assert gripper.read_gap_mm() == pytest.approx(-9.5)
    stats = gripper.stats()
    assert stats["retries"] == 1 and stats["timeouts"] == 0


def test_a_corrupted_reply_is_retried_and_counted(make_gripper, bus: DynamixelBusEmulator) -> None:
    gripper = make_gripper()
    bus.inject_corruption(next_n_replies=1, offset=-1)
    assert gripper.read_gap_mm() == pytest.approx(-9.5)
    stats = gripper.stats()
    assert stats["retries"] == 1 and stats["crc_errors"] == 1


def test_lost_bytes_are_recovered(make_gripper, bus: DynamixelBusEmulator) -> None:
    gripper = make_gripper()
    bus.inject_drop(next_n_bytes=4)
    assert gripper.read_gap_mm() == pytest.approx(-9.5)
    assert gripper.stats()["retries"] == 1 and gripper.stats()["dropped_bytes"] > 0


def test_random_noise_on_the_line_is_ridden_out(make_gripper, bus: DynamixelBusEmulator, clock: FakeClock) -> None:
    gripper = make_gripper(retries=6)
    bus.inject_corruption(0.1)
    bus.inject_drop(0.05)
    gripper.command_gap(60.0)
    _settle(gripper, clock, 2.0)
    bus.clear_faults()
    assert _settle(gripper, clock) == pytest.approx(60.0, abs=0.3)
    stats = gripper.stats()
    assert stats["retries"] > 0 and stats["timeouts"] == 0


def test_a_servo_that_stops_answering_is_a_timeout(make_gripper, bus: DynamixelBusEmulator) -> None:
    gripper = make_gripper(retries=2)
    bus.stop_answering(2)
    with pytest.raises(DeviceTimeoutError, match="servo 2") as caught:
        gripper.read_gap_mm()
    assert caught.value.hint
    stats = gripper.stats()
    assert stats["timeouts"] == 1 and stats["retries"] == 2 and "servo 2" in str(stats["last_error"])
    bus.stop_answering(2, False)
    assert gripper.read_gap_mm() == pytest.approx(-9.5)


def test_an_overload_is_a_fault_with_torque_off(make_gripper, bus: DynamixelBusEmulator, clock: FakeClock) -> None:
    gripper = make_gripper()
    gripper.command_gap(40.0)
    bus.hardware_fault(2, ["overload"])
    with pytest.raises(DeviceFaultError) as caught:
        gripper.read_gap_mm()
    assert caught.value.bits == ["overload"]
    assert "servo 2" in str(caught.value) and "torque is off" in str(caught.value)
    assert "reboot" in caught.value.hint
    assert bus.register(1, "torque_enable") == 0 and bus.register(2, "torque_enable") == 0
    assert bus.register(2, "hardware_error_status") == 0b100000  # no reboot unless asked
    with pytest.raises(DeviceFaultError):
        gripper.read_gap_mm()
    gripper.reboot()
    assert bus.register(2, "hardware_error_status") == 0 and bus.register(2, "torque_enable") == 1
    assert bus.register(2, "operating_mode") == 5
    gripper.command_gap(40.0)
    assert _settle(gripper, clock) == pytest.approx(40.0, abs=0.3)


def test_reboot_on_fault_reboots_but_still_reports(make_gripper, bus: DynamixelBusEmulator) -> None:
    gripper = make_gripper(reboot_on_fault=True)
    bus.hardware_fault(1, ["overheating"])
    with pytest.raises(DeviceFaultError) as caught:
        gripper.read_gap_mm()
    assert caught.value.bits == ["overheating"] and "rebooted" in str(caught.value)
    assert bus.register(1, "hardware_error_status") == 0 and bus.register(1, "torque_enable") == 1
    assert gripper.read_gap_mm() == pytest.approx(-9.5)


def test_a_fault_latched_before_open_is_reported(make_gripper, bus: DynamixelBusEmulator) -> None:
    bus.hardware_fault(1, ["input_voltage"])
    with pytest.raises(DeviceFaultError) as caught:
        make_gripper()
    assert caught.value.bits == ["input_voltage"] and "12 V" in caught.value.hint


def test_watchdog_expiry_is_a_fault(make_gripper, bus: DynamixelBusEmulator, clock: FakeClock) -> None:
    gripper = make_gripper(watchdog_ms=100)
    gripper.command_gap(60.0)
    _settle(gripper, clock, 0.1)
    assert bus.register(1, "bus_watchdog") == 5
    clock.advance(0.5)  # the host stalls
    with pytest.raises(DeviceFaultError, match="bus watchdog expired") as caught:
        gripper.read_gap_mm()
    assert caught.value.bits == ["bus_watchdog"] and "watchdog_ms" in caught.value.hint
    assert bus.register(1, "bus_watchdog") == -1
    gripper.clear_watchdog()
    gripper.command_gap(60.0)
    assert _settle(gripper, clock, 3.0) == pytest.approx(60.0, abs=0.3)  # moving again
    assert bus.register(1, "bus_watchdog") == 5  # and watched again


def test_watchdog_is_disarmed_when_fully_open(make_gripper, bus: DynamixelBusEmulator, clock: FakeClock) -> None:
    gripper = make_gripper()
    gripper.command_gap(gripper.open_gap_mm)
    assert gripper.stats()["watchdog_armed"] == 1
    _settle(gripper, clock, 2.0)
    assert gripper.stats()["watchdog_armed"] == 0
    assert _eventually(lambda: bus.register(1, "bus_watchdog") == 0 and bus.register(2, "bus_watchdog") == 0)
    clock.advance(5.0)
    assert gripper.read_gap_mm() == pytest.approx(gripper.open_gap_mm, abs=0.3)  # a long idle is fine when open


def test_watchdog_zero_disables_it(make_gripper, bus: DynamixelBusEmulator, clock: FakeClock) -> None:
    gripper = make_gripper(watchdog_ms=0)
    gripper.command_gap(30.0)
    gripper.read_gap_mm()
    clock.advance(2.0)
    assert gripper.read_gap_mm() == pytest.approx(30.0, abs=0.3)
    assert bus.register(1, "bus_watchdog") == 0


def test_eeprom_write_with_torque_on_is_refused(make_gripper, bus: DynamixelBusEmulator) -> None:
    gripper = make_gripper()
    with pytest.raises(DeviceError, match="access error") as caught:
        gripper.write_register(1, "operating_mode", 3)
    assert "torque off" in caught.value.hint
    assert bus.register(1, "operating_mode") == 5
    gripper.write_register(1, "torque_enable", 0)
    gripper.write_register(1, "led", 1)
    assert gripper.read_register(1, "led") == 1


# ------------------------------------------------------------------------------------------------- shutdown


def test_shutdown_turns_torque_off_and_is_safe_twice(make_gripper, bus: DynamixelBusEmulator) -> None:
    gripper = make_gripper()
    gripper.command_gap(50.0)
    gripper.shutdown()
    gripper.shutdown()
    assert _eventually(lambda: bus.register(1, "torque_enable") == 0 and bus.register(2, "torque_enable") == 0)
    # The watchdog-off packet follows the torque-off one; the emulator may not have taken it in yet on a busy host.
    assert _eventually(lambda: bus.register(1, "bus_watchdog") == 0)
    with pytest.raises(DeviceError, match="shut down"):
        gripper.read_gap_mm()


def test_shutdown_after_the_bus_is_gone_only_logs(make_gripper, bus: DynamixelBusEmulator, caplog) -> None:
    gripper = make_gripper()
    gripper._port.close()  # the port went away under the driver
    with caplog.at_level(logging.ERROR):
        gripper.shutdown()
    assert "torque off" in caplog.text


def test_an_expiry_the_driver_did_not_cause_is_seen_within_a_period(bus: DynamixelBusEmulator, clock: FakeClock):
    host_clock = FakeClock()  # the servos' time and the host's differ (an emulated rig on simulated time)
    gripper = LegatoGripper(LegatoSettings(port=bus.port, timeout_s=0.03), force_limit_n=10.0, clock=host_clock)
    try:
        gripper.command_gap(60.0)
        gripper.read_gap_mm()
        clock.advance(1.0)  # only the servos' clock jumps: it expires
        with pytest.raises(DeviceFaultError, match="bus watchdog expired"):
            for _ in range(10):  # the host keeps a 20 ms loop, never silent for long
                host_clock.advance(0.02)
                gripper.read_gap_mm()
    finally:
        gripper.shutdown()
