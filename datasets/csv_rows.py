"""Reading a small CSV file whose errors name the file and the line (``FILE:LINE: ...``).

The description, import, predictions and calibration readings files are all read the same way: UTF-8 (a byte-order
mark is allowed), the first non-blank row is the header, blank rows are skipped, and each row keeps the first physical
line it starts on, so a quoted cell that spans lines does not shift the line numbers of the rows after it. What a row
must contain is the caller's business; this module only gets the file into rows or says, in one line, why it cannot.
"""

from __future__ import annotations

import codecs
import csv
import io
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

from forcepool.protocols.errors import ConfigurationError

__all__ = ["CsvRow", "read_csv_table"]


class CsvRow(NamedTuple):
    """One non-blank row after the header."""

    line: int
    """The first physical line of the row (1-based; a quoted cell may carry it over further lines)."""
    cells: list[str]
    """The row's cells as written (not stripped); there may be fewer or more than the header has."""
    values: dict[str, str]
    """The cells by header name; a column the row is too short for is absent, and cells past the header are not
    in it (compare ``len(cells)`` with the header's length to tell)."""


def _line_of(text: str) -> int:
    """The line number of the position just past text (newlines as csv counts them: \\n, \\r\\n or \\r)."""
    return text.count("\n") + text.count("\r") - text.count("\r\n") + 1


def _decode(path: Path, data: bytes, what: str) -> str:
    if data.startswith(codecs.BOM_UTF8):
        data = data[len(codecs.BOM_UTF8):]
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = _line_of(data[: exc.start].decode("utf-8"))
        raise ConfigurationError(f"{path}:{line}: the {what} is not UTF-8 text "
                                 f"(byte 0x{data[exc.start]:02x}: {exc.reason})") from None


def read_csv_table(path: Path, required_columns: Sequence[str], what: str) -> tuple[list[str], list[CsvRow]]:
    """Read a CSV file: return its header (names stripped) and its non-blank rows after it, in file order.

    what names the file in messages ("predictions file"). A row is blank when every cell is empty or white space.
    ConfigurationError, one line naming the file (and the line where there is one), when the file does not exist,
    cannot be read, is not UTF-8 text or not valid CSV, has no header (nothing but blank lines), or its header lacks
    one of required_columns. A file with a header and no rows is not an error here.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ConfigurationError(f"{path}: no such {what}") from None
    except OSError as exc:
        raise ConfigurationError(f"{path}: cannot read the {what}: {exc.strerror or exc}") from None
    text = _decode(path, data, what)
    expected = ",".join(required_columns)
    reader = csv.reader(io.StringIO(text, newline=""))
    header: list[str] | None = None
    rows: list[CsvRow] = []
    start = 1  # the first line of the next row: the line after the last one read
    try:
        for cells in reader:
            line, start = start, reader.line_num + 1
            if not any(cell.strip() for cell in cells):
                continue
            if header is None:
                header = [cell.strip() for cell in cells]
                missing = [c for c in required_columns if c not in header]
                if missing:
                    raise ConfigurationError(f"{path}:{line}: the header lacks the column(s) {', '.join(missing)} "
                                             f"(expected {expected}; got {','.join(header)})")
                continue
            rows.append(CsvRow(line, cells, dict(zip(header, cells, strict=False))))
    except csv.Error as exc:
        raise ConfigurationError(f"{path}:{reader.line_num}: the {what} is not valid CSV: {exc}") from None
    if header is None:
        raise ConfigurationError(f"{path}:1: empty {what} (expected a header line {expected})")
    return header, rows
