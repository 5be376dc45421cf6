"""A pool published in the Exp-Force layout, imported and scored: the chain a user runs with a downloaded dataset."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

#: The installed entry point of this environment (a bare ``collect`` would be whatever PATH finds first).
COLLECT = str(Path(sys.executable).with_name("collect"))

# (object, mass in g, F* in N): a made-up published pool in the paper's layout, F* on the 0.25 N grid.
ROWS = [
    ("paper cup", 8, 0.25), ("lemon", 29, 0.5), ("tennis ball", 58, 0.75), ("apple", 68, 1.25),
    ("gelatin box", 97, 1.75), ("mug", 118, 2.75), ("tuna fish can", 171, 3.5), ("pudding box", 187, 3.5),
    ("rubiks cube", 252, 4.75), ("ceramic mug", 300, 6.25), ("cracker box", 411, 7.0), ("sugar box", 514, 8.75),
    ("mustard bottle", 603, 8.75), ("wood block", 729, 9.25), ("power drill", 1384, 7.0),
]


def run(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([COLLECT, *args], capture_output=True, text=True, cwd=cwd, timeout=120)


def test_import_of_a_published_csv_then_a_baseline_prints_the_mae_table(tmp_path: Path) -> None:
    images = tmp_path / "images"
    images.mkdir()
    lines = ["Object,Image,Mass,Gripping Force"]
    for index, (name, mass_g, force_n) in enumerate(ROWS):
        image = f"object-{index}.png"
        cv2.imwrite(str(images / image), np.full((48, 64, 3), 20 * index % 255, np.uint8))
        lines.append(f"{name},{image},{mass_g},{force_n}")
    (tmp_path / "expforce.csv").write_text("\n".join(lines) + "\n")

    imported = run("pool", "import", "expforce.csv", "--format", "expforce-csv", "--images", "images", cwd=tmp_path)
    assert imported.returncode == 0, imported.stderr
    assert f"imported {len(ROWS)} object(s)" in imported.stdout

    scored = run("evaluate", "--baseline", "mass-regression", "--folds", "5", cwd=tmp_path)
    assert scored.returncode == 0, scored.stderr
    assert "MAE" in scored.stdout and "mass-regression" in scored.stdout
    row = next(line for line in scored.stdout.splitlines() if line.startswith("mass-regression"))
    cells = [cell.strip() for cell in row.replace("│", "|").split("|")]
    assert int(cells[1]) == len(ROWS)
    mae_n = float(cells[2])
    assert 0 < mae_n < 3.0  # a fit on mass, scored on held-out folds: finite and far below the force range


def test_the_published_129_object_pool_imported_then_every_baseline_in_one_table(
        tmp_path: Path, published_pool_files: tuple[Path, Path]) -> None:
    """The issue's figure: on the paper's published pool, under its 5-fold protocol, the best built-in baseline is at
    0.42 N MAE or below, and `--baseline all` prints every baseline in one table."""
    csv_path, images = published_pool_files
    imported = run("pool", "import", str(csv_path), "--format", "expforce-csv", "--images", str(images), cwd=tmp_path)
    assert imported.returncode == 0, imported.stderr
    assert "imported 129 object(s)" in imported.stdout

    scored = run("evaluate", "--baseline", "all", "--folds", "5", cwd=tmp_path)
    assert scored.returncode == 0, scored.stderr
    header = next(line for line in scored.stdout.splitlines() if line.startswith("method"))
    assert "MAE" in header
    mae_n = {}
    for line in scored.stdout.splitlines():
        cells = [cell.strip() for cell in line.replace("│", "|").split("|")]
        if len(cells) > 2 and cells[1] == "129":
            mae_n[cells[0]] = float(cells[2])
    assert list(mae_n) == ["median", "exp-force-avg", "random-exp", "mass-regression", "mass-knn"]
    assert min(mae_n.values()) <= 0.42
    assert mae_n["mass-knn"] < mae_n["mass-regression"] < mae_n["exp-force-avg"] < mae_n["median"]
