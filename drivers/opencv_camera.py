"""A camera through OpenCV's VideoCapture: a USB webcam, a V4L2 device path, or a video file replayed as a camera.

For a rig without a RealSense, or for anyone who wants to replay recorded pre-grasp images: a video file with
``loop = true`` serves its frames over and over, so a campaign can run against a recording.

What ``capture()`` returns: one (height_px, width_px, 3) uint8 RGB image (OpenCV delivers BGR; it is converted).
When the source delivers another size, the frame is resized (cv2.INTER_AREA) if its aspect ratio is the same as the
requested one (1280x960 to 640x480, for example); a source of another aspect ratio is refused when the camera
opens, because stretching the pre-grasp image would change what the predictor sees.

A read is bounded by ``frame_timeout_s`` whatever the backend does: it runs in a worker thread and the camera gives
up waiting after the timeout (DeviceTimeoutError). A read still blocked in the backend makes the next capture fail
at once rather than queue behind it.
"""

from __future__ import annotations

import concurrent.futures
import logging
import os
import sys
from pathlib import Path
from typing import Annotated, Any, ClassVar

import cv2
import numpy as np
from pydantic import Field

from forcepool.drivers.interfaces import Camera, DeviceInfo
from forcepool.protocols.errors import DeviceError, DeviceTimeoutError
from forcepool.protocols.validation import SettingsModel

_log = logging.getLogger(__name__)

VIDEO_GROUP_HINT = "add yourself to the video group (sudo usermod -aG video $USER), then log in again"
NO_CAMERA_HINT = (
    "check the cable; list the cameras with `v4l2-ctl --list-devices` (or ls /dev/video*) and set source to the "
    "right index or /dev/video path (a camera often has two nodes: the first one delivers images)"
)
ASPECT_TOLERANCE = 0.01
"""How far (relative) the source's aspect ratio may differ from the requested one before it is refused."""


class OpenCvCameraSettings(SettingsModel):
    """How to open an OpenCV camera; the keys are those a rig file gives under the camera.

    source: a device index (0), a device path (/dev/video0), a video file path, or a stream URL (rtsp://...).
    width_px, height_px: the image size capture() returns (and the mode asked of a live camera).
    warmup_frames: frames read and discarded at open while a live camera's auto-exposure settles; None means
        10 for a live camera and 0 for a video file or stream.
    frame_timeout_s: how long one read may take before capture() raises DeviceTimeoutError.
    loop: for a video file, start again at its first frame after its last one (a replay camera). Without it, the
        end of the file is a DeviceError.
    """

    what: ClassVar[str] = "opencv camera"

    source: int | Annotated[str, Field(min_length=1)] = 0
    width_px: int = Field(640, gt=0)
    height_px: int = Field(480, gt=0)
    warmup_frames: int | None = Field(None, ge=0)
    frame_timeout_s: float = Field(2.0, gt=0)
    loop: bool = False


def _source_kind(source: int | str) -> str:
    """'device' for an index or /dev path, 'url' for a stream, 'file' for anything else."""
    if isinstance(source, int) or source.isdigit():
        return "device"
    if source.startswith("/dev/"):
        return "device"
    if "://" in source:
        return "url"
    return "file"


def _device_path(source: int | str) -> str | None:
    """The /dev/video node behind a device source on Linux, for hints; None where there is no such node."""
    if isinstance(source, str) and source.startswith("/dev/"):
        return source
    if sys.platform.startswith("linux"):
        return f"/dev/video{int(source)}"
    return None


def _open_error(source: int | str, kind: str) -> DeviceError:
    """Why a source did not open, as precisely as the file system tells."""
    if kind == "file":
        path = Path(str(source))
        if not path.exists():
            return DeviceError(f"opencv camera: no such video file {source}", hint="check the path in the rig file")
        if not os.access(path, os.R_OK):
            return DeviceError(f"opencv camera: no permission to read {source}", hint="check the file's permissions")
        return DeviceError(
            f"opencv camera: OpenCV cannot decode {source}",
            hint="check it plays (ffprobe FILE); re-encode it to MJPG in .avi or H.264 in .mp4",
        )
    if kind == "url":
        return DeviceError(
            f"opencv camera: cannot open stream {source}", hint="check the URL and that the stream is up"
        )
    node = _device_path(source)
    if node is not None and not os.path.exists(node):
        return DeviceError(f"opencv camera: no such device {node} (source {source!r})", hint=NO_CAMERA_HINT)
    if node is not None and not os.access(node, os.R_OK | os.W_OK):
        return DeviceError(f"opencv camera: no permission to open {node}", hint=VIDEO_GROUP_HINT)
    return DeviceError(
        f"opencv camera: cannot open camera {source!r}",
        hint="close other programs using it (fuser /dev/video*); " + NO_CAMERA_HINT,
    )


