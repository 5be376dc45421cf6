"""The exit codes of every `collect` command (also in the README and `collect --help`)."""

from __future__ import annotations

from forcepool.protocols.errors import ConfigurationError, DeviceError, ForcepoolError, PoolError

EXIT_OK = 0
EXIT_INTERNAL = ForcepoolError.exit_code  # an uncaught exception: Python's own exit code 1, with its traceback
EXIT_BAD_INPUT = ConfigurationError.exit_code  # also typer's code for a usage error
EXIT_NEEDS_TELEOP = 3
EXIT_DEVICE_FAULT = DeviceError.exit_code
EXIT_POOL_ERROR = PoolError.exit_code
EXIT_INTERRUPTED = 130

EXIT_CODES_HELP = (
    "Exit codes: 0 measured, 1 internal error, 2 bad input, 3 needs teleoperation, 4 device fault, 5 pool error, "
    "130 interrupted."
)
