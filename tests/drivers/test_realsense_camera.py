"""The RealSense camera against a fake pyrealsense2 (no camera and no pyrealsense2 run here)."""

from __future__ import annotations

import sys
import types
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

from forcepool.drivers.realsense_camera import RealSenseCameraSettings, open_realsense_camera
from forcepool.protocols.errors import ConfigurationError, DeviceError, DeviceTimeoutError

FAST = {"reset_wait_s": 0.0}  # no wall-clock wait after a (fake) hardware reset


@dataclass
class FakeDevice:
    """One camera as the fake library lists it; ``answers`` is whether its stream starts and delivers frames."""

    serial: str
    usb_type: str = "3.2"
    answers: bool = True
    resets: int = 0

    def supports(self, what: str) -> bool:
        return True

    def get_info(self, what: str) -> str:
        return {
            "name": "Intel RealSense D435I",
            "serial_number": self.serial,
            "firmware_version": "5.16.0.1",
            "usb_type_descriptor": self.usb_type,
        }[what]

    def hardware_reset(self) -> None:
        self.resets += 1
        self.answers = self.world.reset_fixes

    world: Any = None


@dataclass
class FakeRealSense:
    """The fake library's world: the devices it lists, how streams behave, and what was called.

    Frame n (counting from 0 after each start) is solid BGR (n % 256, 100, 200), so a test can tell which one
    capture() returned. ``frames_available`` ends the stream after that many frames (try_wait_for_frames then
    returns False, as the real one does on a timeout). ``start_error`` is raised by pipeline.start().
    """

    devices: list[FakeDevice] = field(default_factory=lambda: [FakeDevice("123456789")])
    start_error: str | None = None
    reset_fixes: bool = True
    frames_available: int | None = None
    frame_size_px: tuple[int, int] = (640, 480)
    streams: list[tuple[Any, ...]] = field(default_factory=list)
    enabled_devices: list[str] = field(default_factory=list)
    starts: int = 0
    stops: int = 0
    waits_ms: list[int] = field(default_factory=list)
    frames_served: int = 0


class _Frame:
    def __init__(self, data: np.ndarray) -> None:
        self._data = data

    def get_data(self) -> np.ndarray:
        return self._data

    def __bool__(self) -> bool:
        return True


class _Frameset:
    def __init__(self, color: _Frame) -> None:
        self._color = color

    def get_color_frame(self) -> _Frame:
        return self._color


def make_fake_pyrealsense2(world: FakeRealSense) -> types.ModuleType:
    """A stand-in for pyrealsense2 at the library's API boundary: context, device, config, pipeline and enums."""
    rs = types.ModuleType("pyrealsense2")
    rs.camera_info = types.SimpleNamespace(
        name="name",
        serial_number="serial_number",
        firmware_version="firmware_version",
        usb_type_descriptor="usb_type_descriptor",
    )
    rs.stream = types.SimpleNamespace(color="color", depth="depth")
    rs.format = types.SimpleNamespace(bgr8="bgr8", rgb8="rgb8")

    class context:  # noqa: N801 - the library's spelling
        def query_devices(self) -> list[FakeDevice]:
            return list(world.devices)

    class config:  # noqa: N801
        def __init__(self) -> None:
            self.serial: str | None = None

        def enable_device(self, serial: str) -> None:
            self.serial = serial
            world.enabled_devices.append(serial)

        def enable_stream(self, stream: str, width: int, height: int, fmt: str, fps: int) -> None:
            world.streams.append((stream, width, height, fmt, fps))

    class pipeline:  # noqa: N801
        def __init__(self, ctx: context | None = None) -> None:
            self.device: FakeDevice | None = None
            self.frame_index = 0

        def start(self, cfg: config) -> object:
            if world.start_error is not None:
                raise RuntimeError(world.start_error)
            device = next(d for d in world.devices if cfg.serial in (None, d.serial))
            if not device.answers:
                raise RuntimeError("No device connected")
            world.starts += 1
            self.device = device
            self.frame_index = 0
            return object()

        def try_wait_for_frames(self, timeout_ms: int = 5000) -> tuple[bool, _Frameset | None]:
            world.waits_ms.append(timeout_ms)
            if self.device is None:
                raise RuntimeError("wait_for_frames cannot be called before start()")
            if world.frames_available is not None and world.frames_served >= world.frames_available:
                return False, None
            width, height = world.frame_size_px
            data = np.empty((height, width, 3), dtype=np.uint8)
            data[:] = (self.frame_index % 256, 100, 200)
            self.frame_index += 1
            world.frames_served += 1
            return True, _Frameset(_Frame(data))

        def stop(self) -> None:
            if self.device is None:
                raise RuntimeError("stop() cannot be called before start()")
            world.stops += 1
            self.device = None

    rs.context = context
    rs.config = config
    rs.pipeline = pipeline
    return rs


