"""`collect pool describe`, `collect export` and `collect pool import` through typer's CliRunner on a local app: exit
codes, one-line errors, --json; and one end-to-end pass from `collect run` on the sim rig."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from forcepool.collector.cli.pool_data import describe_command, export_command, import_command
from forcepool.datasets.catalog import load_catalog
from forcepool.datasets.pool import Pool
from forcepool.datasets.pool_table import load_pool_table

app = typer.Typer()
pool_app = typer.Typer()
app.add_typer(pool_app, name="pool")
app.command("export")(export_command)
pool_app.command("describe")(describe_command)
pool_app.command("import")(import_command)

HEADER = "Object,Image,Mass,Gripping Force\n"


def _measure(root: Path, object_id: str, f_star_n: float | None = 1.25, start_force_n: float = 0.25) -> None:
    """One session as the campaign writes it (a PNG and a tiny log per trial), without the simulation."""
    with Pool(root).begin_session(object_id) as builder:
        trials = []
        for index in (1, 2):
            image = builder.image_path(index)
            rgb = np.random.default_rng(index).integers(0, 256, (24, 32, 3), dtype=np.uint8)
            assert cv2.imwrite(str(image), rgb)
            log = builder.log_path(index)
            log.write_bytes(b"\x89MCAP0\r\n")
            trials.append({"index": index, "status": "held" if f_star_n else "dropped", "force_n": f_star_n,
                           "slip_events": 0, "tightenings": 0, "protocol_time_s": 11.0, "image": str(image),
                           "log": str(log), "reason": None})
        builder.commit({
            "object": load_catalog()[object_id].to_dict(), "protocol": {"version": "1", "start_force_n": start_force_n},
            "rig": {"name": "test"}, "seed": 0, "started_at": "2026-01-01T00:00:00Z",
            "ended_at": "2026-01-01T00:01:00Z", "source": "auto",
            "status": "measured" if f_star_n else "needs_teleop", "f_star_n": f_star_n,
            "failure_reason": None if f_star_n else "trial 1: dropped", "trials": trials,
        })


@pytest.fixture
def pool_root(tmp_path: Path) -> Path:
    root = tmp_path / "pool"
    for object_id, f_star_n in (("egg", 0.5), ("mustard", 2.75), ("foam_brick", 0.75)):
        _measure(root, object_id, f_star_n)
    _measure(root, "power_drill", None)
    return root


def _run(*args: str | Path) -> Any:
    return CliRunner().invoke(app, [str(a) for a in args])


def _one_error_line(result: Any, code: int, *fragments: str) -> None:
    assert result.exit_code == code, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.output
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def test_describe_sets_the_latest_description(pool_root: Path) -> None:
    result = _run("pool", "describe", "egg", "--text", "A brown egg.", "--pool", pool_root, "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["id"] == "egg" and data["description"] == "A brown egg." and data["n_descriptions"] == 1
    assert _run("pool", "describe", "egg", "--text", "A white egg.", "--pool", pool_root).exit_code == 0
    history = json.loads(_run("pool", "describe", "egg", "--pool", pool_root, "--json").output)["history"]
    assert [h["description"] for h in history] == ["A brown egg.", "A white egg."]
    table = load_pool_table(pool_root)
    assert table.set_index("id").loc["egg", "description"] == "A white egg."


def test_describe_errors_are_one_line(pool_root: Path, tmp_path: Path) -> None:
    _one_error_line(_run("pool", "describe", "eggs", "--text", "x", "--pool", pool_root), 2, "no sessions of 'eggs'",
                    "did you mean 'egg'")
    _one_error_line(_run("pool", "describe", "egg", "--text", " ", "--pool", pool_root), 2, "empty")
    _one_error_line(_run("pool", "describe", "--pool", pool_root), 2, "give an object id")
    csv_file = tmp_path / "d.csv"
    csv_file.write_text("id,description\negg,An egg.\nbanana,A banana.\n", encoding="utf-8")
    _one_error_line(_run("pool", "describe", "--from-csv", csv_file, "--pool", pool_root), 2, "d.csv:3",
                    "no sessions of 'banana'")
    _one_error_line(_run("pool", "describe", "egg", "--from-csv", csv_file, "--pool", pool_root), 2, "not both")
    _one_error_line(_run("pool", "describe", "egg", "--text", "x", "--pool", tmp_path / "nowhere"), 5,
                    "no pool here")
    assert not (pool_root / "descriptions").exists()


def test_describe_from_csv(pool_root: Path, tmp_path: Path) -> None:
    csv_file = tmp_path / "d.csv"
    csv_file.write_text("id,description\negg,An egg.\nmustard,A bottle.\n", encoding="utf-8")
    result = _run("pool", "describe", "--from-csv", csv_file, "--pool", pool_root)
    assert result.exit_code == 0 and "described 2 object(s)" in result.output
    assert list(load_pool_table(pool_root).set_index("id").loc[["egg", "mustard"], "description"]) == [
        "An egg.", "A bottle."]


def test_export_json_summary_and_refusals(pool_root: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    result = _run("export", "--format", "jsonl", "--out", out, "--pool", pool_root, "--folds", "3", "--seed", "1",
                  "--json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    assert summary["exported"] == ["egg", "foam_brick", "mustard"] and summary["needs_teleop"] == ["power_drill"]
    assert len(summary["folds"]) == 3 and (out / "pool.jsonl").is_file()

    text = _run("export", "--format", "expforce-csv", "--out", out, "--pool", pool_root)
    assert text.exit_code == 0 and "replacing the previous export" in text.output
    assert "1 left out, no F* yet (need teleoperation): power_drill" in text.output

    _one_error_line(_run("export", "--format", "jsonl", "--out", pool_root, "--pool", pool_root), 2, "not empty")
    _one_error_line(_run("export", "--format", "parquet", "--out", tmp_path / "x", "--pool", pool_root), 2,
                    "unknown export format 'parquet'")
    _one_error_line(_run("export", "--format", "jsonl", "--out", tmp_path / "x", "--pool", pool_root, "--seed", "3"),
                    2, "--folds")
    _one_error_line(_run("export", "--format", "jsonl", "--out", tmp_path / "x", "--pool", tmp_path / "none"), 5,
                    "no pool here")
    _measure(pool_root, "egg", 0.75, start_force_n=0.5)
    _one_error_line(_run("export", "--format", "jsonl", "--out", tmp_path / "x", "--pool", pool_root), 2,
                    "start_force_n: ", "0.25 (foam_brick, mustard)", "0.5 (egg)", "--allow-mixed-protocols")
    mixed = _run("export", "--format", "jsonl", "--out", tmp_path / "x", "--pool", pool_root,
                 "--allow-mixed-protocols")
    assert mixed.exit_code == 0 and "different protocol parameters" in mixed.output


def test_import_errors_skip_bad_and_json(tmp_path: Path) -> None:
    folder = tmp_path / "published"
    folder.mkdir()
    assert cv2.imwrite(str(folder / "owl.png"), np.zeros((8, 8, 3), np.uint8))
    csv_file = folder / "pool.csv"
    csv_file.write_text(HEADER + "Ceramic Owl,owl.png,212,3.5\nspoon,,35,1.1\nmustard bottle,,603,2.75\n",
                        encoding="utf-8")
    root = tmp_path / "pool"
    _one_error_line(_run("pool", "import", csv_file, "--pool", root), 2, "pool.csv: 1 bad row(s), nothing imported",
                    "line 3: Gripping Force 1.1 N is not a multiple of 0.25 N", "--skip-bad")
    assert Pool(root).object_ids() == []
    _one_error_line(_run("pool", "import", csv_file, "--format", "parquet", "--pool", root), 2, "parquet")
    result = _run("pool", "import", csv_file, "--skip-bad", "--pool", root, "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert [i["id"] for i in data["imported"]] == ["ceramic_owl", "mustard"]
    assert data["skipped"] == [{"line": 3, "reason": "Gripping Force 1.1 N is not a multiple of 0.25 N"}]
    assert data["unknown_category"] == ["ceramic_owl"] and data["without_image"] == ["mustard"]
    again = _run("pool", "import", csv_file, "--skip-bad", "--pool", root)
    assert again.exit_code == 0 and "imported 0 object(s)" in again.output and "already imported" in again.output
    assert "skipped" in again.output and "pool.csv:3" in again.output


def _collect(*args: str | Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    script = Path(sys.executable).with_name("collect")
    command = [str(script)] if script.exists() else [sys.executable, "-m", "forcepool.collector.cli"]
    return subprocess.run([*command, *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": ""})


@pytest.mark.physics
def test_end_to_end_run_export_import(tmp_path: Path) -> None:
    proc = _collect("run", "--object", "foam_brick", "--trials", "1", "--pool", "pool", "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    f_star_n = json.loads(proc.stdout)["f_star_n"]
    assert _run("pool", "describe", "foam_brick", "--text", "A soft foam brick.", "--pool",
                tmp_path / "pool").exit_code == 0
    export = _run("export", "--format", "expforce-csv", "--out", tmp_path / "csv", "--pool", tmp_path / "pool")
    assert export.exit_code == 0, export.output
    manifest = json.loads((tmp_path / "csv" / "manifest.json").read_text())
    assert manifest["protocol"]["trials"] == 1 and manifest["protocol"]["lift_speed_mm_s"] == 5.0
    imported = _run("pool", "import", tmp_path / "csv" / "pool.csv", "--pool", tmp_path / "again", "--json")
    assert imported.exit_code == 0, imported.output
    row = load_pool_table(tmp_path / "again").iloc[0]
    assert row["id"] == "foam_brick" and row["f_star_n"] == f_star_n and row["source"] == "imported"
    assert Path(row["image_path"]).stat().st_size > 1000  # the 640x480 pre-grasp image came along
