"""The pool's table index (forcepool.datasets.pool_index): a derived cache that must never give a row the session
files do not, whatever happens to the files or to the index between two reads."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import pytest

from forcepool.datasets import pool_index
from forcepool.datasets.pool import Pool
from forcepool.datasets.pool_index import INDEX_FILE, table_fields_by_object
from forcepool.datasets.pool_table import load_pool_table
from forcepool.protocols.errors import PoolError


@pytest.fixture
def trust_every_key(monkeypatch: pytest.MonkeyPatch) -> None:
    """Trust keys recorded at once (the default waits a second after a change): the tests below then exercise the
    index's own comparison of keys, not the re-reading of freshly changed files."""
    monkeypatch.setattr(pool_index, "RACY_MARGIN_NS", -10**18)


def _rewrite_f_star(session_file: Path, f_star_n: float) -> None:
    """Change F* in place, every other byte kept (so 1.25 -> 2.25 keeps the file's size)."""
    text = session_file.read_text(encoding="utf-8")
    old = json.loads(text)["f_star_n"]
    assert text.count(f'"f_star_n": {old!r}') == 1
    session_file.write_text(text.replace(f'"f_star_n": {old!r}', f'"f_star_n": {f_star_n!r}'), encoding="utf-8")


def test_the_index_is_written_and_gives_the_rows_a_full_read_gives(helpers: SimpleNamespace, tmp_path: Path,
                                                                   trust_every_key: None) -> None:
    pool = Pool(tmp_path)
    for object_id in ("egg", "mustard", "banana"):
        helpers.measure(pool, object_id)
    first = load_pool_table(tmp_path)
    assert (tmp_path / INDEX_FILE).is_file()
    again = load_pool_table(tmp_path)  # from the index this time
    assert again.to_dict(orient="records") == first.to_dict(orient="records")
    assert list(first["id"]) == ["banana", "egg", "mustard"]


@pytest.mark.parametrize("margin", ["trusted", "default"])
def test_a_session_file_changed_by_hand_is_read_again(helpers: SimpleNamespace, tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch, margin: str) -> None:
    """Trusted keys: a change of size changes the key. The default margin: a change of the same size within the
    file system clock's tick of the indexing scan may keep every part of the key, so the reader looks again at
    anything changed within a second of the scan."""
    if margin == "trusted":
        monkeypatch.setattr(pool_index, "RACY_MARGIN_NS", -10**18)
    pool = Pool(tmp_path)
    final = helpers.measure(pool, "egg")
    before = float(load_pool_table(tmp_path)["f_star_n"][0])
    changed = before + (10.0 if margin == "trusted" else 1.0)  # 1.25 -> 11.25 changes the size, -> 2.25 does not
    size = (final / "session.json").stat().st_size
    _rewrite_f_star(final / "session.json", changed)
    assert ((final / "session.json").stat().st_size == size) == (margin == "default")
    assert load_pool_table(tmp_path)["f_star_n"][0] == pytest.approx(changed)


def test_a_session_added_or_removed_shows_at_once(helpers: SimpleNamespace, tmp_path: Path,
                                                  trust_every_key: None) -> None:
    pool = Pool(tmp_path)
    helpers.measure(pool, "egg")
    assert list(load_pool_table(tmp_path)["id"]) == ["egg"]
    second = helpers.measure(pool, "egg")
    mustard = helpers.measure(pool, "mustard")
    table = load_pool_table(tmp_path)
    assert list(table["id"]) == ["egg", "mustard"] and list(table["n_sessions"]) == [2, 1]
    assert table["session_id"][0] == second.name
    shutil.rmtree(mustard.parent.parent)
    shutil.rmtree(second)
    table = load_pool_table(tmp_path)
    assert list(table["id"]) == ["egg"] and list(table["n_sessions"]) == [1]


def _with_checksum(body: str) -> str:
    """An index file's text for body, with the checksum the index writes before it."""
    return f"{hashlib.sha256(body.encode()).hexdigest()}\n{body}"


@pytest.mark.parametrize("damage", ["garbage", "a value changed", "other layout", "a column too short",
                                    "a column too long", "truncated", "a directory"])
