"""Tests of the experience pool: layout, atomic commits, crash safety, re-measurement, validation."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from forcepool.datasets.pool import FORMAT_VERSION, Pool
from forcepool.datasets.pool_table import POOL_TABLE_COLUMNS, load_pool_table
from forcepool.datasets.trial_log import read_trial_log
from forcepool.protocols.errors import PoolError


def test_commit_layout_and_record(helpers: SimpleNamespace, tmp_path: Path) -> None:
    pool = Pool(tmp_path / "pool")
    final = helpers.measure(pool, "mustard")
    assert final.parent == pool.root / "objects" / "mustard" / "sessions"
    assert sorted(p.relative_to(final).as_posix() for p in final.rglob("*") if p.is_file()) == [
        "images/trial-0.png", "images/trial-1.png", "images/trial-2.png",
        "logs/trial-0.mcap", "logs/trial-1.mcap", "logs/trial-2.mcap", "session.json"]
    stored = json.loads((final / "session.json").read_text())
    assert stored["format_version"] == FORMAT_VERSION and stored["session_id"] == final.name
    assert stored["trials"][1]["image"] == "images/trial-1.png" and stored["trials"][1]["log"] == "logs/trial-1.mcap"
    assert pool.incomplete_sessions() == [] and not list((pool.root / ".staging").iterdir())
    [session] = pool.sessions()
    assert session.object_id == "mustard" and session.status == "measured" and session.f_star_n == 1.25
    assert session.object["mass_g"] == 603.0
    assert session.trials[2].image_path == final / "images" / "trial-2.png"
    assert session.trials[2].log_path.is_absolute() and read_trial_log(session.trials[2].log_path).complete
    assert pool.object_ids() == ["mustard"]


def test_remeasure_adds_sessions_and_table_shows_latest_successful(helpers: SimpleNamespace, tmp_path: Path) -> None:
    pool = Pool(tmp_path)
    first = helpers.measure(pool, "mustard", f_star_n=2.0)
    second = helpers.measure(pool, "mustard", f_star_n=2.5)
    helpers.measure(pool, "mustard", status="needs_teleop", f_star_n=None, forces_n=[1.0, None, 1.5])
    helpers.measure(pool, "egg", f_star_n=0.5, forces_n=[0.4, 0.45, 0.5])
    helpers.measure(pool, "bleach_cleanser", status="aborted", f_star_n=None)
    sessions = pool.sessions("mustard")
    assert [s.session_id for s in sessions] == sorted(s.session_id for s in sessions)
    assert len(sessions) == 3 and sessions[0].dir == first and first.is_dir()
    assert pool.latest_successful("mustard").dir == second  # type: ignore[union-attr]
    assert pool.latest_successful("bleach_cleanser") is None
    assert pool.latest_successful("unknown") is None
    assert len(pool.sessions()) == 5

    table = load_pool_table(tmp_path)
    assert list(table.columns) == POOL_TABLE_COLUMNS
    assert list(table["id"]) == ["egg", "mustard"]  # bleach has no measured session
    row = table.set_index("id").loc["mustard"]
    assert row["f_star_n"] == 2.5 and row["session_id"] == second.name and row["n_sessions"] == 3
    assert row["image_path"] == str(second / "images" / "trial-0.png") and Path(row["image_path"]).is_file()
    assert row["mass_g"] == 603.0 and row["category"] == "bottle" and row["source"] == "auto"
    assert table.set_index("id").loc["egg"]["trial_forces_n"] == [0.4, 0.45, 0.5]


def test_empty_and_missing_pool(helpers: SimpleNamespace, tmp_path: Path) -> None:
    table = load_pool_table(tmp_path)
    assert table.empty and list(table.columns) == POOL_TABLE_COLUMNS
    assert Pool(tmp_path / "nothing").sessions() == []
    with pytest.raises(PoolError, match="no pool here"):
        load_pool_table(tmp_path / "nothing")


def test_builder_that_raises_leaves_no_listed_session(helpers: SimpleNamespace, tmp_path: Path) -> None:
    pool = Pool(tmp_path)
    helpers.measure(pool, "egg")
    with pytest.raises(RuntimeError, match="camera died"):
        with pool.begin_session("mustard") as builder:
            helpers.write_trial_files(builder, 0)
            builder.image_path(1).write_bytes(b"\x89PNG half")
            raise RuntimeError("camera died")
    assert [s.object_id for s in pool.sessions()] == ["egg"]
    assert pool.object_ids() == ["egg"]
    assert pool.incomplete_sessions() == [builder.staging_dir]
    assert (builder.staging_dir / "images" / "trial-1.png").exists()  # kept for inspection
    assert list(load_pool_table(tmp_path)["id"]) == ["egg"]


def test_half_written_staging_dir_is_ignored_and_reported(helpers: SimpleNamespace, tmp_path: Path) -> None:
    pool = Pool(tmp_path)
    helpers.measure(pool, "egg")
    leftover = tmp_path / ".staging" / "20260101T000000000000Z-abcdef"
    (leftover / "logs").mkdir(parents=True)
    (leftover / "logs" / "trial-0.mcap").write_bytes(b"\x89MCAP0\r\n truncated")
    (leftover / "session.json.tmp").write_text('{"format_version": 1, "sess')
    assert len(pool.sessions()) == 1 and pool.incomplete_sessions() == [leftover]
    assert len(load_pool_table(tmp_path)) == 1


def test_never_overwrites_a_session(helpers: SimpleNamespace, tmp_path: Path) -> None:
    pool = Pool(tmp_path)
    with pool.begin_session("egg") as builder:
        paths = [helpers.write_trial_files(builder, 0)]
        builder.final_dir.mkdir(parents=True)  # someone else's session with the same id
        (builder.final_dir / "session.json").write_text("{}")
        with pytest.raises(PoolError, match="already exists"):
            builder.commit(helpers.make_record("egg", paths))
    assert (builder.final_dir / "session.json").read_text() == "{}"
    assert builder.staging_dir.is_dir()


def test_commit_twice_is_an_error(helpers: SimpleNamespace, tmp_path: Path) -> None:
    pool = Pool(tmp_path)
    with pool.begin_session("egg") as builder:
        record = helpers.make_record("egg", [helpers.write_trial_files(builder, 0)])
        builder.commit(record)
        with pytest.raises(PoolError, match="already committed"):
            builder.commit(record)
        with pytest.raises(PoolError, match="already committed"):
            builder.log_path(1)


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (lambda r: r.pop("seed"), "the field 'seed' is required"),
        (lambda r: r.update(seed="7"), "seed = '7': must be a valid integer"),
        (lambda r: r.update(seed=True), "seed = True: must be a valid integer"),
        (lambda r: r.update(status="great"),
         "status = 'great': must be 'measured', 'needs_teleop', 'device_fault' or 'aborted'"),
        (lambda r: r.update(f_star_n=None), "a 'measured' session needs 'f_star_n'"),
        (lambda r: r.update(f_star_n=float("nan")), "f_star_n = nan: must be a finite number"),
        (lambda r: r.update(f_star_n=1e300), r"f_star_n = 1e\+300: must be a number of newtons in \[0, 200\]"),
        (lambda r: r["object"].update(mass_g="heavy"), "object.mass_g = 'heavy': must be a number of grams"),
        (lambda r: r["object"].update(mass_g=-5.0), "object.mass_g = -5.0: must be a number of grams"),
        (lambda r: r.update(started_at="yesterday"), "started_at = 'yesterday': must be an ISO 8601 time"),
        (lambda r: r.update(started_at="2026-01-01T01:00:00+01:00"),
         r"started_at = '2026-01-01T01:00:00\+01:00': must be in UTC"),
        (lambda r: r.update(ended_at="2025-12-31T00:00:00Z"), "ended_at = .* is before started_at"),
        (lambda r: r["protocol"].pop("version"), "the field 'protocol.version' is required"),
        (lambda r: r.update(object={"id": "egg"}), "object id 'egg' is not the session's"),
        (lambda r: r.update(session_id="x"), "'session_id' is set by the pool"),
        (lambda r: r["trials"][0].pop("slip_events"), r"the field 'trials\[0\].slip_events' is required"),
        (lambda r: r["trials"][0].update(force_n="1 N"), r"trials\[0\].force_n = '1 N': must be a valid number"),
        (lambda r: r["trials"][0].update(log="/elsewhere/x.mcap"), "not inside the session's staging"),
        (lambda r: r["trials"][0].update(image="images/trial-9.png"), "does not exist"),
        (lambda r: r["trials"][0].update(log="../../x.mcap"), "leaves the session directory"),
        (lambda r: r["rig"].update(handle=object()), "cannot be stored as JSON"),
    ],
)
def test_invalid_records_are_pool_errors(helpers: SimpleNamespace, tmp_path: Path, change, expected: str) -> None:  # type: ignore[no-untyped-def]
    pool = Pool(tmp_path)
    with pool.begin_session("mustard") as builder:
        record = helpers.make_record("mustard", [helpers.write_trial_files(builder, 0)])
        change(record)
        with pytest.raises(PoolError, match=expected):
            builder.commit(record)
        # The session is still in staging: a fixed record commits.
        builder.commit(helpers.make_record("mustard", [(builder.image_path(0), builder.log_path(0))]))
    assert len(pool.sessions()) == 1


def test_bad_object_id_and_corrupt_session_file(helpers: SimpleNamespace, tmp_path: Path) -> None:
    pool = Pool(tmp_path)
    with pytest.raises(PoolError, match="object id must be a slug"):
        pool.begin_session("../evil")
    with pytest.raises(PoolError, match="object id must be a slug"):
        pool.sessions("../../etc")
    final = helpers.measure(pool, "egg")
    (final / "session.json").write_text('{"format_version": 1, "session_id": ')
    with pytest.raises(PoolError, match=r"session.json: corrupt session file \(bad JSON"):
        pool.sessions()
    with pytest.raises(PoolError, match=str(final / "session.json")):
        load_pool_table(tmp_path)
    (final / "session.json").write_text(json.dumps({"format_version": 99}))
    with pytest.raises(PoolError, match="newer than this forcepool reads"):
        pool.sessions()


CRASH_WRITER = r"""
import sys
from pathlib import Path
sys.path.insert(0, sys.argv[2])
from conftest import make_record, write_trial_files
from forcepool.datasets.pool import Pool

