"""What is damaged, stale or orphaned in a pool, and the repairs that lose nothing committed.

:func:`check_pool` reads the whole pool and reports each problem once:

- ``staged_complete``: a session in ``.staging`` whose ``session.json`` is valid: it was killed just before its
  rename, so it is whole but never listed. Repair: commit it (the same atomic rename as a session's commit).
- ``unfinished_batch``: a batch of sessions (an import) killed after its commit point, some of its sessions still in
  staging; readers show none of it. Repair: finish it (move the rest into place), which the next writer to take the
  pool's lock also does.
- ``staged_dead``: any other staging leftover (a campaign or import that died mid-way: no valid session file).
  Repair: remove it; it holds nothing the pool lists.
- ``invalid_session``: a committed session whose ``session.json`` does not load (bad JSON, a bad value, a path out
  of the session). Never repaired: it is reported for a person to look at.
- ``missing_file``: a committed session's log or image that is not there.
- ``unreadable_log``: a committed session's log that is not a complete MCAP file.

:func:`repair_pool` applies the repairs above and never deletes or changes a committed session.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

from forcepool.datasets.pool import (
    BATCH_PREFIX,
    OBJECTS_DIR,
    SESSION_FILE,
    SESSIONS_DIR,
    STAGING_DIR,
    Pool,
    SessionRecord,
    batch_journal,
    commit_directory,
    pool_lock,
    read_session_file,
)
from forcepool.datasets.records import IMPORTED_SOURCE
from forcepool.protocols.errors import PoolError

#: The kinds of problem, in the order they are reported.
KINDS = ("invalid_session", "missing_file", "unreadable_log", "unfinished_batch", "staged_complete",
         "staged_dead")


@dataclass(frozen=True)
class Problem:
    """One thing wrong in a pool: its kind (see KINDS), the path it concerns, and what is wrong, in words."""

    kind: str
    path: Path
    detail: str

    @property
    def repairable(self) -> bool:
        """Whether --repair fixes it (staging leftovers only; committed sessions are never touched)."""
        return self.kind in ("unfinished_batch", "staged_complete", "staged_dead")


def check_pool(root: Path) -> list[Problem]:
    """Every problem of the pool at root (see the module docstring); an empty list for a healthy pool."""
    pool = Pool(Path(root))
    if not pool.root.is_dir():
        raise PoolError(f"{pool.root}: no pool here (the directory does not exist)")
    problems: list[Problem] = []
    objects_dir = pool.root / OBJECTS_DIR
    for object_dir in _entries(objects_dir):
        for session_dir in _entries(object_dir / SESSIONS_DIR):
            problems += _check_session(pool, object_dir.name, session_dir)
    for staged in _entries(pool.root / STAGING_DIR):
        problems.append(_check_staged(staged))
    return sorted(problems, key=lambda p: (KINDS.index(p.kind), str(p.path)))


def repair_pool(root: Path) -> list[tuple[Problem, str]]:
    """Finish the unfinished batches, commit the complete staged sessions and remove dead staging; returns each
    repaired problem and what was done. Committed sessions are never changed; a staged session whose final place is
    taken stays in staging."""
    problems = check_pool(root)
    done: list[tuple[Problem, str]] = []
    with pool_lock(Path(root)):  # taking it finishes the batches and removes the dead ones (see pool_lock)
        for problem in problems:
            if problem.kind == "unfinished_batch":
                done.append((problem, "finished: its sessions are in place"))
            elif problem.kind == "staged_complete":
                final_dir = _final_dir(Path(root), problem.path)
                try:
                    commit_directory(problem.path, final_dir, "session")
                except (PoolError, OSError) as error:
                    done.append((problem, f"left in staging: {error}"))
                    continue
                done.append((problem, f"committed to {final_dir}"))
            elif problem.kind == "staged_dead":
                shutil.rmtree(problem.path, ignore_errors=True)
                done.append((problem, "removed"))
    return done


def _entries(directory: Path) -> list[Path]:
    if not directory.is_dir():
        return []
    try:
        return sorted(p for p in directory.iterdir() if p.is_dir() and not p.name.startswith("."))
    except OSError as error:
        raise PoolError(f"{directory}: cannot list the pool: {error}") from None


def _check_session(pool: Pool, object_id: str, session_dir: Path) -> list[Problem]:
    try:
        session = pool.load_session(object_id, session_dir)
    except PoolError as error:
        return [Problem("invalid_session", session_dir / SESSION_FILE, str(error))]
    problems = []
    for path, what in _session_files(session):
        if not path.is_file():
            problems.append(Problem("missing_file", path, f"the {what} of session {session.session_id} is missing"))
        elif what.endswith("log") and not _complete_mcap(path):
            problems.append(Problem("unreadable_log", path, f"the {what} of session {session.session_id} is not a "
                                                              "complete MCAP file"))
    return problems


def _session_files(session: SessionRecord) -> list[tuple[Path, str]]:
    files: list[tuple[Path, str]] = []
    for trial in session.trials:
        files.append((trial.log_path, f"trial {trial.index} log"))
        if trial.image_path is not None:
            files.append((trial.image_path, f"trial {trial.index} image"))
    for lift in session.data.verification.lifts if session.data.verification else []:
        files.append((session.dir / lift.log, f"verification lift {lift.index} log"))
    if session.source == IMPORTED_SOURCE and session.image_path is not None:
        files.append((session.image_path, "image"))
    return files


def _complete_mcap(path: Path) -> bool:
    """Whether path is an MCAP file with its summary (read from the end; the messages are not decoded)."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as stream:
            return make_reader(stream).get_summary() is not None
    except Exception:  # noqa: BLE001 - any failure to read the footer means the file is not complete
        return False


def _check_staged(staged: Path) -> Problem:
    if staged.name.startswith(BATCH_PREFIX):
        journal = batch_journal(staged)
        if journal is None:
            return Problem("staged_dead", staged, "a batch of sessions (an import) killed before its commit: none "
                                                  "of it is in the pool")
        return Problem("unfinished_batch", staged, f"a committed batch of {len(journal)} session(s) (an import) "
                                                   "killed while moving them into place; none is listed yet")
    session_file = staged / SESSION_FILE
    try:
        stored, session = read_session_file(session_file)
        object_id = session.object_id
        if stored.get("session_id") != staged.name:
            raise PoolError(f"{session_file}: session_id does not match its directory")
    except PoolError as error:
        return Problem("staged_dead", staged, f"staging left over by a run or import that did not finish "
                                              f"({type(error).__name__}: {error})")
    return Problem("staged_complete", staged, f"a complete session of {object_id!r} that was never moved into "
                                              "place (killed just before its commit)")


def _final_dir(root: Path, staged: Path) -> Path:
    _stored, session = read_session_file(staged / SESSION_FILE)
    return Pool(root).session_dir(session.object_id, staged.name)
