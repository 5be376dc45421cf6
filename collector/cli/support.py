"""What every `collect` command shares: the consoles, the exit codes, and turning expected failures into one line.

Exit codes (also in the README and `collect --help`):
  0  measured / done          3  needs teleoperation       5  pool error
  1  internal error (a bug)   4  device fault              130 interrupted (Ctrl-C, SIGTERM, SIGHUP)
  2  bad input (unknown object, bad option, malformed catalog or rig file)
"""

from __future__ import annotations

import functools
from typing import Any, Callable, Optional, TypeVar

import typer
from rich.console import Console

from forcepool.collector.cli.exit_codes import EXIT_INTERRUPTED, EXIT_OK
from forcepool.protocols.errors import ForcepoolError

err_console = Console(stderr=True, soft_wrap=True)
out_console = Console(soft_wrap=True)

_Command = TypeVar("_Command", bound=Callable[..., Optional[int]])


def error_line(error: ForcepoolError) -> str:
    """The one line an expected failure prints: the error, and what to try when it says."""
    hint = f" (hint: {error.hint})" if error.hint else ""
    return f"error: {error}{hint}"


def exits_cleanly(command: _Command) -> _Command:
    """Turn a command's return value into its exit code, and every expected failure into one line and its code."""

    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> None:
        try:
            code = command(*args, **kwargs)
        except ForcepoolError as error:
            err_console.print(error_line(error), markup=False, highlight=False)
            raise typer.Exit(error.exit_code) from None
        except KeyboardInterrupt:
            err_console.print("interrupted; what was recorded so far is kept")
            raise typer.Exit(EXIT_INTERRUPTED) from None
        raise typer.Exit(code or EXIT_OK)

    return wrapper  # type: ignore[return-value]
