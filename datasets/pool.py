"""The experience pool: every measurement session of every object, on disk, written atomically.

Layout of a pool rooted at ``<root>``::

    <root>/objects/<object_id>/sessions/<session_id>/session.json
                                                    images/trial-<n>.png
                                                    logs/trial-<n>.mcap
                                                    logs/verify-<n>.mcap   verification lifts
    <root>/descriptions/<batch_id>.json             object descriptions, append-only (see descriptions.py)
    <root>/.staging/<session_id>/                   a session being written (never listed)
    <root>/.staging/batch-<batch_id>/               sessions committed together or not at all (an import)

A session is built in ``.staging`` and moved into place with one ``os.rename`` after its files and its
``session.json`` are fsynced, so a process killed at any instant leaves a pool that lists and loads with no
half-written session. Sessions are never overwritten: re-measuring an object adds a session. Session ids sort
by creation time (UTC timestamp with microseconds, then a short random suffix).

A batch (:class:`SessionBatch`) makes many sessions appear at once: each is staged with its ``session.json`` inside
the batch's staging directory, then a journal listing them is written (the commit point), then each is renamed into
place and the journal removed. Readers hide the sessions a journal lists, so a batch killed half-way shows nothing
until it is finished; the next writer that takes the pool's lock finishes it (and removes a batch killed before its
journal), as does ``collect pool check --repair``.

Sessions of source ``"imported"`` (a published pool brought in by forcepool.datasets.import_pool) have no trials
and no logs: only F*, the object snapshot and, when the published pool had one, the object's image, which is the
session-level ``image`` key (a path relative to the session directory, or null). No other source may set it.

What a session.json holds is :class:`forcepool.datasets.records.Session`; the writer lock and the batches'
journals are in forcepool.datasets.pool_batch, the crash-safe writes in forcepool.datasets.pool_files (their names
are re-exported here).
"""

from __future__ import annotations

import functools
import json
import logging
import os
import shutil
import stat
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

from forcepool.datasets.catalog import OBJECT_ID_RE
from forcepool.datasets.pool_batch import (
    BATCH_JOURNAL,
    BATCH_PREFIX,
    batch_journal,
    finish_batches,
    holds_lock,
    pending_batches,
    pool_lock,
)
from forcepool.datasets.pool_files import (
    OBJECTS_DIR,
    SESSION_FILE,
    SESSIONS_DIR,
    STAGING_DIR,
    commit_directory,
    fsync_path,
    fsync_tree,
    list_dir,
    new_session_id,
    scan_dir,
    session_dir,
    write_atomically,
)
from forcepool.datasets.records import (
    FORMAT_VERSION,
    IMPORTED_SOURCE,
    TELEOP_SOURCE,
    Session,
    SessionStatus,
    Trial,
    record_json,
)
from forcepool.protocols.errors import PoolError
from forcepool.protocols.validation import validate_model

__all__ = [
    "BATCH_JOURNAL",
    "BATCH_PREFIX",
    "FORMAT_VERSION",
    "IMPORTED_SOURCE",
    "OBJECTS_DIR",
    "SESSIONS_DIR",
    "SESSION_FILE",
    "STAGING_DIR",
    "Pool",
    "SessionBatch",
    "SessionBuilder",
    "SessionRecord",
    "TrialRecord",
    "batch_journal",
    "commit_directory",
    "finish_batches",
    "fsync_path",
    "fsync_tree",
    "new_session_id",
    "pending_batches",
    "pool_lock",
    "leaves_directory",
    "read_session_file",
]

logger = logging.getLogger(__name__)

#: The keys of session.json the pool sets, not the writer.
_RESERVED_KEYS = ("format_version", "session_id")
#: One trial of a committed session, its paths absolute (see :class:`forcepool.datasets.records.Trial`).
TrialRecord = Trial


