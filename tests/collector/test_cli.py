"""The `collect` command as a user runs it: the installed console script, on the built-in simulation."""

from __future__ import annotations

import json
import math
import statistics
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

COLLECT = str(Path(sys.executable).with_name("collect"))


def collect(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([COLLECT, *args], cwd=cwd, capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def mustard_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess[str]]:
    workdir = tmp_path_factory.mktemp("mustard")
    return workdir, collect("run", "--object", "mustard", "--json", cwd=workdir)


def test_run_mustard_prints_f_star_and_leaves_three_readable_logs(mustard_run) -> None:
    workdir, proc = mustard_run
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)  # stdout holds the JSON object and nothing else
    assert out["object"] == "mustard"
    assert out["status"] == "measured"
    forces = out["trial_forces_n"]
    assert len(forces) == 3
    assert out["f_star_protocol_n"] == pytest.approx(math.ceil(round(statistics.median(forces) / 0.25, 9)) * 0.25)
    # The verified label: mustard needs m g / mu = 8.45 N, so 8.5 N holds and 8.25 N slips.
    assert out["verified"] is True and out["f_star_n"] == pytest.approx(8.5)
    lifts = {lift["evidence"]: lift for lift in out["verification"]["lifts"] if lift["evidence"]}
    assert lifts["held_at_f_star"]["target_force_n"] == 8.5 and lifts["held_at_f_star"]["outcome"] == "held"
    assert lifts["failed_below_f_star"]["target_force_n"] == 8.25 and lifts["failed_below_f_star"]["held"] is False
    assert all(Path(lift["log"]).is_file() for lift in out["verification"]["lifts"])
    session = Path(out["session"])
    assert session.is_dir() and session.is_relative_to(workdir / "pool")
    assert len(out["trials"]) == 3
    for trial in out["trials"]:
        assert trial["status"] == "measured"
        assert trial["force_n"] > 0
        assert trial["slip_events"] >= 1
        assert trial["protocol_time_s"] > 10.0  # the lift alone is 50 mm at 5 mm/s
        log = Path(trial["log"])
        assert log.is_file() and log.is_relative_to(session)
        with log.open("rb") as stream:
            reader = make_reader(stream)
            topics = {channel.topic for channel in reader.get_summary().channels.values()}
            assert {"/tactile", "/camera/pregrasp", "/protocol/events"} <= topics
            assert sum(1 for _ in reader.iter_messages(topics=["/tactile"])) > 5000


def test_pool_list_and_show_after_a_run(mustard_run) -> None:
    workdir, proc = mustard_run
    assert proc.returncode == 0, proc.stderr
    run_out = json.loads(proc.stdout)
    listing = collect("pool", "list", "--json", cwd=workdir)
    assert listing.returncode == 0, listing.stderr
    rows = json.loads(listing.stdout)
    assert [row["id"] for row in rows] == ["mustard"]
    assert rows[0]["f_star_n"] == run_out["f_star_n"]
    assert rows[0]["source"] == "auto"
    shown = collect("pool", "show", "mustard", "--json", cwd=workdir)
    assert shown.returncode == 0, shown.stderr
    sessions = json.loads(shown.stdout)["sessions"]
    assert len(sessions) == 1 and sessions[0]["f_star_n"] == run_out["f_star_n"]
    human = collect("pool", "list", cwd=workdir)
    assert human.returncode == 0 and "mustard" in human.stdout


