"""`collect pool list` into a pipe prints plain columns: every id whole (they are what a user types next), one line
per object, however many there are; and it gets there without loading what a plain table does not need."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

COLLECT = str(Path(sys.executable).with_name("collect"))
NAMES = [f"plastic strawberry container number {i} with a long name" for i in range(250)]


@pytest.fixture(scope="module")
def pool_of_250(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A pool of 250 imported objects with long names (more rows than print_table draws with rich)."""
    folder = tmp_path_factory.mktemp("pool_list")
    (folder / "images").mkdir()
    png = cv2.imencode(".png", np.zeros((8, 8, 3), np.uint8))[1].tobytes()
    lines = ["Object,Image,Mass,Gripping Force"]
    for index, name in enumerate(NAMES):
        (folder / "images" / f"{index}.png").write_bytes(png)
        lines.append(f"{name},images/{index}.png,{50 + index},1.25")
    (folder / "pool.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    imported = subprocess.run([COLLECT, "pool", "import", str(folder / "pool.csv"), "--format", "expforce-csv",
                               "--pool", str(folder / "pool")], capture_output=True, text=True)
    assert imported.returncode == 0, imported.stderr
    return folder / "pool"


def test_pool_list_in_a_pipe_prints_every_id_whole(pool_of_250: Path) -> None:
    listing = subprocess.run([COLLECT, "pool", "list", "--pool", str(pool_of_250)], capture_output=True, text=True,
                             env={"COLUMNS": "80", "PATH": "/usr/bin:/bin"})
    assert listing.returncode == 0, listing.stderr
    rows = listing.stdout.splitlines()
    assert rows[0] == f"{len(NAMES)} objects measured in {pool_of_250}/"
    ids = [row.split()[0] for row in rows[2:]]
    assert ids == sorted(name.replace(" ", "_") for name in NAMES)


def test_a_plain_pool_list_loads_neither_rich_nor_pandas_nor_numpy(pool_of_250: Path) -> None:
    """Plain columns need no console library (rich's import is a twentieth of a warm list at 10,000 objects), and
    the table's rows no DataFrame: neither the first list (which writes the index) nor the next loads them."""
    code = ("import sys\nfrom forcepool.collector.cli import main\n"
            f"sys.argv = ['collect', 'pool', 'list', '--pool', {str(pool_of_250)!r}]\n"
            "try:\n    main()\nexcept SystemExit as exit:\n    code = exit.code\n"
            "loaded = sorted(m for m in ('rich', 'pandas', 'numpy') if m in sys.modules)\n"
            "print('loaded:', ','.join(loaded), 'exit:', code, file=sys.stderr)\n")
    for _ in range(2):
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
        assert proc.stderr.strip().splitlines()[-1] == "loaded:  exit: 0"
        assert proc.stdout.splitlines()[0] == f"{len(NAMES)} objects measured in {pool_of_250}/"
