"""What every `collect` command shares: the consoles, the exit codes, and turning expected failures into one line.

Exit codes (also in the README and `collect --help`):
  0  measured / done          3  needs teleoperation       5  pool error
  1  internal error (a bug)   4  device fault              130 interrupted (Ctrl-C, SIGTERM, SIGHUP)
  2  bad input (unknown object, bad option, malformed catalog or rig file)
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Collection, Mapping, Sequence
from typing import TYPE_CHECKING, Any, Callable, Literal, Optional, TypeVar

import typer

from forcepool.collector.cli.exit_codes import EXIT_INTERRUPTED, EXIT_OK
from forcepool.protocols.errors import ForcepoolError

if TYPE_CHECKING:
    from rich.console import Console

#: Past this many rows a table prints plain columns even on a terminal: rich lays out about 2,000 rows a second.
RICH_TABLE_MAX_ROWS = 200

_Command = TypeVar("_Command", bound=Callable[..., Optional[int]])


@functools.cache
def _console(stderr: bool) -> Console:
    from rich.console import Console  # 40 ms of imports, which a command printing plain text never pays

    return Console(stderr=stderr, soft_wrap=True)


def __getattr__(name: str) -> Console:
    """``err_console`` and ``out_console``, the rich consoles on stderr and stdout, made when first used."""
    if name in ("err_console", "out_console"):
        return _console(stderr=name == "err_console")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
            _console(stderr=True).print(error_line(error), markup=False, highlight=False)
            raise typer.Exit(error.exit_code) from None
        except KeyboardInterrupt:
            _console(stderr=True).print("interrupted; what was recorded so far is kept")
            raise typer.Exit(EXIT_INTERRUPTED) from None
        raise typer.Exit(code or EXIT_OK)

    return wrapper  # type: ignore[return-value]


def print_table(title: str, cells: Mapping[str, Sequence[str]], *, numeric: Collection[str] = (),
                never_cut: Collection[str] = ("id",)) -> None:
    """A table on stdout: rich's on a terminal, :func:`plain_columns` in a pipe or past :data:`RICH_TABLE_MAX_ROWS`
    rows. The columns named in never_cut (the ids the user types back) are never cut or wrapped, at any width; in
    plain columns nothing is. The numeric columns are right-aligned."""
    count = len(next(iter(cells.values()), ()))
    if count <= RICH_TABLE_MAX_ROWS and _console(stderr=False).is_terminal:
        from rich import box
        from rich.table import Table

        table = Table(title=title, box=box.SIMPLE_HEAD)  # no column rules: more room at 80 columns
        for column, values in cells.items():
            justify: Literal["left", "right"] = "right" if column in numeric else "left"
            if column in never_cut:
                table.add_column(column, justify=justify, no_wrap=True,
                                 min_width=max((len(v) for v in values), default=len(column)))
            else:
                table.add_column(column, justify=justify)
        for row in zip(*cells.values(), strict=True):
            table.add_row(*row)
        _console(stderr=False).print(table)
    else:  # a pipe, or too many rows for rich (about half a millisecond a row): plain columns, nothing cut
        print(title)
        if count:
            print(plain_columns(cells, numeric))


def plain_columns(cells: Mapping[str, Sequence[str]], numeric: Collection[str] = ()) -> str:
    """Columns of text under their headers, two spaces apart, the numeric ones right-aligned, nothing cut."""
    padded = []
    for header, column in cells.items():  # a column at a time: at 10,000 rows, a cell at a time cost 0.1 s
        width = max(len(header), max(map(len, column), default=0))
        pad = str.rjust if header in numeric else str.ljust
        padded.append([pad(header, width), *map(pad, column, itertools.repeat(width, len(column)))])
    return "\n".join("  ".join(line).rstrip() for line in zip(*padded, strict=True))
