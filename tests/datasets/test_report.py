"""Reports of a pool: the table per category against a pool whose counts are known, the figures, the files."""

from __future__ import annotations

import math
import struct
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from forcepool.datasets.pool import Pool
from forcepool.datasets.pool_table import load_pool_table
from forcepool.datasets.report import (
    CATEGORY_COLUMNS,
    OBJECT_COLUMNS,
    category_table,
    markdown_table,
    object_table,
    write_report,
)
from forcepool.datasets.trial_log import TrialLogWriter
from forcepool.protocols.errors import PoolError

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def add_session(pool: Pool, object_id: str, category: str, mass_g: float, trial_forces_n: list[float | None],
                f_star_n: float | None, status: str = "measured", source: str = "auto") -> None:
    """Commit one session of a made-up object: a tiny real trial log per trial, the given forces and status."""
    with pool.begin_session(object_id) as builder:
        trials = []
        for index, force_n in enumerate(trial_forces_n, start=1):
            log = builder.log_path(index)
            metadata = {"protocol": {"version": "1"}, "object": {"id": object_id}, "rig": {"name": "test"},
                        "trial": {"index": index}}
            with TrialLogWriter(log, 0, metadata) as writer:
                writer.tactile(0.0, 0.0, (0.0, 0.0), False)
            trials.append({"index": index, "status": "measured" if force_n is not None else "force_limit",
                           "force_n": force_n, "slip_events": 1, "tightenings": 1, "protocol_time_s": 12.0,
                           "image": None, "log": log, "reason": None})
        builder.commit({
            "object": {"id": object_id, "name": object_id.replace("_", " "), "category": category, "mass_g": mass_g,
                       "description": f"a {object_id}"},
            "protocol": {"version": "1"}, "rig": {"name": "test"}, "seed": 0, "started_at": "2026-01-01T00:00:00Z",
            "ended_at": "2026-01-01T00:01:00Z", "source": source, "status": status, "f_star_n": f_star_n,
            "failure_reason": None if status == "measured" else "trial 1: force_limit", "trials": trials})


@pytest.fixture
def known_pool(tmp_path: Path) -> Path:
    """Three fragile-light objects (one failed first, then measured by teleop), two cuboids (one never measured),
    one object of a category the paper does not have, and an interrupted session."""
    pool = Pool(tmp_path / "pool")
    add_session(pool, "straw", "fragile-light", 1.0, [0.24, 0.25, 0.26], 0.25)
    add_session(pool, "egg", "fragile-light", 60.0, [1.4, 1.5, 1.6], 1.5)
    add_session(pool, "chip", "fragile-light", 2.0, [0.3, None], None, status="needs_teleop")
    add_session(pool, "chip", "fragile-light", 2.0, [], 0.5, source="teleop")
    add_session(pool, "sugar_box", "cuboid", 514.0, [7.0, 7.2, 6.9], 7.25)
    add_session(pool, "drill", "cuboid", 1384.0, [None], None, status="needs_teleop")
    add_session(pool, "brick", "cuboid", 28.0, [0.5], None, status="aborted")
    add_session(pool, "gizmo", "unknown", 100.0, [2.0, 2.2, 2.1], 2.25)
    return pool.root


def test_category_table_counts(known_pool: Path) -> None:
    table = category_table(known_pool)
    assert list(table.columns) == CATEGORY_COLUMNS
    assert list(table["category"]) == ["fragile-light", "cuboid", "unknown", "all"]
    rows = table.set_index("category")
    light = rows.loc["fragile-light"]
    assert (light["objects"], light["measured"], light["failures"], light["pending"]) == (3, 3, 1, 0)
    assert (light["f_star_min_n"], light["f_star_median_n"], light["f_star_max_n"]) == (0.25, 0.5, 1.5)
    assert light["teleop_pct"] == pytest.approx(100 / 3)
    cuboid = rows.loc["cuboid"]  # the drill failed; the brick was only interrupted (not a failure, but pending)
    assert (cuboid["objects"], cuboid["measured"], cuboid["failures"], cuboid["pending"]) == (3, 1, 1, 2)
    assert cuboid["f_star_min_n"] == cuboid["f_star_max_n"] == 7.25 and cuboid["teleop_pct"] == 0.0
    total = rows.loc["all"]
    assert (total["objects"], total["measured"], total["failures"], total["pending"]) == (7, 5, 2, 2)
    assert total["f_star_median_n"] == 1.5 and total["teleop_pct"] == pytest.approx(20.0)


