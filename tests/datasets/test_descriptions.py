"""Descriptions: append-only history in the pool, the latest shown by load_pool_table, bulk CSV all-or-nothing."""

from __future__ import annotations

import json
from datetime import datetime, timezone
from pathlib import Path
from types import SimpleNamespace

import pytest

from forcepool.datasets.catalog import load_catalog
from forcepool.datasets.descriptions import (
    DESCRIPTIONS_DIR,
    add_descriptions,
    describe,
    describe_from_csv,
    description_history,
    latest_descriptions,
    read_descriptions_csv,
)
from forcepool.datasets.pool import Pool
from forcepool.datasets.pool_table import load_pool_table
from forcepool.protocols.errors import ConfigurationError, PoolError


@pytest.fixture
def pool_root(tmp_path: Path, helpers: SimpleNamespace) -> Path:
    root = tmp_path / "pool"
    for object_id in ("egg", "mustard"):
        helpers.measure(Pool(root), object_id, n_trials=1)
    helpers.measure(Pool(root), "drill", n_trials=1, status="needs_teleop", f_star_n=None)
    return root


def _descriptions(root: Path) -> dict[str, str]:
    table = load_pool_table(root)
    return dict(zip(table["id"], table["description"], strict=True))


def _batch_files(root: Path) -> list[Path]:
    directory = root / DESCRIPTIONS_DIR
    return sorted(directory.iterdir()) if directory.is_dir() else []


def test_the_table_falls_back_to_the_catalog_description(pool_root: Path) -> None:
    assert _descriptions(pool_root)["egg"] == load_catalog()["egg"].description
    assert latest_descriptions(pool_root) == {}


def test_a_new_description_is_the_latest_and_the_history_stays(pool_root: Path) -> None:
    first = describe(pool_root, "egg", "  A brown hen's egg.  ", now=datetime(2026, 1, 2, tzinfo=timezone.utc))
    assert first.text == "A brown hen's egg." and first.time.startswith("2026-01-02T00:00:00")
    assert _descriptions(pool_root)["egg"] == "A brown hen's egg."
    first_file = _batch_files(pool_root)[0]
    first_bytes = first_file.read_bytes()

    describe(pool_root, "egg", "A white egg, 60 g, cracks above 25 N.")
    assert _descriptions(pool_root)["egg"] == "A white egg, 60 g, cracks above 25 N."
    assert _descriptions(pool_root)["mustard"] == load_catalog()["mustard"].description
    history = description_history(pool_root, "egg")
    assert [e.text for e in history] == ["A brown hen's egg.", "A white egg, 60 g, cracks above 25 N."]
    assert history[0].time < history[1].time and all(e.origin == "cli" for e in history)
    assert len(_batch_files(pool_root)) == 2 and first_file.read_bytes() == first_bytes  # never rewritten


def test_an_object_that_needs_teleop_can_be_described(pool_root: Path) -> None:
    describe(pool_root, "drill", "A cordless drill.")
    assert latest_descriptions(pool_root)["drill"].text == "A cordless drill."


def test_an_unknown_id_is_a_clear_error_and_writes_nothing(pool_root: Path) -> None:
    with pytest.raises(ConfigurationError, match=r"no sessions of 'eggs'.*did you mean 'egg'"):
        describe(pool_root, "eggs", "text")
    with pytest.raises(ConfigurationError, match="no sessions of 'banana'"):
        describe(pool_root, "banana", "text")  # in the catalog, but never measured
    assert _batch_files(pool_root) == []


def test_an_empty_text_or_a_missing_pool_is_refused(pool_root: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigurationError, match="empty"):
        describe(pool_root, "egg", "   ")
    with pytest.raises(PoolError, match="no pool here"):
        describe(tmp_path / "nowhere", "egg", "text")
    with pytest.raises(ConfigurationError, match="twice"):
        add_descriptions(pool_root, [("egg", "a"), ("egg", "b")])
    assert _batch_files(pool_root) == []


def test_a_bulk_csv_is_one_batch(pool_root: Path, tmp_path: Path) -> None:
    path = tmp_path / "d.csv"
    path.write_text('id,description\negg,"An egg, brown."\n\nmustard,A yellow bottle.\n', encoding="utf-8")
    entries = describe_from_csv(pool_root, path)
    assert [(e.object_id, e.text) for e in entries] == [("egg", "An egg, brown."), ("mustard", "A yellow bottle.")]
    assert len(_batch_files(pool_root)) == 1 and entries[0].origin == f"csv:{path}"
    assert _descriptions(pool_root) == {"egg": "An egg, brown.", "mustard": "A yellow bottle."}


