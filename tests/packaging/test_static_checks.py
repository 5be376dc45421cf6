"""The static checks of the source: mypy --strict over every part as installed (forcepool.protocols, ...), and ruff.

mypy cannot follow the editable install's import hook, so the test lays the parts out as the wheel installs them
(``forcepool/<part>`` links to the repository's folders) and checks them there, with the settings in pyproject.toml.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PARTS = ("protocols", "drivers", "sim", "datasets", "collector")


def test_mypy_strict_finds_no_error_in_any_part(tmp_path: Path) -> None:
    installed_layout = tmp_path / "forcepool"
    installed_layout.mkdir()
    for part in PARTS:
        (installed_layout / part).symlink_to(ROOT / part, target_is_directory=True)
    packages = [argument for part in PARTS for argument in ("-p", f"forcepool.{part}")]
    proc = subprocess.run(
        [sys.executable, "-m", "mypy", "--config-file", str(ROOT / "pyproject.toml"),
         "--cache-dir", str(tmp_path / "mypy-cache"), *packages],
        cwd=tmp_path, capture_output=True, text=True,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_ruff_finds_nothing() -> None:
    proc = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", str(ROOT)],
                          cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