def test_object_table(known_pool: Path) -> None:
    objects = object_table(load_pool_table(known_pool)).set_index("id")
    assert list(objects.columns) == OBJECT_COLUMNS[1:]
    assert list(objects.index) == ["straw", "chip", "egg", "sugar_box", "gizmo"]  # by category, then F*
    egg = objects.loc["egg"]
    assert egg["n_trials"] == 3 and egg["trial_spread_n"] == pytest.approx(0.2)
    assert egg["apparent_mu"] == pytest.approx(0.060 * 9.81 / 1.5)
    chip = objects.loc["chip"]  # teleop: no trial forces
    assert chip["n_trials"] == 0 and math.isnan(chip["trial_spread_n"]) and chip["n_sessions"] == 2


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def test_write_report_writes_figures_and_tables(known_pool: Path, tmp_path: Path) -> None:
    out = tmp_path / "report" / "deep"
    report = write_report(known_pool, out)
    assert set(report.figures) == {"f_star_vs_mass", "f_star_per_category", "trial_force_spread"}
    for path in report.figures.values():
        width, height = png_size(path)
        assert width >= 600 and height >= 300 and path.stat().st_size > 10_000
    back = pd.read_csv(report.files["categories_csv"])
    assert list(back.columns) == CATEGORY_COLUMNS and list(back["objects"]) == [3, 3, 1, 7]
    assert len(pd.read_csv(report.files["objects_csv"])) == 5
    summary = report.files["summary_md"].read_text()
    assert "| fragile-light | 3 | 3 | 1 | 0.25 | 0.50 | 1.50 | 1 | 0 | 33.33 |" in summary
    assert "| cuboid | 3 | 1 | 0 | 7.25 | 7.25 | 7.25 | 1 | 2 | 0.00 |" in summary
    assert "![f_star_vs_mass](f_star_vs_mass.png)" in summary
    again = write_report(known_pool, out)  # a report is regenerated in place
    assert again.files == report.files


def test_report_of_a_pool_with_failures_only(tmp_path: Path) -> None:
    pool = Pool(tmp_path / "pool")
    add_session(pool, "drill", "odd", 1384.0, [None], None, status="needs_teleop")
    report = write_report(pool.root, tmp_path / "out")
    assert report.objects.empty and list(report.categories["measured"]) == [0, 0]
    assert all(path.stat().st_size > 5_000 for path in report.figures.values())
    assert "| odd | 1 | 0 | 0 | - | - | - | 1 | 1 | - |" in report.files["summary_md"].read_text()


def test_empty_or_missing_pool_is_an_error(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(PoolError, match="the pool is empty"):
        write_report(tmp_path / "empty", tmp_path / "out")
    with pytest.raises(PoolError, match="no pool here"):
        write_report(tmp_path / "missing", tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_markdown_table() -> None:
    frame = pd.DataFrame({"name": ["a", "b"], "count": [1, 2], "force_n": [0.5, math.nan]})
    assert markdown_table(frame, {"force_n": "force (N)"}) == (
        "| name | count | force (N) |\n|---|---:|---:|\n| a | 1 | 0.50 |\n| b | 2 | - |\n")


def test_importing_the_report_does_not_import_matplotlib_and_drawing_leaves_pyplot_alone(known_pool: Path,
                                                                                          tmp_path: Path) -> None:
    # matplotlib's boxplot imports pyplot itself; what matters is that no figure is left in pyplot's registry
    code = ("import sys; import forcepool.datasets.report as r; assert 'matplotlib' not in sys.modules; "
            f"r.write_report({str(known_pool)!r}, {str(tmp_path / 'out')!r}); "
            "from matplotlib import pyplot; assert pyplot.get_fignums() == []")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
