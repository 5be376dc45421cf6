"""`collect pool describe --auto`, `collect predict` and `collect evaluate --method exp-force` through the real
`collect` app, against the local chat-completions and embeddings server, on the paper's published pool imported as
a user imports it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from forcepool.collector.cli import app
from forcepool.datasets.import_pool import import_expforce_csv
from forcepool.datasets.pool_table import load_pool_table
from forcepool.datasets.vlm_prompts import BUILTIN_PROMPT

runner = CliRunner()


@pytest.fixture
def pool(tmp_path: Path, published_pool_files: tuple[Path, Path]) -> Path:
    csv_path, images = published_pool_files
    import_expforce_csv(tmp_path / "pool", csv_path, images_dir=images)
    return tmp_path / "pool"


def collect(*args: str) -> Any:
    return runner.invoke(app, list(args))


def one_error_line(result: Any) -> str:
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in result.output, result.output
    return str(lines[0])


def test_describe_auto_describes_every_object_from_its_image_once(pool: Path, fake_vlm: Any) -> None:
    model = ["--model", "vlm", "--base-url", fake_vlm.url, "--pool", str(pool)]
    result = collect("pool", "describe", "--auto", *model)
    assert result.exit_code == 0, result.output
    assert "described 129 object(s) with vlm (prompt exp-force-1; 129 asked, 0 from the cache)" in result.stdout
    table = load_pool_table(pool)
    for row in table.itertuples():  # each description is the model's answer for that object's own image
        assert row.description == fake_vlm.description_of(Path(row.image_path).read_bytes())
    history = collect("pool", "describe", "lemon", "--json", "--pool", str(pool))
    [entry] = json.loads(history.stdout)["history"]
    assert entry["origin"] == "vlm" and entry["model"] == "vlm" and entry["prompt_version"] == "exp-force-1"
    assert entry["time"].endswith("Z")
    shown = collect("pool", "describe", "lemon", "--pool", str(pool))
    assert "model" in shown.stdout and "exp-force-1" in shown.stdout

    again = collect("pool", "describe", "--auto", "lemon", "banana", "--json", *model)
    assert again.exit_code == 0, again.output
    data = json.loads(again.stdout)
    assert [d["id"] for d in data["described"]] == ["lemon", "banana"]
    assert (data["asked"], data["cached"]) == (0, 2)  # a rerun costs nothing
    assert fake_vlm.count("/v1/chat/completions") == 129

    mine = pool.parent / "mine.toml"  # the user's own prompt: a new version is asked afresh, and recorded
    mine.write_text(BUILTIN_PROMPT.read_text(encoding="utf-8").replace('"exp-force-1"', '"lab-2"'), encoding="utf-8")
    edited = collect("pool", "describe", "--auto", "lemon", "--prompt", str(mine), "--json", *model)
    assert edited.exit_code == 0, edited.output
    assert (json.loads(edited.stdout)["asked"], json.loads(edited.stdout)["prompt_version"]) == (1, "lab-2")
    history = json.loads(collect("pool", "describe", "lemon", "--json", "--pool", str(pool)).stdout)["history"]
    assert [h["prompt_version"] for h in history] == ["exp-force-1", "exp-force-1", "lab-2"]


def test_describe_auto_errors(pool: Path, fake_vlm: Any, dead_url: str) -> None:
    result = collect("pool", "describe", "--auto", "--pool", str(pool))
    assert result.exit_code == 2 and "name the model to ask with --model" in one_error_line(result)
    result = collect("pool", "describe", "--auto", "no_such_thing", "--model", "vlm", "--base-url", fake_vlm.url,
                     "--pool", str(pool))
    assert result.exit_code == 2 and "no measured object 'no_such_thing'" in one_error_line(result)
    result = collect("pool", "describe", "--auto", "lemon", "--text", "x", "--pool", str(pool))
    assert result.exit_code == 2 and "not several" in one_error_line(result)
    result = collect("pool", "describe", "--auto", "lemon", "--model", "vlm", "--base-url", dead_url,
                     "--max-retries", "0", "--pool", str(pool))
    assert result.exit_code == 4 and f"no model endpoint at {dead_url}" in one_error_line(result)
    result = collect("pool", "describe", "--auto", "lemon", "--model", "vlm", "--base-url", fake_vlm.url,
                     "--api-key", "refused", "--pool", str(pool))
    assert result.exit_code == 2 and "refused the API key" in one_error_line(result)
    result = collect("pool", "describe", "--auto", "lemon", "--model", "text-only", "--base-url", fake_vlm.url,
                     "--pool", str(pool))
    assert result.exit_code == 2 and "does not take image input" in one_error_line(result)
    assert not collect("pool", "describe", "lemon", "--json", "--pool", str(pool)).stdout.count('"vlm"')


def test_predict_prints_f_hat_the_neighbours_and_the_reasoning(pool: Path, fake_vlm: Any, tmp_path: Path) -> None:
    query = tmp_path / "query.png"
    assert cv2.imwrite(str(query), np.random.default_rng(5).integers(0, 256, (24, 32, 3), dtype=np.uint8))
    args = ["predict", "--image", str(query), "--name", "Small lemon", "--mass-g", "90", "--k", "3",
            "--model", "vlm", "--base-url", fake_vlm.url, "--pool", str(pool)]
    result = collect(*args, "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["description"] == fake_vlm.description_of(query.read_bytes())
    assert data["retrieval"] == "tfidf" and len(data["neighbours"]) == 3
    assert {"lemon", "large_lemon", "small_lime"} & {n["id"] for n in data["neighbours"]}  # retrieved by name
    # The server answers the mean of the examples it was shown: they are the neighbours listed.
    assert data["force_n"] == pytest.approx(np.mean([n["f_star_n"] for n in data["neighbours"]]))
    assert data["reasoning"] == "the mean F* of the 3 examples"
    predict_request = fake_vlm.requests[-1]["body"]["messages"][0]["content"]
    assert "Small lemon (mass 90 g)" in " ".join(p.get("text", "") for p in predict_request)
    assert sum(p["type"] == "image_url" for p in predict_request) == 4  # three experiences and the query

    shown = collect(*args)
    assert shown.exit_code == 0, shown.output
    assert f"F-hat = {data['force_n']:.2f} N for Small lemon" in shown.stdout
    assert "reasoning: the mean F* of the 3 examples" in shown.stdout
    assert all(n["id"] in shown.stdout for n in data["neighbours"])
    assert fake_vlm.count("/v1/chat/completions") == 2  # the description and the force, the rerun from the cache

    embedded = collect(*args, "--json", "--embeddings-model", "embed")
    assert embedded.exit_code == 0, embedded.output
    assert json.loads(embedded.stdout)["retrieval"] == "embed" and fake_vlm.count("/v1/embeddings") == 1


def test_evaluate_exp_force_uses_the_baselines_folds_and_metrics(pool: Path, fake_vlm: Any) -> None:
    args = ["evaluate", "--baseline", "all", "--method", "exp-force", "--folds", "5", "--k", "7", "--model", "vlm",
            "--base-url", fake_vlm.url, "--pool", str(pool)]
    result = collect(*args, "--json")
    assert result.exit_code == 0, result.output
    scores = {row["method"]: row for row in json.loads(result.stdout)["scores"]}
    assert list(scores) == ["median", "exp-force-avg", "random-exp", "mass-regression", "mass-knn", "exp-force"]
    # The server answers the mean F* of the examples, and Exp-Force retrieves as exp-force-avg does: same folds,
    # same neighbours, so the same scores.
    for metric in ("n", "mae_n", "rmse_n", "appropriate_pct", "overestimate_pct", "insufficient_pct"):
        assert scores["exp-force"][metric] == pytest.approx(scores["exp-force-avg"][metric]), metric
    assert fake_vlm.count("/v1/chat/completions") == 129  # each object a query once
    table = collect(*args[:1], *args[3:])  # --method alone
    assert table.exit_code == 0, table.output
    assert "exp-force on pool" in table.stdout and f"{scores['exp-force']['mae_n']:.3f}" in table.stdout
    assert fake_vlm.count("/v1/chat/completions") == 129  # all from the cache

    result = collect("evaluate", "--method", "oracle", "--model", "vlm", "--pool", str(pool))
    assert result.exit_code == 2 and "unknown method 'oracle'" in one_error_line(result)
