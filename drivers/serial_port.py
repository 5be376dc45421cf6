"""Opening serial ports by pyserial URL, with failures turned into DeviceErrors that say what to do.

Every serial driver opens its port here, so that ``/dev/ttyUSB0``, ``/dev/serial/by-id/...``, an emulator's
pseudo-terminal, ``loop://`` and ``spy://`` all work the same way and fail with the same clear hints.
"""

from __future__ import annotations

import errno
import logging
import os
from pathlib import Path

import serial

from forcepool.protocols.errors import DeviceError

_log = logging.getLogger(__name__)

DIALOUT_HINT = "add yourself to the dialout group (sudo usermod -aG dialout $USER), then log in again"
NO_PORT_HINT = (
    "check the cable and power; /dev/ttyUSB* and /dev/ttyACM* renumber on replug, so name the port by "
    "/dev/serial/by-id/... in the rig file"
)
FTDI_LATENCY_HINT = (
    "set the FTDI latency timer to 1 ms (echo 1 | sudo tee /sys/bus/usb-serial/devices/{name}/latency_timer, "
    "or a udev rule) for a fast control loop"
)


def open_serial(url: str, baud: int, *, timeout_s: float, what: str, **options: object) -> serial.Serial:
    """Open ``url`` at ``baud`` for ``what`` (for example "LEGATO gripper"), or raise a DeviceError with a hint.

    ``timeout_s`` is the read timeout; ``options`` go to :func:`serial.serial_for_url` (rtscts, write_timeout, ...).
    """
    try:
        port = serial.serial_for_url(url, baudrate=baud, timeout=timeout_s, **options)
    except serial.SerialException as error:
        raise _open_error(url, what, error) from error
    except (OSError, ValueError) as error:
        raise _open_error(url, what, error) from error
    warn_if_slow_ftdi(url)
    return port


def _open_error(url: str, what: str, error: Exception) -> DeviceError:
    code = getattr(error, "errno", None)
    text = str(error)
    if code == errno.EACCES or "Permission denied" in text:
        return DeviceError(f"{what}: no permission to open {url}", hint=DIALOUT_HINT)
    if code == errno.ENOENT or "No such file" in text or "could not open port" in text:
        return DeviceError(f"{what}: no device at {url}", hint=NO_PORT_HINT)
    if code == errno.EBUSY or "busy" in text.lower():
        return DeviceError(f"{what}: {url} is in use by another program", hint="close the other program (fuser PORT)")
    return DeviceError(f"{what}: cannot open {url}: {text}", hint=NO_PORT_HINT)


def ftdi_latency_timer_ms(url: str) -> int | None:
    """The FTDI latency timer of the USB serial port behind ``url`` in ms, or None when it is not an FTDI port."""
    try:
        name = Path(os.path.realpath(url)).name
    except (OSError, ValueError):
        return None
    timer = Path("/sys/bus/usb-serial/devices") / name / "latency_timer"
    try:
        return int(timer.read_text().strip())
    except (OSError, ValueError):
        return None


def warn_if_slow_ftdi(url: str) -> None:
    """Log a warning when ``url`` is an FTDI port (a U2D2) with its latency timer above 1 ms (16 ms by default)."""
    latency_ms = ftdi_latency_timer_ms(url)
    if latency_ms is not None and latency_ms > 1:
        name = Path(os.path.realpath(url)).name
        _log.warning("%s: FTDI latency timer is %d ms; %s", url, latency_ms, FTDI_LATENCY_HINT.format(name=name))
