"""Suite-wide settings."""

from __future__ import annotations

import hashlib
import os
import signal
from pathlib import Path

import pytest
from hypothesis import settings

# In CI the property tests run the same examples every time, so a submission never fails on a draw of luck; on a
# developer's machine they explore new examples on every run, where a failure can be looked into.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


def pytest_configure(config: object) -> None:
    """Tests send SIGINT and SIGHUP to the processes they start and check that those stop safely. A suite launched
    with them ignored (under nohup, or as a background job of a script) would hand the ignore down to every child,
    which then never sees the signal: give the children the default dispositions whatever the launch."""
    if signal.getsignal(signal.SIGHUP) is signal.SIG_IGN:
        signal.signal(signal.SIGHUP, signal.SIG_DFL)
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


#: The Exp-Force paper's published pool of 129 objects (Object,Image,Mass,Gripping Force; g and N), as its project
#: page publishes it (the images are not kept here: see published_pool_files).
PUBLISHED_POOL_CSV = Path(__file__).resolve().parent / "fixtures" / "expforce_pool_129.csv"


@pytest.fixture
def published_pool_files(tmp_path: Path) -> tuple[Path, Path]:
    """The published pool's CSV and a folder of stand-in images (a small PNG per row, its colours drawn from the
    row's name), ready for `collect pool import CSV --format expforce-csv --images DIR`."""
    import csv

    import cv2
    import numpy as np

    images = tmp_path / "published-images"
    images.mkdir()
    with PUBLISHED_POOL_CSV.open(encoding="utf-8", newline="") as file:
        for row in csv.DictReader(file):
            seed = int.from_bytes(hashlib.sha256(row["Object"].encode()).digest()[:4], "little")
            pixels = np.random.default_rng(seed).integers(0, 256, (24, 32, 3), dtype=np.uint8)
            assert cv2.imwrite(str(images / row["Image"]), pixels)
    return PUBLISHED_POOL_CSV, images
