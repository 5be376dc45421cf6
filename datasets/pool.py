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
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import math
import os
import secrets
import shutil
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import datetime, timedelta, timezone
from pathlib import Path
from types import TracebackType
from typing import Any, Iterator

from forcepool.datasets._json import json_default
from forcepool.datasets.catalog import MAX_FORCE_N, MAX_MASS_G, OBJECT_ID_RE
from forcepool.datasets.records import SessionStatus
from forcepool.protocols.errors import PoolError

__all__ = [
    "FORMAT_VERSION",
    "IMPORTED_SOURCE",
    "Pool",
    "SessionBatch",
    "SessionBuilder",
    "SessionRecord",
    "TrialRecord",
    "batch_journal",
    "commit_directory",
    "pool_lock",
    "fsync_path",
    "finish_batches",
    "fsync_tree",
    "new_session_id",
    "pending_batches",
    "validate_record",
]

logger = logging.getLogger(__name__)

#: The version of session.json this code writes and the newest it reads.
FORMAT_VERSION = 1
SESSION_FILE = "session.json"
STAGING_DIR = ".staging"
OBJECTS_DIR = "objects"
SESSIONS_DIR = "sessions"
SESSION_STATUSES = tuple(status.value for status in SessionStatus)
#: The source of sessions brought in from a published pool: no trials, no logs, an optional session-level image.
IMPORTED_SOURCE = "imported"
_RESERVED_KEYS = ("session_id", "format_version")
_RECORD_KEYS: dict[str, tuple[type, ...]] = {
    "object": (dict,), "protocol": (dict,), "rig": (dict,), "seed": (int,), "started_at": (str,),
    "ended_at": (str,), "source": (str,), "status": (str,), "f_star_n": (float, int, type(None)),
    "failure_reason": (str, type(None)), "trials": (list,),
}
_TRIAL_KEYS: dict[str, tuple[type, ...]] = {
    "index": (int,), "status": (str,), "force_n": (float, int, type(None)), "slip_events": (int,),
    "tightenings": (int,), "protocol_time_s": (float, int), "image": (str, type(None)), "log": (str,),
    "reason": (str, type(None)),
}

_id_lock = threading.Lock()
_last_stamp: list[datetime] = [datetime.min.replace(tzinfo=timezone.utc)]


def new_session_id(now: datetime | None = None) -> str:
    """A new session id, e.g. ``20260101T120000123456Z-3fa2c1``: UTC time with microseconds, then 6 random hex
    digits. Ids made by one process are strictly increasing, so they sort in creation order."""
    with _id_lock:
        stamp = (now or datetime.now(timezone.utc)).astimezone(timezone.utc)
        if stamp <= _last_stamp[0]:
            stamp = _last_stamp[0] + timedelta(microseconds=1)
        _last_stamp[0] = stamp
    return stamp.strftime("%Y%m%dT%H%M%S%fZ") + "-" + secrets.token_hex(3)


def _type_names(types: tuple[type, ...]) -> str:
    return " or ".join("null" if t is type(None) else t.__name__ for t in types)