def test_unknown_object_is_one_line_with_the_closest_ids_and_writes_nothing(tmp_path: Path) -> None:
    proc = collect("run", "--object", "mustrd", cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "mustrd" in lines[0] and "mustard" in lines[0]
    assert "Traceback" not in proc.stderr
    assert list(tmp_path.iterdir()) == []


def test_malformed_catalog_is_one_clear_line(tmp_path: Path) -> None:
    bad = tmp_path / "mine.toml"
    bad.write_text('[[object]]\nid = "brick"\nname = "brick"\ncategory = "cuboid"\nmass_g = -3\n'
                   'shape = "box"\nsize_mm = [50, 50, 50]\nfriction = 0.5\n')
    proc = collect("objects", "list", "--catalog", str(bad), cwd=tmp_path)
    assert proc.returncode == 2
    line = proc.stderr.strip()
    assert len(line.splitlines()) == 1 and "mine.toml" in line and "brick" in line and "mass_g" in line


def test_objects_list_covers_every_category(tmp_path: Path) -> None:
    proc = collect("objects", "list", "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    objects = json.loads(proc.stdout)
    assert len(objects) >= 20
    assert {o["category"] for o in objects} == {
        "fragile-light", "fragile-heavy", "cuboid", "cylinder", "bottle", "odd"
    }
    assert "mustard" in {o["id"] for o in objects}


def test_an_object_beyond_the_force_limit_needs_teleoperation(tmp_path: Path) -> None:
    mine = tmp_path / "heavy.toml"
    mine.write_text('[[object]]\nid = "anvil"\nname = "slippery anvil"\ncategory = "cuboid"\nmass_g = 1400\n'
                    'shape = "box"\nsize_mm = [60, 60, 120]\nfriction = 0.5\n')
    proc = collect("run", "--object", "anvil", "--catalog", str(mine), "--trials", "1", "--json", cwd=tmp_path)
    assert proc.returncode == 3, proc.stderr
    out = json.loads(proc.stdout)
    assert out["status"] == "needs_teleop"
    assert out["f_star_n"] is None
    assert out["trials"][0]["status"] == "force_limit"
    assert "force_limit" in out["failure_reason"]
    assert Path(out["session"]).is_dir()  # the failed campaign is recorded too


def test_help_explains_the_exit_codes(tmp_path: Path) -> None:
    proc = collect("--help", cwd=tmp_path)
    assert proc.returncode == 0
    for words in ("needs teleoperation", "bad input", "device fault"):
        assert words in proc.stdout
    run_help = collect("run", "--help", cwd=tmp_path)
    assert run_help.returncode == 0 and "--object" in run_help.stdout and "--pool" in run_help.stdout


def test_protocol_file_sets_parameters_and_a_bad_one_is_one_line(tmp_path: Path) -> None:
    protocol = tmp_path / "short.toml"
    protocol.write_text("trials = 1\nlift_height_mm = 30.0\n\n[timeouts_s]\nclosing = 40.0\n")
    proc = collect("run", "--object", "mustard", "--protocol", str(protocol), "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert len(out["trials"]) == 1
    # A 30 mm lift is too short for the tightenings the mustard needs; the lift goes on until the grip holds.
    assert out["f_star_n"] >= 8.45
    [session] = Path(out["session"]).parent.iterdir()
    record = json.loads((session / "session.json").read_text())
    assert record["protocol"]["lift_height_mm"] == 30.0
    assert record["protocol"]["timeouts_s"] == {"closing": 40.0}

    protocol.write_text('lift_speed_mm_s = "fast"\n')
    bad = collect("run", "--object", "mustard", "--protocol", str(protocol), cwd=tmp_path)
    assert bad.returncode == 2
    assert bad.stderr.strip().count("\n") == 0 and "lift_speed_mm_s" in bad.stderr and "short.toml" in bad.stderr


@pytest.mark.parametrize(("line", "field"), [
    ("force_limit_n = 50.0", "force_limit_n"),
    ("lift_height_mm = 1e6", "lift_height_mm"),
    ("lift_speed_mm_s = 1e-300", "lift_speed_mm_s"),
    ("round_step_n = 1e300", "round_step_n"),
    ("[timeouts_s]\nclosing = inf", "timeouts_s.closing"),
    ("force_limit_n = true", "force_limit_n"),
])
def test_a_protocol_file_cannot_remove_a_safety_margin(tmp_path: Path, line: str, field: str) -> None:
    protocol = tmp_path / "protocol.toml"
    protocol.write_text(line + "\n")
    done = collect("run", "--object", "mustard", "--protocol", str(protocol), cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    [message] = done.stderr.strip().splitlines()
    assert message.startswith("error: ") and str(protocol) in message and field in message
    assert not (tmp_path / "pool").exists(), "refused before the rig opened or the pool was touched"


def test_a_protocol_file_may_lower_the_force_limit(tmp_path: Path) -> None:
    protocol = tmp_path / "protocol.toml"
    protocol.write_text("force_limit_n = 5.0\ntrials = 1\nverify = false\n")
    done = collect("run", "--object", "mustard", "--protocol", str(protocol), "--json", cwd=tmp_path)
    out = json.loads(done.stdout)
    session = json.loads((Path(out["session"]) / "session.json").read_text())
    assert session["protocol"]["force_limit_n"] == 5.0
    assert out["status"] == "needs_teleop" and "force_limit" in out["failure_reason"]


def test_bad_values_are_refused_before_the_rig_opens(tmp_path: Path) -> None:
    """Values that once ran the whole campaign and then failed at commit (or with a traceback) stop at the start."""
    long_id = tmp_path / "catalog.toml"
    long_id.write_text(
        '[[object]]\nid = "' + "a" * 304 + '"\nname = "long"\ncategory = "cuboid"\nmass_g = 100.0\n'
        'shape = "box"\nsize_mm = [50.0, 50.0, 80.0]\nfriction = 0.5\n'
    )
    noisy = tmp_path / "rig.toml"
    noisy.write_text('rig = "sim"\n[settings]\nforce_noise_n = nan\n')
    typed = tmp_path / "typed.toml"
    typed.write_text('rig = "sim"\n[settings]\ntime_step_s = "x"\n')
    cases = [
        (["run", "--object", "a" * 304, "--catalog", str(long_id)], "at most 64 characters"),
        (["run", "--object", "mustard", "--rig", str(noisy)], "force_noise_n"),
        (["run", "--object", "mustard", "--rig", str(typed)], "time_step_s"),
    ]
    for args, expected in cases:
        done = collect(*args, cwd=tmp_path)
        assert done.returncode == 2, (args, done.stderr)
        [message] = done.stderr.strip().splitlines()
        assert expected in message and "Traceback" not in done.stderr
        assert not (tmp_path / "pool").exists()


@pytest.mark.parametrize("command", [["run", "--object", "mustard"], ["doctor"], ["evaluate", "--baseline", "median"]])
def test_a_negative_seed_is_a_usage_error_not_a_traceback(tmp_path: Path, command: list[str]) -> None:
    done = collect(*command, "--seed", "-1", cwd=tmp_path)
    assert done.returncode == 2 and "Traceback" not in done.stderr and "--seed" in done.stderr
