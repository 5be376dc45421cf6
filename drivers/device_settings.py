"""Checking a rig file's device table against the settings a backend knows."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from forcepool.protocols.errors import ConfigurationError


def reject_unknown_settings(settings: Mapping[str, Any], known: Iterable[str], what: str, table: str) -> None:
    """Raise a ConfigurationError naming the first key of ``settings`` that is not in ``known``, listing the known
    ones; ``what`` names the device ("LEGATO gripper") and ``table`` its rig-file table ("gripper")."""
    known = list(known)
    unknown = [key for key in settings if key not in known]
    if unknown:
        raise ConfigurationError(
            f"{what}: unknown setting {unknown[0]!r}; known settings: {', '.join(known)}",
            hint=f"check the spelling in the [{table}] table of the rig file",
        )
