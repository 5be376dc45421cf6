"""Shared helpers of the datasets tests: a valid session record and a trial log written like the collector's.

The tests run in importlib import mode, so they reach these helpers through the ``helpers`` fixture; the crash
test's child process imports this file directly.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from forcepool.datasets.catalog import load_catalog
from forcepool.datasets.pool import Pool, SessionBuilder
from forcepool.datasets.trial_log import TrialLogWriter

EPOCH_NS = 1_767_225_600_000_000_000  # 2026-01-01T00:00:00Z


def random_image(seed: int = 0, height: int = 48, width: int = 64) -> np.ndarray:
    """A random (H, W, 3) uint8 RGB image."""
    return np.random.default_rng(seed).integers(0, 256, (height, width, 3), dtype=np.uint8)



def write_trial_files(builder: SessionBuilder, index: int, n_tactile: int = 50) -> tuple[Path, Path]:
    """Write a PNG and a small MCAP log for one trial into the builder's staging dir."""
    import cv2

    image = builder.image_path(index)
    rgb = random_image(index)
    assert cv2.imwrite(str(image), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    log = builder.log_path(index)
    metadata = {"protocol": {"version": "1"}, "object": {"id": builder.object_id}, "rig": {"name": "test"},
                "trial": {"index": index, "seed": 1}}
    with TrialLogWriter(log, EPOCH_NS, metadata) as writer:
        writer.pregrasp_image(0.0, rgb)
        for i in range(n_tactile):
            writer.tactile(i * 0.002, i * 0.002, (0.1, 0.1), False)
        writer.event(n_tactile * 0.002, "outcome", "held", force_n=0.2)
    return image, log


def make_record(object_id: str, trial_paths: list[tuple[Path | None, Path]], status: str = "measured",
                f_star_n: float | None = 1.25, forces_n: list[float | None] | None = None) -> dict[str, Any]:
    """A valid session record as the collector would pass it."""
    obj = load_catalog()[object_id].to_dict() if object_id in load_catalog() else {"id": object_id,
                                                                                   "name": object_id}
    forces_n = forces_n or [1.0, 1.1, 1.2][: len(trial_paths)]
    trials = []
    for index, ((image, log), force) in enumerate(zip(trial_paths, forces_n, strict=False)):
        trials.append({"index": index, "status": "held" if force is not None else "dropped", "force_n": force,
                       "slip_events": 1, "tightenings": 1, "protocol_time_s": 12.5,
                       "image": None if image is None else str(image), "log": str(log),
                       "reason": None if force is not None else "object dropped"})
    return {"object": obj, "protocol": {"version": "1", "start_force_n": 0.25}, "rig": {"name": "test"},
            "seed": 7, "started_at": "2026-01-01T00:00:00Z", "ended_at": "2026-01-01T00:01:00+00:00",
            "source": "auto", "status": status, "f_star_n": f_star_n,
            "failure_reason": None if status == "measured" else "force limit reached", "trials": trials}


def measure(pool: Pool, object_id: str, n_trials: int = 3, **kwargs: Any) -> Path:
    """Write and commit one full session; returns its final dir."""
    with pool.begin_session(object_id) as builder:
        paths = [write_trial_files(builder, i) for i in range(n_trials)]
        return builder.commit(make_record(object_id, paths, **kwargs))


@pytest.fixture
def helpers() -> SimpleNamespace:
    """The helpers of this file, for the test modules."""
    return SimpleNamespace(random_image=random_image, write_trial_files=write_trial_files, make_record=make_record,
                           measure=measure, EPOCH_NS=EPOCH_NS)