def session_from(record: Session | Mapping[str, Any], where: str) -> Session:
    """record as a :class:`Session`: a mapping (a record built by hand, or read from disk without the pool's own
    keys) is validated, and a bad value is a PoolError naming ``where`` and the field."""
    if isinstance(record, Session):
        return record
    return validate_model(Session, record, where, error=PoolError, noun="field")


@dataclass(frozen=True)
class SessionRecord:
    """One committed session: its id, its object's id, its directory and its record (``data``), read from its
    session.json. The trials' and the image's paths are absolute here.

    ``record`` is the whole session.json as a dict, as stored (relative paths, the pool's own keys included).
    """

    session_id: str
    object_id: str
    dir: Path
    record: dict[str, Any]
    data: Session

    @property
    def status(self) -> SessionStatus:
        """How the session ended (see SessionStatus)."""
        return self.data.status

    @property
    def f_star_n(self) -> float | None:
        """The minimum grasp force F* in newtons, or None."""
        return self.data.f_star_n

    @property
    def verified(self) -> bool:
        """Whether F* is proven by lifts: an automatic session's verification lifts (its "verified"), or a
        teleoperated session's accepted evidence (teleop accepts F* only with it). Imported labels are not."""
        if self.f_star_n is None:
            return False
        return self.source == TELEOP_SOURCE or self.data.verified

    @property
    def object(self) -> dict[str, Any]:
        """The catalog snapshot of the object as it was when measured."""
        return dict(self.data.object)

    @property
    def source(self) -> str:
        """How F* was found: "auto" (the automatic protocol), "teleop", "imported"."""
        return self.data.source

    @property
    def started_at(self) -> str:
        """ISO 8601 UTC start time."""
        return self.data.started_at

    @property
    def ended_at(self) -> str:
        """ISO 8601 UTC end time."""
        return self.data.ended_at

    @property
    def image_path(self) -> Path | None:
        """The object's pre-grasp image (absolute path): the first trial's, or an imported session's own; or None."""
        image = self.data.trials[0].image if self.data.trials else self.data.image
        return None if image is None else self.dir / image

    @property
    def trials(self) -> list[TrialRecord]:
        """The trials, in the order recorded, with absolute image and log paths."""
        return [trial.in_session(self.dir) for trial in self.data.trials]


