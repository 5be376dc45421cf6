"""The README's Python example runs as printed."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

README = Path(__file__).resolve().parents[2] / "README.md"


def test_the_from_python_example_runs(tmp_path: Path) -> None:
    section = README.read_text(encoding="utf-8").split("## From Python", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    status, f_star = proc.stdout.split()[:2]
    assert status == "measured" and float(f_star) > 0
    assert (tmp_path / "pool" / "objects" / "mustard").is_dir()
