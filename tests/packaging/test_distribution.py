"""The distribution installs under the one import name `forcepool`, so it sits beside Hugging Face `datasets`; the
repository's root folders are namespace portions of it (no __init__.py), so they shadow nothing run from the root."""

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
    # Every module of the source tree is in the wheel (a subpackage missing from pyproject's list would not be).
    sources = {f"forcepool/{path.relative_to(ROOT).as_posix()}"
               for part in PARTS for path in (ROOT / part).rglob("*.py")}
    assert sources <= set(names), sorted(sources - set(names))
    assert "forcepool/datasets/objects.toml" in names
    assert "forcepool/datasets/prompt_files/exp_force.toml" in names
    assert not any(name.startswith("forcepool/tests") for name in names)


def test_forcepool_imports_without_the_repository_on_the_path(tmp_path: Path) -> None:
    code = "import forcepool.collector.cli, forcepool.datasets.pool, sys; print(forcepool.datasets.pool.__file__)"
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True)
    assert proc.stdout.strip().endswith("pool.py")


def test_collect_help_imports_no_command_and_no_heavy_library() -> None:
    """`collect --help` lists the commands from their names and help alone (see forcepool.collector.cli), so it
    loads neither a command's module nor numpy, pandas, PyBullet, OpenCV, MCAP or matplotlib."""
    code = ("import sys\nfrom forcepool.collector.cli import app\n"
            "try:\n    app(['--help'])\nexcept SystemExit:\n    pass\n"
            "heavy = {'numpy', 'pandas', 'pybullet', 'cv2', 'mcap', 'matplotlib', 'forcepool.collector.campaign',\n"
            "         'forcepool.collector.cli.run', 'forcepool.collector.cli.pool'}\n"
            "print('loaded:', ','.join(sorted(heavy & set(sys.modules))))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert "run " in proc.stdout and "calibrate" in proc.stdout
    assert proc.stdout.strip().splitlines()[-1] == "loaded:"


def test_python_run_from_the_repository_root_finds_the_installed_packages() -> None:
    """The root folders are namespace portions (no __init__.py), so a notebook or a `python -c` in the clone gets
    Hugging Face's `datasets`, not the repository's folder of that name; forcepool's own is forcepool.datasets."""
    code = ("import datasets, forcepool.datasets.pool as pool\n"
            "print(hasattr(datasets, 'load_dataset'), pool.__name__)\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert proc.stdout.split() == ["True", "forcepool.datasets.pool"]