def test_a_damaged_index_costs_a_full_read_never_a_wrong_row(helpers: SimpleNamespace, tmp_path: Path,
                                                             trust_every_key: None, damage: str) -> None:
    pool = Pool(tmp_path)
    helpers.measure(pool, "egg")
    helpers.measure(pool, "mustard")
    expected = load_pool_table(tmp_path).to_dict(orient="records")
    index = tmp_path / INDEX_FILE
    stored = index.read_text()
    checksum, body = stored.split("\n", 1)
    assert hashlib.sha256(body.encode()).hexdigest() == checksum
    columns = json.loads(body)
    if damage == "garbage":
        index.write_bytes(b"\x00\xff not json")
    elif damage == "a value changed":  # valid JSON of the right layout, one F* off: only the checksum tells
        assert columns["fields"]["f_star_n"][0] != 7.5
        columns["fields"]["f_star_n"][0] = 7.5
        index.write_text(f"{checksum}\n{json.dumps(columns)}")
    elif damage == "other layout":  # the right checksum, the fields as a mapping per session instead of columns
        columns["fields"] = [dict(zip(columns["fields"], values, strict=True))
                             for values in zip(*columns["fields"].values(), strict=True)]
        index.write_text(_with_checksum(json.dumps(columns)))
    elif damage in ("a column too short", "a column too long"):  # the right checksum, one F* missing or one more
        if damage == "a column too short":
            columns["fields"]["f_star_n"].pop()
        else:
            columns["fields"]["f_star_n"].append(7.5)
        index.write_text(_with_checksum(json.dumps(columns)))
    elif damage == "truncated":
        index.write_text(stored[: len(stored) // 2])
    else:
        index.unlink()
        index.mkdir()
    assert load_pool_table(tmp_path).to_dict(orient="records") == expected
    if damage != "a directory":
        assert index.read_text() == stored  # rewritten whole


def test_an_index_of_the_old_layout_is_replaced(helpers: SimpleNamespace, tmp_path: Path,
                                                trust_every_key: None) -> None:
    pool = Pool(tmp_path)
    helpers.measure(pool, "egg")
    old = tmp_path / ".index" / "table-fields-v1.json"
    old.parent.mkdir()
    old.write_text('{"objects": {}}')  # what it says is never read: the name is the layout
    assert list(load_pool_table(tmp_path)["id"]) == ["egg"]
    assert (tmp_path / INDEX_FILE).is_file() and not old.exists()


def test_a_corrupt_session_is_still_an_error_after_indexing(helpers: SimpleNamespace, tmp_path: Path,
                                                            trust_every_key: None) -> None:
    pool = Pool(tmp_path)
    final = helpers.measure(pool, "egg")
    load_pool_table(tmp_path)
    (final / "session.json").write_text('{"format_version": 1, "sess', encoding="utf-8")
    with pytest.raises(PoolError, match="session.json: corrupt session file"):
        load_pool_table(tmp_path)


def test_an_image_replaced_by_a_link_out_of_the_session_after_indexing_is_refused(
        helpers: SimpleNamespace, tmp_path: Path, trust_every_key: None) -> None:
    pool = Pool(tmp_path / "pool")
    final = helpers.measure(pool, "egg")
    image = Path(load_pool_table(pool.root)["image_path"][0])
    shutil.rmtree(image.parent)
    image.parent.symlink_to("/etc")  # the session.json is untouched: only the read-time check can see this
    with pytest.raises(PoolError, match="leads out of the session directory"):
        table_fields_by_object(pool)
    assert final.is_dir()


def test_unfinished_batch_sessions_stay_hidden(helpers: SimpleNamespace, tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch, trust_every_key: None) -> None:
    pool = Pool(tmp_path)
    final = helpers.measure(pool, "egg")
    load_pool_table(tmp_path)
    # the journal of a batch killed half-way, stood in by its effect: it names this session
    monkeypatch.setattr(Pool, "unfinished_batch_sessions", lambda self: {final.name})
    assert table_fields_by_object(pool) == {}
    assert load_pool_table(tmp_path).empty


def test_an_unchanged_pool_is_read_from_the_index_alone(helpers: SimpleNamespace, tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch,
                                                        trust_every_key: None) -> None:
    pool = Pool(tmp_path)
    for object_id in ("egg", "mustard"):
        helpers.measure(pool, object_id)
    first = table_fields_by_object(pool)
    written = (tmp_path / INDEX_FILE).stat().st_mtime_ns

    def no_full_read(*_args: object) -> None:
        raise AssertionError("a session was read in full")

    monkeypatch.setattr(Pool, "load_session", no_full_read)
    assert table_fields_by_object(pool) == first
    assert (tmp_path / INDEX_FILE).stat().st_mtime_ns == written  # nothing changed, nothing rewritten
