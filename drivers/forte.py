"""FORTE tactile fingers over USB serial: the ESP32-S3's 2 kHz line stream, parsed, filtered and calibrated.

A reader thread reads the port as fast as the board sends, parses its lines (:mod:`forcepool.protocols.forte`) and
feeds the shared finger pipeline (:mod:`forcepool.drivers.tactile_pipeline`: baseline, 11-sample median,
calibration, the band-power slip detector). :meth:`ForteFingers.read` returns the latest sample and raises a
DeviceTimeoutError when no valid line came for ``stale_timeout_s`` (0.1 s) of wall time, so a stuck port is
reported within about 100 ms instead of served as stale data. A reader failure (the port vanished on replug)
surfaces as a DeviceError on the next call.

Opening: the ESP32 resets when the port opens (its boot banner, then partial lines); the driver flushes the input,
lets the parser drop whatever does not parse, and waits up to ``open_timeout_s`` for the first valid line.

Rig file::

    [tactile]
    backend = "forte"
    port = "/dev/serial/by-id/usb-Espressif_USB_JTAG_serial_debug_unit_...-if00"   # not /dev/ttyACM0: it renumbers
    calibration = "fingers-calibration.json"   # from collect calibrate fingers
    # baud = 2000000, rtscts = true, stale_timeout_s = 0.1, smoothing = "none", slip_threshold = 2.0, ...
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any, ClassVar

import serial
from pydantic import Field

from forcepool.drivers.finger_calibration import FingerCalibration
from forcepool.drivers.interfaces import DeviceInfo
from forcepool.drivers.serial_port import open_serial
from forcepool.drivers.tactile_stream import StreamingTactileSensor, StreamSettings, calibration_argument
from forcepool.protocols.errors import DeviceError
from forcepool.protocols.forte import ForteLineParser

_log = logging.getLogger(__name__)

WHAT = "FORTE fingers"
STALE_HINT = (
    "the FORTE stream stopped: replug the fingers' USB cable, check the port (name it by /dev/serial/by-id/... in "
    "the rig file) and that no other program reads it"
)
OPEN_HINT = (
    "no valid FORTE line arrived: check the port is the FORTE board (not the gripper's), that its firmware streams, "
    "and replug it; the ESP32 resets on open and needs a moment to boot"
)
READ_TIMEOUT_S = 0.02
READ_CHUNK_BYTES = 4096


class ForteSettings(StreamSettings):
    """The keys of the ``[tactile]`` table with ``backend = "forte"``: those of :class:`StreamSettings` and

    port: a pyserial URL (``/dev/serial/by-id/...`` recommended; an emulator's ``/dev/pts/N``). baud: nominal on
    the ESP32's native USB (2 000 000). rtscts: hardware flow control.
    """

    what: ClassVar[str] = WHAT
    port: str = Field(min_length=1)
    baud: int = Field(2_000_000, gt=0)
    rtscts: bool = True


class ForteFingers(StreamingTactileSensor):
    """The FORTE fingers on one serial port (see the module docstring). Open with :func:`open_forte_fingers`."""

    what = WHAT
    stale_hint = STALE_HINT
    open_hint = OPEN_HINT

    def __init__(
        self,
        settings: ForteSettings,
        *,
        clock: Callable[[], float] | None = None,
        calibration: FingerCalibration | None = None,
    ) -> None:
        super().__init__(settings, clock=clock, calibration=calibration)
        self.parser = ForteLineParser()
        self._port = open_serial(
            settings.port, settings.baud, timeout_s=READ_TIMEOUT_S, what=WHAT, rtscts=settings.rtscts
        )
        try:
            self._port.reset_input_buffer()  # what the port buffered before the board's reset is stale or partial
        except (serial.SerialException, OSError) as error:
            self.shutdown()
            raise DeviceError(f"{WHAT}: cannot clear {settings.port}: {error}", hint=STALE_HINT) from error
        self._start("forte-reader")

    def _receive(self) -> None:
        port = self._port
        try:
            waiting = port.in_waiting
            data = port.read(min(max(1, waiting), READ_CHUNK_BYTES))
        except (serial.SerialException, OSError, TypeError, AttributeError) as error:
            # TypeError/AttributeError: pyserial's read on a port closed under it (fd None).
            raise DeviceError(f"reading {self.settings.port} failed: {error}", hint=STALE_HINT) from error
        if not data:
            return
        parser = self.parser
        parsed_before, dropped_before = parser.lines_parsed, parser.lines_dropped
        rows = parser.feed(data)
        self._accept(rows, parser.lines_parsed - parsed_before, parser.lines_dropped - dropped_before)

    def _close_transport(self) -> None:
        try:
            self._port.close()
        except (serial.SerialException, OSError) as error:
            _log.debug("%s: closing %s: %s", WHAT, self.settings.port, error)

    def stats(self) -> dict[str, float | int | str]:
        """samples, dropped_lines, rate_hz, last_error, and the dropped lines by reason (dropped_<reason>)."""
        stats = super().stats()
        with self._lock:
            for reason, count in self.parser.dropped_by_reason.items():
                stats[f"dropped_{reason}"] = count
        return stats

    def info(self) -> DeviceInfo:
        """The fingers' port, calibration and pipeline settings."""
        s = self.settings
        p = s.pipeline
        return DeviceInfo(
            kind="tactile",
            backend="forte",
            model="FORTE fingers (ESP32-S3, 6 x ELVR-L01D)",
            details={
                "port": s.port,
                "baud": str(s.baud),
                "calibration": s.calibration or self.calibration.source or "given",
                "calibration_fitted_at": self.calibration.fitted_at,
                "smoothing": p.smoothing,
                "slip_detrend": p.slip_detrend,
                "slip_threshold": str(p.slip_threshold),
                "stale_timeout_s": str(s.stale_timeout_s),
            },
        )


def open_forte_fingers(
    *,
    clock: Callable[[], float] | None = None,
    calibration: FingerCalibration | None = None,
    where: str | None = None,
    **settings: Any,
) -> ForteFingers:
    """Open FORTE fingers from rig-file settings (see :class:`ForteSettings`).

    ``clock`` timestamps the samples (default time.monotonic; the emulated rig passes its simulated clock);
    ``calibration`` may be given as a FingerCalibration object, or (as the registry passes the rig file's setting)
    a path. ``where`` names the settings' source in an error (a rig file's table).
    """
    calibration = calibration_argument(calibration, settings)
    return ForteFingers(ForteSettings.from_settings(settings, where), clock=clock, calibration=calibration)
