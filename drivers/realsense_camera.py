"""The Intel RealSense D435i wrist camera through pyrealsense2 (the optional extra ``forcepool[realsense]``).

It takes the pre-grasp image: the colour stream at 640x480, bgr8, 30 fps (a mode that also works on a USB 2 link),
returned as an RGB array. pyrealsense2 is imported only when the camera opens, so nobody else needs it.

Opening follows what helps in librealsense's issue tracker (#8735, #12097, #7526, #6628, #2269, #13791):

- find the device (by serial when one is given);
- start the colour stream and wait for its first frame; when the device does not answer (the stream does not start,
  or no frame comes), do one ``hardware_reset()``, wait ``reset_wait_s`` for it to come back, and try once more;
- "Couldn't resolve requests" means the mode is not offered on this link: a clear error, no reset;
- discard ``settle_frames`` frames while auto-exposure settles (the first frames are dark);
- log and report the USB type the device reports (2.1 or 3.2).
"""

from __future__ import annotations

import importlib
import logging
import time
from types import ModuleType
from typing import Any, ClassVar

import numpy as np
from pydantic import Field, field_validator

from forcepool.drivers.interfaces import Camera, DeviceInfo
from forcepool.protocols.errors import ConfigurationError, DeviceError, DeviceTimeoutError
from forcepool.protocols.validation import SettingsModel

_log = logging.getLogger(__name__)

INSTALL_HINT = "pip install 'forcepool[realsense]'"
NO_DEVICE_HINT = (
    "plug the camera into a USB 3 port with a USB 3 cable (a short one; avoid hubs), then check it is listed by "
    "`rs-enumerate-devices`"
)
USB_LINK_HINT = (
    "the camera does not offer this mode on its current USB link: use a USB 3 port and cable "
    "(`rs-enumerate-devices` shows the link and the modes offered), or ask for a mode the link offers"
)
FRAME_TIMEOUT_HINT = "check the USB cable and port (USB 3); replug the camera, or raise frame_timeout_ms"


class RealSenseCameraSettings(SettingsModel):
    """How to open a RealSense camera; the keys are those a rig file gives under the camera.

    serial: the device's serial number, to pick one of several cameras (None: the first one found).
    width_px, height_px, fps: the colour stream's mode (640x480 at 30 fps works on USB 2 and 3).
    settle_frames: frames discarded at open while auto-exposure settles.
    frame_timeout_ms: how long capture() (and open) waits for a frame.
    reset_wait_s: how long to wait after a hardware reset for the device to come back before the one retry.
    """

    what: ClassVar[str] = "realsense camera"

    serial: str | None = Field(None, min_length=1)
    width_px: int = Field(640, gt=0)
    height_px: int = Field(480, gt=0)
    fps: int = Field(30, gt=0)
    settle_frames: int = Field(30, ge=0)
    frame_timeout_ms: int = Field(5000, gt=0)
    reset_wait_s: float = Field(5.0, ge=0)

    @field_validator("serial", mode="before")
    @classmethod
    def _serial_as_text(cls, value: Any) -> Any:
        """A TOML file may give the serial number as a bare number."""
        return str(value) if isinstance(value, int) and not isinstance(value, bool) else value


def import_pyrealsense2() -> ModuleType:
    """Import pyrealsense2, or raise a ConfigurationError saying which extra to install."""
    try:
        return importlib.import_module("pyrealsense2")
    except ImportError as error:
        raise ConfigurationError(
            f"the realsense camera needs pyrealsense2, which is not installed ({error}); "
            f"install it with: {INSTALL_HINT}",
            hint=INSTALL_HINT,
        ) from error


class _NotAnswering(Exception):
    """The device was found but its stream did not start or no frame came: worth one hardware reset."""