class SessionBuilder:
    """A session being written in the pool's staging area. Use as a context manager from Pool.begin_session.

    Write trial files to :meth:`image_path` and :meth:`log_path`, then :meth:`commit` the record. If the
    ``with`` block raises, the staging directory is kept for inspection (see Pool.incomplete_sessions) and
    never listed.
    """

    def __init__(self, pool: Pool, object_id: str, session_id: str, staging_parent: Path | None = None) -> None:
        self.pool = pool
        self.object_id = object_id
        self.session_id = session_id
        self.staging_dir = (staging_parent or pool.root / STAGING_DIR) / session_id
        self.final_dir = pool.session_dir(object_id, session_id)
        self._committed: Path | None = None
        try:
            self.staging_dir.mkdir(parents=True, exist_ok=False)
        except OSError as exc:
            raise PoolError(f"{self.staging_dir}: cannot create staging directory: {exc}") from None

    @property
    def root(self) -> Path:
        """The session's directory while it is being built (in staging); trial paths may be relative to it."""
        return self.staging_dir

    def __enter__(self) -> SessionBuilder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc is not None and self._committed is None:
            logger.warning("session %s of %r failed (%s: %s); its files stay in %s", self.session_id,
                           self.object_id, exc_type.__name__ if exc_type else "error", exc, self.staging_dir)
        elif self._committed is None:
            logger.warning("session %s of %r ended without commit(); its files stay in %s", self.session_id,
                           self.object_id, self.staging_dir)

    def _trial_file(self, folder: str, trial_index: int, suffix: str, prefix: str = "trial") -> Path:
        if isinstance(trial_index, bool) or not isinstance(trial_index, int) or trial_index < 0:
            raise PoolError(f"trial index must be a non-negative int, got {trial_index!r}")
        if self._committed is not None:
            raise PoolError(f"session {self.session_id} is already committed")
        directory = self.staging_dir / folder
        directory.mkdir(exist_ok=True)
        return directory / f"{prefix}-{trial_index}{suffix}"

    def image_path(self, trial_index: int) -> Path:
        """Where to write trial trial_index's pre-grasp PNG (inside staging; the folder exists)."""
        return self._trial_file("images", trial_index, ".png")

    def log_path(self, trial_index: int) -> Path:
        """Where to write trial trial_index's MCAP log (inside staging; the folder exists)."""
        return self._trial_file("logs", trial_index, ".mcap")

    def verification_log_path(self, lift_index: int) -> Path:
        """Where to write verification lift lift_index's MCAP log (inside staging; the folder exists)."""
        return self._trial_file("logs", lift_index, ".mcap", prefix="verify")

    def _relative(self, where: str, key: str, value: str) -> str:
        path = Path(value)
        if path.is_absolute():
            try:
                path = path.relative_to(self.staging_dir)
            except ValueError:
                raise PoolError(f"{where}: {key!r} path {value} is not inside the session's staging "
                                f"directory {self.staging_dir}") from None
        if ".." in path.parts:
            raise PoolError(f"{where}: {key!r} path {value} leaves the session directory")
        if not (self.staging_dir / path).is_file():
            raise PoolError(f"{where}: {key!r} file {self.staging_dir / path} does not exist")
        return path.as_posix()

    def commit(self, record: Session | Mapping[str, Any]) -> Path:
        """Write the record as session.json and move the session into place; return its final dir.

        record is a :class:`Session` (a mapping of its fields is validated into one, see :func:`session_from`).
        Trials' ``image`` and ``log`` may be the paths from image_path/log_path or relative to the session dir;
        they are stored relative. Raises PoolError for a bad record (the staging dir then stays, uncommitted,
        so the caller can fix the record and commit again) or if the session dir already exists.
        """
        with pool_lock(self.pool.root):
            self.write_record(record)
            self.check_final_dir_free()
            self.move_into_place()
        return self.final_dir

    def check_final_dir_free(self) -> None:
        """PoolError if the session's final directory exists: sessions are never overwritten."""
        if self.final_dir.exists():
            raise PoolError(f"{self.final_dir}: session already exists; sessions are never overwritten")

    def move_into_place(self) -> None:
        """Rename the staged session (its session.json written) to its final directory; the caller holds the
        pool's lock."""
        try:
            commit_directory(self.staging_dir, self.final_dir, "session")  # fsyncs session.json with the rest
        except OSError as exc:
            raise PoolError(f"session {self.session_id} of {self.object_id!r}: cannot commit the session: "
                            f"{exc}") from None
        self._committed = self.final_dir
        logger.info("committed session %s of %r to %s", self.session_id, self.object_id, self.final_dir)

    def write_record(self, record: Session | Mapping[str, Any]) -> None:
        """Validate the record and write it as the staged session's session.json (paths made relative, see
        :meth:`commit`); the session stays in staging. Raises PoolError for a bad record."""
        if self._committed is not None:
            raise PoolError(f"session {self.session_id} is already committed at {self._committed}")
        where = f"session {self.session_id} of {self.object_id!r}"
        if isinstance(record, Mapping):
            for key in _RESERVED_KEYS:
                if key in record:
                    raise PoolError(f"{where}: {key!r} is set by the pool, not by the caller")
        elif not isinstance(record, Session):
            raise PoolError(f"{where}: record must be a Session, got {type(record).__name__}")
        session = self._relative_paths(session_from(record, where), where)
        try:
            text = record_json(session, {"format_version": FORMAT_VERSION, "session_id": self.session_id})
        except (TypeError, ValueError) as exc:
            raise PoolError(f"{where}: record cannot be stored as JSON: {exc}") from None
        try:  # not fsynced here: both callers fsync the whole staged tree before it counts (commit_directory, a batch)
            tmp = self.staging_dir / (SESSION_FILE + ".tmp")
            tmp.write_text(text, encoding="utf-8")
            os.replace(tmp, self.staging_dir / SESSION_FILE)
        except OSError as exc:
            raise PoolError(f"{where}: cannot write the session file: {exc}") from None

    def _relative_paths(self, session: Session, where: str) -> Session:
        """session with its paths relative to the session directory; PoolError for a path out of it or to no file."""
        if session.object_id != self.object_id:
            raise PoolError(f"{where}: record's object id {session.object_id!r} is not the session's")
        trials = []
        for position, trial in enumerate(session.trials):
            trial_where = f"{where}: trials[{position}]"
            image = None if trial.image is None else self._relative(trial_where, "image", trial.image)
            trials.append(trial.model_copy(update={"log": self._relative(trial_where, "log", trial.log),
                                                   "image": image}))
        update: dict[str, Any] = {"trials": trials}
        if session.image is not None:
            update["image"] = self._relative(where, "image", session.image)
        if session.verification is not None:
            lifts = [lift.model_copy(update={"log": self._relative(f"{where}: verification.lifts[{position}]", "log",
                                                                   lift.log)})
                     for position, lift in enumerate(session.verification.lifts)]
            update["verification"] = session.verification.model_copy(update={"lifts": lifts})
        return session.model_copy(update=update)


