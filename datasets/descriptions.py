"""Object descriptions in the pool: the short text the predictor shows beside each experience, kept with its history.

The catalog gives each object a one-sentence description, and each session stores it in its object snapshot. A
researcher often wants a better one (what the object is made of, how it breaks) without re-measuring: that is a
description entry. Entries are append-only, like sessions: adding one never changes or removes another, and the
latest entry of an object is what :func:`forcepool.datasets.pool.load_pool_table` shows in its ``description``
column (an object with no entry shows its snapshot's catalog description).

Layout: each call that adds descriptions writes one batch file::

    <root>/descriptions/<batch_id>.json   {"format_version": 1, "batch_id": ..., "created_at": ..., "origin": ...,
                                           "entries": [{"object_id": ..., "text": ..., "time": ...}, ...]}

A batch is written to a hidden temporary file, fsynced, and linked into place under a name that cannot exist yet
(the link fails rather than overwrite), so a bulk update from a CSV file is all-or-nothing even if the process is
killed midway. Batch ids sort by creation time (the same form as session ids), so history order is file order.
"""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from forcepool.datasets.catalog import did_you_mean
from forcepool.datasets.csv_rows import read_csv_table
from forcepool.datasets.pool import Pool, fsync_path, new_session_id
from forcepool.datasets.records import FORMAT_VERSION, DescriptionBatch, DescriptionItem, record_json
from forcepool.protocols.errors import ConfigurationError, PoolError
from forcepool.protocols.validation import validate_model

__all__ = [
    "DESCRIPTIONS_DIR",
    "DescriptionEntry",
    "add_descriptions",
    "describe",
    "describe_from_csv",
    "description_history",
    "latest_descriptions",
    "read_descriptions_csv",
]

DESCRIPTIONS_DIR = "descriptions"
#: The columns a bulk description file must have (others are ignored).
CSV_COLUMNS = ("id", "description")


@dataclass(frozen=True)
class DescriptionEntry:
    """One description of one object, as stored.

    Attributes:
        object_id: the object's id in the pool.
        text: the description (stripped of surrounding whitespace, never empty).
        time: ISO 8601 UTC time the entry was added.
        batch_id: the batch file that holds it (entries added together share one).
        origin: where it came from: ``"cli"`` for one given with ``--text``, ``"csv:<path>"`` for a bulk file,
            ``"vlm"`` for one a vision-language model wrote (``collect pool describe --auto``).
        model: the model that wrote it (None for a person's).
        prompt_version: the version of the prompt file the model was given (None for a person's).
    """

    object_id: str
    text: str
    time: str
    batch_id: str
    origin: str
    model: str | None = None
    prompt_version: str | None = None


def _clean_text(text: object, where: str) -> str:
    if not isinstance(text, str):
        raise ConfigurationError(f"{where}: the description must be text, got {type(text).__name__}")
    try:
        text.encode("utf-8")
    except UnicodeEncodeError as exc:  # bytes that were not UTF-8 arrive from argv or a file as lone surrogates
        bad_byte = ord(text[exc.start]) - 0xDC00
        shown = f"byte 0x{bad_byte:02x}" if 0x80 <= bad_byte <= 0xFF else f"character {text[exc.start]!r}"
        raise ConfigurationError(f"{where}: the description is not UTF-8 text ({shown} at position "
                                 f"{exc.start})") from None
    cleaned = text.strip()
    if not cleaned:
        raise ConfigurationError(f"{where}: the description is empty")
    return cleaned


def _check_known(pool: Pool, object_ids: Sequence[str], where: dict[str, str] | None = None) -> None:
    known = set(pool.object_ids())
    for object_id in object_ids:
        if object_id not in known:
            hint = did_you_mean(object_id, sorted(known))
            prefix = f"{where[object_id]}: " if where and object_id in where else ""
            raise ConfigurationError(
                f"{prefix}no sessions of {object_id!r} in {pool.root}: only measured or imported objects can be "
                f"described{hint}"
            )


def add_descriptions(
    pool_root: Path, items: Sequence[tuple[str, str]], *, origin: str = "cli", now: datetime | None = None,
    model: str | None = None, prompt_version: str | None = None,
) -> list[DescriptionEntry]:
    """Add one description per (object_id, text) pair, all in one atomic batch; return the entries written.

    model and prompt_version say which model wrote the texts from which prompt (both kept with each entry).

    Every object must have at least one session in the pool (ConfigurationError otherwise, naming it and the closest
    ids); texts are stripped and must not be empty; an object may appear once per batch. Nothing is written unless
    every item is good. Earlier descriptions are kept: the new ones become the latest.
    """
    pool = Pool(Path(pool_root))
    if not pool.root.exists():
        raise PoolError(f"{pool.root}: no pool here (the directory does not exist)")
    if not items:
        raise ConfigurationError("no descriptions to add")
    cleaned: list[tuple[str, str]] = []
    seen: set[str] = set()
    for object_id, text in items:
        if object_id in seen:
            raise ConfigurationError(f"{object_id!r} is described twice in one batch")
        seen.add(object_id)
        cleaned.append((object_id, _clean_text(text, f"description of {object_id!r}")))
    _check_known(pool, [object_id for object_id, _ in cleaned])

    stamp = (now or datetime.now(timezone.utc)).astimezone(timezone.utc)
    batch_id = new_session_id(stamp)
    time = stamp.isoformat(timespec="microseconds").replace("+00:00", "Z")
    entries = [DescriptionEntry(object_id, text, time, batch_id, origin, model, prompt_version)
               for object_id, text in cleaned]
    by_model = {} if model is None else {"model": model, "prompt_version": prompt_version}
    document = DescriptionBatch(
        format_version=FORMAT_VERSION, batch_id=batch_id, created_at=time, origin=origin,
        entries=[DescriptionItem(object_id=e.object_id, text=e.text, time=e.time, **by_model) for e in entries],
    )
    directory = pool.root / DESCRIPTIONS_DIR
    final = directory / f"{batch_id}.json"
    tmp = directory / f".{batch_id}.{secrets.token_hex(3)}.tmp"
    text = record_json(document, ensure_ascii=False)
    try:
        directory.mkdir(parents=True, exist_ok=True)
        try:
            with open(tmp, "x", encoding="utf-8") as handle:
                handle.write(text)
                handle.flush()
                os.fsync(handle.fileno())
            os.link(tmp, final)  # fails if final exists: never overwrite
        except FileExistsError:
            raise PoolError(f"{final}: already exists; descriptions are never overwritten") from None
        finally:
            tmp.unlink(missing_ok=True)
        fsync_path(directory, directory=True)
    except OSError as exc:
        raise PoolError(f"{directory}: cannot write descriptions: {exc}") from None
    return entries


