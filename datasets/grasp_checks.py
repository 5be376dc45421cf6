"""Grasp checks on disk: each check recorded in the pool, next to the sessions, and never overwritten::

    <pool>/grasp_checks/<object_id>/<check_id>/check.json    the record (forcepool.datasets.records.GraspCheckRecord)
                                               grasp.mcap    the log, like a trial's
                                               pregrasp.png  the pre-grasp image

A check is built in ``<pool>/grasp_checks/.staging/<check_id>`` and moved into place with one rename after its
files are fsynced, so a crash leaves no half-written check (the same rule as the pool's sessions).
"""

from __future__ import annotations

import json
from pathlib import Path

from forcepool.datasets.pool import Pool, commit_directory, new_session_id
from forcepool.datasets.records import FORMAT_VERSION, GraspCheckRecord, record_json
from forcepool.protocols.errors import PoolError
from forcepool.protocols.validation import validate_model

__all__ = ["CHECKS_DIR", "CHECK_FILE", "CHECK_FORMAT_VERSION", "GraspCheckBuilder", "grasp_checks"]

CHECKS_DIR = "grasp_checks"
CHECK_FILE = "check.json"
#: The version of check.json: the pool's one format version.
CHECK_FORMAT_VERSION = FORMAT_VERSION


class GraspCheckBuilder:
    """A grasp check's directory built in staging and moved into place atomically (like a pool session)."""

    def __init__(self, pool_root: Path, object_id: str) -> None:
        self.check_id = new_session_id()
        self.staging_dir = pool_root / CHECKS_DIR / ".staging" / self.check_id
        self.final_dir = pool_root / CHECKS_DIR / object_id / self.check_id
        try:
            self.staging_dir.mkdir(parents=True, exist_ok=False)
        except OSError as error:
            raise PoolError(f"{self.staging_dir}: cannot create the grasp check's staging directory: {error}") from None
        self.log_path = self.staging_dir / "grasp.mcap"
        self.image_path = self.staging_dir / "pregrasp.png"

    def commit(self, record: GraspCheckRecord) -> Path:
        """Write record as check.json and move the check into place; return its directory. A check that exists is
        never overwritten (PoolError, the staging directory kept)."""
        if record.check_id != self.check_id:
            raise PoolError(f"grasp check {self.check_id}: the record's check_id {record.check_id!r} is not this "
                            "check's")
        try:
            text = record_json(record)
        except (TypeError, ValueError) as error:
            raise PoolError(f"grasp check {self.check_id}: the record cannot be stored as JSON: {error}") from None
        try:
            (self.staging_dir / CHECK_FILE).write_text(text, encoding="utf-8")
            commit_directory(self.staging_dir, self.final_dir, "grasp check")
        except OSError as error:
            raise PoolError(f"grasp check {self.check_id}: cannot commit it: {error}") from None
        return self.final_dir


def grasp_checks(pool: Pool, object_id: str | None = None) -> list[GraspCheckRecord]:
    """The recorded grasp checks (of one object, or all), oldest first, each with its directory (``dir``). A check
    whose check.json does not read or holds a bad value is a PoolError naming the file (and the field)."""
    root = pool.root / CHECKS_DIR
    if not root.is_dir():
        return []
    folders = [root / object_id] if object_id is not None else sorted(
        p for p in root.iterdir() if p.is_dir() and not p.name.startswith("."))
    records = []
    for folder in folders:
        if not folder.is_dir():
            continue
        for check_dir in sorted(p for p in folder.iterdir() if p.is_dir()):
            path = check_dir / CHECK_FILE
            try:
                stored = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, ValueError) as error:
                raise PoolError(f"{path}: cannot read the grasp check: {error}") from None
            records.append(validate_model(GraspCheckRecord, stored, str(path), error=PoolError, noun="field")
                           .in_dir(check_dir))
    records.sort(key=lambda r: r.check_id)
    return records