class SessionBatch:
    """Sessions that enter the pool together or not at all (an import's rows). Take the pool's lock around the
    whole batch, from :meth:`begin_session` to :meth:`commit`, so that no one else finishes or removes it.

    Stage each session with :meth:`begin_session` and its files, then :meth:`commit` every (builder, record). A
    batch killed before its journal is written leaves only its staging directory, which the next lock holder
    removes; one killed after is finished by the next lock holder (see :func:`finish_batches`); readers see none
    of it in the meantime.
    """

    def __init__(self, pool: Pool) -> None:
        if not holds_lock(pool.root):
            raise PoolError(f"{pool.root}: a session batch needs the pool's lock held around it")
        self.pool = pool
        self.staging_dir = pool.root / STAGING_DIR / (BATCH_PREFIX + new_session_id())
        try:
            self.staging_dir.mkdir(parents=True)
        except OSError as exc:
            raise PoolError(f"{self.staging_dir}: cannot create staging directory: {exc}") from None

    def begin_session(self, object_id: str) -> SessionBuilder:
        """Stage one more session of object_id in the batch."""
        return self.pool.begin_session(object_id, staging_parent=self.staging_dir)

    def discard(self) -> None:
        """Remove everything staged (before :meth:`commit`)."""
        shutil.rmtree(self.staging_dir, ignore_errors=True)

    def commit(self, sessions: Sequence[tuple[SessionBuilder, Session | Mapping[str, Any]]]) -> list[Path]:
        """Write every record, then the journal, then move every session into place; return their final
        directories in order. A PoolError before the journal is written leaves the pool as it was (the batch stays
        staged for :meth:`discard`); after it, the batch is committed and finishing it is only renames."""
        with pool_lock(self.pool.root):
            for builder, record in sessions:
                builder.check_final_dir_free()
                builder.write_record(record)
            journal = [[builder.object_id, builder.session_id] for builder, _record in sessions]
            try:
                fsync_tree(self.staging_dir)
                write_atomically(self.staging_dir / BATCH_JOURNAL, json.dumps({"sessions": journal}) + "\n")
            except OSError as exc:
                raise PoolError(f"{self.staging_dir}: cannot write the batch's journal: {exc}") from None
            finish_batches(self.pool.root)
        return [builder.final_dir for builder, _record in sessions]



def leaves_directory(directory: str | Path, relative: str) -> bool:
    """Whether the stored path ``relative`` leads out of ``directory``. A plain relative path with no ``..`` and no
    link on the way stays inside by construction (one lstat per part, not a realpath of the whole absolute path,
    which at 10,000 sessions was the dearest part of reading a pool); anything else is resolved and compared."""
    parts = _plain_parts(relative)
    if parts is not None:
        current = str(directory)
        for part in parts:
            current = f"{current}{os.sep}{part}"  # not os.path.join: a tenth of the cost, parts are plain names
            try:
                if stat.S_ISLNK(os.lstat(current).st_mode):
                    break
            except (OSError, ValueError):  # nothing there (nor, then, further on): no link on the way
                return False
        else:
            return False
    return not Path(directory, relative).resolve().is_relative_to(Path(directory).resolve())


