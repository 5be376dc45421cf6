"""The table fields of every committed session, kept in a derived index so that the table's readers (`pool list`,
export, report, evaluate) do not parse and validate 10,000 session files on every call.

The index, ``<pool>/.index/table-fields-v2.json``, holds for each object its sessions directory's key, its session
ids, and each session's session.json key and the fields the pool table takes from it (:class:`TableFields`), as
they were when that file was last read and validated in full. A key is a file's or directory's (inode, size,
modification and status-change times, link count): a reader stats each sessions directory and session.json and
uses the stored fields where the keys match; every other session is read and validated in full, as
:meth:`forcepool.datasets.pool.Pool.sessions` does, and the index is rewritten.

The index holds nothing the sessions do not. It is stored in columns (one JSON list per field, which reads about
three times faster than an object per session), after the SHA-256 of those bytes: a missing, unreadable, damaged or
differently laid out index costs one full read, never a wrong row. The image path a row exposes is checked to stay
inside its session directory on every read, cached or not. A pool that cannot be written to (a read-only copy) is
read in full each time. ``collect pool check`` never uses the index.
"""

from __future__ import annotations

import contextlib
import gc
import hashlib
import json
import logging
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

from forcepool.datasets.pool import Pool, SessionRecord, leaves_directory
from forcepool.datasets.pool_files import OBJECTS_DIR, SESSION_FILE, SESSIONS_DIR, write_atomically
from forcepool.datasets.records import SessionStatus
from forcepool.protocols.errors import PoolError

__all__ = ["INDEX_FILE", "TableFields", "table_fields_by_object"]

logger = logging.getLogger(__name__)

#: Where the index lives, relative to the pool root. The version is in the name: another layout is another file.
INDEX_FILE = Path(".index") / "table-fields-v2.json"
#: The layouts before it, removed when the index is written (nothing reads them any more).
_OLD_INDEX_FILES = (Path(".index") / "table-fields-v1.json",)


class TableFields(NamedTuple):
    """What the pool table needs of one session: its status and F* (N), whether lifts verify it, the object
    snapshot's name, category, mass (g) and description, the image path (relative to the session directory, or
    None), the trials' forces (N), the source and the start and end times (ISO 8601 UTC), and the mass weighed on
    the arm (g; None where it was not). An index stored with other fields is read in full, and rewritten."""

    session_id: str
    status: str
    f_star_n: float | None
    f_star_verified: bool
    name: str | None
    category: str | None
    mass_g: float | None
    description: str
    image: str | None
    trial_forces_n: list[float]
    source: str
    started_at: str
    ended_at: str
    mass_g_measured: float | None

    @property
    def measured(self) -> bool:
        """Whether the session found F* (status "measured")."""
        return self.status == _MEASURED

    @classmethod
    def of(cls, session: SessionRecord) -> TableFields:
        """The fields of a session read and validated in full."""
        data = session.data
        obj = session.object
        image = data.trials[0].image if data.trials else data.image
        return cls(session_id=session.session_id, status=session.status.value, f_star_n=session.f_star_n,
                   f_star_verified=session.verified, name=obj.get("name"), category=obj.get("category"),
                   mass_g=obj.get("mass_g"), description=obj.get("description", ""), image=image,
                   trial_forces_n=[t.force_n for t in data.trials if t.force_n is not None],
                   source=session.source, started_at=session.started_at, ended_at=session.ended_at,
                   mass_g_measured=data.mass_g_measured)


_MEASURED = SessionStatus.MEASURED.value  # compared with on every row, where the enum's lookup showed

#: The fields stored as columns of their own (the session ids are a column already).
_COLUMNS = TableFields._fields[1:]

#: A file or directory as last seen: (inode, size, modification ns, status-change ns, link count). The status-change
#: time is set by the kernel on every change and cannot be set back by copying tools (cp -p, rsync -a, touch),
#: and a directory's link count changes with its subdirectories, so an unchanged key means unchanged contents.
FileKey = tuple[int, int, int, int, int]

