"""The pool's files on disk: its layout, its session ids, and the writes that survive a crash (fsync, a staged tree
moved into place with one rename, a file written whole or not at all). Used by the pool, its batches, its grasp
checks and its descriptions."""

from __future__ import annotations

import os
import secrets
import threading
from datetime import datetime, timedelta, timezone
from pathlib import Path

from forcepool.protocols.errors import PoolError

__all__ = [
    "OBJECTS_DIR",
    "SESSIONS_DIR",
    "SESSION_FILE",
    "STAGING_DIR",
    "commit_directory",
    "fsync_path",
    "fsync_tree",
    "list_dir",
    "new_session_id",
    "scan_dir",
    "session_dir",
    "write_atomically",
]

SESSION_FILE = "session.json"
STAGING_DIR = ".staging"
OBJECTS_DIR = "objects"
SESSIONS_DIR = "sessions"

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



def list_dir(directory: Path) -> list[Path]:
    """The entries of a pool directory; one that cannot be listed (no permission) is a PoolError naming it."""
    try:
        return list(directory.iterdir())
    except OSError as exc:
        raise PoolError(f"{directory}: cannot list the pool: {exc}") from None


def scan_dir(directory: str | Path) -> list[os.DirEntry[str]]:
    """The entries of a pool directory as os.DirEntry (their kind known without a stat on most file systems); none
    when the directory does not exist or is not a directory; PoolError naming it when it cannot be listed."""
    try:
        with os.scandir(directory) as entries:
            return list(entries)
    except (FileNotFoundError, NotADirectoryError):
        return []
    except OSError as exc:
        raise PoolError(f"{directory}: cannot list the pool: {exc}") from None


def write_atomically(path: Path, text: str) -> None:
    """Write a text file whole or not at all (a temporary file, fsynced, renamed over path). Raises OSError.
    Writers racing for one path each write their own temporary file; the last rename wins."""
    tmp = path.with_name(f"{path.name}.{secrets.token_hex(4)}.tmp")
    with open(tmp, "w", encoding="utf-8") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)
    fsync_path(path.parent, directory=True)


def session_dir(root: Path, object_id: str, session_id: str) -> Path:
    """The final directory of a session in the pool at root (whether or not it exists)."""
    return Path(root) / OBJECTS_DIR / object_id / SESSIONS_DIR / session_id