class OpenCvCamera(Camera):
    """A Camera through cv2.VideoCapture. Open it with :func:`open_opencv_camera`."""

    def __init__(self, settings: OpenCvCameraSettings) -> None:
        self.settings = settings
        self._kind = _source_kind(settings.source)
        source: int | str = settings.source
        if isinstance(source, str) and source.isdigit():
            source = int(source)
        self._source = source
        self._capture: cv2.VideoCapture | None = None
        self._reader = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="opencv-camera")
        self._pending: concurrent.futures.Future[tuple[bool, np.ndarray | None]] | None = None
        self._frames_captured = 0
        self._frames_discarded = 0
        self._loops = 0
        self._timeouts = 0
        self._resized = False
        self._last_error = ""
        self._source_size = (0, 0)
        self._closed = False
        self._open()

    def _open(self) -> None:
        settings = self.settings
        if self._kind == "file" and not Path(str(self._source)).is_file():
            raise _open_error(self._source, self._kind)
        if self._kind == "url":
            timeout_ms = int(settings.frame_timeout_s * 1000)
            params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, timeout_ms, cv2.CAP_PROP_READ_TIMEOUT_MSEC, timeout_ms]
            capture = cv2.VideoCapture(self._source, cv2.CAP_ANY, params)
        else:
            capture = cv2.VideoCapture(self._source)
        if not capture.isOpened():
            capture.release()
            raise _open_error(self._source, self._kind)
        self._capture = capture
        if self._kind == "device":
            capture.set(cv2.CAP_PROP_FRAME_WIDTH, settings.width_px)
            capture.set(cv2.CAP_PROP_FRAME_HEIGHT, settings.height_px)
            # Keep the driver's queue short, so that capture() returns a recent image, not one from seconds ago.
            capture.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        width = int(capture.get(cv2.CAP_PROP_FRAME_WIDTH))
        height = int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT))
        if width > 0 and height > 0:
            try:
                self._check_size(width, height)
            except DeviceError:
                self.shutdown()
                raise
        _log.info(
            "opencv camera %r open (%s, backend %s, %dx%d)",
            settings.source,
            self._kind,
            capture.getBackendName(),
            width,
            height,
        )
        warmup = settings.warmup_frames
        if warmup is None:
            warmup = 10 if self._kind == "device" else 0
        try:
            for _ in range(warmup):
                self._read_bgr()
                self._frames_discarded += 1
        except DeviceError:
            self.shutdown()
            raise

    def _check_size(self, width: int, height: int) -> None:
        """Accept the source's size when it can be resized to the requested one without distortion."""
        self._source_size = (width, height)
        wanted_w, wanted_h = self.settings.width_px, self.settings.height_px
        if (width, height) == (wanted_w, wanted_h):
            return
        if abs((width / height) / (wanted_w / wanted_h) - 1.0) > ASPECT_TOLERANCE:
            raise DeviceError(
                f"opencv camera {self.settings.source!r}: delivers {width}x{height}, whose aspect ratio differs from "
                f"the requested {wanted_w}x{wanted_h}; the image would be distorted",
                hint="set width_px and height_px to the source's size, or give a source with the same aspect ratio",
            )
        if not self._resized:
            _log.info(
                "opencv camera %r: resizing %dx%d to %dx%d", self.settings.source, width, height, wanted_w, wanted_h
            )
        self._resized = True

    def _read_once(self) -> tuple[bool, np.ndarray | None]:
        """One read in the worker thread; for a looping file, the end of the file rewinds to its first frame."""
        capture = self._capture
        if capture is None:
            return False, None
        ok, frame = capture.read()
        if not ok and self._kind == "file" and self.settings.loop:
            capture.set(cv2.CAP_PROP_POS_FRAMES, 0)
            self._loops += 1
            ok, frame = capture.read()
        return ok, frame

    def _read_bgr(self) -> np.ndarray:
        if self._closed or self._capture is None:
            raise DeviceError("opencv camera: capture after shutdown", hint="open the camera again")
        if self._pending is not None and not self._pending.done():
            self._timeouts += 1
            raise self._fail(
                DeviceTimeoutError(
                    f"opencv camera {self.settings.source!r}: an earlier read is still blocked in the backend",
                    hint="replug the camera, or close other programs using it",
                )
            )
        self._pending = self._reader.submit(self._read_once)
        timeout_s = self.settings.frame_timeout_s
        try:
            ok, frame = self._pending.result(timeout=timeout_s)
        except concurrent.futures.TimeoutError:
            self._timeouts += 1
            raise self._fail(
                DeviceTimeoutError(
                    f"opencv camera {self.settings.source!r}: no frame within {timeout_s} s",
                    hint="check the cable and that no other program holds the camera",
                )
            ) from None
        self._pending = None
        if not ok or frame is None:
            if self._kind == "file" and not self.settings.loop:
                raise self._fail(
                    DeviceError(
                        f"opencv camera: video file {self.settings.source} has no more frames",
                        hint="set loop = true to replay the file as a camera",
                    )
                )
            self._timeouts += 1
            raise self._fail(
                DeviceTimeoutError(
                    f"opencv camera {self.settings.source!r}: the read failed (no frame)",
                    hint="check the cable; a camera that stopped streaming may need replugging",
                )
            )
        return frame

    def _fail(self, error: DeviceError) -> DeviceError:
        self._last_error = str(error)
        return error

    def capture(self) -> np.ndarray:
        """One RGB image as a (height_px, width_px, 3) uint8 array."""
        frame = self._read_bgr()
        if frame.ndim == 2:
            frame = cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
        height, width = frame.shape[:2]
        if (width, height) != self._source_size:
            self._check_size(width, height)
        if (width, height) != (self.settings.width_px, self.settings.height_px):
            frame = cv2.resize(frame, (self.settings.width_px, self.settings.height_px), interpolation=cv2.INTER_AREA)
        self._frames_captured += 1
        return np.ascontiguousarray(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB), dtype=np.uint8)

    def info(self) -> DeviceInfo:
        """The source, its backend and sizes."""
        backend = self._capture.getBackendName() if self._capture is not None else "closed"
        return DeviceInfo(
            kind="camera",
            backend="opencv",
            model=f"OpenCV {backend}",
            details={
                "source": str(self.settings.source),
                "source_kind": self._kind,
                "width_px": str(self.settings.width_px),
                "height_px": str(self.settings.height_px),
                "source_size_px": f"{self._source_size[0]}x{self._source_size[1]}",
                "loop": str(self.settings.loop).lower(),
            },
        )

    def stats(self) -> dict[str, float | int | str]:
        """Frames captured and discarded, file loops, read timeouts, whether frames are resized, the last error."""
        return {
            "frames_captured": self._frames_captured,
            "warmup_frames_discarded": self._frames_discarded,
            "loops": self._loops,
            "timeouts": self._timeouts,
            "resized": int(self._resized),
            "last_error": self._last_error,
        }

    def shutdown(self) -> None:
        """Release the capture (safe to call twice)."""
        if self._closed:
            return
        self._closed = True
        capture, self._capture = self._capture, None
        pending = self._pending
        if pending is not None and not pending.done():
            # A read blocked in the backend: releasing under it is unsafe, so leave the release to the worker.
            pending.add_done_callback(lambda _future: capture.release() if capture is not None else None)
        elif capture is not None:
            capture.release()
        self._reader.shutdown(wait=False)


def open_opencv_camera(*, where: str | None = None, **settings: Any) -> OpenCvCamera:
    """Open an OpenCV camera from a rig file's settings (see :class:`OpenCvCameraSettings` for the keys); ``where``
    names their source in an error (a rig file's table)."""
    return OpenCvCamera(OpenCvCameraSettings.from_settings(settings, where))