pool = Pool(Path(sys.argv[1]))
objects = ["egg", "mustard", "sugar_box"]
n = 0
while True:
    object_id = objects[n % len(objects)]
    with pool.begin_session(object_id) as builder:
        paths = [write_trial_files(builder, i, n_tactile=3000) for i in range(3)]
        builder.commit(make_record(object_id, paths))
    n += 1
    print(n, flush=True)
"""


@pytest.mark.parametrize("kill_after_s", [0.05, 0.35, 0.8, 1.3])
def test_sigkill_mid_write_leaves_a_readable_pool(
    helpers: SimpleNamespace, tmp_path: Path, kill_after_s: float
) -> None:
    root = tmp_path / "pool"
    child = subprocess.Popen([sys.executable, "-c", CRASH_WRITER, str(root), str(Path(__file__).parent)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        # Wait until the child is importing/writing, then kill it at a point inside a session.
        deadline = time.monotonic() + 30
        while not (root / ".staging").exists() and time.monotonic() < deadline and child.poll() is None:
            time.sleep(0.005)
        assert child.poll() is None, child.stderr.read().decode() if child.stderr else ""
        time.sleep(kill_after_s)
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=10)
    assert child.returncode == -signal.SIGKILL

    pool = Pool(root)
    sessions = pool.sessions()  # lists and loads without error
    for session in sessions:
        assert len(session.trials) == 3
        for trial in session.trials:
            log = read_trial_log(trial.log_path)
            assert log.complete and len(log.tactile) == 3000 and log.pregrasp_image is not None
    table = load_pool_table(root)
    assert len(table) == len({s.object_id for s in sessions})
    # Whatever was in flight when the process died is in staging, not in the pool.
    assert len(pool.incomplete_sessions()) <= 1


KILLED_AT_RENAME = r"""
import os, signal, sys
from pathlib import Path
sys.path.insert(0, sys.argv[2])
from conftest import measure
from forcepool.datasets.pool import Pool

