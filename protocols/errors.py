"""The typed errors of forcepool.

One base, :class:`ForcepoolError`, and a subclass per kind. Where a standard library type fits, it is mixed in,
so that callers who know nothing of forcepool can still catch it (a :class:`DeviceTimeoutError` is also a
:class:`TimeoutError`). Each kind carries the CLI exit code it maps to, so the command line gives one clear line
and a distinct exit code without a table of its own.
"""

from __future__ import annotations


class ForcepoolError(Exception):
    """Base of every error forcepool raises on purpose.

    ``hint``, when given, tells the user what to try (add yourself to the dialout group, check the baud rate, ...);
    ``collect doctor`` prints it beside the error.
    """

    exit_code: int = 1

    def __init__(self, *args: object, hint: str | None = None) -> None:
        super().__init__(*args)
        self.hint = hint


class ConfigurationError(ForcepoolError, ValueError):
    """A configuration, catalog entry, parameter or command-line value is wrong (bad input)."""

    exit_code = 2


class DeviceError(ForcepoolError, OSError):
    """A device cannot be reached or misbehaves."""

    exit_code = 4


class DeviceTimeoutError(DeviceError, TimeoutError):
    """A device did not answer in time."""


class DeviceFaultError(DeviceError):
    """A device reported a fault; ``bits`` names the decoded fault flags (for example ``["overload"]``)."""

    def __init__(self, message: str, bits: list[str] | None = None, hint: str | None = None) -> None:
        super().__init__(message, hint=hint)
        self.bits = list(bits or [])


class ForceLimitError(DeviceError):
    """A command would drive the grasp force past the configured force limit."""


class ProtocolError(ForcepoolError, ValueError):
    """Bytes on a wire do not form a valid packet or line."""

    exit_code = 4


class PoolError(ForcepoolError):
    """The experience pool on disk is unreadable, inconsistent, or cannot be written."""

    exit_code = 5
