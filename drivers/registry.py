"""Rigs and device backends chosen by name, the way python-can picks ``can.Bus(interface=...)``.

Each entry maps a name to ``"module:factory"``; the module is imported only when that rig or backend is opened, so
an optional backend's library (pyrealsense2, franky) is needed only by those who choose it. Third-party packages add
their own without forking, through entry points (``name = "package.module:factory"``):

- ``forcepool.rigs``: whole rigs, called as ``factory(seed=..., force_limit_n=..., **settings)``, returning a Rig;
- ``forcepool.grippers``, ``forcepool.tactile``, ``forcepool.cameras``, ``forcepool.arms``: single devices that a rig
  file names by ``backend``, called as ``factory(**settings)``; a gripper factory also gets ``force_limit_n=``.

A factory that declares a ``where`` parameter is also told where its settings came from (``rig file bench.toml
[gripper]``), for its errors; the others are called without it.
"""

from __future__ import annotations

import importlib
import inspect
import logging
from importlib.metadata import entry_points
from typing import Any, Callable, ClassVar

from pydantic import Field

from forcepool.drivers.interfaces import Device, Rig
from forcepool.protocols.errors import ConfigurationError
from forcepool.protocols.validation import SettingsModel

_log = logging.getLogger(__name__)

ENTRY_POINT_GROUP = "forcepool.rigs"


DEVICE_KINDS = ("gripper", "tactile", "camera", "arm")

DEVICE_ENTRY_POINT_GROUPS: dict[str, str] = {
    "gripper": "forcepool.grippers",
    "tactile": "forcepool.tactile",
    "camera": "forcepool.cameras",
    "arm": "forcepool.arms",
}

BUILTIN_BACKENDS: dict[str, dict[str, str]] = {
    "gripper": {"legato": "forcepool.drivers.legato:open_legato_gripper"},
    "tactile": {
        "forte": "forcepool.drivers.forte:open_forte_fingers",
        "can": "forcepool.drivers.can_tactile:open_can_tactile",
    },
    "camera": {
        "opencv": "forcepool.drivers.opencv_camera:open_opencv_camera",
        "realsense": "forcepool.drivers.realsense_camera:open_realsense_camera",
    },
    "arm": {"franka": "forcepool.drivers.franka_arm:open_franka_arm"},
}

DEFAULT_RIG = "sim"
DEFAULT_FORCE_LIMIT_N = 10.0


def _with_entry_points(builtin: dict[str, str], group: str) -> dict[str, str]:
    found = dict(builtin)
    for entry in entry_points(group=group):
        found.setdefault(entry.name, entry.value)
    return found


def available_rigs() -> dict[str, str]:
    """Every rig name known here, with its ``module:factory`` target. All come from entry points: forcepool's own
    ``sim`` and ``emulated`` (declared in its pyproject.toml, so that this package never names the simulation) and
    any other package's."""
    return _with_entry_points({}, ENTRY_POINT_GROUP)


def available_backends(kind: str) -> dict[str, str]:
    """Every backend of one device kind ("gripper", "tactile", "camera", "arm"), built-in and from entry points."""
    if kind not in DEVICE_KINDS:
        raise ConfigurationError(f"unknown device kind {kind!r}; kinds: {', '.join(DEVICE_KINDS)}")
    return _with_entry_points(BUILTIN_BACKENDS[kind], DEVICE_ENTRY_POINT_GROUPS[kind])


def _load_factory(what: str, target: str) -> Callable[..., Any]:
    module_name, _, attribute = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise ConfigurationError(f"{what} needs {error.name!r}, which is not installed: {error}") from error
    try:
        factory: Callable[..., Any] = getattr(module, attribute)
    except AttributeError as error:
        raise ConfigurationError(f"{what}: {module_name} has no factory {attribute!r}") from error
    return factory


class _ForceLimit(SettingsModel):
    """A force limit alone, in N: positive and finite."""

    what: ClassVar[str] = "force limit"
    force_limit_n: float = Field(gt=0)


def check_force_limit(force_limit_n: float, where: str = "force limit") -> float:
    """``force_limit_n`` as a float, or a ConfigurationError naming ``where`` when it is not a positive, finite
    number of newtons."""
    return _ForceLimit.from_settings({"force_limit_n": force_limit_n}, where).force_limit_n


def _call_factory(factory: Callable[..., Any], where: str | None, **arguments: Any) -> Any:
    """Call ``factory``, telling it ``where`` its settings came from when it declares that parameter."""
    if where is not None and _takes_where(factory):
        arguments["where"] = where
    return factory(**arguments)


def _takes_where(factory: Callable[..., Any]) -> bool:
    try:
        return "where" in inspect.signature(factory).parameters
    except (TypeError, ValueError):  # a builtin or an object without a signature
        return False


def open_rig(
    name: str = DEFAULT_RIG, *, seed: int = 0, force_limit_n: float = DEFAULT_FORCE_LIMIT_N, where: str | None = None,
    **settings: Any,
) -> Rig:
    """Open the rig called ``name`` with a seed (for simulated noise) and a force limit in newtons; ``where`` names
    the settings' source (a rig file's ``[settings]``) for the rig's errors."""
    rigs = available_rigs()
    if name not in rigs:
        raise ConfigurationError(f"unknown rig {name!r}; known rigs: {', '.join(sorted(rigs))} (or a rig file)")
    force_limit_n = check_force_limit(force_limit_n)
    factory = _load_factory(f"rig {name!r}", rigs[name])
    _log.debug("opening rig %s with %s", name, settings)
    rig = _call_factory(factory, where, seed=seed, force_limit_n=force_limit_n, **settings)
    if not isinstance(rig, Rig):
        raise ConfigurationError(f"rig {name!r} ({rigs[name]}) made a {type(rig).__name__}, not a Rig")
    return rig


def open_device(kind: str, backend: str, *, where: str | None = None, **settings: Any) -> Device:
    """Open one device of ``kind`` through the backend called ``backend`` with its settings; ``where`` names their
    source (a rig file's table) for the backend's errors."""
    backends = available_backends(kind)
    if backend not in backends:
        raise ConfigurationError(
            f"unknown {kind} backend {backend!r}; known {kind} backends: {', '.join(sorted(backends))}"
        )
    factory = _load_factory(f"{kind} backend {backend!r}", backends[backend])
    _log.debug("opening %s backend %s with %s", kind, backend, settings)
    device = _call_factory(factory, where, **settings)
    if not isinstance(device, Device):
        raise ConfigurationError(f"{kind} backend {backend!r} ({backends[backend]}) made a {type(device).__name__}, "
                                 "not a Device")
    return device
