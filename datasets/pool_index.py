"""The table fields of every committed session, kept in a derived index so that the table's readers (`pool list`,
export, report, evaluate) do not parse and validate 10,000 session files on every call.

The index, ``<pool>/.index/table-fields-v1.json``, maps each session directory (relative to the pool) to a digest
of its session.json's bytes and the fields the pool table takes from it (:class:`TableFields`), as they were when
that file was last read and validated in full. A reader reads each session.json's bytes and hashes them (no JSON
parse, no validation) and uses the stored fields when the digest matches; every other session is read and
validated in full, as :meth:`forcepool.datasets.pool.Pool.sessions` does, and the index is rewritten.

The index holds nothing the sessions do not. It is content-addressed, so timestamps (a copy, a restore, a file
rewritten within the file system's clock tick) cannot make it stale; a missing, unreadable or corrupt index costs
one full read, never a wrong row. The image path a row exposes is checked to stay inside its session directory on
every read, cached or not. A pool that cannot be written to (a read-only copy) is read in full each time.
``collect pool check`` never uses the index.
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import astuple, dataclass
from dataclasses import fields as dataclass_fields
from pathlib import Path

from forcepool.datasets.pool import Pool, SessionRecord, leaves_directory
from forcepool.datasets.pool_files import OBJECTS_DIR, SESSION_FILE, SESSIONS_DIR, write_atomically
from forcepool.datasets.records import SessionStatus
from forcepool.protocols.errors import PoolError

__all__ = ["INDEX_FILE", "TableFields", "table_fields_by_object"]

logger = logging.getLogger(__name__)

#: Where the index lives, relative to the pool root. The version is in the name: another layout is another file.
INDEX_FILE = Path(".index") / "table-fields-v1.json"


@dataclass(frozen=True)
class TableFields:
    """What the pool table needs of one session: its status and F* (N), whether lifts verify it, the object
    snapshot's name, category, mass (g) and description, the image path (relative to the session directory, or
    None), the trials' forces (N), the source and the start and end times (ISO 8601 UTC), and the mass weighed on
    the arm (g; None where it was not). An index stored before that last field has another layout: it is read in
    full, and rewritten."""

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
        return self.status == SessionStatus.MEASURED.value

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


@dataclass
class _ObjectEntry:
    """What the index knows of one object: its sessions directory's key and listing, and each session's
    session.json key and table fields. Keys recorded too close to their scan are kept as None (not trusted)."""

    directory_key: FileKey | None
    session_ids: list[str]
    sessions: dict[str, tuple[FileKey | None, TableFields]]


def _trusted(key: FileKey | None, scan_started_ns: int) -> FileKey | None:
    return key if key is not None and key[3] < scan_started_ns - RACY_MARGIN_NS else None


_FIELD_COUNT = len(dataclass_fields(TableFields))


def _stored_fields(session_id: str, values: object) -> TableFields:
    """A session's fields as the index stores them (a list in field order), checked enough that an index of
    another layout is refused rather than read as rows."""
    if not isinstance(values, list) or len(values) != _FIELD_COUNT or values[0] != session_id:
        raise ValueError(f"session {session_id}: not this index's layout")
    return TableFields(*values)


def _read_index(path: Path) -> dict[str, _ObjectEntry]:
    """The stored index, or an empty one when it is missing or unreadable (logged: it only costs a full read)."""
    try:
        stored = json.loads(path.read_bytes())
        return {object_id: _ObjectEntry(
            directory_key=None if entry["key"] is None else tuple(entry["key"]),
            session_ids=list(entry["ids"]),
            sessions={sid: (None if key is None else tuple(key), _stored_fields(sid, values))
                      for sid, (key, values) in entry["sessions"].items()})
            for object_id, entry in stored["objects"].items()}
    except FileNotFoundError:
        return {}
    except (OSError, ValueError, TypeError, KeyError) as exc:
        logger.info("%s: index unreadable (%s); reading every session in full", path, exc)
        return {}


def _write_index(path: Path, entries: dict[str, _ObjectEntry]) -> None:
    """Store the index; a pool that cannot be written to keeps reading in full (logged, never an error)."""
    text = json.dumps({"objects": {
        object_id: {"key": entry.directory_key, "ids": entry.session_ids,
                    "sessions": {sid: [key, astuple(fields)] for sid, (key, fields) in entry.sessions.items()}}
        for object_id, entry in entries.items()}}, separators=(",", ":"))
    try:
        path.parent.mkdir(exist_ok=True)
        write_atomically(path, text)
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
        if all(key is not None and key == _key(f"{sessions_dir}{os.sep}{session_id}{os.sep}{SESSION_FILE}")
               for session_id, (key, _fields) in known.sessions.items()):
            _check_images(known, sessions_dir)
            return known, False  # the common case: nothing changed, nothing built
        session_ids = known.session_ids
    else:
        session_ids = pool.listed_session_ids(object_id) if directory_key is not None else []
    sessions = {}
    for session_id in session_ids:
        directory = f"{sessions_dir}{os.sep}{session_id}"
        file_key = _key(f"{directory}{os.sep}{SESSION_FILE}")
        cached = known.sessions.get(session_id) if known is not None else None
        if cached is not None and file_key is not None and cached[0] == file_key:
            fields = cached[1]
        else:
            fields = TableFields.of(pool.load_session(object_id, Path(directory)))
        sessions[session_id] = (_trusted(file_key, scan_started_ns), fields)
    entry = _ObjectEntry(_trusted(directory_key, scan_started_ns), session_ids, sessions)
    _check_images(entry, sessions_dir)
    return entry, entry != known


def _check_images(entry: _ObjectEntry, sessions_dir: str) -> None:
    """PoolError when a row's image path now leads out of its session (a link put there after it was indexed)."""
    for session_id, (_key_now, fields) in entry.sessions.items():
        directory = f"{sessions_dir}{os.sep}{session_id}"
        if fields.image is not None and leaves_directory(directory, fields.image):
            raise PoolError(f"{directory}{os.sep}{SESSION_FILE}: image = {fields.image!r}: leads out of the "
                            "session directory")


def table_fields_by_object(pool: Pool) -> dict[str, list[TableFields]]:
    """Every committed session's table fields, by object id (sorted), oldest first within each object; sessions
    of unfinished batches hidden. A corrupt session is a PoolError naming its file, as for a full read."""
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
        fields = [entry.sessions[sid][1] for sid in entry.session_ids if sid not in hidden]
        if fields:
            by_object[object_id] = fields
    return by_object
