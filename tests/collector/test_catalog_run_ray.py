"""`collect run --executor ray` on a local Ray instance: the same F* and pool semantics as local jobs, a stop that
reaches every actor, and an actor that dies mid-object replaced without a second session.

Ray is a test dependency; these tests start real local Ray instances (a few seconds each).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from forcepool.collector.catalog_campaign import CatalogRunSetup
from forcepool.collector.params import ProtocolParams
from forcepool.datasets.catalog import load_catalog
from forcepool.datasets.pool import Pool

COLLECT = str(Path(sys.executable).with_name("collect"))
QUICK = ["--trials", "1", "--no-verify"]
TWO = ["--object", "banana", "--object", "tuna_fish_can"]


def _staged_sessions(pool_dir: Path) -> list[Path]:
    staging = pool_dir / ".staging"
    return [p for p in staging.iterdir() if p.is_dir()] if staging.is_dir() else []


def test_ray_jobs_measure_what_local_jobs_measure_one_session_each(tmp_path: Path) -> None:
    on_ray = subprocess.run([COLLECT, "run", *TWO, "--executor", "ray", "--jobs", "2", *QUICK, "--pool",
                             str(tmp_path / "ray-pool"), "--json"], capture_output=True, text=True, timeout=600)
    assert on_ray.returncode == 0, on_ray.stderr
    local = subprocess.run([COLLECT, "run", *TWO, "--jobs", "2", *QUICK, "--pool", str(tmp_path / "local-pool"),
                            "--json"], capture_output=True, text=True, timeout=600)
    assert local.returncode == 0, local.stderr
    ray_f_star = {r["object"]: (r["status"], r["f_star_n"]) for r in json.loads(on_ray.stdout)}
    local_f_star = {r["object"]: (r["status"], r["f_star_n"]) for r in json.loads(local.stdout)}
    assert ray_f_star == local_f_star
    assert sorted(s.object_id for s in Pool(tmp_path / "ray-pool").sessions()) == ["banana", "tuna_fish_can"]
    assert _staged_sessions(tmp_path / "ray-pool") == []


def test_ctrl_c_at_the_terminal_stops_every_ray_job_in_order(tmp_path: Path) -> None:
    pool_dir = tmp_path / "pool"
    process = subprocess.Popen(
        [COLLECT, "run", "--object", "mustard", *TWO, "--executor", "ray", "--jobs", "2", "--trials", "3",
         "--no-verify", "--pool", str(pool_dir), "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 300
        while len(_staged_sessions(pool_dir)) < 2:  # both actors are measuring
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline
            time.sleep(0.05)
        os.killpg(process.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the whole process group
        stdout, stderr = process.communicate(timeout=300)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    assert process.returncode == 130, stderr
    assert "Traceback" not in stderr
    reports = json.loads(stdout)
    assert len(reports) == 2 and {r["status"] for r in reports} <= {"aborted", "measured"}
    assert sorted(s.object_id for s in Pool(pool_dir).sessions()) == sorted(r["object"] for r in reports)
    assert _staged_sessions(pool_dir) == []


@pytest.fixture()
def local_ray() -> object:
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def test_an_actor_that_dies_mid_object_is_replaced_and_the_object_gets_one_session(tmp_path: Path,
                                                                                    local_ray: object) -> None:
    from forcepool.collector.campaign_ray import _RayRun

    pool_dir = tmp_path / "pool"
    setup = CatalogRunSetup(rig="sim", params=ProtocolParams().with_overrides(trials=1, verify=False),
                            pool_root=pool_dir, seed=0, parallel=True)
    run = _RayRun(local_ray, setup, [load_catalog().get("banana")], 1, False, None)
    killed: list[bool] = []

    def kill_the_actor_once_it_measures() -> None:
        deadline = time.monotonic() + 300
        while not _staged_sessions(pool_dir) and time.monotonic() < deadline:
            time.sleep(0.02)
        local_ray.kill(run.actors[0])  # type: ignore[attr-defined]
        killed.append(True)

    killer = threading.Thread(target=kill_the_actor_once_it_measures)
    killer.start()
    result = run.run()
    killer.join()
    assert killed
    assert [(o.object_id, o.status) for o in result.outcomes] == [("banana", "measured")]
    assert len(Pool(pool_dir).sessions("banana")) == 1
    # The dead actor's half-written session stays in staging, never listed.
    assert len(_staged_sessions(pool_dir)) == 1


def test_ray_is_imported_only_for_the_ray_executor() -> None:
    code = ("import sys, forcepool.collector.cli.run, forcepool.collector.campaign_jobs; "
            "assert 'ray' not in sys.modules, 'ray imported'")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
