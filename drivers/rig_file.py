"""Rig files: a TOML file that names the backend and settings of each device, the force limit and calibrations.

Two forms. A rig of real devices::

    name = "bench-legato"
    force_limit_n = 10.0
    control_period_s = 0.002

    [gripper]
    backend = "legato"
    port = "/dev/serial/by-id/usb-FTDI_USB__-__Serial_Converter_FT4TFSV6-if00-port0"

    [tactile]
    backend = "forte"
    port = "/dev/serial/by-id/usb-Espressif_USB_JTAG_serial_debug_unit_DC:DA:0C:1F:2A:3C-if00"
    calibration = "fingers-calibration.json"   # relative to this file

    [camera]
    backend = "realsense"

    [arm]
    backend = "franka"
    host = "172.16.0.2"

or a built-in (or entry-point) rig with settings of its own::

    rig = "emulated"
    force_limit_n = 10.0
    [settings]
    servo_fault = "none"

``--rig`` on the command line takes a rig name or the path of such a file.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from forcepool.drivers.hardware_rig import HardwareRig, close_quietly
from forcepool.drivers.interfaces import Device, Rig
from forcepool.drivers.registry import DEVICE_KINDS, check_force_limit, open_device, open_rig
from forcepool.protocols.errors import ConfigurationError

# Settings that name a file: a relative path in a rig file is relative to the rig file's folder.
PATH_SETTINGS = frozenset({"calibration"})
_TOP_LEVEL = frozenset({"name", "rig", "force_limit_n", "control_period_s", "settings", *DEVICE_KINDS})


@dataclass(frozen=True)
class DeviceSpec:
    """One device of a rig file: its kind, backend name and settings."""

    kind: str
    backend: str
    settings: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class RigSpec:
    """What ``--rig`` names: a registered rig with settings, or a rig of devices from a file.

    ``force_limit_n`` is None when the file leaves it to the command line (or the default).
    """

    name: str
    source: str | None = None
    registered: str | None = None
    settings: dict[str, Any] = field(default_factory=dict)
    devices: tuple[DeviceSpec, ...] = ()
    force_limit_n: float | None = None
    control_period_s: float = 0.002


def looks_like_rig_file(value: str) -> bool:
    """Whether a ``--rig`` value is a path (it ends in .toml or names an existing file) rather than a rig name."""
    return value.endswith(".toml") or "/" in value or Path(value).is_file()


def resolve_rig_spec(value: str) -> RigSpec:
    """Turn a ``--rig`` value (a rig name or a rig file path) into a RigSpec."""
    if looks_like_rig_file(value):
        return load_rig_file(Path(value))
    return RigSpec(name=value, registered=value)


def load_rig_file(path: Path) -> RigSpec:
    """Read and check a rig file; every error names the file and the field."""
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as error:
        raise ConfigurationError(f"rig file {path} does not exist") from error
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigurationError(f"rig file {path}: cannot read it: {error}") from error
    except tomllib.TOMLDecodeError as error:
        raise ConfigurationError(f"rig file {path}: not valid TOML: {error}") from error
    unknown = sorted(set(data) - _TOP_LEVEL)
    if unknown:
        raise ConfigurationError(
            f"rig file {path}: unknown field {unknown[0]!r}; known fields: {', '.join(sorted(_TOP_LEVEL))}"
        )
    name = str(data.get("name", path.stem))
    force_limit_n = None
    if "force_limit_n" in data:
        try:
            force_limit_n = check_force_limit(data["force_limit_n"])
        except ConfigurationError as error:
            raise ConfigurationError(f"rig file {path}: {error}") from error
    period_s = data.get("control_period_s", 0.002)
    if not isinstance(period_s, (int, float)) or not period_s > 0:
        raise ConfigurationError(f"rig file {path}: control_period_s must be a positive number of seconds")
    if "rig" in data:
        present = [kind for kind in DEVICE_KINDS if kind in data]
        if present:
            raise ConfigurationError(
                f"rig file {path}: give either rig = NAME or device tables, not both (found [{present[0]}])"
            )
        settings = data.get("settings", {})
        if not isinstance(settings, dict):
            raise ConfigurationError(f"rig file {path}: [settings] must be a table")
        return RigSpec(
            name=name, source=str(path), registered=str(data["rig"]), settings=settings,
            force_limit_n=force_limit_n, control_period_s=float(period_s),
        )
    devices = tuple(_device_spec(path, data, kind) for kind in DEVICE_KINDS)
    return RigSpec(
        name=name, source=str(path), devices=devices, force_limit_n=force_limit_n, control_period_s=float(period_s)
    )


def _device_spec(path: Path, data: dict[str, Any], kind: str) -> DeviceSpec:
    table = data.get(kind)
    if table is None:
        raise ConfigurationError(f"rig file {path}: no [{kind}] table (a rig needs {', '.join(DEVICE_KINDS)})")
    if not isinstance(table, dict) or not isinstance(table.get("backend"), str):
        raise ConfigurationError(f"rig file {path}: [{kind}] needs backend = \"NAME\"")
    settings = {key: value for key, value in table.items() if key != "backend"}
    for key in PATH_SETTINGS & set(settings):
        settings[key] = str((path.parent / str(settings[key])).resolve())
    return DeviceSpec(kind=kind, backend=table["backend"], settings=settings)


def open_device_from_spec(spec: DeviceSpec, force_limit_n: float) -> Device:
    """Open one device of a rig file (a gripper also gets the rig's force limit in N)."""
    settings = dict(spec.settings)
    if spec.kind == "gripper":
        settings["force_limit_n"] = force_limit_n
    return open_device(spec.kind, spec.backend, **settings)


def open_rig_spec(spec: RigSpec, *, seed: int = 0, force_limit_n: float) -> Rig:
    """Open what a RigSpec names with the force limit in N (already resolved from the command line and the file)."""
    if spec.registered is not None:
        return open_rig(spec.registered, seed=seed, force_limit_n=force_limit_n, **spec.settings)
    opened: list[Device] = []
    try:
        for device_spec in spec.devices:
            opened.append(open_device_from_spec(device_spec, force_limit_n))
    except BaseException:
        close_quietly(opened)
        raise
    gripper, tactile, camera, arm = opened
    return HardwareRig(
        spec.name, gripper=gripper, tactile=tactile, camera=camera, arm=arm,  # type: ignore[arg-type]
        force_limit_n=force_limit_n, control_period_s=spec.control_period_s, source=spec.source,
    )