@functools.lru_cache(maxsize=1024)
def _plain_parts(relative: str) -> tuple[str, ...] | None:
    """The parts of a stored relative path, or None when it is absolute or has a ``..`` (cached: a pool's sessions
    share a handful of image paths)."""
    parts = tuple(part for part in relative.replace(os.altsep or os.sep, os.sep).split(os.sep) if part not in ("", "."))
    return None if os.path.isabs(relative) or ".." in parts else parts


def _read_session_bytes(path: Path) -> bytes:
    """The bytes of a session.json; PoolError naming it when it is missing, not a regular file or unreadable."""
    try:
        # O_NONBLOCK: opening a FIFO planted in the pool must not block every reader; no effect on a regular file
        descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except FileNotFoundError:
        raise PoolError(f"{path}: missing; the session directory is not a committed session") from None
    except OSError as exc:
        raise PoolError(f"{path}: cannot read: {exc}") from None
    with open(descriptor, "rb") as stream:
        if not stat.S_ISREG(os.fstat(descriptor).st_mode):
            raise PoolError(f"{path}: not a regular file; the session directory is not a committed session")
        try:
            return stream.read()
        except OSError as exc:
            raise PoolError(f"{path}: cannot read: {exc}") from None


def read_session_file(path: Path) -> tuple[dict[str, Any], Session]:
    """A session.json as stored (a dict) and as its record, validated (its paths relative, inside its directory);
    PoolError naming the file and the field otherwise. Files of every format version up to FORMAT_VERSION read."""
    try:
        text = _read_session_bytes(path).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise PoolError(f"{path}: cannot read: {exc}") from None
    try:
        stored = json.loads(text)
    except ValueError as exc:
        raise PoolError(f"{path}: corrupt session file (bad JSON: {exc})") from None
    if not isinstance(stored, dict):
        raise PoolError(f"{path}: corrupt session file (not a JSON object)")
    version = stored.get("format_version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise PoolError(f"{path}: missing or bad 'format_version'")
    if version > FORMAT_VERSION:
        raise PoolError(f"{path}: format_version {version} is newer than this forcepool reads "
                        f"({FORMAT_VERSION}); upgrade forcepool")
    session = session_from({k: v for k, v in stored.items() if k not in _RESERVED_KEYS}, str(path))
    problem = session.stored_path_problem()
    if problem is not None:
        raise PoolError(f"{path}: {problem}")
    return stored, session


class Pool:
    """An experience pool rooted at a directory (default ./pool). Nothing is created until a session is begun;
    a root that does not exist yet reads as an empty pool."""

    def __init__(self, root: Path = Path("pool")) -> None:
        self.root = Path(root).absolute()

    def __repr__(self) -> str:
        return f"Pool({str(self.root)!r})"

    def session_dir(self, object_id: str, session_id: str) -> Path:
        """The final directory of a session (whether or not it exists)."""
        return session_dir(self.root, object_id, session_id)

    def _check_root(self) -> None:
        if self.root.exists() and not self.root.is_dir():
            raise PoolError(f"{self.root}: the pool root is not a directory")

    def begin_session(self, object_id: str, staging_parent: Path | None = None) -> SessionBuilder:
        """Start writing a new session of object_id in staging (or in a batch's staging_parent); returns a
        SessionBuilder (a context manager)."""
        if not isinstance(object_id, str) or not OBJECT_ID_RE.match(object_id):
            raise PoolError(f"object id must be a slug of lower-case letters, digits, '_' and '-', "
                            f"got {object_id!r}")
        self._check_root()
        return SessionBuilder(self, object_id, new_session_id(), staging_parent)

    def object_ids(self) -> list[str]:
        """Ids of the objects that have at least one committed session, sorted."""
        return list(self.session_ids_by_object())

    def session_ids_by_object(self) -> dict[str, list[str]]:
        """Every object with a committed session, by id (sorted), with its session ids (sorted, so oldest first).
        Sessions of unfinished batches are hidden."""
        hidden = self.unfinished_batch_sessions()
        found = {}
        for object_id in self.listed_object_ids():
            session_ids = [sid for sid in self.listed_session_ids(object_id) if sid not in hidden]
            if session_ids:
                found[object_id] = session_ids
        return found

    def listed_object_ids(self) -> list[str]:
        """The object directories' names that are object ids, sorted, whether or not they hold a session."""
        self._check_root()
        return sorted(entry.name for entry in scan_dir(os.path.join(self.root, OBJECTS_DIR))
                      if OBJECT_ID_RE.match(entry.name))

    def listed_session_ids(self, object_id: str) -> list[str]:
        """The session directories of an object, sorted (oldest first), unfinished batches' sessions included."""
        sessions = os.path.join(self.root, OBJECTS_DIR, object_id, SESSIONS_DIR)
        return sorted(entry.name for entry in scan_dir(sessions) if not entry.name.startswith(".") and entry.is_dir())

    def unfinished_batch_sessions(self) -> set[str]:
        """Ids of the sessions of batches not finished yet: hidden, so that a batch shows all or nothing."""
        return {session_id for journal in pending_batches(self.root).values() for _oid, session_id in journal or []}

    def load_session(self, object_id: str, directory: Path) -> SessionRecord:
        """The committed session in directory (of object_id), validated; PoolError naming its file otherwise."""
        return self._load(object_id, directory)

    def _load(self, object_id: str, directory: Path) -> SessionRecord:
        path = directory / SESSION_FILE
        stored, session = read_session_file(path)
        if stored.get("session_id") != directory.name:
            raise PoolError(f"{path}: session_id {stored.get('session_id')!r} does not match its directory")
        if session.object_id != object_id:
            raise PoolError(f"{path}: object id {session.object_id!r} does not match its directory")
        for field, value in session.paths():
            if value is not None and leaves_directory(directory, value):
                raise PoolError(f"{path}: {field} = {value!r}: leads out of the session directory")
        return SessionRecord(session_id=directory.name, object_id=object_id, dir=directory, record=stored,
                             data=session)

    def sessions(self, object_id: str | None = None) -> list[SessionRecord]:
        """Committed sessions (of one object, or all), parsed, oldest first. Staging leftovers are ignored.

        Raises PoolError naming the file for a corrupt session.json.
        """
        if object_id is not None and (not isinstance(object_id, str) or not OBJECT_ID_RE.match(object_id)):
            raise PoolError(f"object id must be a slug of lower-case letters, digits, '_' and '-', "
                            f"got {object_id!r}")
        if object_id is None:
            by_object = self.session_ids_by_object()
        else:
            hidden = self.unfinished_batch_sessions()
            by_object = {object_id: [sid for sid in self.listed_session_ids(object_id) if sid not in hidden]}
        records = [self._load(oid, self.session_dir(oid, sid)) for oid, ids in by_object.items() for sid in ids]
        records.sort(key=lambda r: (r.session_id, r.object_id))
        return records

    def latest_successful(self, object_id: str) -> SessionRecord | None:
        """The newest session of object_id with status "measured", or None."""
        measured = [s for s in self.sessions(object_id) if s.status == SessionStatus.MEASURED]
        return measured[-1] if measured else None

    def incomplete_sessions(self) -> list[Path]:
        """Staging directories of sessions that were never committed (a crash, an exception, no commit()).

        They are never listed as sessions; this reports them for inspection or removal.
        """
        self._check_root()
        staging = self.root / STAGING_DIR
        if not staging.is_dir():
            return []
        return sorted(p for p in list_dir(staging) if p.is_dir())

