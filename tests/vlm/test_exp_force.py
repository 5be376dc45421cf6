"""Exp-Force's steps in Python against the local server: what a query is shown, and the mass it is shown."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd
import pytest

from forcepool.datasets.exp_force import ExpForce, predict_force
from forcepool.datasets.pool_table import POOL_TABLE_COLUMNS
from forcepool.datasets.vlm_client import VlmEndpoint
from forcepool.datasets.vlm_prompts import load_prompt
from forcepool.protocols.errors import ConfigurationError


def image(path: Path, value: int) -> str:
    assert cv2.imwrite(str(path), np.full((12, 16, 3), value, np.uint8))
    return str(path)


def table(tmp_path: Path) -> pd.DataFrame:
    rows = [("glass_jar", "A glass jar", 300.0, 2.0, "a slippery glass jar"),
            ("rubber_ball", "A rubber ball", 50.0, 0.5, "a grippy rubber ball"),
            ("glass_bottle", "A glass bottle", 600.0, 3.0, "a slippery glass bottle")]
    records = [{"id": i, "name": n, "category": "odd", "mass_g": m, "description": d,
                "image_path": image(tmp_path / f"{i}.png", index), "f_star_n": f, "source": "auto"}
               for index, (i, n, m, f, d) in enumerate(rows)]
    return pd.DataFrame(records, columns=POOL_TABLE_COLUMNS)


def test_the_query_is_shown_its_nearest_experiences_with_their_measured_mass(fake_vlm: Any, tmp_path: Path) -> None:
    pool = table(tmp_path)
    pool["mass_g_measured"] = [310.0, float("nan"), 590.0]  # the rig's scale, where it weighed the object
    predictor = ExpForce.for_pool(tmp_path / "pool", VlmEndpoint(model="vlm", base_url=fake_vlm.url), load_prompt())
    query = Path(image(tmp_path / "query.png", 77))
    result = predict_force(pool, predictor, query, name="glass jar", mass_g=280.0, k=2,
                           description="a slippery glass jar of jam")
    assert [n.object_id for n in result.neighbours] == ["glass_jar", "glass_bottle"]
    assert [n.mass_g for n in result.neighbours] == [310.0, 590.0]
    assert result.force_n == pytest.approx(2.5) and result.description == "a slippery glass jar of jam"
    assert fake_vlm.count("/v1/chat/completions") == 1  # the description was given: only the force is asked
    text = " ".join(p.get("text", "") for p in fake_vlm.requests[-1]["body"]["messages"][0]["content"])
    assert "A glass jar (mass 310 g)" in text and "glass jar (mass 280 g). a slippery glass jar of jam" in text


def test_predict_errors(fake_vlm: Any, tmp_path: Path) -> None:
    predictor = ExpForce.for_pool(tmp_path, VlmEndpoint(model="vlm", base_url=fake_vlm.url), load_prompt())
    with pytest.raises(ConfigurationError, match="no such image"):
        predict_force(table(tmp_path), predictor, tmp_path / "none.png")
    with pytest.raises(ConfigurationError, match="no measured objects"):
        predict_force(table(tmp_path).iloc[:0], predictor, Path(image(tmp_path / "q.png", 1)))
    assert fake_vlm.requests == []