#: A key is trusted only when its status change is this much older than the scan that recorded it: file systems
#: stamp times from a coarse clock (a few ms), so a change within the same tick as the scan could keep the key.
RACY_MARGIN_NS = 1_000_000_000


def _key(path: str) -> FileKey | None:
    try:
        st = os.stat(path)
    except (FileNotFoundError, NotADirectoryError):
        return None
    except OSError as exc:
        raise PoolError(f"{path}: cannot read: {exc}") from None
    return (st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_nlink)


class _ObjectEntry(NamedTuple):
    """What the index knows of one object: its sessions directory's key and listing, and each listed session's
    session.json key and table fields, in the listing's order. Keys recorded too close to their scan are kept as
    None (not trusted)."""

    directory_key: FileKey | None
    session_ids: list[str]
    file_keys: list[FileKey | None]
    fields: list[TableFields]


def _trusted(key: FileKey | None, scan_started_ns: int) -> FileKey | None:
    return key if key is not None and key[3] < scan_started_ns - RACY_MARGIN_NS else None


def _as_key(stored: list[int] | None) -> FileKey | None:
    return None if stored is None else (stored[0], stored[1], stored[2], stored[3], stored[4])


def _read_index(path: Path) -> dict[str, _ObjectEntry]:
    """The stored index, or an empty one when it is missing, unreadable, damaged or of another layout (logged: it
    only costs a full read)."""
    try:
        data = path.read_bytes()
        digest, body = data[:64], data[65:]
        if data[64:65] != b"\n" or hashlib.sha256(body).hexdigest().encode() != digest:
            raise ValueError("its checksum does not match its contents")
        stored = json.loads(body)
        columns = stored["fields"]
        if tuple(columns) != _COLUMNS:
            raise ValueError("not this index's fields")
        session_ids = stored["session_ids"]
        file_keys = list(map(_as_key, stored["file_keys"]))
        if any(len(column) != len(session_ids) for column in (file_keys, *columns.values())) \
                or sum(stored["session_counts"]) != len(session_ids):
            raise ValueError("its columns differ in length")
        fields = list(map(TableFields, session_ids, *columns.values()))
        entries = {}
        start = 0
        for object_id, directory_key, count in zip(stored["objects"], stored["directory_keys"],
                                                   stored["session_counts"], strict=True):
            end = start + count
            entries[object_id] = _ObjectEntry(_as_key(directory_key), session_ids[start:end], file_keys[start:end],
                                              fields[start:end])
            start = end
        return entries
    except FileNotFoundError:
        return {}
    except (OSError, ValueError, TypeError, KeyError, IndexError, AttributeError) as exc:
        logger.info("%s: index unreadable (%s); reading every session in full", path, exc)
        return {}


def _write_index(path: Path, entries: dict[str, _ObjectEntry]) -> None:
    """Store the index; a pool that cannot be written to keeps reading in full (logged, never an error)."""
    every_field = [fields for entry in entries.values() for fields in entry.fields]
    by_column = list(zip(*every_field, strict=True)) if every_field else [()] * len(TableFields._fields)
    body = json.dumps({
        "objects": list(entries), "directory_keys": [entry.directory_key for entry in entries.values()],
        "session_counts": [len(entry.session_ids) for entry in entries.values()],
        "session_ids": list(by_column[0]), "file_keys": [key for entry in entries.values() for key in entry.file_keys],
        "fields": {name: list(column) for name, column in zip(_COLUMNS, by_column[1:], strict=True)},
    }, separators=(",", ":"))
    try:
        path.parent.mkdir(exist_ok=True)
        write_atomically(path, f"{hashlib.sha256(body.encode()).hexdigest()}\n{body}")
        for old in _OLD_INDEX_FILES:
            (path.parent.parent / old).unlink(missing_ok=True)
    except OSError as exc:
        logger.info("%s: index not written (%s); the next read is a full one again", path, exc)


