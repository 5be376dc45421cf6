"""The distribution installs under the one import name `forcepool`, so it sits beside Hugging Face `datasets`."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PARTS = ("protocols", "drivers", "sim", "datasets", "collector")


def test_wheel_puts_only_forcepool_into_site_packages(tmp_path: Path) -> None:
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "--wheel-dir", str(tmp_path), str(ROOT)],
        check=True, capture_output=True, text=True,
    )
    [wheel] = tmp_path.glob("forcepool-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    top_level = {name.split("/")[0] for name in names}
    assert {name for name in top_level if not name.endswith(".dist-info")} == {"forcepool"}
    for part in PARTS:
        assert f"forcepool/{part}/__init__.py" in names
    assert "forcepool/datasets/objects.toml" in names
    assert not any(name.startswith("forcepool/tests") for name in names)


def test_forcepool_imports_without_the_repository_on_the_path(tmp_path: Path) -> None:
    code = "import forcepool.collector.cli, forcepool.datasets.pool, sys; print(forcepool.datasets.pool.__file__)"
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True)
    assert proc.stdout.strip().endswith("pool.py")
