"""Rigs chosen by name, the way python-can picks ``can.Bus(interface=...)``.

Each entry maps a name to ``"module:factory"``; the module is imported only when that rig is opened, so an optional
backend's library is needed only by those who choose it. Third-party packages add rigs through the entry point
group ``forcepool.rigs`` (``name = "package.module:factory"``) without forking.

A factory is called as ``factory(seed=..., force_limit_n=..., **settings)`` and returns a :class:`Rig`.
"""

from __future__ import annotations

import importlib
import logging
from importlib.metadata import entry_points
from typing import Any, Callable

from forcepool.drivers.interfaces import Rig
from forcepool.protocols.errors import ConfigurationError

_log = logging.getLogger(__name__)

ENTRY_POINT_GROUP = "forcepool.rigs"

BUILTIN_RIGS: dict[str, str] = {
    "sim": "forcepool.sim.rig:open_sim_rig",
}

DEFAULT_RIG = "sim"
DEFAULT_FORCE_LIMIT_N = 10.0


def available_rigs() -> dict[str, str]:
    """Every rig name known here, built-in and from entry points, with its ``module:factory`` target."""
    rigs = dict(BUILTIN_RIGS)
    for entry in entry_points(group=ENTRY_POINT_GROUP):
        rigs.setdefault(entry.name, entry.value)
    return rigs


def _load_factory(name: str, target: str) -> Callable[..., Rig]:
    module_name, _, attribute = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise ConfigurationError(f"rig {name!r} needs {error.name!r}, which is not installed: {error}") from error
    try:
        return getattr(module, attribute)
    except AttributeError as error:
        raise ConfigurationError(f"rig {name!r}: {module_name} has no factory {attribute!r}") from error


def open_rig(
    name: str = DEFAULT_RIG, *, seed: int = 0, force_limit_n: float = DEFAULT_FORCE_LIMIT_N, **settings: Any
) -> Rig:
    """Open the rig called ``name`` with a seed (for simulated noise) and a force limit in newtons."""
    rigs = available_rigs()
    if name not in rigs:
        raise ConfigurationError(f"unknown rig {name!r}; known rigs: {', '.join(sorted(rigs))}")
    if not force_limit_n > 0:
        raise ConfigurationError(f"force_limit_n must be positive, got {force_limit_n}")
    factory = _load_factory(name, rigs[name])
    _log.debug("opening rig %s with %s", name, settings)
    return factory(seed=seed, force_limit_n=force_limit_n, **settings)