def _object_entry(pool: Pool, object_id: str, known: _ObjectEntry | None,
                  scan_started_ns: int) -> tuple[_ObjectEntry, bool]:
    """One object's entry as it is now, and whether it differs from ``known``: what is unchanged comes from
    ``known``, the rest is read in full."""
    # Strings, not os.path.join or pathlib, on this path: 20,000 joins were a third of reading 10,000 sessions.
    sessions_dir = f"{pool.root}{os.sep}{OBJECTS_DIR}{os.sep}{object_id}{os.sep}{SESSIONS_DIR}"
    directory_key = _key(sessions_dir)
    if known is not None and directory_key is not None and known.directory_key == directory_key:
        for session_id, key in zip(known.session_ids, known.file_keys, strict=True):
            if key is None or key != _key(f"{sessions_dir}{os.sep}{session_id}{os.sep}{SESSION_FILE}"):
                break
        else:
            _check_images(known.fields, sessions_dir)
            return known, False  # the common case: nothing changed, nothing built
        session_ids = known.session_ids
    else:
        session_ids = pool.listed_session_ids(object_id) if directory_key is not None else []
    cached = {} if known is None else dict(zip(known.session_ids, zip(known.file_keys, known.fields, strict=True),
                                               strict=True))
    file_keys: list[FileKey | None] = []
    fields: list[TableFields] = []
    for session_id in session_ids:
        directory = f"{sessions_dir}{os.sep}{session_id}"
        file_key = _key(f"{directory}{os.sep}{SESSION_FILE}")
        stored_key, stored_fields = cached.get(session_id, (None, None))
        if stored_fields is not None and file_key is not None and stored_key == file_key:
            fields.append(stored_fields)
        else:
            fields.append(TableFields.of(pool.load_session(object_id, Path(directory))))
        file_keys.append(_trusted(file_key, scan_started_ns))
    entry = _ObjectEntry(_trusted(directory_key, scan_started_ns), list(session_ids), file_keys, fields)
    _check_images(entry.fields, sessions_dir)
    return entry, entry != known


def _check_images(fields: list[TableFields], sessions_dir: str) -> None:
    """PoolError when a row's image path now leads out of its session (a link put there after it was indexed)."""
    for session in fields:
        if session.image is not None:
            directory = f"{sessions_dir}{os.sep}{session.session_id}"
            if leaves_directory(directory, session.image):
                raise PoolError(f"{directory}{os.sep}{SESSION_FILE}: image = {session.image!r}: leads out of the "
                                "session directory")


def table_fields_by_object(pool: Pool) -> dict[str, list[TableFields]]:
    """Every committed session's table fields, by object id (sorted), oldest first within each object; sessions
    of unfinished batches hidden. A corrupt session is a PoolError naming its file, as for a full read."""
    with _collector_paused():
        return _table_fields_by_object(pool)


@contextlib.contextmanager
def _collector_paused() -> Iterator[None]:
    """Python's cyclic garbage collector paused: reading the index makes some 300,000 small objects at 10,000
    sessions, none of them in a cycle, and the collector walked them 180 times (a tenth of the read)."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def _table_fields_by_object(pool: Pool) -> dict[str, list[TableFields]]:
    index_path = pool.root / INDEX_FILE
    scan_started_ns = time.time_ns()
    stored = _read_index(index_path)
    hidden = pool.unfinished_batch_sessions()
    current: dict[str, _ObjectEntry] = {}
    changed = False
    for object_id in pool.listed_object_ids():
        current[object_id], object_changed = _object_entry(pool, object_id, stored.get(object_id), scan_started_ns)
        changed = changed or object_changed
    if changed or current.keys() != stored.keys():
        _write_index(index_path, current)
    by_object = {}
    for object_id, entry in current.items():
        fields = [session for session in entry.fields if session.session_id not in hidden]
        if fields:
            by_object[object_id] = fields
    return by_object
