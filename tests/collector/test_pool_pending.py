"""`collect pool pending`: the objects whose automatic measurement failed and that nothing measured since."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from forcepool.collector.campaign import run_campaign
from forcepool.collector.params import ProtocolParams
from forcepool.collector.pending import pending_objects
from forcepool.datasets.catalog import load_catalog
from forcepool.datasets.pool import Pool
from forcepool.datasets.records import SessionStatus
from forcepool.drivers.registry import open_rig

#: The installed entry point of this environment (a bare ``collect`` would be whatever PATH finds first).
COLLECT = str(Path(sys.executable).with_name("collect"))

PENDING = [COLLECT, "pool", "pending"]


def _session(pool: Pool, object_id: str, status: str, *, reason: str | None = None, f_star_n: float | None = None,
             source: str = "auto", trial_status: str = "measured") -> None:
    obj = load_catalog().get(object_id)
    with pool.begin_session(object_id) as session:
        log = session.log_path(1)
        log.write_bytes(b"")
        record: dict[str, Any] = {
            "object": obj.to_dict(), "protocol": ProtocolParams().as_record(), "rig": {"name": "sim"}, "seed": 0,
            "started_at": "2026-01-01T00:00:00+00:00", "ended_at": "2026-01-01T00:01:00+00:00", "source": source,
            "status": status, "f_star_n": f_star_n, "failure_reason": reason,
            "trials": [{"index": 1, "status": trial_status, "force_n": None, "slip_events": 0, "tightenings": 0,
                        "protocol_time_s": 1.0, "image": None, "log": str(log), "reason": reason}],
        }
        session.commit(record)


def test_pending_lists_failures_not_measured_since(tmp_path: Path) -> None:
    pool = Pool(tmp_path / "pool")
    _session(pool, "mustard", "measured", f_star_n=5.0)
    _session(pool, "power_drill", "needs_teleop", reason="trial 1: force_limit: still slipping",
             trial_status="force_limit")
    _session(pool, "sugar_box", "needs_teleop", reason="trial 2: dropped: grasp force lost", trial_status="dropped")
    _session(pool, "sugar_box", "measured", f_star_n=7.0, source="teleop")  # measured by hand since: done
    _session(pool, "bleach_cleanser", "needs_teleop", reason="trial 1: force_limit", trial_status="force_limit")
    _session(pool, "bleach_cleanser", "aborted", reason="quit by the operator", source="teleop")
    _session(pool, "wood_block", "measured", f_star_n=6.25)
    _session(pool, "wood_block", "needs_teleop", reason="trial 3: not_lifted", trial_status="not_lifted")
    pending = {p.object_id: p for p in pending_objects(pool)}
    assert sorted(pending) == ["bleach_cleanser", "power_drill", "wood_block"]
    assert pending["power_drill"].reason == "trial 1: force_limit: still slipping"
    assert pending["power_drill"].failed_status == "force_limit"
    assert pending["bleach_cleanser"].attempts_since == 1  # the aborted teleop session is no success
    assert pending["wood_block"].previous_f_star_n == 6.25  # measured once, failed when re-measured

    proc = subprocess.run([*PENDING, "--pool", str(pool.root), "--json"], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    rows = json.loads(proc.stdout)
    assert [r["object_id"] for r in rows] == ["bleach_cleanser", "power_drill", "wood_block"]
    assert rows[1]["reason"] == "trial 1: force_limit: still slipping"
    wide = {**os.environ, "COLUMNS": "200"}
    table = subprocess.run([*PENDING, "--pool", str(pool.root)], capture_output=True, text=True, timeout=120,
                           env=wide)
    assert table.returncode == 0 and "power_drill" in table.stdout and "collect teleop --object" in table.stdout


def test_a_campaign_that_fails_on_the_sim_is_pending_with_its_reason(tmp_path: Path) -> None:
    pool = Pool(tmp_path / "pool")
    bleach = load_catalog().get("bleach_cleanser")  # m g / mu = 12.3 N, above this force limit
    with open_rig("sim", seed=0, force_limit_n=3.0) as rig:
        result = run_campaign(rig, bleach, ProtocolParams(trials=1, force_limit_n=3.0), pool, seed=0)
    assert result.status == SessionStatus.NEEDS_TELEOP
    [pending] = pending_objects(pool)
    assert pending.object_id == "bleach_cleanser"
    assert pending.reason == result.failure_reason and pending.failed_status == result.trials[-1].status


def test_an_empty_pool_has_nothing_pending_and_a_missing_one_is_an_error(tmp_path: Path) -> None:
    (tmp_path / "pool").mkdir()
    proc = subprocess.run([*PENDING, "--pool", str(tmp_path / "pool"), "--json"], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0 and json.loads(proc.stdout) == []
    missing = subprocess.run([*PENDING, "--pool", str(tmp_path / "nowhere")], capture_output=True,
                             text=True, timeout=120)
    assert missing.returncode == 5 and "no pool here" in missing.stderr
