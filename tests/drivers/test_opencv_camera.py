"""The OpenCV camera, against short real video files written with cv2.VideoWriter (no mock)."""

from __future__ import annotations

import threading
from pathlib import Path

import cv2
import numpy as np
import pytest

from forcepool.drivers.opencv_camera import OpenCvCamera, OpenCvCameraSettings, open_opencv_camera
from forcepool.protocols.errors import ConfigurationError, DeviceError, DeviceTimeoutError

# Frame colours as RGB; MJPG is lossy, so colours are compared with a tolerance.
RED = (255, 0, 0)
GREEN = (0, 255, 0)
BLUE = (0, 0, 255)
COLOURS_RGB = [RED, GREEN, BLUE]
TOLERANCE = 12


def write_video(path: Path, colours_rgb: list[tuple[int, int, int]], size_px: tuple[int, int] = (640, 480)) -> Path:
    """Write one solid-colour frame per entry of colours_rgb into an MJPG .avi of size_px (width, height)."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, size_px)
    assert writer.isOpened()
    for red, green, blue in colours_rgb:
        frame = np.zeros((size_px[1], size_px[0], 3), dtype=np.uint8)
        frame[:] = (blue, green, red)  # OpenCV writes BGR
        writer.write(frame)
    writer.release()
    return path


def mean_rgb(image: np.ndarray) -> np.ndarray:
    return image.reshape(-1, 3).mean(axis=0)


def assert_colour(image: np.ndarray, rgb: tuple[int, int, int]) -> None:
    assert np.all(np.abs(mean_rgb(image) - np.array(rgb)) < TOLERANCE), (mean_rgb(image), rgb)


@pytest.fixture
def video(tmp_path: Path) -> Path:
    return write_video(tmp_path / "colours.avi", COLOURS_RGB)


def test_capture_returns_rgb_frames_in_order(video: Path) -> None:
    camera = open_opencv_camera(source=str(video))
    try:
        for colour in COLOURS_RGB:
            image = camera.capture()
            assert image.shape == (480, 640, 3)
            assert image.dtype == np.uint8
            assert_colour(image, colour)
        assert camera.stats()["frames_captured"] == 3
    finally:
        camera.shutdown()


def test_loop_replays_the_file(video: Path) -> None:
    camera = open_opencv_camera(source=str(video), loop=True)
    try:
        seen = [camera.capture() for _ in range(7)]
        for index, image in enumerate(seen):
            assert_colour(image, COLOURS_RGB[index % 3])
        assert camera.stats()["loops"] == 2
    finally:
        camera.shutdown()


def test_end_of_file_without_loop_is_a_device_error(video: Path) -> None:
    camera = open_opencv_camera(source=str(video))
    try:
        for _ in COLOURS_RGB:
            camera.capture()
        with pytest.raises(DeviceError, match="no more frames") as caught:
            camera.capture()
        assert "loop" in (caught.value.hint or "")
        assert not isinstance(caught.value, DeviceTimeoutError)
    finally:
        camera.shutdown()


def test_warmup_frames_are_discarded(video: Path) -> None:
    camera = open_opencv_camera(source=str(video), warmup_frames=2)
    try:
        assert_colour(camera.capture(), BLUE)
        assert camera.stats()["warmup_frames_discarded"] == 2
    finally:
        camera.shutdown()


def test_a_larger_source_of_the_same_aspect_is_resized(tmp_path: Path) -> None:
    path = write_video(tmp_path / "big.avi", [GREEN], size_px=(1280, 960))
    camera = open_opencv_camera(source=str(path))
    try:
        image = camera.capture()
        assert image.shape == (480, 640, 3)
        assert_colour(image, GREEN)
        assert camera.stats()["resized"] == 1
        assert camera.info().details["source_size_px"] == "1280x960"
    finally:
        camera.shutdown()


def test_a_source_of_another_aspect_is_refused(tmp_path: Path) -> None:
    path = write_video(tmp_path / "wide.avi", [GREEN], size_px=(640, 360))
    with pytest.raises(DeviceError, match="aspect ratio") as caught:
        open_opencv_camera(source=str(path))
    assert "width_px" in (caught.value.hint or "")


def test_requested_size_other_than_640x480(tmp_path: Path) -> None:
    path = write_video(tmp_path / "small.avi", [RED], size_px=(320, 240))
    camera = open_opencv_camera(source=str(path), width_px=320, height_px=240)
    try:
        assert camera.capture().shape == (240, 320, 3)
    finally:
        camera.shutdown()


def test_missing_file_is_a_device_error(tmp_path: Path) -> None:
    with pytest.raises(DeviceError, match="no such video file"):
        open_opencv_camera(source=str(tmp_path / "absent.avi"))


def test_undecodable_file_is_a_device_error(tmp_path: Path) -> None:
    path = tmp_path / "noise.avi"
    path.write_bytes(b"not a video at all" * 100)
    with pytest.raises(DeviceError) as caught:
        open_opencv_camera(source=str(path))
    assert caught.value.hint


def test_missing_device_names_the_node_and_hints() -> None:
    with pytest.raises(DeviceError) as caught:
        open_opencv_camera(source="/dev/video-forcepool-absent")
    assert "/dev/video-forcepool-absent" in str(caught.value)
    assert "v4l2-ctl" in (caught.value.hint or "")


def test_device_index_without_a_device_is_a_device_error() -> None:
    with pytest.raises(DeviceError) as caught:
        open_opencv_camera(source=63, warmup_frames=0)
    assert caught.value.hint


def test_a_read_that_times_out_is_a_device_timeout(video: Path) -> None:
    """A backend stuck inside read() (injected: a real file never blocks) is bounded by frame_timeout_s."""
    camera = open_opencv_camera(source=str(video), frame_timeout_s=0.05)
    try:
        release = threading.Event()
        original = camera._read_once

        def blocked_read() -> tuple[bool, np.ndarray | None]:
            release.wait(5)
            return original()

        camera._read_once = blocked_read  # type: ignore[method-assign]  # a backend stuck in read()
        with pytest.raises(DeviceTimeoutError, match="no frame within"):
            camera.capture()
        with pytest.raises(DeviceTimeoutError, match="still blocked"):
            camera.capture()
        assert isinstance(DeviceTimeoutError("x"), TimeoutError)
        release.set()
        assert camera.stats()["timeouts"] == 2
    finally:
        camera.shutdown()


def test_unknown_setting_names_it_and_lists_known_keys() -> None:
    with pytest.raises(ConfigurationError) as caught:
        OpenCvCameraSettings.from_settings({"source": 0, "widht_px": 640})
    message = str(caught.value)
    assert "'widht_px'" in message
    for key in ("source", "width_px", "height_px", "warmup_frames", "frame_timeout_s", "loop"):
        assert key in message


@pytest.mark.parametrize(
    "settings",
    [
        {"width_px": 0},
        {"height_px": -1},
        {"frame_timeout_s": 0},
        {"warmup_frames": -1},
        {"loop": "yes"},
        {"source": ""},
    ],
)
def test_bad_values_are_configuration_errors(settings: dict[str, object]) -> None:
    with pytest.raises(ConfigurationError):
        OpenCvCameraSettings.from_settings(settings)


def test_info_and_stats(video: Path) -> None:
    camera = open_opencv_camera(source=str(video), loop=True)
    try:
        info = camera.info()
        assert info.kind == "camera"
        assert info.backend == "opencv"
        assert info.details["source"] == str(video)
        assert info.details["loop"] == "true"
        assert set(camera.stats()) >= {"frames_captured", "timeouts", "loops", "last_error"}
    finally:
        camera.shutdown()


def test_shutdown_is_safe_twice_and_capture_after_it_fails(video: Path) -> None:
    camera = open_opencv_camera(source=str(video))
    assert isinstance(camera, OpenCvCamera)
    camera.shutdown()
    camera.shutdown()
    with pytest.raises(DeviceError, match="after shutdown"):
        camera.capture()
