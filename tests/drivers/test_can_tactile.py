"""The CAN tactile driver on python-can's virtual bus: a second bus in the test sends the frames."""

from __future__ import annotations

import itertools
import threading
import time

import can
import numpy as np
import pytest

from forcepool.drivers.can_tactile import CanTactileSettings, open_can_tactile
from forcepool.drivers.finger_calibration import FingerCalibration, FingerModel
from forcepool.protocols.errors import ConfigurationError, DeviceError, DeviceTimeoutError

GAINS = np.array([0.20, 0.16, 0.12, 0.19, 0.15, 0.13])
BASE = np.array([1.0, 1.0, 1.1, 0.9, 1.0, 1.0])
_channels = itertools.count()


def calibration():
    models = [FingerModel(tuple(g / np.sum(g**2))) for g in (GAINS[:3], GAINS[3:])]
    return FingerCalibration(models[0], models[1])


class Sender:
    """A thread on a second virtual bus sending the frames of the current load at about 2 kHz."""

    def __init__(self, settings: CanTactileSettings) -> None:
        self.settings = settings
        self.bus = can.Bus(interface="virtual", channel=settings.channel)
        self.forces = (0.0, 0.0)
        self.paused = threading.Event()
        self.stop = threading.Event()
        self.extra: list[can.Message] = []
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def run(self):
        while not self.stop.is_set():
            if not self.paused.is_set():
                while self.extra:
                    self.bus.send(self.extra.pop(0))
                values = BASE + GAINS * np.repeat(self.forces, 3)
                for _ in range(4):
                    for message in self.settings.messages(values):
                        self.bus.send(message)
            time.sleep(0.002)

    def close(self):
        self.stop.set()
        self.thread.join()
        self.bus.shutdown()


@pytest.fixture(
    params=[
        {},
        {"arbitration_ids": [0x200], "value_bytes": 1, "scale": 0.01, "channel_order": [6, 5, 4, 3, 2, 1]},
        {"arbitration_ids": [0x10, 0x11, 0x12], "value_bytes": 4, "signed": True, "byte_order": "big", "offset": -1.0},
    ],
    ids=["two-frames-u16-le", "one-frame-u8-reversed", "three-frames-i32-be"],
)
def layout(request):
    return {"scale": 1e-4, **request.param}


@pytest.fixture
def rig(layout):
    channel = f"forcepool-test-{next(_channels)}"
    settings = {"interface": "virtual", "channel": channel, **layout}
    sender = Sender(CanTactileSettings.from_settings(settings))
    driver = open_can_tactile(calibration=calibration(), **settings)
    try:
        yield sender, driver
    finally:
        driver.shutdown()
        sender.close()


def settle(driver, samples=200):
    assert driver.wait_for_samples(driver.samples_seen + samples, 5.0)


def test_forces_after_zeroing(rig, layout):
    sender, driver = rig
    settle(driver, 600)
    driver.zero()
    sender.forces = (0.5, 1.0)
    settle(driver, 100)
    tolerance = 0.1 if layout.get("value_bytes") == 1 else 0.01  # 8-bit values at 0.01 are coarse
    assert driver.read().finger_forces_n == pytest.approx((0.5, 1.0), abs=tolerance)
    stats = driver.stats()
    assert stats["samples"] > 600 and stats["bus_errors"] == 0


def test_stale_stream_is_a_timeout(rig):
    sender, driver = rig
    settle(driver)
    sender.paused.set()
    time.sleep(0.25)
    with pytest.raises(DeviceTimeoutError):
        driver.read()
    sender.paused.clear()
    settle(driver)
    driver.read()


def test_error_frames_are_counted_and_bus_off_is_a_device_error(rig):
    sender, driver = rig
    settle(driver)
    sender.extra.append(can.Message(arbitration_id=0x04, is_error_frame=True))  # controller problem
    settle(driver)
    assert driver.stats()["bus_errors"] == 1
    driver.read()
    sender.extra.append(can.Message(arbitration_id=0x40, is_error_frame=True))  # bus-off
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline and not driver.stats()["last_error"].startswith("DeviceError"):
        time.sleep(0.01)
    with pytest.raises(DeviceError, match="bus-off"):
        driver.read()


def test_wrong_length_frames_are_dropped(rig, layout):
    sender, driver = rig
    settle(driver)
    first_id = (layout.get("arbitration_ids") or [0x100])[0]
    sender.extra.append(can.Message(arbitration_id=first_id, data=b"\x01"))
    sender.extra.append(can.Message(arbitration_id=0x7FF, data=b"\x01\x02"))  # another device: ignored
    settle(driver)
    assert driver.stats()["dropped_lines"] == 1


def test_no_frames_on_open_is_a_timeout():
    with pytest.raises(DeviceTimeoutError):
        open_can_tactile(interface="virtual", channel="forcepool-silent", open_timeout_s=0.1, calibration=calibration())


def test_settings_errors():
    with pytest.raises(ConfigurationError, match="unknown setting 'bitrat'"):
        CanTactileSettings.from_settings({"bitrat": 500000})
    with pytest.raises(ConfigurationError, match="arbitration_ids"):
        CanTactileSettings.from_settings({"arbitration_ids": [1, 2, 3, 4]})
    with pytest.raises(ConfigurationError, match="channel_order"):
        CanTactileSettings.from_settings({"channel_order": [1, 1, 2, 3, 4, 5]})
    with pytest.raises(ConfigurationError, match="value_bytes"):
        CanTactileSettings.from_settings({"value_bytes": 3})
    with pytest.raises(DeviceError, match="cannot open"):
        open_can_tactile(interface="no-such-interface", channel="x")