def describe(pool_root: Path, object_id: str, text: str, *, now: datetime | None = None) -> DescriptionEntry:
    """Add one description of one object (see :func:`add_descriptions`); return the entry."""
    return add_descriptions(pool_root, [(object_id, text)], origin="cli", now=now)[0]


def _read_batch(path: Path) -> list[DescriptionEntry]:
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise PoolError(f"{path}: cannot read: {exc}") from None
    except ValueError as exc:
        raise PoolError(f"{path}: corrupt description file (bad JSON: {exc})") from None
    if not isinstance(document, dict):
        raise PoolError(f"{path}: corrupt description file (not a JSON object)")
    batch = validate_model(DescriptionBatch, document, str(path), error=PoolError, noun="field")
    return [DescriptionEntry(item.object_id, item.text, item.time, path.stem, batch.origin, item.model,
                             item.prompt_version) for item in batch.entries]


def _all_entries(pool_root: Path) -> list[DescriptionEntry]:
    directory = Path(pool_root) / DESCRIPTIONS_DIR
    try:
        if not directory.is_dir():
            return []
        files = sorted(p for p in directory.iterdir() if p.suffix == ".json" and not p.name.startswith("."))
    except OSError as exc:
        raise PoolError(f"{directory}: cannot list descriptions: {exc}") from None
    return [entry for path in files for entry in _read_batch(path)]


def description_history(pool_root: Path, object_id: str) -> list[DescriptionEntry]:
    """Every description entry of object_id, oldest first (empty when it was never described)."""
    return [e for e in _all_entries(pool_root) if e.object_id == object_id]


def latest_descriptions(pool_root: Path) -> dict[str, DescriptionEntry]:
    """The latest description entry of each described object, by object id. A corrupt batch file is a PoolError
    naming it."""
    latest: dict[str, DescriptionEntry] = {}
    for entry in _all_entries(pool_root):
        latest[entry.object_id] = entry
    return latest


def read_descriptions_csv(path: Path) -> list[tuple[str, str]]:
    """Read a bulk description file: a CSV (UTF-8, header row) with columns ``id`` and ``description``.

    Returns (object_id, text) pairs in file order. A missing column, an empty id or description, or an id given
    twice is a ConfigurationError naming the file and the line. Whether the ids are in the pool is not checked here
    (:func:`describe_from_csv` checks it, by line).
    """
    return [(object_id, text) for _line, object_id, text in _read_csv_rows(Path(path))]


def _read_csv_rows(path: Path) -> list[tuple[int, str, str]]:
    header, table = read_csv_table(path, CSV_COLUMNS, "description file")
    rows: list[tuple[int, str, str]] = []
    seen: dict[str, int] = {}
    for start, cells, values in table:
        where = f"{path}:{start}"
        if len(cells) < len(header):
            raise ConfigurationError(f"{where}: {len(cells)} field(s), the header has {len(header)}")
        object_id = values["id"].strip()
        if not object_id:
            raise ConfigurationError(f"{where}: empty id")
        if object_id in seen:
            raise ConfigurationError(f"{where}: {object_id!r} is already described on line {seen[object_id]}")
        seen[object_id] = start
        rows.append((start, object_id, _clean_text(values["description"], where)))
    if not rows:
        raise ConfigurationError(f"{path}: no rows after the header")
    return rows


def describe_from_csv(pool_root: Path, path: Path, *, now: datetime | None = None) -> list[DescriptionEntry]:
    """Add every description of a bulk CSV file (see :func:`read_descriptions_csv`) in one atomic batch.

    All-or-nothing: a bad row, or an id with no sessions in the pool, is a ConfigurationError naming its line, and
    nothing is written.
    """
    path = Path(path)
    rows = _read_csv_rows(path)
    pool = Pool(Path(pool_root))
    if not pool.root.exists():
        raise PoolError(f"{pool.root}: no pool here (the directory does not exist)")
    _check_known(pool, [object_id for _line, object_id, _text in rows],
                 where={object_id: f"{path}:{line}" for line, object_id, _text in rows})
    return add_descriptions(pool.root, [(object_id, text) for _line, object_id, text in rows],
                            origin=f"csv:{path}", now=now)
