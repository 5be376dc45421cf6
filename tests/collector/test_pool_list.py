"""`collect pool list` into a pipe prints plain columns: every id whole (they are what a user types next), one line
per object, however many there are."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

COLLECT = str(Path(sys.executable).with_name("collect"))


def test_pool_list_in_a_pipe_prints_every_id_whole(tmp_path: Path) -> None:
    names = [f"plastic strawberry container number {i} with a long name" for i in range(250)]
    (tmp_path / "images").mkdir()
    png = cv2.imencode(".png", np.zeros((8, 8, 3), np.uint8))[1].tobytes()
    lines = ["Object,Image,Mass,Gripping Force"]
    for index, name in enumerate(names):
        (tmp_path / "images" / f"{index}.png").write_bytes(png)
        lines.append(f"{name},images/{index}.png,{50 + index},1.25")
    (tmp_path / "pool.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    pool = ["--pool", str(tmp_path / "pool")]
    imported = subprocess.run([COLLECT, "pool", "import", str(tmp_path / "pool.csv"), "--format", "expforce-csv",
                               *pool], capture_output=True, text=True)
    assert imported.returncode == 0, imported.stderr
    listing = subprocess.run([COLLECT, "pool", "list", *pool], capture_output=True, text=True,
                             env={"COLUMNS": "80", "PATH": "/usr/bin:/bin"})
    assert listing.returncode == 0, listing.stderr
    rows = listing.stdout.splitlines()
    assert rows[0] == f"{len(names)} objects measured in {tmp_path / 'pool'}/"
    ids = [row.split()[0] for row in rows[2:]]
    assert ids == sorted(name.replace(" ", "_") for name in names)
