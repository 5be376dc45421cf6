"""The report's figures keep a bounded size however large the pool: the trial-spread figure shows at most
SPREAD_FIGURE_MAX_OBJECTS objects, those with the widest spread."""

from __future__ import annotations

import struct
from pathlib import Path

import pandas as pd

from forcepool.datasets.pool_table import POOL_TABLE_COLUMNS
from forcepool.datasets.report import (
    SPREAD_FIGURE_MAX_OBJECTS,
    _colours,
    _plot_trial_spread,
    object_table,
    spread_figure_objects,
)


def _pool_table(count: int) -> pd.DataFrame:
    rows = []
    for index in range(count):
        spread_n = 0.01 * index  # object i spreads 0.01 i N: the widest are the last ones
        rows.append({"id": f"obj_{index:05d}", "name": f"object {index}", "category": "cuboid", "mass_g": 100.0,
                     "description": "", "image_path": None, "f_star_n": 2.0, "f_star_verified": True,
                     "trial_forces_n": [2.0, 2.0 + spread_n], "source": "auto", "session_id": "s",
                     "started_at": "", "ended_at": "", "n_sessions": 1})
    return pd.DataFrame(rows, columns=POOL_TABLE_COLUMNS)


def _png_height_px(path: Path) -> int:
    width_px, height_px = struct.unpack(">II", path.read_bytes()[16:24])
    return int(height_px)


def test_the_trial_spread_figure_stops_growing_and_shows_the_widest_spreads(tmp_path: Path) -> None:
    heights = {}
    for count in (SPREAD_FIGURE_MAX_OBJECTS, 5 * SPREAD_FIGURE_MAX_OBJECTS):
        table = _pool_table(count)
        objects = object_table(table)
        path = _plot_trial_spread(objects, table, _colours(["cuboid"]), tmp_path / f"spread-{count}.png")
        heights[count] = _png_height_px(path)
    assert heights[5 * SPREAD_FIGURE_MAX_OBJECTS] == heights[SPREAD_FIGURE_MAX_OBJECTS]
    shown = spread_figure_objects(object_table(_pool_table(5 * SPREAD_FIGURE_MAX_OBJECTS)))
    widest = {f"obj_{index:05d}" for index in range(4 * SPREAD_FIGURE_MAX_OBJECTS, 5 * SPREAD_FIGURE_MAX_OBJECTS)}
    assert set(shown["id"]) == widest
