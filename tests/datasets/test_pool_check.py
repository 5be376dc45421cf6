"""`collect pool check`: what is damaged, stale or orphaned in a pool, and --repair, which loses nothing committed."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

from forcepool.datasets.pool import Pool
from forcepool.datasets.pool_check import check_pool, repair_pool

COLLECT = str(Path(sys.executable).with_name("collect"))


def _damaged_pool(root: Path, helpers: SimpleNamespace) -> dict[str, Path]:
    pool = Pool(root)
    good = helpers.measure(pool, "mustard")
    missing = helpers.measure(pool, "egg")
    (missing / "logs" / "trial-1.mcap").unlink()
    truncated = helpers.measure(pool, "banana")
    log = truncated / "logs" / "trial-0.mcap"
    log.write_bytes(log.read_bytes()[:200])
    invalid = helpers.measure(pool, "sugar_box")
    (invalid / "session.json").write_text("{not json", encoding="utf-8")
    # Killed just before the rename: complete in staging. Killed mid-campaign: a dead staging folder.
    staged = helpers.measure(pool, "strawberry")
    staging = root / ".staging" / staged.name
    shutil.move(str(staged), staging)
    dead = root / ".staging" / "20260101T000000000000Z-dead00"
    (dead / "logs").mkdir(parents=True)
    (dead / "logs" / "trial-1.mcap").write_bytes(b"\x89MCAP0\r\n")
    return {"good": good, "missing": missing, "log": log, "invalid": invalid, "staged": staging, "dead": dead,
            "final": staged}


def test_every_kind_of_damage_is_reported_once(tmp_path: Path, helpers: SimpleNamespace) -> None:
    paths = _damaged_pool(tmp_path / "pool", helpers)
    problems = {(p.kind, p.path) for p in check_pool(tmp_path / "pool")}
    assert problems == {
        ("invalid_session", paths["invalid"] / "session.json"),
        ("missing_file", paths["missing"] / "logs" / "trial-1.mcap"),
        ("unreadable_log", paths["log"]),
        ("staged_complete", paths["staged"]),
        ("staged_dead", paths["dead"]),
    }


def test_repair_commits_whole_staged_sessions_removes_dead_ones_and_touches_nothing_committed(
    tmp_path: Path, helpers: SimpleNamespace
) -> None:
    root = tmp_path / "pool"
    paths = _damaged_pool(root, helpers)
    committed = {p: p.read_bytes() for p in (root / "objects").rglob("*") if p.is_file()}
    done = dict((p.kind, action) for p, action in repair_pool(root))
    assert done["staged_complete"].startswith("committed") and done["staged_dead"] == "removed"
    assert (paths["final"] / "session.json").is_file() and not paths["staged"].exists() and not paths["dead"].exists()
    assert [s.session_id for s in Pool(root).sessions("strawberry")] == [paths["final"].name]
    assert all(p.read_bytes() == data for p, data in committed.items()), "a committed file changed"
    left = {p.kind for p in check_pool(root)}
    assert left == {"invalid_session", "missing_file", "unreadable_log"}


def test_collect_pool_check_exits_5_on_problems_and_0_on_a_healthy_pool(tmp_path: Path,
                                                                       helpers: SimpleNamespace) -> None:
    root = tmp_path / "pool"
    helpers.measure(Pool(root), "mustard")
    done = subprocess.run([COLLECT, "pool", "check", "--pool", str(root)], capture_output=True, text=True)
    assert done.returncode == 0 and "no problems" in done.stdout
    dead = root / ".staging" / "20260101T000000000000Z-dead00"
    dead.mkdir(parents=True)
    done = subprocess.run([COLLECT, "pool", "check", "--pool", str(root), "--json"], capture_output=True, text=True)
    assert done.returncode == 5
    report = json.loads(done.stdout)
    assert [p["kind"] for p in report["problems"]] == ["staged_dead"] and not report["healthy"]
    done = subprocess.run([COLLECT, "pool", "check", "--pool", str(root), "--repair"], capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "repaired staged_dead" in done.stdout and not dead.exists()