@pytest.mark.parametrize(("text", "where"), [
    ("id,description\negg,fine\nmustard,\n", r"d\.csv:3: .*empty"),
    ("id,description\negg,fine\n,no id\n", r"d\.csv:3: empty id"),
    ("id,description\negg,fine\negg,again\n", r"d\.csv:3: 'egg' is already described on line 2"),
    ("id,text\negg,fine\n", r"d\.csv:1: the header lacks the column\(s\) description"),
    ("id,description\negg,fine\nmustard\n", r"d\.csv:3: 1 field"),
    ('id,description\negg,"two\nlines"\nmustard,\n', r"d\.csv:4: .*empty"),  # a quoted field spans lines 2-3
    ("id,description\negg,fine\nbanana,not measured\n", r"d\.csv:3: no sessions of 'banana'"),
    ("", r"d\.csv:1: empty description file"),
])
def test_a_bad_csv_row_names_its_line_and_nothing_is_written(pool_root: Path, tmp_path: Path, text: str,
                                                            where: str) -> None:
    path = tmp_path / "d.csv"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigurationError, match=where):
        describe_from_csv(pool_root, path)
    assert _batch_files(pool_root) == []


def test_read_descriptions_csv_accepts_a_bom_and_extra_columns(tmp_path: Path) -> None:
    path = tmp_path / "d.csv"
    path.write_bytes("\ufeffid,description,note\negg,An egg.,x\n".encode())
    assert read_descriptions_csv(path) == [("egg", "An egg.")]


def test_a_leftover_temporary_file_is_ignored_and_a_corrupt_batch_is_named(pool_root: Path) -> None:
    describe(pool_root, "egg", "An egg.")
    directory = pool_root / DESCRIPTIONS_DIR
    (directory / ".20990101T000000000000Z-abcdef.123456.tmp").write_text("{half", encoding="utf-8")
    assert _descriptions(pool_root)["egg"] == "An egg."
    bad = directory / "20990101T000000000000Z-abcdef.json"
    bad.write_text("{not json", encoding="utf-8")
    with pytest.raises(PoolError, match=str(bad)):
        load_pool_table(pool_root)
    bad.write_text(json.dumps({"format_version": 1, "entries": [{"object_id": "egg"}]}), encoding="utf-8")
    with pytest.raises(PoolError, match=r"entries\[0\]"):
        latest_descriptions(pool_root)


def test_filesystem_failures_are_pool_errors_naming_the_directory(pool_root: Path,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    directory = pool_root / DESCRIPTIONS_DIR
    directory.write_text("a file where the folder goes", encoding="utf-8")
    with pytest.raises(PoolError, match="cannot write descriptions: .*File exists") as caught:
        describe(pool_root, "egg", "An egg.")
    assert "never overwritten" not in str(caught.value)  # not mistaken for a batch that exists
    directory.unlink()
    describe(pool_root, "egg", "An egg.")
    real_iterdir = Path.iterdir

    def iterdir(self: Path):  # type: ignore[no-untyped-def]
        if self == directory:
            raise PermissionError(13, "Permission denied", str(self))
        return real_iterdir(self)

    monkeypatch.setattr(Path, "iterdir", iterdir)
    with pytest.raises(PoolError, match="cannot list descriptions: .*Permission denied"):
        latest_descriptions(pool_root)
    with pytest.raises(PoolError, match="cannot list descriptions"):
        load_pool_table(pool_root)


def test_a_non_utf8_byte_on_the_command_line_is_refused_and_leaves_no_file(pool_root: Path) -> None:
    """argv bytes that are not UTF-8 reach Python as lone surrogates; they must be one line, exit 2, and no
    temporary file may be left behind."""
    import os
    import subprocess
    import sys

    collect = os.fsencode(Path(sys.executable).with_name("collect"))
    done = subprocess.run([collect, b"pool", b"describe", b"egg", b"--text", b"bad \xff byte", b"--pool",
                           os.fsencode(pool_root)], capture_output=True, timeout=120)
    assert done.returncode == 2 and b"Traceback" not in done.stderr
    assert done.stderr.strip().splitlines() == [
        b"error: description of 'egg': the description is not UTF-8 text (byte 0xff at position 4)"]
    assert _batch_files(pool_root) == []
    with pytest.raises(ConfigurationError, match="not UTF-8"):
        describe(pool_root, "egg", "bad \udcff byte")