@pytest.fixture
def fake_rs(monkeypatch: pytest.MonkeyPatch) -> FakeRealSense:
    """Insert a fake ``pyrealsense2`` into sys.modules (this is a fake, not the vendor library) and return its world."""
    world = FakeRealSense()
    for device in world.devices:
        device.world = world
    monkeypatch.setitem(sys.modules, "pyrealsense2", make_fake_pyrealsense2(world))
    return world


def test_missing_library_says_which_extra_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)  # makes `import pyrealsense2` fail
    with pytest.raises(ConfigurationError) as caught:
        open_realsense_camera()
    assert "pip install 'forcepool[realsense]'" in str(caught.value)
    assert caught.value.hint == "pip install 'forcepool[realsense]'"


def test_colour_stream_at_640x480_bgr8_30fps_and_rgb_out(fake_rs: FakeRealSense) -> None:
    camera = open_realsense_camera(**FAST)
    try:
        assert fake_rs.streams == [("color", 640, 480, "bgr8", 30)]
        assert fake_rs.enabled_devices == ["123456789"]
        image = camera.capture()
        assert image.shape == (480, 640, 3)
        assert image.dtype == np.uint8
        assert image.flags["C_CONTIGUOUS"]
        # BGR (n, 100, 200) comes out as RGB (200, 100, n)
        assert tuple(image[0, 0][:2]) == (200, 100)
    finally:
        camera.shutdown()


def test_settle_frames_are_discarded(fake_rs: FakeRealSense) -> None:
    camera = open_realsense_camera(settle_frames=30, **FAST)
    try:
        image = camera.capture()
        # frame 0 proves the stream answers, frames 1..30 settle auto-exposure, capture() gets frame 31
        assert image[0, 0, 2] == 31
        assert camera.stats()["settle_frames_discarded"] == 30
        assert camera.stats()["frames_captured"] == 1
    finally:
        camera.shutdown()


def test_frame_timeout_is_a_device_timeout(fake_rs: FakeRealSense) -> None:
    camera = open_realsense_camera(settle_frames=2, frame_timeout_ms=250, **FAST)
    try:
        fake_rs.frames_available = fake_rs.frames_served  # the stream stops delivering
        with pytest.raises(DeviceTimeoutError, match="Frame didn't arrive within 250 ms") as caught:
            camera.capture()
        assert isinstance(caught.value, TimeoutError)
        assert caught.value.hint
        assert fake_rs.waits_ms[-1] == 250
        assert camera.stats()["timeouts"] == 1
        assert "Frame didn't arrive" in str(camera.stats()["last_error"])
    finally:
        camera.shutdown()


def test_timeout_while_settling_stops_the_pipeline(fake_rs: FakeRealSense) -> None:
    fake_rs.frames_available = 5
    with pytest.raises(DeviceTimeoutError):
        open_realsense_camera(settle_frames=30, **FAST)
    assert fake_rs.stops == fake_rs.starts == 1


def test_a_device_that_does_not_answer_is_reset_once_and_retried(fake_rs: FakeRealSense) -> None:
    device = fake_rs.devices[0]
    device.answers = False
    camera = open_realsense_camera(settle_frames=0, **FAST)
    try:
        assert device.resets == 1
        assert camera.stats()["hardware_resets"] == 1
        assert camera.capture().shape == (480, 640, 3)
    finally:
        camera.shutdown()


def test_no_frame_after_start_also_counts_as_not_answering(fake_rs: FakeRealSense) -> None:
    fake_rs.frames_available = 0
    fake_rs.reset_fixes = True

    def reset() -> None:
        fake_rs.devices[0].resets += 1
        fake_rs.frames_available = None  # the reset brings the stream back

    fake_rs.devices[0].hardware_reset = reset  # type: ignore[method-assign]
    camera = open_realsense_camera(settle_frames=1, **FAST)
    try:
        assert fake_rs.devices[0].resets == 1
        assert fake_rs.stops == 1  # the silent first pipeline was stopped before the reset
    finally:
        camera.shutdown()