pool = Pool(Path(sys.argv[1]))
measure(pool, "egg")
def die(*args, **kwargs):  # the process dies at the last instant before the session moves into place
    os.kill(os.getpid(), signal.SIGKILL)
os.rename = die
measure(pool, "mustard")
"""


def test_sigkill_just_before_the_rename(tmp_path: Path) -> None:
    root = tmp_path / "pool"
    child = subprocess.run([sys.executable, "-c", KILLED_AT_RENAME, str(root), str(Path(__file__).parent)],
                           capture_output=True, timeout=60)
    assert child.returncode == -signal.SIGKILL, child.stderr.decode()
    pool = Pool(root)
    assert [s.object_id for s in pool.sessions()] == ["egg"]
    [leftover] = pool.incomplete_sessions()
    assert (leftover / "session.json").is_file()  # complete, but never moved into place: not listed
    assert list(load_pool_table(root)["id"]) == ["egg"]


def test_commit_directory_fsyncs_the_whole_tree_and_never_overwrites(tmp_path: Path,
                                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    import forcepool.datasets.pool_files as pool_module  # the pool's atomic writes

    staging = tmp_path / "staging" / "tree"
    (staging / "a" / "b").mkdir(parents=True)
    for name in ("top.txt", "a/mid.txt", "a/b/deep.txt"):
        (staging / name).write_text(name, encoding="utf-8")
    synced: list[tuple[Path, bool]] = []
    real_fsync_path = pool_module.fsync_path

    def record(path: Path, directory: bool = False) -> None:
        synced.append((Path(path), directory))
        real_fsync_path(path, directory)

    monkeypatch.setattr(pool_module, "fsync_path", record)
    final = tmp_path / "final" / "parents" / "tree"
    assert pool_module.commit_directory(staging, final) == final
    assert not staging.exists() and (final / "a" / "b" / "deep.txt").read_text() == "a/b/deep.txt"
    before_rename = {(p.relative_to(staging).as_posix(), d) for p, d in synced if staging in (p, *p.parents)}
    assert before_rename == {("top.txt", False), ("a/mid.txt", False), ("a/b/deep.txt", False),
                             (".", True), ("a", True), ("a/b", True)}
    assert synced[-2:] == [(final.parent, True), (staging.parent, True)]  # the rename made durable

    again = tmp_path / "staging" / "again"
    again.mkdir()
    (again / "x.txt").write_text("new", encoding="utf-8")
    with pytest.raises(PoolError, match=r"tree: check already exists; it is never overwritten"):
        pool_module.commit_directory(again, final, "check")
    assert (again / "x.txt").read_text() == "new" and sorted(p.name for p in final.iterdir()) == ["a", "top.txt"]


@pytest.mark.parametrize("unlistable", ["objects", ".staging"])
def test_an_unlistable_pool_directory_is_a_pool_error(helpers: SimpleNamespace, tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch, unlistable: str) -> None:
    """Permissions do not hold for root, who runs these tests, so the refusal to list is injected (a mock)."""
    from typer.testing import CliRunner

    from forcepool.collector.cli import app

    pool = Pool(tmp_path)
    helpers.measure(pool, "egg")
    (tmp_path / ".staging").mkdir(exist_ok=True)
    real_iterdir = Path.iterdir

    def iterdir(self: Path):  # type: ignore[no-untyped-def]
        if self == tmp_path / unlistable:
            raise PermissionError(13, "Permission denied", str(self))
        return real_iterdir(self)

    real_scandir = os.scandir

    def scandir(path: str | Path):  # type: ignore[no-untyped-def]
        if Path(path) == tmp_path / unlistable:
            raise PermissionError(13, "Permission denied", str(path))
        return real_scandir(path)

    monkeypatch.setattr(Path, "iterdir", iterdir)
    monkeypatch.setattr(os, "scandir", scandir)
    with pytest.raises(PoolError, match=f"{unlistable}: cannot list the pool: .*Permission denied"):
        load_pool_table(tmp_path) if unlistable == "objects" else pool.incomplete_sessions()
    result = CliRunner().invoke(app, ["pool", "list", "--pool", str(tmp_path)])
    assert result.exit_code == 5 and "Traceback" not in result.output
    assert f"{unlistable}: cannot list the pool" in result.output


@pytest.mark.parametrize("path", ["../../../../etc/hostname", "/etc/hostname", "images/../../../x.png", "link.png"])
def test_a_path_out_of_the_session_makes_the_session_invalid(helpers: SimpleNamespace, tmp_path: Path,
                                                             path: str) -> None:
    pool = Pool(tmp_path / "pool")
    final = helpers.measure(pool, "mustard")
    (final / "link.png").symlink_to("/etc/hostname")  # a link inside the session that leads out of it
    session_file = final / "session.json"
    record = json.loads(session_file.read_text())
    record["trials"][0]["image"] = path
    session_file.write_text(json.dumps(record))
    with pytest.raises(PoolError, match="session") as caught:
        pool.sessions("mustard")
    assert str(session_file) in str(caught.value) and "image" in str(caught.value)
    with pytest.raises(PoolError):
        load_pool_table(pool.root)


def test_a_fifo_in_place_of_a_session_file_is_an_invalid_session_not_a_hang(helpers: SimpleNamespace,
                                                                            tmp_path: Path) -> None:
    import os

    pool = Pool(tmp_path / "pool")
    final = helpers.measure(pool, "mustard")
    (final / "session.json").unlink()
    os.mkfifo(final / "session.json")
    with pytest.raises(PoolError, match="not a regular file"):
        pool.sessions("mustard")