def _check_type(where: str, key: str, value: Any, types: tuple[type, ...]) -> None:
    if isinstance(value, bool) and bool not in types:
        raise PoolError(f"{where}: {key!r} must be {_type_names(types)}, got bool")
    if not isinstance(value, types):
        raise PoolError(f"{where}: {key!r} must be {_type_names(types)}, got {type(value).__name__} {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise PoolError(f"{where}: {key!r} must be finite, got {value!r}")


def _check_time(where: str, key: str, value: str) -> datetime:
    try:
        parsed = datetime.fromisoformat(value)
    except ValueError:
        raise PoolError(f"{where}: {key!r} must be an ISO 8601 time, got {value!r}") from None
    if parsed.utcoffset() != timedelta(0):
        raise PoolError(f"{where}: {key!r} must be in UTC (offset Z or +00:00), got {value!r}")
    return parsed


def validate_record(record: Mapping[str, Any], where: str = "session record", *, check_paths: bool = True) -> None:
    """Check a session record's required keys and their types; raise PoolError naming the key otherwise.

    Paths (trials' ``image`` and ``log``, an imported session's ``image``, verification lifts' ``log``) must be
    relative and stay inside the session directory (no ``..``); :meth:`Pool.sessions` also checks that they do
    not lead out of it through a link.
    """
    if not isinstance(record, Mapping):
        raise PoolError(f"{where}: must be a dict, got {type(record).__name__}")
    for key, types in _RECORD_KEYS.items():
        if key not in record:
            raise PoolError(f"{where}: missing key {key!r}")
        _check_type(where, key, record[key], types)
    if not isinstance(record["object"].get("id"), str):
        raise PoolError(f"{where}: 'object' must hold the catalog snapshot with its 'id'")
    if "version" not in record["protocol"]:
        raise PoolError(f"{where}: 'protocol' must include 'version'")
    started = _check_time(where, "started_at", record["started_at"])
    ended = _check_time(where, "ended_at", record["ended_at"])
    if ended < started:
        raise PoolError(f"{where}: 'ended_at' {record['ended_at']} is before 'started_at' {record['started_at']}")
    if record["status"] not in SESSION_STATUSES:
        raise PoolError(f"{where}: 'status' must be one of {', '.join(SESSION_STATUSES)}, got {record['status']!r}")
    if not record["source"]:
        raise PoolError(f"{where}: 'source' must not be empty")
    if record["status"] == SessionStatus.MEASURED and record["f_star_n"] is None:
        raise PoolError(f"{where}: a 'measured' session needs 'f_star_n'")
    f_star_n = record["f_star_n"]
    if f_star_n is not None and not (math.isfinite(f_star_n) and 0 <= f_star_n <= MAX_FORCE_N):
        raise PoolError(f"{where}: 'f_star_n' must be a number of newtons in [0, {MAX_FORCE_N:g}], got {f_star_n!r}")
    mass_g = record["object"].get("mass_g")
    if mass_g is not None and (isinstance(mass_g, bool) or not isinstance(mass_g, (int, float))
                               or not (math.isfinite(mass_g) and 0 < mass_g <= MAX_MASS_G)):
        raise PoolError(f"{where}: 'object.mass_g' must be a number of grams in (0, {MAX_MASS_G:g}], got {mass_g!r}")
    if "image" in record:
        if record["source"] != IMPORTED_SOURCE:
            raise PoolError(f"{where}: only {IMPORTED_SOURCE!r} sessions have a session-level 'image'; "
                            "a measured session keeps its images in its trials")
        _check_type(where, "image", record["image"], (str, type(None)))
    if record["source"] == IMPORTED_SOURCE and record["trials"]:
        raise PoolError(f"{where}: an {IMPORTED_SOURCE!r} session has no trials (it holds a published F* only)")
    seen: set[int] = set()
    for position, trial in enumerate(record["trials"]):
        trial_where = f"{where}: trials[{position}]"
        if not isinstance(trial, Mapping):
            raise PoolError(f"{trial_where}: must be a dict, got {type(trial).__name__}")
        for key, types in _TRIAL_KEYS.items():
            if key not in trial:
                raise PoolError(f"{trial_where}: missing key {key!r}")
            _check_type(trial_where, key, trial[key], types)
        if trial["index"] in seen:
            raise PoolError(f"{trial_where}: duplicate trial index {trial['index']}")
        seen.add(trial["index"])
    for where_path, key, value in _record_paths(record, where) if check_paths else []:
        if value is None and key == "image":
            continue
        if not isinstance(value, str) or not value or Path(value).is_absolute() or ".." in Path(value).parts:
            raise PoolError(f"{where_path}: {key!r} must be a path inside the session directory, got {value!r}")


def _record_paths(record: Mapping[str, Any], where: str) -> list[tuple[str, str, Any]]:
    """Every path a session record holds: (where, key, value)."""
    paths: list[tuple[str, str, Any]] = []
    if "image" in record:
        paths.append((where, "image", record["image"]))
    for position, trial in enumerate(record["trials"]):
        paths += [(f"{where}: trials[{position}]", "image", trial["image"]),
                  (f"{where}: trials[{position}]", "log", trial["log"])]
    verification = record.get("verification")
    if isinstance(verification, Mapping):
        lifts = verification.get("lifts")
        if not isinstance(lifts, list) or not all(isinstance(lift, Mapping) for lift in lifts):
            raise PoolError(f"{where}: 'verification.lifts' must be a list of lifts")
        paths += [(f"{where}: verification.lifts[{i}]", "log", lift.get("log")) for i, lift in enumerate(lifts)]
    return paths


LOCK_FILE = ".lock"


@dataclass
class _HeldLock:
    """This process's hold on one pool's lock: the threads' lock, and how deep the current holder is in it."""

    thread_lock: threading.RLock = field(default_factory=threading.RLock)
    depth: int = 0


_locks: dict[Path, _HeldLock] = {}
_locks_guard = threading.Lock()


@contextlib.contextmanager
def pool_lock(root: Path) -> Iterator[None]:
    """Hold the pool's writer lock (an exclusive ``fcntl.flock`` on ``<root>/.lock``) for the block.

    A session's commit takes it around its check that the final directory is free and its rename, and an import
    from its duplicate check to its last commit, so that two imports of one file cannot both find it new. (Grasp
    checks and description batches get unique names and are never overwritten, so they need no lock.) It is
    re-entrant within a process (an import commits its sessions while holding it) and released if the process
    dies. Readers never take it: every write is atomic on its own. Whoever takes it first finishes the batches a
    killed writer left (see :func:`finish_batches`).
    """
    root = Path(root).absolute()
    with _locks_guard:
        held = _locks.setdefault(root, _HeldLock())
    with held.thread_lock:
        held.depth += 1
        try:
            if held.depth > 1:
                yield
                return
            root.mkdir(parents=True, exist_ok=True)
            try:
                handle = open(root / LOCK_FILE, "a+b")  # noqa: SIM115 - held for the block, closed below
            except OSError as exc:
                raise PoolError(f"{root / LOCK_FILE}: cannot open the pool's lock file: {exc}") from None
            with handle:
                fcntl.flock(handle, fcntl.LOCK_EX)
                try:
                    finish_batches(root)
                    yield
                finally:
                    fcntl.flock(handle, fcntl.LOCK_UN)
        finally:
            held.depth -= 1


def _holds_lock(root: Path) -> bool:
    with _locks_guard:
        held = _locks.get(Path(root).absolute())
    return held is not None and held.depth > 0


def fsync_path(path: Path, directory: bool = False) -> None:
    """fsync one file, or (directory=True) one directory, so that its entries survive a power loss."""
    fd = os.open(path, os.O_RDONLY | (os.O_DIRECTORY if directory else 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_tree(root: Path) -> None:
    """fsync every file under root, then every directory of it (root included). Raises OSError."""
    for dirpath, _dirnames, filenames in os.walk(root):
        for name in filenames:
            fsync_path(Path(dirpath) / name)
    for dirpath, _dirnames, _filenames in os.walk(root):
        fsync_path(Path(dirpath), directory=True)


def commit_directory(staging_dir: Path, final_dir: Path, what: str = "directory") -> Path:
    """Move a fully written staged tree into place atomically; return final_dir.

    fsyncs every file and directory of staging_dir, creates final_dir's parent, refuses a final_dir that exists
    (PoolError naming it as a ``what``: nothing is ever overwritten; staging_dir is then left as it is), renames
    staging_dir to final_dir with one ``os.rename``, and fsyncs both parents so the rename itself is durable. A
    process killed at any instant leaves the whole tree in staging or the whole tree in place. Other failures are
    OSError (the caller words them).
    """
    staging_dir, final_dir = Path(staging_dir), Path(final_dir)
    fsync_tree(staging_dir)
    final_dir.parent.mkdir(parents=True, exist_ok=True)
    if os.path.lexists(final_dir):
        raise PoolError(f"{final_dir}: {what} already exists; it is never overwritten")
    os.rename(staging_dir, final_dir)
    fsync_path(final_dir.parent, directory=True)
    fsync_path(staging_dir.parent, directory=True)
    return final_dir


def _list_dir(directory: Path) -> list[Path]:
    """The entries of a pool directory; one that cannot be listed (no permission) is a PoolError naming it."""
    try:
        return list(directory.iterdir())
    except OSError as exc:
        raise PoolError(f"{directory}: cannot list the pool: {exc}") from None


@dataclass(frozen=True)
class TrialRecord:
    """One trial of a session, with absolute paths. force_n is the trial's grasp force in newtons."""

    index: int
    status: str
    force_n: float | None
    slip_events: int
    tightenings: int
    protocol_time_s: float
    image_path: Path | None
    log_path: Path
    reason: str | None


@dataclass(frozen=True)
class SessionRecord:
    """One committed session, parsed from its session.json. Paths are absolute.

    ``record`` is the whole session.json as a dict (relative paths, as stored).
    """

    session_id: str
    object_id: str
    dir: Path
    record: dict[str, Any]

    @property
    def status(self) -> SessionStatus:
        """How the session ended (see SessionStatus)."""
        return SessionStatus(self.record["status"])

    @property
    def f_star_n(self) -> float | None:
        """The minimum grasp force F* in newtons, or None."""
        value = self.record["f_star_n"]
        return None if value is None else float(value)

    @property
    def verified(self) -> bool:
        """Whether F* is proven by lifts: an automatic session's verification lifts (its "verified"), or a
        teleoperated session's accepted evidence (teleop accepts F* only with it). Imported labels are not."""
        if self.f_star_n is None:
            return False
        if self.source == "teleop":
            return True
        return bool(self.record.get("verified", False))

    @property
    def object(self) -> dict[str, Any]:
        """The catalog snapshot of the object as it was when measured."""
        return dict(self.record["object"])

    @property
    def source(self) -> str:
        """How F* was found: "auto" (the automatic protocol), "teleop", ..."""
        return str(self.record["source"])

    @property
    def started_at(self) -> str:
        """ISO 8601 UTC start time."""
        return str(self.record["started_at"])

    @property
    def ended_at(self) -> str:
        """ISO 8601 UTC end time."""
        return str(self.record["ended_at"])

    @property
    def image_path(self) -> Path | None:
        """The object's pre-grasp image (absolute path): the first trial's, or an imported session's own; or None."""
        trials = self.record["trials"]
        if trials:
            image = trials[0]["image"]
        else:
            image = self.record.get("image")
        return None if image is None else self.dir / image

    @property
    def trials(self) -> list[TrialRecord]:
        """The trials, in the order recorded, with absolute image and log paths."""
        out = []
        for t in self.record["trials"]:
            out.append(TrialRecord(
                index=int(t["index"]), status=str(t["status"]),
                force_n=None if t["force_n"] is None else float(t["force_n"]),
                slip_events=int(t["slip_events"]), tightenings=int(t["tightenings"]),
                protocol_time_s=float(t["protocol_time_s"]),
                image_path=None if t["image"] is None else self.dir / t["image"],
                log_path=self.dir / t["log"], reason=t["reason"]))
        return out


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

    def commit(self, record: Mapping[str, Any]) -> Path:
        """Validate the record, write session.json and move the session into place; return its final dir.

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

    def write_record(self, record: Mapping[str, Any]) -> None:
        """Validate the record and write it as the staged session's session.json (paths made relative, see
        :meth:`commit`); the session stays in staging. Raises PoolError for a bad record."""
        if self._committed is not None:
            raise PoolError(f"session {self.session_id} is already committed at {self._committed}")
        where = f"session {self.session_id} of {self.object_id!r}"
        if not isinstance(record, Mapping):
            raise PoolError(f"{where}: record must be a dict, got {type(record).__name__}")
        for key in _RESERVED_KEYS:
            if key in record:
                raise PoolError(f"{where}: {key!r} is set by the pool, not by the caller")
        out: dict[str, Any] = {"format_version": FORMAT_VERSION, "session_id": self.session_id, **record}
        trials = record.get("trials")
        if isinstance(trials, list):
            out["trials"] = [dict(t) if isinstance(t, Mapping) else t for t in trials]
            for t in out["trials"]:  # accept Path objects for the paths
                if isinstance(t, dict):
                    for key in ("image", "log"):
                        if isinstance(t.get(key), Path):
                            t[key] = str(t[key])
        if isinstance(out.get("image"), Path):
            out["image"] = str(out["image"])
        validate_record(out, where, check_paths=False)  # the paths are made relative and checked below
        if out["object"]["id"] != self.object_id:
            raise PoolError(f"{where}: record's object id {out['object']['id']!r} is not the session's")
        for position, trial in enumerate(out["trials"]):
            trial_where = f"{where}: trials[{position}]"
            trial["log"] = self._relative(trial_where, "log", trial["log"])
            if trial["image"] is not None:
                trial["image"] = self._relative(trial_where, "image", trial["image"])
        if out.get("image") is not None:
            out["image"] = self._relative(where, "image", out["image"])
        verification = out.get("verification")
        if isinstance(verification, Mapping):
            out["verification"] = verification = dict(verification)
            lifts = verification.get("lifts")
            if not isinstance(lifts, list):
                raise PoolError(f"{where}: verification.lifts must be a list")
            verification["lifts"] = [dict(lift) for lift in lifts]
            for position, lift in enumerate(verification["lifts"]):
                lift["log"] = self._relative(f"{where}: verification.lifts[{position}]", "log", str(lift.get("log")))
        try:
            text = json.dumps(out, indent=2, allow_nan=False, default=json_default)
        except (TypeError, ValueError) as exc:
            raise PoolError(f"{where}: record cannot be stored as JSON: {exc}") from None

        try:  # not fsynced here: both callers fsync the whole staged tree before it counts (commit_directory, a batch)
            tmp = self.staging_dir / (SESSION_FILE + ".tmp")
            tmp.write_text(text + "\n", encoding="utf-8")
            os.replace(tmp, self.staging_dir / SESSION_FILE)
        except OSError as exc:
            raise PoolError(f"{where}: cannot write the session file: {exc}") from None


def _write_atomically(path: Path, text: str) -> None:
    """Write a text file whole or not at all (a temporary file, fsynced, renamed over path). Raises OSError."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)
    fsync_path(path.parent, directory=True)


BATCH_PREFIX = "batch-"
BATCH_JOURNAL = "batch.json"


class SessionBatch:
    """Sessions that enter the pool together or not at all (an import's rows). Take the pool's lock around the
    whole batch, from :meth:`begin_session` to :meth:`commit`, so that no one else finishes or removes it.

    Stage each session with :meth:`begin_session` and its files, then :meth:`commit` every (builder, record). A
    batch killed before its journal is written leaves only its staging directory, which the next lock holder
    removes; one killed after is finished by the next lock holder (see :func:`finish_batches`); readers see none
    of it in the meantime.
    """

    def __init__(self, pool: Pool) -> None:
        if not _holds_lock(pool.root):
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

    def commit(self, sessions: list[tuple[SessionBuilder, Mapping[str, Any]]]) -> list[Path]:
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
                _write_atomically(self.staging_dir / BATCH_JOURNAL, json.dumps({"sessions": journal}) + "\n")
            except OSError as exc:
                raise PoolError(f"{self.staging_dir}: cannot write the batch's journal: {exc}") from None
            finish_batches(self.pool.root)
        return [builder.final_dir for builder, _record in sessions]


def _batch_dirs(root: Path) -> list[Path]:
    staging = root / STAGING_DIR
    if not staging.is_dir():
        return []
    return sorted(p for p in _list_dir(staging) if p.name.startswith(BATCH_PREFIX) and p.is_dir())


def batch_journal(batch_dir: Path) -> list[tuple[str, str]] | None:
    """The (object_id, session_id) of a batch's journal; None when it has none (it was never committed)."""
    path = batch_dir / BATCH_JOURNAL
    try:
        entries = json.loads(path.read_text(encoding="utf-8"))["sessions"]
        return [(str(object_id), str(session_id)) for object_id, session_id in entries]
    except FileNotFoundError:
        return None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise PoolError(f"{path}: unreadable batch journal: {exc}") from None


def pending_batches(root: Path) -> dict[Path, list[tuple[str, str]] | None]:
    """The batches a writer left in staging: each batch directory with its journal (None if never committed)."""
    return {batch_dir: batch_journal(batch_dir) for batch_dir in _batch_dirs(Path(root))}


def finish_batches(root: Path) -> list[Path]:
    """Move the staged sessions of every committed batch into place and remove every batch directory; return the
    sessions moved. Call it holding the pool's lock: a batch still staged under the lock belongs to a writer that
    died, as the batch's writer holds the lock throughout."""
    pool = Pool(Path(root))
    moved: list[Path] = []
    for batch_dir, journal in pending_batches(pool.root).items():
        for object_id, session_id in journal or []:
            staged = batch_dir / session_id
            if staged.is_dir():
                try:
                    moved.append(commit_directory(staged, pool.session_dir(object_id, session_id), "session"))
                except OSError as exc:
                    raise PoolError(f"{staged}: cannot finish the batch: {exc}") from None
        shutil.rmtree(batch_dir)
        if journal is not None:
            logger.info("finished the batch of %d session(s) in %s", len(journal), batch_dir)
    return moved


class Pool:
    """An experience pool rooted at a directory (default ./pool). Nothing is created until a session is begun;
    a root that does not exist yet reads as an empty pool."""

    def __init__(self, root: Path = Path("pool")) -> None:
        self.root = Path(root).absolute()

    def __repr__(self) -> str:
        return f"Pool({str(self.root)!r})"

    def session_dir(self, object_id: str, session_id: str) -> Path:
        """The final directory of a session (whether or not it exists)."""
        return self.root / OBJECTS_DIR / object_id / SESSIONS_DIR / session_id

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
        return self._object_ids(self._unfinished_batch_sessions())

    def _object_ids(self, hidden: set[str]) -> list[str]:
        self._check_root()
        objects = self.root / OBJECTS_DIR
        if not objects.is_dir():
            return []
        return sorted(p.name for p in _list_dir(objects)
                      if OBJECT_ID_RE.match(p.name) and self._session_dirs(p.name, hidden))

    def _unfinished_batch_sessions(self) -> set[str]:
        """Ids of the sessions of batches not finished yet: hidden, so that a batch shows all or nothing."""
        return {session_id for journal in pending_batches(self.root).values() for _oid, session_id in journal or []}

    def _session_dirs(self, object_id: str, hidden: set[str]) -> list[Path]:
        sessions = self.root / OBJECTS_DIR / object_id / SESSIONS_DIR
        if not sessions.is_dir():
            return []
        return sorted(p for p in _list_dir(sessions)
                      if p.is_dir() and not p.name.startswith(".") and p.name not in hidden)

    def load_session(self, object_id: str, directory: Path) -> SessionRecord:
        """The committed session in directory (of object_id), validated; PoolError naming its file otherwise."""
        return self._load(object_id, directory)

    def _load(self, object_id: str, directory: Path) -> SessionRecord:
        path = directory / SESSION_FILE
        if path.exists() and not path.is_file():  # a FIFO or a device would block every reader
            raise PoolError(f"{path}: not a regular file; the session directory is not a committed session")
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise PoolError(f"{path}: missing; the session directory is not a committed session") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise PoolError(f"{path}: cannot read: {exc}") from None
        try:
            record = json.loads(text)
        except ValueError as exc:
            raise PoolError(f"{path}: corrupt session file (bad JSON: {exc})") from None
        if not isinstance(record, dict):
            raise PoolError(f"{path}: corrupt session file (not a JSON object)")
        version = record.get("format_version")
        if not isinstance(version, int) or version < 1:
            raise PoolError(f"{path}: missing or bad 'format_version'")
        if version > FORMAT_VERSION:
            raise PoolError(f"{path}: format_version {version} is newer than this forcepool reads "
                            f"({FORMAT_VERSION}); upgrade forcepool")
        validate_record(record, str(path))
        if record.get("session_id") != directory.name:
            raise PoolError(f"{path}: session_id {record.get('session_id')!r} does not match its directory")
        if record["object"]["id"] != object_id:
            raise PoolError(f"{path}: object id {record['object']['id']!r} does not match its directory")
        root = directory.resolve()
        for where, key, value in _record_paths(record, str(path)):
            if isinstance(value, str) and not (directory / value).resolve().is_relative_to(root):
                raise PoolError(f"{where}: {key!r} {value!r} leads out of the session directory")
        return SessionRecord(session_id=directory.name, object_id=object_id, dir=directory, record=record)

    def sessions(self, object_id: str | None = None) -> list[SessionRecord]:
        """Committed sessions (of one object, or all), parsed, oldest first. Staging leftovers are ignored.

        Raises PoolError naming the file for a corrupt session.json.
        """
        if object_id is not None and (not isinstance(object_id, str) or not OBJECT_ID_RE.match(object_id)):
            raise PoolError(f"object id must be a slug of lower-case letters, digits, '_' and '-', "
                            f"got {object_id!r}")
        hidden = self._unfinished_batch_sessions()
        ids = self._object_ids(hidden) if object_id is None else [object_id]
        records = [self._load(oid, d) for oid in ids for d in self._session_dirs(oid, hidden)]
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
        return sorted(p for p in _list_dir(staging) if p.is_dir())