class RealSenseCamera(Camera):
    """A Camera on a RealSense colour stream. Open it with :func:`open_realsense_camera`."""

    def __init__(self, settings: RealSenseCameraSettings) -> None:
        self.settings = settings
        self._rs = import_pyrealsense2()
        self._pipeline: Any = None
        self._serial = ""
        self._name = ""
        self._firmware = ""
        self._usb_type = ""
        self._frames_captured = 0
        self._settle_frames_discarded = 0
        self._timeouts = 0
        self._hardware_resets = 0
        self._last_error = ""
        self._closed = False
        self._open()

    # --- opening ---

    def _open(self) -> None:
        rs = self._rs
        context = rs.context()
        device = self._find_device(context)
        try:
            self._start(context, device)
        except _NotAnswering as error:
            _log.warning("realsense %s does not answer (%s); resetting it once", self._describe(device), error)
            try:
                device.hardware_reset()
            except RuntimeError as reset_error:
                self._last_error = str(reset_error)
                raise DeviceError(
                    f"realsense camera {self._describe(device)} does not answer and would not reset: {reset_error}",
                    hint=NO_DEVICE_HINT,
                ) from reset_error
            self._hardware_resets += 1
            if self.settings.reset_wait_s > 0:
                time.sleep(self.settings.reset_wait_s)
            context = rs.context()
            device = self._find_device(context)
            try:
                self._start(context, device)
            except _NotAnswering as second:
                self._last_error = str(second)
                raise DeviceError(
                    f"realsense camera {self._describe(device)} does not answer after a hardware reset: {second}",
                    hint=NO_DEVICE_HINT,
                ) from second
        try:
            for _ in range(self.settings.settle_frames):
                self._wait_frame()
                self._settle_frames_discarded += 1
        except DeviceError:
            self.shutdown()
            raise
        _log.info(
            "realsense %s open: %dx%d at %d fps, USB %s, firmware %s, %d settle frames discarded",
            self._describe(device),
            self.settings.width_px,
            self.settings.height_px,
            self.settings.fps,
            self._usb_type or "unknown",
            self._firmware or "unknown",
            self._settle_frames_discarded,
        )

    def _find_device(self, context: Any) -> Any:
        rs = self._rs
        devices = list(context.query_devices())
        serials = [self._info(device, rs.camera_info.serial_number) for device in devices]
        if not devices:
            self._last_error = "no RealSense device found"
            raise DeviceError("realsense camera: no RealSense device found", hint=NO_DEVICE_HINT)
        if self.settings.serial is None:
            return devices[0]
        for device, serial in zip(devices, serials, strict=True):
            if serial == self.settings.serial:
                return device
        self._last_error = f"no RealSense device with serial {self.settings.serial}"
        raise DeviceError(
            f"realsense camera: no device with serial {self.settings.serial}; found {', '.join(serials)}",
            hint="set serial to one of the serials found (`rs-enumerate-devices -s` lists them)",
        )

    def _info(self, device: Any, what: Any) -> str:
        try:
            if hasattr(device, "supports") and not device.supports(what):
                return ""
            return str(device.get_info(what))
        except RuntimeError:
            return ""

    def _describe(self, device: Any) -> str:
        rs = self._rs
        name = self._info(device, rs.camera_info.name) or "device"
        serial = self._info(device, rs.camera_info.serial_number)
        return f"{name} {serial}".strip()

    def _start(self, context: Any, device: Any) -> None:
        """Start the colour stream on device and wait for its first frame (not counted as a settle frame)."""
        rs = self._rs
        settings = self.settings
        self._serial = self._info(device, rs.camera_info.serial_number)
        self._name = self._info(device, rs.camera_info.name)
        self._firmware = self._info(device, rs.camera_info.firmware_version)
        self._usb_type = self._info(device, rs.camera_info.usb_type_descriptor)
        if self._usb_type.startswith("2"):
            _log.warning(
                "realsense %s is on a USB %s link: 640x480 colour at 30 fps works, higher modes may not",
                self._serial,
                self._usb_type,
            )
        config = rs.config()
        if self._serial:
            config.enable_device(self._serial)
        config.enable_stream(rs.stream.color, settings.width_px, settings.height_px, rs.format.bgr8, settings.fps)
        pipeline = rs.pipeline(context)
        try:
            pipeline.start(config)
        except RuntimeError as error:
            text = str(error)
            if "resolve requests" in text:
                self._last_error = text
                raise DeviceError(
                    f"realsense camera {self._serial}: {settings.width_px}x{settings.height_px} bgr8 at "
                    f"{settings.fps} fps is not available on its USB {self._usb_type or 'unknown'} link ({text})",
                    hint=USB_LINK_HINT,
                ) from error
            raise _NotAnswering(f"the stream did not start: {text}") from error
        success, frames = pipeline.try_wait_for_frames(settings.frame_timeout_ms)
        if not success or not frames or not frames.get_color_frame():
            try:
                pipeline.stop()
            except RuntimeError:
                pass
            raise _NotAnswering(f"Frame didn't arrive within {settings.frame_timeout_ms} ms after the stream started")
        self._pipeline = pipeline

    # --- frames ---

    def _wait_frame(self) -> Any:
        """The next colour frame, or a DeviceTimeoutError."""
        if self._closed or self._pipeline is None:
            raise DeviceError("realsense camera: capture after shutdown", hint="open the camera again")
        timeout_ms = self.settings.frame_timeout_ms
        success, frames = self._pipeline.try_wait_for_frames(timeout_ms)
        color = frames.get_color_frame() if success and frames else None
        if not color:
            self._timeouts += 1
            message = f"realsense camera {self._serial}: Frame didn't arrive within {timeout_ms} ms"
            self._last_error = message
            raise DeviceTimeoutError(message, hint=FRAME_TIMEOUT_HINT)
        return color

    def capture(self) -> np.ndarray:
        """One RGB image as a (height_px, width_px, 3) uint8 array (the stream's bgr8, channels reversed)."""
        color = self._wait_frame()
        bgr = np.asanyarray(color.get_data())
        expected = (self.settings.height_px, self.settings.width_px, 3)
        if bgr.shape != expected or bgr.dtype != np.uint8:
            message = (
                f"realsense camera {self._serial}: frame of shape {bgr.shape} {bgr.dtype}, expected {expected} uint8"
            )
            self._last_error = message
            raise DeviceError(message, hint="report this: the stream delivered another format than asked")
        self._frames_captured += 1
        return np.ascontiguousarray(bgr[:, :, ::-1])

    # --- description ---

    def info(self) -> DeviceInfo:
        """The camera model, serial, firmware, USB link and stream mode."""
        settings = self.settings
        return DeviceInfo(
            kind="camera",
            backend="realsense",
            model=self._name or "Intel RealSense",
            details={
                "serial": self._serial,
                "firmware": self._firmware,
                "usb_type": self._usb_type,
                "stream": f"color {settings.width_px}x{settings.height_px} bgr8 {settings.fps} fps",
            },
        )

    def stats(self) -> dict[str, float | int | str]:
        """Frames captured, settle frames discarded, frame timeouts, hardware resets, the USB type, the last error."""
        return {
            "frames_captured": self._frames_captured,
            "settle_frames_discarded": self._settle_frames_discarded,
            "timeouts": self._timeouts,
            "hardware_resets": self._hardware_resets,
            "usb_type": self._usb_type,
            "last_error": self._last_error,
        }

    def shutdown(self) -> None:
        """Stop the pipeline (safe to call twice)."""
        if self._closed:
            return
        self._closed = True
        pipeline, self._pipeline = self._pipeline, None
        if pipeline is not None:
            try:
                pipeline.stop()
            except RuntimeError as error:  # stopping a pipeline whose device was unplugged
                _log.warning("realsense %s: stopping the pipeline failed: %s", self._serial, error)


def open_realsense_camera(*, where: str | None = None, **settings: Any) -> RealSenseCamera:
    """Open a RealSense camera from a rig file's settings (see :class:`RealSenseCameraSettings` for the keys);
    ``where`` names their source in an error (a rig file's table)."""
    return RealSenseCamera(RealSenseCameraSettings.from_settings(settings, where))
