"""`collect doctor`: open each device of a rig, exercise it briefly, and say what is wrong and what to try.

Each device gets one row: found or not, model and firmware, its stream rate where it streams, the last error, and a
hint for each failure (permissions, wrong baud rate, no device). Devices of a rig file are opened one by one, so one
missing device does not hide the state of the others.
"""

from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass
from typing import Callable

from forcepool.drivers.hardware_rig import WallClock
from forcepool.drivers.interfaces import Arm, Camera, Clock, Device, Gripper, TactileSensor
from forcepool.drivers.rig_file import DeviceSpec, RigSpec, open_device_from_spec, open_rig_spec
from forcepool.protocols.errors import ConfigurationError, DeviceTimeoutError, ForcepoolError

_log = logging.getLogger(__name__)

# How long the tactile stream is read to measure its rate, in s of rig time.
STREAM_SAMPLE_S = 0.5

_GENERIC_HINTS: list[tuple[type[BaseException], str]] = [
    (DeviceTimeoutError, "the device did not answer: check its power, cable, port and baud rate"),
    (ConfigurationError, "fix the rig file or the option named in the error"),
    (PermissionError, "add yourself to the dialout group (sudo usermod -aG dialout $USER), then log in again"),
]


@dataclass
class DeviceCheck:
    """The outcome of checking one device; ``rate_hz`` is set for streaming devices."""

    kind: str
    backend: str
    healthy: bool
    model: str = ""
    details: str = ""
    rate_hz: float | None = None
    error: str | None = None
    hint: str | None = None


def hint_for(error: BaseException) -> str | None:
    """What to try about ``error``: its own hint when it has one, else one by its kind."""
    hint = getattr(error, "hint", None)
    if isinstance(hint, str) and hint:
        return hint
    for kind, generic in _GENERIC_HINTS:
        if isinstance(error, kind):
            return generic
    return None


def _failed(kind: str, backend: str, error: BaseException) -> DeviceCheck:
    return DeviceCheck(kind, backend, False, error=f"{type(error).__name__}: {error}", hint=hint_for(error))


def _exercise(kind: str, device: Device, clock: Clock) -> DeviceCheck:
    """Read ``device`` the way a trial does and describe it."""
    info = device.info()
    check = DeviceCheck(kind, info.backend, True, model=info.model)
    firmware = info.details.get("firmware") or info.details.get("firmware_version")
    check.details = f"firmware {firmware}" if firmware else ""
    try:
        if isinstance(device, Gripper):
            check.details = _join(check.details, f"gap {device.read_gap_mm():.1f} mm")
        elif isinstance(device, Arm):
            check.details = _join(check.details, f"height {device.read_height_mm():.1f} mm")
        elif isinstance(device, Camera):
            image = device.capture()
            check.details = _join(check.details, f"image {image.shape[1]}x{image.shape[0]}")
        elif isinstance(device, TactileSensor):
            check.rate_hz = _stream_rate_hz(device, clock)
            reading = device.read()
            forces = ", ".join(f"{f:.2f}" for f in reading.finger_forces_n)
            check.details = _join(check.details, f"forces {forces} N")
    except ForcepoolError as error:
        check.healthy = False
        check.error = f"{type(error).__name__}: {error}"
        check.hint = hint_for(error)
    stats = device.stats()
    if check.error is None and stats.get("last_error"):
        check.error = f"earlier: {stats['last_error']}"
    return check


def _stream_rate_hz(sensor: TactileSensor, clock: Clock) -> float | None:
    """The sensor's stream rate over STREAM_SAMPLE_S of rig time: its own figure where it has one."""
    steps = max(1, math.ceil(STREAM_SAMPLE_S / clock.period_s))
    distinct_t_s: set[float] = set()
    for _ in range(steps):
        clock.tick()
        distinct_t_s.add(sensor.read().t_s)
    rate = sensor.stats().get("rate_hz")
    if isinstance(rate, (int, float)):
        return float(rate)
    return len(distinct_t_s) / (steps * clock.period_s)


def _join(*parts: str) -> str:
    return ", ".join(part for part in parts if part)


def _already_open(device: Device) -> Device:
    return device


def _open_into(device_spec: DeviceSpec, force_limit_n: float, opened: list[Device]) -> Device:
    """Open one device of a rig file, keeping it in ``opened`` so it is shut down after its check."""
    opened.append(open_device_from_spec(device_spec, force_limit_n))
    return opened[-1]


def check_rig(spec: RigSpec, *, seed: int, force_limit_n: float) -> list[DeviceCheck]:
    """Check every device of the rig ``spec`` names; never raises for a device problem, it reports it."""
    if spec.registered is not None:
        try:
            rig = open_rig_spec(spec, seed=seed, force_limit_n=force_limit_n)
        except ForcepoolError as error:
            return [_failed("rig", spec.registered, error)]
        with rig:
            devices: list[tuple[str, Device]] = [
                ("gripper", rig.gripper), ("tactile", rig.tactile), ("camera", rig.camera), ("arm", rig.arm)
            ]
            return [_check_one(kind, functools.partial(_already_open, device), rig.clock) for kind, device in devices]
    clock = WallClock(spec.control_period_s)
    checks = []
    for device_spec in spec.devices:
        opened: list[Device] = []

        open_it = functools.partial(_open_into, device_spec, force_limit_n, opened)
        checks.append(_check_one(device_spec.kind, open_it, clock, backend=device_spec.backend))
        for device in opened:
            try:
                device.shutdown()
            except ForcepoolError as error:
                _log.error("shutting down %s after its check: %s", device_spec.kind, error)
    return checks


def _check_one(kind: str, get_device: Callable[[], Device], clock: Clock, backend: str = "") -> DeviceCheck:
    try:
        device = get_device()
    except ForcepoolError as error:
        return _failed(kind, backend, error)
    return _exercise(kind, device, clock)
