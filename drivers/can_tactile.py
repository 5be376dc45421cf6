"""Tactile fingers whose six pressure channels arrive as CAN frames (python-can), through the FORTE pipeline.

The same finger pipeline as the serial FORTE driver (:mod:`forcepool.drivers.tactile_pipeline`): baseline, median,
calibration, slip detector. Only the transport differs: each sample is spread over one frame per channel group, laid
out as :mod:`forcepool.protocols.can_tactile` describes and decodes (``arbitration_ids``, ``channel_order``,
``value_bytes``, ``signed``, ``byte_order``, ``scale``, ``offset``). A frame with another id is ignored; one of a
known id but the wrong length is counted as dropped.

Errors: a bus error (python-can's CanError on receive), a bus-off error frame or a bus in the ERROR state end the
stream, and the next call raises a DeviceError; other error frames are counted (``bus_errors``). A stream that
stops is a DeviceTimeoutError after ``stale_timeout_s``, as for FORTE.

Rig file::

    [tactile]
    backend = "can"
    interface = "socketcan"
    channel = "can0"
    arbitration_ids = [0x100, 0x101]     # left finger's three channels, then the right's
    value_bytes = 2
    signed = false
    byte_order = "little"
    scale = 0.0001                       # raw units per count
    calibration = "fingers-calibration.json"
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any, ClassVar

import can
from pydantic import Field

from forcepool.drivers.finger_calibration import FingerCalibration
from forcepool.drivers.interfaces import DeviceInfo
from forcepool.drivers.tactile_stream import StreamingTactileSensor, StreamSettings, calibration_argument
from forcepool.protocols.can_tactile import CanFrameLayout, CanTactileDecoder, FrameVerdict
from forcepool.protocols.errors import DeviceError

_log = logging.getLogger(__name__)

WHAT = "CAN tactile fingers"
STALE_HINT = (
    "the CAN tactile stream stopped: check the bus wiring and termination, the bitrate, and that the sensor is "
    "powered (ip -details link show can0)"
)
OPEN_HINT = "no tactile frame arrived: check the channel, the bitrate and the arbitration ids"
RECEIVE_TIMEOUT_S = 0.02
CAN_ERR_BUSOFF = 0x40  # SocketCAN error class bit in an error frame's id


class CanTactileSettings(StreamSettings, CanFrameLayout):
    """The keys of the ``[tactile]`` table with ``backend = "can"`` (see the module docstring): those of
    :class:`StreamSettings`, the frame layout's (:class:`CanFrameLayout`), and the bus's: interface and channel
    (python-can's names), bitrate (None: the interface's own)."""

    what: ClassVar[str] = WHAT
    interface: str = "socketcan"
    channel: str | int = "can0"
    bitrate: int | None = Field(None, gt=0)

    @property
    def layout(self) -> CanFrameLayout:
        """The frame layout these settings describe."""
        return CanFrameLayout(**{name: getattr(self, name) for name in CanFrameLayout.model_fields})

    def messages(self, channels: Any) -> list[can.Message]:
        """The frames of one sample of six raw channel values (for tests and emulators)."""
        layout = self.layout
        return [can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=arbitration_id > 0x7FF,
                            is_fd=layout.frame_bytes > 8)
                for arbitration_id, data in layout.encode(channels)]


class CanTactile(StreamingTactileSensor):
    """Tactile fingers on a CAN bus (see the module docstring). Open with :func:`open_can_tactile`."""

    what = WHAT
    stale_hint = STALE_HINT
    open_hint = OPEN_HINT

    def __init__(
        self,
        settings: CanTactileSettings,
        *,
        clock: Callable[[], float] | None = None,
        calibration: FingerCalibration | None = None,
    ) -> None:
        super().__init__(settings, clock=clock, calibration=calibration)
        self._decoder = CanTactileDecoder(settings.layout)
        self.bus_errors = 0
        options: dict[str, Any] = {"interface": settings.interface, "channel": settings.channel}
        if settings.bitrate is not None:
            options["bitrate"] = settings.bitrate
        try:
            self._bus = can.Bus(**options)
        except (can.CanError, OSError, ValueError, ImportError) as error:
            raise DeviceError(
                f"{WHAT}: cannot open CAN {settings.interface}:{settings.channel}: {error}",
                hint="check the interface name and that the channel is up (ip link set can0 up type can bitrate ...)",
            ) from error
        self._start("can-tactile-reader")

    def _receive(self) -> None:
        try:
            message = self._bus.recv(timeout=RECEIVE_TIMEOUT_S)
        except can.CanError as error:
            raise DeviceError(f"CAN bus error: {error}", hint=STALE_HINT) from error
        if message is None:
            if getattr(self._bus, "state", None) == can.BusState.ERROR:
                raise DeviceError("the CAN bus is off (ERROR state)", hint=STALE_HINT)
            return
        if message.is_error_frame:
            if message.arbitration_id & CAN_ERR_BUSOFF:
                raise DeviceError("bus-off error frame on the CAN bus", hint=STALE_HINT)
            with self._lock:
                self.bus_errors += 1
                self._last_error = f"CAN error frame 0x{message.arbitration_id:x}"
            return
        verdict = self._decoder.feed(message.arbitration_id, bytes(message.data))
        if verdict is FrameVerdict.SAMPLE:
            self._accept(self._decoder.sample[None, :], 1, 0)
        elif verdict is FrameVerdict.DROPPED:
            self._accept([], 0, 1)

    def _close_transport(self) -> None:
        try:
            self._bus.shutdown()
        except (can.CanError, OSError) as error:
            _log.debug("%s: shutting the bus down: %s", WHAT, error)

    def stats(self) -> dict[str, float | int | str]:
        """samples, dropped_lines (dropped frames), rate_hz, last_error, bus_errors."""
        stats = super().stats()
        stats["bus_errors"] = self.bus_errors
        return stats

    def info(self) -> DeviceInfo:
        """The bus, the frame layout, the calibration and pipeline settings."""
        s = self.settings
        return DeviceInfo(
            kind="tactile",
            backend="can",
            model="tactile fingers over CAN",
            details={
                "interface": s.interface,
                "channel": str(s.channel),
                "arbitration_ids": ",".join(f"0x{i:x}" for i in s.arbitration_ids),
                "value": f"{'int' if s.signed else 'uint'}{8 * s.value_bytes} {s.byte_order}-endian x {s.scale:g}",
                "calibration": s.calibration or self.calibration.source or "given",
                "smoothing": s.pipeline.smoothing,
            },
        )


def open_can_tactile(
    *,
    clock: Callable[[], float] | None = None,
    calibration: FingerCalibration | None = None,
    where: str | None = None,
    **settings: Any,
) -> CanTactile:
    """Open CAN tactile fingers from rig-file settings (see :class:`CanTactileSettings`).

    ``clock`` timestamps the samples (default time.monotonic); ``calibration`` may be given as a FingerCalibration
    object, or (as the registry passes the rig file's setting) a path. ``where`` names the settings' source in an
    error (a rig file's table).
    """
    calibration = calibration_argument(calibration, settings)
    return CanTactile(CanTactileSettings.from_settings(settings, where), clock=clock, calibration=calibration)
