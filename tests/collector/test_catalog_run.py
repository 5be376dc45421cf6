"""`collect run` of many objects (--object repeated, --all) in job processes: the same F* as each object alone, one
session each, --skip-measured, the worst exit code, and a stop signal that stops every job in order.

Everything runs the real `collect` on the simulated rig; one trial and no verification keep each campaign short.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from forcepool.datasets.pool import Pool

COLLECT = str(Path(sys.executable).with_name("collect"))
QUICK = ["--trials", "1", "--no-verify"]


def collect(*args: str, cwd: Path, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([COLLECT, *args], cwd=cwd, capture_output=True, text=True, timeout=600, env=env)


@pytest.fixture(scope="module")
def two_object_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess[str]]:
    work = tmp_path_factory.mktemp("catalog-run")
    proc = collect("run", "--object", "banana", "--object", "tuna_fish_can", "--jobs", "2", *QUICK,
                   "--pool", str(work / "pool"), "--json", cwd=work)
    return work, proc


def test_two_objects_in_two_jobs_get_the_f_star_each_gets_alone(
        two_object_run: tuple[Path, subprocess.CompletedProcess[str]]) -> None:
    work, proc = two_object_run
    assert proc.returncode == 0, proc.stderr
    reports = {report["object"]: report for report in json.loads(proc.stdout)}
    assert set(reports) == {"banana", "tuna_fish_can"}
    for object_id, report in reports.items():
        alone = collect("run", "--object", object_id, *QUICK, "--pool", str(work / "alone"), "--json", cwd=work)
        assert alone.returncode == 0, alone.stderr
        single = json.loads(alone.stdout)
        assert report["status"] == single["status"] == "measured"
        assert report["f_star_n"] == single["f_star_n"]
        assert report["trial_forces_n"] == single["trial_forces_n"]
    pool = Pool(work / "pool")
    assert sorted(s.object_id for s in pool.sessions()) == ["banana", "tuna_fish_can"]
    assert not (work / "pool" / ".staging").exists() or not any((work / "pool" / ".staging").iterdir())


def test_skip_measured_leaves_out_what_has_an_f_star_from_the_same_protocol(
        two_object_run: tuple[Path, subprocess.CompletedProcess[str]]) -> None:
    work, first = two_object_run
    assert first.returncode == 0, first.stderr
    pool_dir = str(work / "pool")
    again = collect("run", "--object", "banana", "--object", "tuna_fish_can", *QUICK, "--skip-measured",
                    "--pool", pool_dir, "--json", cwd=work)
    assert again.returncode == 0, again.stderr
    assert [report["status"] for report in json.loads(again.stdout)] == ["skipped", "skipped"]
    assert len(Pool(pool_dir).sessions()) == 2
    # Another protocol (two trials) is not the same measurement: measured again.
    other = collect("run", "--object", "banana", "--trials", "2", "--no-verify", "--skip-measured", "--pool",
                    pool_dir, "--json", cwd=work)
    assert other.returncode == 0, other.stderr
    assert json.loads(other.stdout)["status"] == "measured"
    assert len(Pool(pool_dir).sessions("banana")) == 2


def test_all_with_a_catalog_file_measures_its_objects_and_exits_with_the_worst_code(tmp_path: Path) -> None:
    catalog = tmp_path / "two.toml"
    box = 'category = "cuboid"\nshape = "box"\n'
    catalog.write_text(
        f'[[object]]\nid = "light_box"\nname = "light box"\n{box}size_mm = [40, 40, 40]\nmass_g = 50\nfriction = 0.8\n'
        f'[[object]]\nid = "heavy_box"\nname = "heavy box"\n{box}size_mm = [50,50,50]\nmass_g = 900\nfriction = 0.3\n',
        encoding="utf-8")
    proc = collect("run", "--all", "--catalog", str(catalog), "--jobs", "1", *QUICK, "--force-limit-n", "3",
                   "--pool", str(tmp_path / "pool"), cwd=tmp_path)
    assert proc.returncode == 3, proc.stdout + proc.stderr  # heavy_box needs more than 3 N: needs teleoperation
    assert "Traceback" not in proc.stderr
    statuses = {s.object_id: s.status for s in Pool(tmp_path / "pool").sessions()}
    assert statuses == {"light_box": "measured", "heavy_box": "needs_teleop"}
    assert "light_box" in proc.stdout and "heavy_box" in proc.stdout  # the summary table
    assert "need teleoperation (heavy_box)" in proc.stderr


def test_object_and_all_together_or_neither_is_bad_input(tmp_path: Path) -> None:
    assert collect("run", "--all", "--object", "banana", cwd=tmp_path).returncode == 2
    neither = collect("run", cwd=tmp_path)
    assert neither.returncode == 2 and "--all" in neither.stderr


def _processes_with(marker: str) -> list[int]:
    """The pids of live processes whose environment carries marker (the run and every process it started)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            if marker.encode() in (entry / "environ").read_bytes():
                stat = (entry / "stat").read_text()
                if stat.rsplit(")", 1)[1].split()[0] != "Z":
                    pids.append(int(entry.name))
        except OSError:
            continue
    return pids


@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM])
def test_a_stop_signal_stops_every_job_in_order_and_keeps_what_was_measured(tmp_path: Path,
                                                                            stop_signal: signal.Signals) -> None:
    marker = f"FORCEPOOL_TEST_RUN={uuid.uuid4().hex}"
    env = dict(os.environ, FORCEPOOL_TEST_RUN=marker.split("=", 1)[1])
    pool_dir = tmp_path / "pool"
    objects = ["mustard", "banana", "tuna_fish_can", "apple"]
    process = subprocess.Popen(
        [COLLECT, "run", *[arg for o in objects for arg in ("--object", o)], "--jobs", "2", "--trials", "3",
         "--no-verify", "--pool", str(pool_dir), "--json"],
        cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        staging = pool_dir / ".staging"
        deadline = time.monotonic() + 300
        # Both jobs are in a campaign once two sessions are being written.
        while not (staging.is_dir() and len([p for p in staging.iterdir() if p.is_dir()]) >= 2):
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline
            time.sleep(0.05)
        process.send_signal(stop_signal)
        stdout, stderr = process.communicate(timeout=300)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 130, stderr
    assert "Traceback" not in stderr
    reports = json.loads(stdout)
    assert len(reports) == 2  # the two being measured; the other two never started
    sessions = Pool(pool_dir).sessions()
    assert sorted(s.object_id for s in sessions) == sorted(r["object"] for r in reports)
    assert {r["status"] for r in reports} <= {"aborted", "measured"}
    assert not any(p.is_dir() for p in (pool_dir / ".staging").iterdir())  # nothing left half-written
    deadline = time.monotonic() + 30
    while _processes_with(marker) and time.monotonic() < deadline:  # every job and log worker has exited
        time.sleep(0.1)
    assert _processes_with(marker) == []
