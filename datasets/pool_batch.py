"""The pool's writer lock and its batches: sessions that enter the pool together or not at all.

A batch (:class:`forcepool.datasets.pool.SessionBatch`) stages each of its sessions, with its ``session.json``,
inside ``<root>/.staging/batch-<batch_id>/``, then writes a journal listing them (the commit point), then renames
each into place and removes the journal. Readers hide the sessions a journal lists, so a batch killed half-way
shows nothing until it is finished; the next writer that takes the pool's lock finishes it (and removes a batch
killed before its journal), as does ``collect pool check --repair``.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import shutil
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

from forcepool.datasets.pool_files import STAGING_DIR, commit_directory, list_dir, session_dir
from forcepool.protocols.errors import PoolError

__all__ = [
    "BATCH_JOURNAL",
    "BATCH_PREFIX",
    "LOCK_FILE",
    "batch_journal",
    "finish_batches",
    "holds_lock",
    "pending_batches",
    "pool_lock",
]

logger = logging.getLogger(__name__)

LOCK_FILE = ".lock"
BATCH_PREFIX = "batch-"
BATCH_JOURNAL = "batch.json"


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


def holds_lock(root: Path) -> bool:
    """Whether this process holds the pool's lock (in this thread or another)."""
    with _locks_guard:
        held = _locks.get(Path(root).absolute())
    return held is not None and held.depth > 0


def _batch_dirs(root: Path) -> list[Path]:
    staging = root / STAGING_DIR
    if not staging.is_dir():
        return []
    return sorted(p for p in list_dir(staging) if p.name.startswith(BATCH_PREFIX) and p.is_dir())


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
    root = Path(root).absolute()
    moved: list[Path] = []
    for batch_dir, journal in pending_batches(root).items():
        for object_id, session_id in journal or []:
            staged = batch_dir / session_id
            if staged.is_dir():
                try:
                    moved.append(commit_directory(staged, session_dir(root, object_id, session_id), "session"))
                except OSError as exc:
                    raise PoolError(f"{staged}: cannot finish the batch: {exc}") from None
        shutil.rmtree(batch_dir)
        if journal is not None:
            logger.info("finished the batch of %d session(s) in %s", len(journal), batch_dir)
    return moved
