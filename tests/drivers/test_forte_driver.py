"""The FORTE driver against the emulated board over a real pseudo-terminal: forces, zero, slip, a stalled stream,
corrupt and dropped bytes, the ESP32's reset banner, a vanished port, lockstep with a coupled board, shutdown."""

from __future__ import annotations

import threading
import time

import pytest

from forcepool.drivers.forte import ForteSettings, open_forte_fingers
from forcepool.protocols.errors import ConfigurationError, DeviceError, DeviceTimeoutError
from forcepool.sim.forte_emulator import ForteBoardEmulator

FORCE_TOLERANCE_N = 0.03


def wait_until(predicate, timeout_s=2.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return False


@pytest.fixture
def board():
    emulator = ForteBoardEmulator(seed=1)
    try:
        yield emulator
    finally:
        emulator.close()


@pytest.fixture
def fingers(board):
    driver = open_forte_fingers(port=board.port, calibration=board.calibration())
    try:
        yield driver
    finally:
        driver.shutdown()


def settle(driver, seconds=0.3):
    target = driver.samples_seen + int(seconds * 2000 * 0.8)
    assert driver.wait_for_samples(target, seconds * 5)


def test_forces_after_zeroing(board, fingers):
    settle(fingers)
    fingers.zero()
    assert fingers.read().finger_forces_n == pytest.approx((0.0, 0.0), abs=FORCE_TOLERANCE_N)
    board.set_load((0.5, 1.5))
    settle(fingers, 0.05)
    reading = fingers.read()
    assert reading.finger_forces_n == pytest.approx((0.5, 1.5), abs=FORCE_TOLERANCE_N)
    assert not reading.slip
    stats = fingers.stats()
    assert stats["samples"] > 500 and stats["dropped_lines"] == 0 and stats["last_error"] == ""
    assert 1000 < stats["rate_hz"] < 4000  # the stream's rate by its timestamps, loosely


def test_zero_takes_the_current_load_as_baseline(board, fingers):
    board.set_load((0.4, 0.4))
    settle(fingers)
    fingers.zero()
    board.set_load((0.9, 0.4))
    settle(fingers, 0.05)
    assert fingers.read().finger_forces_n == pytest.approx((0.5, 0.0), abs=FORCE_TOLERANCE_N)


def test_slip_vibration_is_flagged_and_no_slip_without_it(board, fingers):
    board.set_load((1.0, 1.0))
    settle(fingers, 0.5)
    assert not fingers.read().slip
    board.set_load((1.0, 1.0), slipping=True)
    assert wait_until(lambda: fingers.read().slip, 2.0)


def test_a_stalled_stream_is_a_timeout_within_the_stale_timeout(board, fingers):
    settle(fingers, 0.1)
    fingers.read()
    board.stall()
    stalled_at = time.monotonic()
    with pytest.raises(DeviceTimeoutError) as caught:
        deadline = stalled_at + 2.0
        while time.monotonic() < deadline:
            fingers.read()
            time.sleep(0.002)
    elapsed = time.monotonic() - stalled_at
    assert elapsed < 0.1 + 0.9  # the 100 ms bound, with a wide margin: a loaded machine delays the reading loop
    assert "replug" in caught.value.hint
    board.resume()
    assert wait_until(lambda: _reads(fingers))


def _reads(driver):
    try:
        driver.read()
    except DeviceTimeoutError:
        return False
    return True


def test_corrupt_and_dropped_bytes_are_counted_and_survived(board, fingers):
    settle(fingers, 0.1)
    fingers.zero()
    board.set_load((1.0, 0.5))
    board.set_faults(drop_byte_rate=0.002, corrupt_byte_rate=0.002)
    settle(fingers, 0.3)
    board.set_faults()
    settle(fingers, 0.05)
    stats = fingers.stats()
    assert stats["dropped_lines"] > 10
    assert fingers.read().finger_forces_n == pytest.approx((1.0, 0.5), abs=FORCE_TOLERANCE_N)


def test_overlong_garbage_and_the_reset_banner_are_survived(board, fingers):
    settle(fingers, 0.1)
    before = fingers.stats()["dropped_lines"]
    board.inject_garbage(2000)
    board.inject_reset()
    settle(fingers, 0.1)
    stats = fingers.stats()
    assert stats["dropped_overlong"] >= 1
    assert stats["dropped_lines"] >= before + 5
    assert _reads(fingers)


def test_the_boot_banner_on_open_is_survived():
    with ForteBoardEmulator(seed=2, reset_on_start=True) as emulator:
        emulator.set_load((0.2, 0.2))
        driver = open_forte_fingers(port=emulator.port, calibration=emulator.calibration())
        try:
            settle(driver, 0.1)
            assert _reads(driver)
        finally:
            driver.shutdown()


def test_no_valid_line_on_open_is_a_timeout_with_a_hint(board):
    board.stall()
    with pytest.raises(DeviceTimeoutError) as caught:
        open_forte_fingers(port=board.port, calibration=board.calibration(), open_timeout_s=0.2)
    assert "replug" in caught.value.hint


def test_a_vanished_port_is_a_device_error_on_the_next_read():
    emulator = ForteBoardEmulator(seed=3)
    driver = open_forte_fingers(port=emulator.port, calibration=emulator.calibration())
    try:
        settle(driver, 0.05)
        emulator.close()
        assert wait_until(lambda: driver.stats()["last_error"] != "")
        with pytest.raises(DeviceError):
            driver.read()
    finally:
        driver.shutdown()
        emulator.close()


def test_shutdown_twice_and_read_after_shutdown(board):
    driver = open_forte_fingers(port=board.port, calibration=board.calibration())
    driver.shutdown()
    driver.shutdown()
    with pytest.raises(DeviceError):
        driver.read()


def test_no_such_port_is_a_device_error():
    with pytest.raises(DeviceError, match="no device"):
        open_forte_fingers(port="/dev/nonexistent-forte")


def test_settings():
    settings = ForteSettings.from_settings({"port": "/dev/x", "slip_threshold": 3.0, "smoothing": "kalman"})
    assert settings.pipeline.slip_threshold == 3.0 and settings.pipeline.smoothing == "kalman"
    with pytest.raises(ConfigurationError, match="unknown setting 'bad_key'.*stale_timeout_s"):
        ForteSettings.from_settings({"port": "/dev/x", "bad_key": 1})
    with pytest.raises(ConfigurationError, match="port"):
        ForteSettings.from_settings({"baud": 115200})
    with pytest.raises(ConfigurationError, match="smoothing"):
        ForteSettings.from_settings({"port": "/dev/x", "smoothing": "heavy"})
    with pytest.raises(ConfigurationError, match="no such calibration file"):
        open_forte_fingers(port="/dev/x", calibration="/nonexistent/cal.json")


def test_info_names_the_port_and_calibration(board, fingers):
    info = fingers.info()
    assert info.kind == "tactile" and info.backend == "forte"
    assert info.details["port"] == board.port


# -- coupled: the emulated rig's lockstep ---------------------------------------------------------------------------


@pytest.fixture
def coupled():
    board = ForteBoardEmulator(seed=4, mode="coupled")
    clock = {"t": 0.0}
    result = {}

    def opener():
        result["driver"] = open_forte_fingers(
            port=board.port, clock=lambda: clock["t"], calibration=board.calibration()
        )

    thread = threading.Thread(target=opener)
    thread.start()
    while thread.is_alive():
        board.advance(0.002, (0.0, 0.0), False)
        thread.join(0.002)
    driver = result["driver"]

    def step(forces, slipping=False):
        seen = driver.samples_seen
        clock["t"] += 0.002
        sent = board.advance(0.002, forces, slipping)
        assert sent == 4
        assert driver.wait_for_samples(seen + sent, 2.0)
        return driver.read()

    try:
        yield board, driver, step, clock
    finally:
        driver.shutdown()
        board.close()


def test_coupled_lockstep_and_slip_latency_in_simulated_time(coupled):
    board, driver, step, clock = coupled
    for _ in range(300):
        reading = step((1.0, 1.0))
        assert not reading.slip
    driver.zero()
    onset = clock["t"]
    for _ in range(100):
        reading = step((1.0, 1.0), slipping=True)
        if reading.slip:
            break
    assert reading.slip
    assert reading.t_s - onset < 0.1
    # A tightening (2 mm, +0.125 N per finger over 20 ms) while no longer slipping: the flag ends, none after.
    for _ in range(100):
        step((1.0, 1.0))
    for i in range(300):
        force = 1.0 + 0.125 * min(1.0, (i + 1) / 10)
        assert not step((force, force)).slip
    assert driver.read().finger_forces_n == pytest.approx((0.125, 0.125), abs=FORCE_TOLERANCE_N)


def test_coupled_stall_counts_nothing_and_times_out(coupled):
    board, driver, step, clock = coupled
    step((0.0, 0.0))
    board.stall()
    # Lines written before the stall may still be in the pseudo-terminal on a loaded host: count once they are in.
    seen = driver.samples_seen
    while driver.wait_for_samples(seen + 1, 0.2):
        seen = driver.samples_seen
    assert board.advance(0.002, (0.0, 0.0), False) == 0
    assert not driver.wait_for_samples(seen + 1, 0.05)
    # Stalls are timed on the driver's clock (here the coupled rig's simulated time): a slow host is no stall...
    time.sleep(0.15)
    driver.read()
    # ...but 150 ms of rig time without a sample is.
    clock["t"] += 0.15
    with pytest.raises(DeviceTimeoutError):
        driver.read()