def test_still_no_answer_after_the_reset_is_a_device_error(fake_rs: FakeRealSense) -> None:
    fake_rs.devices[0].answers = False
    fake_rs.reset_fixes = False
    with pytest.raises(DeviceError, match="after a hardware reset") as caught:
        open_realsense_camera(**FAST)
    assert fake_rs.devices[0].resets == 1  # exactly one reset, no loop
    assert "USB 3" in (caught.value.hint or "")
    assert "rs-enumerate-devices" in (caught.value.hint or "")


def test_no_device_found_is_a_device_error_with_a_hint(fake_rs: FakeRealSense) -> None:
    fake_rs.devices.clear()
    with pytest.raises(DeviceError, match="no RealSense device found") as caught:
        open_realsense_camera(**FAST)
    assert "USB 3" in (caught.value.hint or "")
    assert "rs-enumerate-devices" in (caught.value.hint or "")


def test_serial_picks_the_device_and_an_unknown_serial_lists_the_found_ones(fake_rs: FakeRealSense) -> None:
    other = FakeDevice("987654321", world=fake_rs)
    fake_rs.devices.append(other)
    camera = open_realsense_camera(serial="987654321", settle_frames=0, **FAST)
    try:
        assert fake_rs.enabled_devices == ["987654321"]
        assert camera.info().details["serial"] == "987654321"
    finally:
        camera.shutdown()
    with pytest.raises(DeviceError, match="123456789, 987654321"):
        open_realsense_camera(serial="555", **FAST)
    assert other.resets == 0 and fake_rs.devices[0].resets == 0


def test_couldnt_resolve_requests_is_a_clear_error_without_reset(fake_rs: FakeRealSense) -> None:
    fake_rs.start_error = "Couldn't resolve requests"
    fake_rs.devices[0].usb_type = "2.1"
    with pytest.raises(DeviceError, match="not available on its USB 2.1 link") as caught:
        open_realsense_camera(**FAST)
    assert "USB 3" in (caught.value.hint or "")
    assert fake_rs.devices[0].resets == 0


def test_usb_type_is_reported(fake_rs: FakeRealSense, caplog: pytest.LogCaptureFixture) -> None:
    fake_rs.devices[0].usb_type = "2.1"
    with caplog.at_level("INFO", logger="forcepool.drivers.realsense_camera"):
        camera = open_realsense_camera(settle_frames=0, **FAST)
    try:
        assert camera.stats()["usb_type"] == "2.1"
        assert camera.info().details["usb_type"] == "2.1"
        assert camera.info().backend == "realsense"
        assert "USB 2.1" in caplog.text
    finally:
        camera.shutdown()


def test_a_frame_of_the_wrong_shape_is_refused(fake_rs: FakeRealSense) -> None:
    camera = open_realsense_camera(settle_frames=0, **FAST)
    try:
        fake_rs.frame_size_px = (320, 240)
        with pytest.raises(DeviceError, match="expected"):
            camera.capture()
    finally:
        camera.shutdown()


def test_shutdown_stops_the_pipeline_once_and_is_safe_twice(fake_rs: FakeRealSense) -> None:
    camera = open_realsense_camera(settle_frames=0, **FAST)
    camera.shutdown()
    camera.shutdown()
    assert fake_rs.stops == 1
    with pytest.raises(DeviceError, match="after shutdown"):
        camera.capture()


def test_unknown_setting_names_it_and_lists_known_keys() -> None:
    with pytest.raises(ConfigurationError) as caught:
        RealSenseCameraSettings.from_settings({"serail": "123"})
    message = str(caught.value)
    assert "'serail'" in message
    for key in ("serial", "width_px", "height_px", "fps", "settle_frames", "frame_timeout_ms"):
        assert key in message


def test_settings_accept_a_numeric_serial_and_refuse_bad_values() -> None:
    assert RealSenseCameraSettings.from_settings({"serial": 123456789}).serial == "123456789"
    for bad in ({"fps": 0}, {"settle_frames": -1}, {"frame_timeout_ms": 0}, {"width_px": 1.5}):
        with pytest.raises(ConfigurationError):
            RealSenseCameraSettings.from_settings(bad)
