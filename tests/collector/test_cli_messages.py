"""What `collect` prints as a new user meets it, in a pipe at 80 columns: warnings in the CLI's one-line style, ids
never cut, the same "did you mean" everywhere an id is typed, and plain wording."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from forcepool.datasets.catalog import load_catalog
from forcepool.datasets.trial_log import TrialLogWriter

COLLECT = str(Path(sys.executable).with_name("collect"))
CATALOG = """\
[[object]]
id = "a_rather_long_object_identifier"
name = "long one"
category = "odd"
mass_g = 50.0
shape = "box"
size_mm = [30, 40, 50]
friction = 0.6
description = "An object whose id is long."
"""


def collect(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "COLUMNS": "80"}
    return subprocess.run([COLLECT, *args], cwd=cwd, capture_output=True, text=True, timeout=300, env=env)


def test_warnings_come_out_in_the_cli_style(tmp_path: Path) -> None:
    """A truncated trial log is read with warnings; each is one `warning: ...` line like the `error: ...` lines."""
    log = tmp_path / "trial-1.mcap"
    metadata = {"protocol": {"version": "1"}, "object": {"id": "egg", "name": "egg"}, "rig": {"name": "test"},
                "trial": {"index": 1, "seed": 0}}
    with TrialLogWriter(log, 0, metadata) as writer:
        for i in range(2000):
            writer.tactile(i * 0.01, i * 0.01, (0.2, 0.2), False)
            writer.gripper_state(i * 0.01, 50.0, 50.0)
    log.write_bytes(log.read_bytes()[: log.stat().st_size // 2])
    proc = collect("log", "plot", str(log), "--out", str(tmp_path / "plot.png"), cwd=tmp_path)
    lines = proc.stderr.splitlines()
    assert lines, proc.stdout
    assert all(line.startswith(("warning: ", "error: ")) for line in lines), proc.stderr
    assert any(line.startswith("warning: trial log ") for line in lines)
    assert "WARNING" not in proc.stderr and "forcepool." not in proc.stderr


def test_objects_list_never_cuts_an_id_in_a_pipe(tmp_path: Path) -> None:
    (tmp_path / "mine.toml").write_text(CATALOG, encoding="utf-8")
    proc = collect("objects", "list", "--catalog", "mine.toml", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    words = set(proc.stdout.split())
    ids = load_catalog([tmp_path / "mine.toml"]).ids()
    assert "a_rather_long_object_identifier" in ids
    assert set(ids) <= words  # every id whole, as the user must type it
    assert "…" not in proc.stdout and "..." not in proc.stdout


def test_pool_show_suggests_the_close_ids_like_run_does(tmp_path: Path) -> None:
    rows = "Object,Image,Mass,Gripping Force\nmustard bottle,,603,8.75\nbanana,,66,1.25\n"
    (tmp_path / "published.csv").write_text(rows, encoding="utf-8")
    assert collect("pool", "import", "published.csv", cwd=tmp_path).returncode == 0
    shown = collect("pool", "show", "mustrad", cwd=tmp_path)
    assert shown.returncode == 2
    assert shown.stderr.strip() == "error: no sessions of 'mustrad' in pool/; did you mean 'mustard'?"
    run = collect("run", "--object", "mustrad", cwd=tmp_path)
    assert "did you mean 'mustard'?" in run.stderr  # the same words from the same helper
    far = collect("pool", "show", "zzz", cwd=tmp_path)
    assert far.stderr.strip() == "error: no sessions of 'zzz' in pool/"


def test_run_says_which_object_once_and_one_trial_is_no_median(tmp_path: Path) -> None:
    proc = collect("run", "--object", "egg", "--trials", "1", "--no-verify", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "measuring egg: chicken egg, 60 g, on rig 'sim'" in proc.stderr
    assert "F* = 1.50 N (the one trial's force, rounded up; not verified)" in proc.stdout
    assert "median of 1" not in proc.stdout + proc.stderr


def test_the_published_table_without_its_images_imports_and_says_so(tmp_path: Path) -> None:
    """The paper's published 129-object table (tests/fixtures), shared without its image files but one."""
    import csv

    import cv2
    import numpy as np

    published = Path(__file__).resolve().parents[1] / "fixtures" / "expforce_pool_129.csv"
    (tmp_path / "pool.csv").write_bytes(published.read_bytes())
    with published.open(encoding="utf-8", newline="") as file:
        rows = list(csv.DictReader(file))
    assert cv2.imwrite(str(tmp_path / rows[0]["Image"]), np.full((48, 64, 3), 90, np.uint8))
    imported = collect("pool", "import", "pool.csv", cwd=tmp_path)
    assert imported.returncode == 0, imported.stderr
    assert f"imported {len(rows)} object(s)" in imported.stdout
    assert f"{len(rows) - 1} image file(s) not found in {tmp_path}" in imported.stderr
    exported = collect("export", "--format", "imagefolder", "--out", "hf", "--json", cwd=tmp_path)
    assert exported.returncode == 0, exported.stderr
    assert len(json.loads(exported.stdout)["left_out_no_image"]) == len(rows) - 1
