"""read_csv_table: the header, each non-blank row with its first physical line, and one-line errors naming the file
and the line."""

from __future__ import annotations

from pathlib import Path

import pytest

from forcepool.datasets.csv_rows import CsvRow, read_csv_table
from forcepool.protocols.errors import ConfigurationError

COLUMNS = ("id", "value")


def write(path: Path, data: str | bytes) -> Path:
    path.write_bytes(data.encode("utf-8") if isinstance(data, str) else data)
    return path


def lines(path: Path) -> list[int]:
    return [row.line for row in read_csv_table(path, COLUMNS, "test file")[1]]


def test_header_and_rows_with_their_cells_and_values(tmp_path: Path) -> None:
    path = write(tmp_path / "t.csv", "\ufeff id , value ,note\na,1,x\nb,2\n")
    header, rows = read_csv_table(path, COLUMNS, "test file")
    assert header == ["id", "value", "note"]
    assert rows == [CsvRow(2, ["a", "1", "x"], {"id": "a", "value": "1", "note": "x"}),
                    CsvRow(3, ["b", "2"], {"id": "b", "value": "2"})]  # a short row: no "note"


def test_blank_lines_are_skipped_and_counted(tmp_path: Path) -> None:
    path = write(tmp_path / "t.csv", "\n\nid,value\n\na,1\n , \n,,\nb,2\n\n")
    assert read_csv_table(path, COLUMNS, "test file")[0] == ["id", "value"]
    assert lines(path) == [5, 8]


def test_a_quoted_cell_over_several_lines_keeps_its_first_line_and_the_next_rows_theirs(tmp_path: Path) -> None:
    path = write(tmp_path / "t.csv", 'id,value\na,"one\ntwo\nthree"\n\nb,2\nc,"x\r\ny"\r\nd,4\n')
    header, rows = read_csv_table(path, COLUMNS, "test file")
    assert [(row.line, row.values["id"]) for row in rows] == [(2, "a"), (6, "b"), (7, "c"), (9, "d")]
    assert rows[0].values["value"] == "one\ntwo\nthree"


@pytest.mark.parametrize("newline", ["\r\n", "\r"])
def test_other_line_endings_count_the_same(tmp_path: Path, newline: str) -> None:
    path = write(tmp_path / "t.csv", newline.join(["id,value", "a,1", "", "b,2", ""]))
    assert lines(path) == [2, 4]


def test_a_header_with_no_rows_is_not_an_error_here(tmp_path: Path) -> None:
    assert read_csv_table(write(tmp_path / "t.csv", "id,value\n\n"), COLUMNS, "test file") == (["id", "value"], [])


def errors(path: Path) -> str:
    with pytest.raises(ConfigurationError) as info:
        read_csv_table(path, COLUMNS, "test file")
    message = str(info.value)
    assert message.startswith(str(path)) and "\n" not in message
    return message


def test_a_missing_file(tmp_path: Path) -> None:
    assert errors(tmp_path / "none.csv") == f"{tmp_path / 'none.csv'}: no such test file"


def test_an_unreadable_file(tmp_path: Path) -> None:
    folder = tmp_path / "folder.csv"
    folder.mkdir()
    assert errors(folder).startswith(f"{folder}: cannot read the test file: ")


def test_not_utf8_names_the_line(tmp_path: Path) -> None:
    path = write(tmp_path / "t.csv", b"\xef\xbb\xbfid,value\r\na,1\r\nb,caf\xe9\r\n")
    assert errors(path) == f"{path}:3: the test file is not UTF-8 text (byte 0xe9: invalid continuation byte)"


def test_malformed_csv_names_the_line(tmp_path: Path) -> None:
    path = write(tmp_path / "t.csv", "id,value\na,1\nb," + "x" * 200_000 + "\n")
    message = errors(path)
    assert message.startswith(f"{path}:3: the test file is not valid CSV: field larger than field limit")


@pytest.mark.parametrize("text", ["", "\n \n,\n"])
def test_an_empty_file_has_no_header(tmp_path: Path, text: str) -> None:
    path = write(tmp_path / "t.csv", text)
    assert errors(path) == f"{path}:1: empty test file (expected a header line id,value)"


def test_missing_columns_are_named_with_the_header_line(tmp_path: Path) -> None:
    path = write(tmp_path / "t.csv", "\nname,other\na,1\n")
    assert errors(path) == (f"{path}:2: the header lacks the column(s) id, value (expected id,value; "
                            f"got name,other)")


def test_missing_columns_are_reported_before_a_malformed_row_after_the_header(tmp_path: Path) -> None:
    path = write(tmp_path / "t.csv", "id\na," + "x" * 200_000 + "\n")
    assert f"{path}:1: the header lacks the column(s) value" in errors(path)
