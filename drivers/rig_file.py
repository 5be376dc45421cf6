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
    pad_friction = 0.8

``--rig`` on the command line takes a rig name or the path of such a file.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from pydantic import Field, model_validator

from forcepool.drivers.hardware_rig import HardwareRig, close_quietly
from forcepool.drivers.interfaces import Device, Rig
from forcepool.drivers.registry import DEVICE_KINDS, open_device, open_rig
from forcepool.protocols.errors import ConfigurationError
from forcepool.protocols.validation import SettingsModel, validate_model

# Settings that name a file: a relative path in a rig file is relative to the rig file's folder.
PATH_SETTINGS = frozenset({"calibration"})


class RigFileTable(SettingsModel):
    """The top level of a rig file: a name, the force limit in N, the control period in s, and either a registered
    ``rig`` with its ``[settings]`` or one table per device kind (each checked by :func:`_device_spec`, its
    settings by the backend)."""

    what: ClassVar[str] = "rig file"

    name: str | None = None
    rig: str | None = Field(None, min_length=1)
    force_limit_n: float | None = Field(None, gt=0)
    control_period_s: float = Field(0.002, gt=0)
    settings: dict[str, Any] = Field(default_factory=dict)
    gripper: Any = None
    tactile: Any = None
    camera: Any = None
    arm: Any = None

    @model_validator(mode="after")
    def _rig_or_devices(self) -> RigFileTable:
        present = [kind for kind in DEVICE_KINDS if getattr(self, kind) is not None]
        if self.rig is not None and present:
            raise ValueError(f"give either rig = NAME or device tables, not both (found [{present[0]}])")
        return self


@dataclass(frozen=True)
class DeviceSpec:
    """One device of a rig file: its kind, backend name and settings."""

    kind: str
    backend: str
    settings: dict[str, Any] = field(default_factory=dict)
    where: str | None = None  # the file and table the settings came from, for the backend's errors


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
    top = validate_model(RigFileTable, data, f"rig file {path}", noun="field")
    name = top.name if top.name is not None else path.stem
    if top.rig is not None:
        return RigSpec(
            name=name, source=str(path), registered=top.rig, settings=top.settings,
            force_limit_n=top.force_limit_n, control_period_s=top.control_period_s,
        )
    devices = tuple(_device_spec(path, data, kind) for kind in DEVICE_KINDS)
    return RigSpec(
        name=name, source=str(path), devices=devices, force_limit_n=top.force_limit_n,
        control_period_s=top.control_period_s,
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
    return DeviceSpec(kind=kind, backend=table["backend"], settings=settings, where=f"rig file {path} [{kind}]")


def open_device_from_spec(spec: DeviceSpec, force_limit_n: float) -> Device:
    """Open one device of a rig file (a gripper also gets the rig's force limit in N)."""
    settings = dict(spec.settings)
    if spec.kind == "gripper":
        settings["force_limit_n"] = force_limit_n
    return open_device(spec.kind, spec.backend, where=spec.where, **settings)


def open_rig_spec(spec: RigSpec, *, seed: int = 0, force_limit_n: float) -> Rig:
    """Open what a RigSpec names with the force limit in N (already resolved from the command line and the file)."""
    if spec.registered is not None:
        where = f"rig file {spec.source} [settings]" if spec.source is not None else None
        return open_rig(spec.registered, seed=seed, force_limit_n=force_limit_n, where=where, **spec.settings)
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
