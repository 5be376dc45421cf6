"""The evaluation harness: the paper's outcomes at their boundaries, the metrics against hand-computed values, the
predictions file's errors, the folds, and each baseline on a pool whose answer is known."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from forcepool.datasets import evaluation
from forcepool.datasets.evaluation import (
    APPROPRIATE,
    INSUFFICIENT,
    OVERESTIMATE,
    SCORE_COLUMNS,
    TfidfEmbedder,
    cross_validate,
    evaluate_baselines,
    evaluate_predictions,
    judge_force,
    read_predictions,
    score,
    top_k_stable,
)
from forcepool.datasets.export import kfold_splits
from forcepool.datasets.import_pool import import_expforce_csv
from forcepool.datasets.pool_table import POOL_TABLE_COLUMNS, load_pool_table
from forcepool.protocols.errors import ConfigurationError, PoolError


def pool_table(rows: list[tuple[str, str, float, float, str]]) -> pd.DataFrame:
    """A pool table (as load_pool_table gives it) of (id, category, mass_g, f_star_n, description) rows."""
    records = [{"id": i, "name": i.replace("_", " "), "category": c, "mass_g": m, "description": d,
                "image_path": None, "f_star_n": f, "trial_forces_n": [f], "source": "auto", "session_id": "s",
                "started_at": "", "ended_at": "", "n_sessions": 1} for i, c, m, f, d in rows]
    return pd.DataFrame(records, columns=POOL_TABLE_COLUMNS)


# -- the paper's outcomes -----------------------------------------------------------------------------------------
@pytest.mark.parametrize(("predicted", "f_star", "outcome"), [
    (0.99, 1.0, INSUFFICIENT), (1.0, 1.0, APPROPRIATE),  # below F* does not hold; F* itself does
    (3.0, 1.0, APPROPRIATE), (3.01, 1.0, OVERESTIMATE),  # 3 F* is the bound while 3 F* < F* + 4 N
    (7.0, 3.0, APPROPRIATE), (7.01, 3.0, OVERESTIMATE),  # F* + 4 N is the bound while it is < 3 F*
    (6.0, 2.0, APPROPRIATE), (6.001, 2.0, OVERESTIMATE),  # both bounds meet at F* = 2 N
    (0.1 + 0.2, 0.3, APPROPRIATE), (0.3 - 1e-6, 0.3, INSUFFICIENT),  # rounding is not a miss; a micro-newton is
    (0.75, 0.25, APPROPRIATE), (1.0, 0.25, OVERESTIMATE),  # the paper's lightest object (a straw)
    (11.0, 7.0, APPROPRIATE), (11.25, 7.0, OVERESTIMATE),  # and its heaviest (the drill)
    (0.0, 0.0, APPROPRIATE), (0.01, 0.0, OVERESTIMATE),
])
def test_judge_force_at_the_paper_boundaries(predicted: float, f_star: float, outcome: str) -> None:
    assert judge_force(predicted, f_star) == outcome


def test_score_against_hand_computed_values() -> None:
    scores = score([1.0, 2.0, 10.0, 0.5], [1.0, 1.0, 2.0, 1.0])  # errors 0, 1, 8, -0.5
    assert scores.n == 4
    assert scores.mae_n == pytest.approx(9.5 / 4)
    assert scores.rmse_n == pytest.approx(math.sqrt((0 + 1 + 64 + 0.25) / 4))
    assert (scores.appropriate_pct, scores.overestimate_pct, scores.insufficient_pct) == (50.0, 25.0, 25.0)
    with pytest.raises(ConfigurationError, match="no predictions"):
        score([], [])
    with pytest.raises(ConfigurationError, match="one length"):
        score([1.0], [1.0, 2.0])


# -- predictions from a file --------------------------------------------------------------------------------------
def write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def test_read_predictions_accepts_extra_columns_blank_lines_and_a_bom(tmp_path: Path) -> None:
    path = write(tmp_path / "p.csv", "\ufeffnote,id,predicted_force_n\nx,egg,1.5\n\n y , mug , 2 \n")
    frame = read_predictions(path)
    assert list(frame["id"]) == ["egg", "mug"]
    assert list(frame["predicted_force_n"]) == [1.5, 2.0]
    assert list(frame["line"]) == [2, 4]


@pytest.mark.parametrize(("text", "message"), [
    ("", "empty predictions file"),
    ("id,force\negg,1\n", r":1: the header lacks the column\(s\) predicted_force_n"),
    ("id,predicted_force_n\n", "no predictions after the header"),
    ("id,predicted_force_n\negg,1.0\nmug,strong\n", r":3: predicted_force_n 'strong' of 'mug' is not a number"),
    ("id,predicted_force_n\negg,1.0\nmug,\n", r":3: predicted_force_n '' of 'mug' is not a number"),
    ("id,predicted_force_n\n,1.0\n", ":2: empty id"),
    ("id,predicted_force_n\negg\n", ":2: 1 field"),
    ("id,predicted_force_n\negg,-0.5\n", r":2: predicted_force_n of 'egg' must be a finite force >= 0 N"),
    ("id,predicted_force_n\negg,nan\n", ":2: .* must be a finite force"),
    ("id,predicted_force_n\negg,1\nmug,2\negg,3\n", r":4: 'egg' is predicted twice \(first on line 2\)"),
])
def test_read_predictions_errors_name_the_line(tmp_path: Path, text: str, message: str) -> None:
    path = write(tmp_path / "p.csv", text)
    with pytest.raises(ConfigurationError, match=message) as info:
        read_predictions(path)
    assert str(info.value).startswith(str(path))


def test_read_predictions_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigurationError, match="no such predictions file"):
        read_predictions(tmp_path / "nothing.csv")


SMALL = [("egg", "fragile-light", 60.0, 1.5, "an egg"), ("cup", "fragile-light", 8.0, 0.5, "a cup"),
         ("box", "cuboid", 400.0, 7.0, "a box")]


def test_evaluate_predictions_overall_and_per_category(tmp_path: Path) -> None:
    predictions = read_predictions(write(tmp_path / "p.csv", "id,predicted_force_n\negg,2.0\ncup,0.25\nbox,12.0\n"))
    scores = evaluate_predictions(predictions, pool_table(SMALL), method="mine")
    assert list(scores.columns) == SCORE_COLUMNS
    assert list(scores["category"]) == ["all", "fragile-light", "cuboid"]  # the paper's order of categories
    overall, fragile, cuboid = scores.to_dict(orient="records")
    assert overall["method"] == "mine" and overall["n"] == 3
    assert overall["mae_n"] == pytest.approx((0.5 + 0.25 + 5.0) / 3)
    assert overall["rmse_n"] == pytest.approx(math.sqrt((0.25 + 0.0625 + 25.0) / 3))
    # egg 2.0 vs 1.5: appropriate; cup 0.25 vs 0.5: insufficient; box 12 vs 7: over F* + 4 N
    assert (overall["appropriate_pct"], overall["overestimate_pct"], overall["insufficient_pct"]) == pytest.approx(
        (100 / 3, 100 / 3, 100 / 3))
    assert fragile["n"] == 2 and fragile["mae_n"] == pytest.approx(0.375) and fragile["insufficient_pct"] == 50.0
    assert cuboid["n"] == 1 and cuboid["overestimate_pct"] == 100.0


def test_evaluate_predictions_unknown_and_missing_ids(tmp_path: Path) -> None:
    unknown = read_predictions(write(tmp_path / "u.csv", "id,predicted_force_n\negg,2\ncup,1\nbox,7\ndrill,7\n"))
    with pytest.raises(ConfigurationError, match=r"u.csv:5: 'drill' is not a measured object of the pool"):
        evaluate_predictions(unknown, pool_table(SMALL), source=str(tmp_path / "u.csv"))
    missing = read_predictions(write(tmp_path / "m.csv", "id,predicted_force_n\negg,2\n"))
    with pytest.raises(ConfigurationError, match=r"no prediction for 2 measured object\(s\) of the pool: box, cup"):
        evaluate_predictions(missing, pool_table(SMALL))
    with pytest.raises(PoolError, match="no measured objects"):
        evaluate_predictions(missing, pool_table([]))


# -- folds --------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(("n", "folds", "seed"), [(5, 5, 0), (7, 2, 1), (30, 5, 3), (31, 4, 99), (129, 5, 0)])
def test_every_object_is_a_query_once_and_never_in_its_own_folds_pool(n: int, folds: int, seed: int) -> None:
    rows = [(f"o{i:03d}", "cuboid", 10.0 + i, 0.25 * (1 + i % 20), f"object {i}") for i in range(n)]
    predicted = cross_validate(pool_table(rows), "median", folds=folds, seed=seed)
    assert sorted(predicted["id"]) == [r[0] for r in rows]  # each once
    sizes = predicted["fold"].value_counts()
    assert len(sizes) == folds and sizes.max() - sizes.min() <= 1
    splits = kfold_splits([r[0] for r in rows], folds, seed)
    for fold, split in enumerate(splits):
        assert not set(split["query"]) & set(split["pool"])
        assert set(split["query"]) | set(split["pool"]) == {r[0] for r in rows}
        assert set(predicted.loc[predicted["fold"] == fold, "id"]) == set(split["query"])  # the export's folds


def test_cross_validation_is_deterministic_for_a_seed() -> None:
    rows = [(f"o{i}", "odd", 10.0 * i, 0.25 * i, f"thing number {i}") for i in range(1, 21)]
    table = pool_table(rows)
    shuffled = table.sample(frac=1.0, random_state=3)  # the order of the pool does not matter either
    for name in evaluation.BASELINES:
        first = cross_validate(table, name, folds=4, k=3, seed=11)
        again = cross_validate(shuffled, name, folds=4, k=3, seed=11)
        pd.testing.assert_frame_equal(first, again)
    assert not cross_validate(table, "random-exp", seed=1).equals(cross_validate(table, "random-exp", seed=2))


# -- baselines ----------------------------------------------------------------------------------------------------
def test_median_baseline_predicts_the_median_of_the_other_folds() -> None:
    rows = [(f"o{i}", "odd", 10.0, float(i), "") for i in range(1, 11)]
    predicted = cross_validate(pool_table(rows), "median", folds=5, seed=4).set_index("id")
    forces = {r[0]: r[3] for r in rows}
    for split in kfold_splits([r[0] for r in rows], 5, 4):
        expected = float(np.median([forces[i] for i in split["pool"]]))
        assert all(predicted.loc[q, "predicted_force_n"] == expected for q in split["query"])


def test_mass_regression_is_exact_on_a_power_law_pool() -> None:
    rows = [(f"o{i}", "cuboid", m, 0.05 * m ** 0.8, "") for i, m in enumerate([1, 5, 40, 80, 120, 300, 520, 1384])]
    predicted = cross_validate(pool_table(rows), "mass-regression", folds=4, seed=0)
    assert np.allclose(predicted["predicted_force_n"], predicted["f_star_n"], rtol=1e-9)
    [row] = evaluate_baselines(pool_table(rows), "mass-regression", folds=4).to_dict(orient="records")
    assert row["mae_n"] == pytest.approx(0.0, abs=1e-9)
    law = evaluation.PowerLaw.fit(pool_table(rows))
    assert (law.exponent, law.scale_n) == pytest.approx((0.8, 0.05))


def test_mass_regression_without_a_slope_predicts_the_geometric_mean_and_never_a_negative_force() -> None:
    flat = [(f"o{i}", "odd", 100.0, f, "") for i, f in enumerate([1.0, 2.0, 3.0, 4.0])]
    predicted = cross_validate(pool_table(flat), "mass-regression", folds=4, seed=0).set_index("id")
    assert predicted.loc["o0", "predicted_force_n"] == pytest.approx(24 ** (1 / 3))  # of 2, 3 and 4
    steep = [("a", "odd", 100.0, 1.0, ""), ("b", "odd", 200.0, 5.0, ""), ("c", "odd", 300.0, 9.0, ""),
             ("tiny", "odd", 1.0, 0.0, "")]
    predicted = cross_validate(pool_table(steep), "mass-regression", folds=4, seed=0).set_index("id")
    assert (predicted["predicted_force_n"] > 0).all()  # a straight line gives -2.96 N for the 1 g object
    assert predicted.loc["tiny", "predicted_force_n"] < 0.01


def test_mass_baselines_prefer_the_measured_mass_where_the_table_has_one() -> None:
    rows = [(f"o{i}", "cuboid", m, 0.05 * m ** 0.8, "") for i, m in enumerate([5, 40, 80, 120, 300, 520])]
    table = pool_table(rows)
    truth = table["mass_g"].copy()
    table["mass_g"] = 1000.0  # a catalog that is wrong for every object...
    table["mass_g_measured"] = truth  # ...and the rig's scale right for all but one, which it could not weigh
    table.loc[0, "mass_g_measured"] = float("nan")
    table.loc[0, "mass_g"] = truth[0]
    for name in ("mass-regression", "mass-knn"):
        predicted = cross_validate(table, name, folds=3, seed=0)
        assert np.allclose(predicted["predicted_force_n"], predicted["f_star_n"], rtol=1e-9), name


def test_mass_knn_carries_the_neighbours_offset_from_the_power_law_to_the_querys_mass() -> None:
    # Two kinds on one power law each: rubber things hold at half the force of glass things of the same mass.
    masses = [10.0, 20.0, 40.0, 80.0, 160.0, 320.0, 640.0, 1280.0]
    rows = [(f"glass_{m:.0f}", "odd", m, 0.1 * m ** 0.7, "a slippery glass jar") for m in masses]
    rows += [(f"rubber_{m:.0f}", "odd", m, 0.05 * m ** 0.7, "a grippy rubber ball") for m in masses]
    # Leave-one-out with k = 3: each object's neighbours are three of its own kind, at other masses.
    table = pool_table(rows)
    knn = cross_validate(table, "mass-knn", folds=len(rows), k=3, seed=0)
    plain = cross_validate(table, "mass-regression", folds=len(rows), seed=0)
    knn_error = np.abs(knn["predicted_force_n"] / knn["f_star_n"] - 1)
    plain_error = np.abs(plain["predicted_force_n"] / plain["f_star_n"] - 1)
    assert (plain_error > 0.25).all()  # mass alone cannot tell glass from rubber: about 1.4 times off either way
    assert (knn_error < 0.1).all(), knn_error.max()


def test_exp_force_avg_retrieves_the_textually_nearest_experience() -> None:
    rows = [
        ("red_apple", "odd", 150.0, 1.25, "A round red apple, a crisp fruit."),
        ("green_apple", "odd", 160.0, 1.5, "A round green apple, a sour fruit."),
        ("glass_bottle", "bottle", 500.0, 6.0, "A tall glass bottle of sparkling water."),
        ("plastic_bottle", "bottle", 450.0, 5.5, "A tall plastic bottle of still water."),
        ("paper_cup", "fragile-light", 8.0, 0.5, "An empty disposable paper cup."),
        ("paper_cups", "fragile-light", 16.0, 0.75, "Two empty disposable paper cups stacked."),
    ]
    # Leave-one-out (as many folds as objects) with k = 1: each object's prediction is its twin's F*.
    predicted = cross_validate(pool_table(rows), "exp-force-avg", folds=len(rows), k=1, seed=0).set_index("id")
    twins = {"red_apple": 1.5, "green_apple": 1.25, "glass_bottle": 5.5, "plastic_bottle": 6.0, "paper_cup": 0.75,
             "paper_cups": 0.5}
    assert predicted["predicted_force_n"].to_dict() == twins
    # k = 2: the twin and the next nearest; k above the pool's size averages the whole pool.
    many = cross_validate(pool_table(rows), "exp-force-avg", folds=len(rows), k=99, seed=0).set_index("id")
    total = sum(r[3] for r in rows)
    assert many.loc["red_apple", "predicted_force_n"] == pytest.approx((total - 1.25) / 5)


def test_tfidf_embedding_is_a_cosine_similarity() -> None:
    texts = ["mustard bottle, yellow plastic", "a wooden block", "bleach bottle, white plastic"]
    embedder = TfidfEmbedder(texts)
    vectors = embedder.embed(texts)
    assert np.allclose(np.linalg.norm(vectors, axis=1), 1.0)
    similarity = vectors @ vectors.T
    assert np.allclose(np.diag(similarity), 1.0)
    assert similarity[0, 2] > similarity[0, 1]  # the two plastic bottles are nearer than a bottle and a block
    query = embedder.embed(["bottles of plastic", "zzzz qqqq"])
    assert (query[0] @ vectors.T).argmax() in (0, 2)  # character n-grams match "bottles" to "bottle"
    assert np.allclose(query[1], 0.0)  # no known term: a zero vector, similar to nothing


def test_random_exp_averages_k_distinct_experiences_of_the_folds_pool() -> None:
    rows = [(f"o{i}", "odd", 10.0, float(2 ** i), "") for i in range(10)]  # every subset has its own mean
    table = pool_table(rows)
    forces = {r[0]: r[3] for r in rows}
    one = cross_validate(table, "random-exp", folds=5, k=1, seed=7).set_index("id")
    three = cross_validate(table, "random-exp", folds=5, k=3, seed=7).set_index("id")
    for split in kfold_splits(list(forces), 5, 7):
        pool_forces = [forces[i] for i in split["pool"]]
        for query in split["query"]:
            assert one.loc[query, "predicted_force_n"] in pool_forces
            total = three.loc[query, "predicted_force_n"] * 3
            # a sum of three distinct powers of two has exactly three bits set, all of them in the fold's pool
            assert total == int(total) and bin(int(total)).count("1") == 3
            assert all(2 ** b in pool_forces for b in range(10) if int(total) >> b & 1)


def test_evaluate_baselines_rows_and_per_category() -> None:
    rows = [(f"o{i}", ("cuboid", "odd")[i % 2], 20.0 * i + 5, 0.25 * (i + 1), f"thing {i}") for i in range(12)]
    scores = evaluate_baselines(pool_table(rows), "all", folds=3, k=2, seed=0, per_category=True)
    assert list(scores.columns) == SCORE_COLUMNS
    overall = scores[scores["category"] == "all"]
    assert list(overall["method"]) == ["median", "exp-force-avg", "random-exp", "mass-regression", "mass-knn"]
    assert (overall["n"] == 12).all()
    shares = overall[["appropriate_pct", "overestimate_pct", "insufficient_pct"]].sum(axis=1)
    assert np.allclose(shares, 100.0)
    assert len(scores) == 5 + 5 * 2 and set(scores["category"]) == {"all", "cuboid", "odd"}
    only = evaluate_baselines(pool_table(rows), ["median", "mass-regression"], folds=3)
    assert list(only["method"]) == ["median", "mass-regression"]


def test_baseline_errors() -> None:
    table = pool_table(SMALL)
    with pytest.raises(ConfigurationError, match="unknown baseline 'nearest'; the baselines are median, "):
        cross_validate(table, "nearest")
    with pytest.raises(ConfigurationError, match="--folds 5 needs at least 5 objects with an F\\*; the pool has 3"):
        cross_validate(table, "median", folds=5)
    with pytest.raises(ConfigurationError, match="--folds must be a whole number >= 2"):
        cross_validate(table, "median", folds=1)
    with pytest.raises(ConfigurationError, match="k .* must be an integer >= 1"):
        cross_validate(table, "exp-force-avg", folds=3, k=0)
    with pytest.raises(PoolError, match="no measured objects"):
        evaluate_baselines(pool_table([]))
    unweighed = pool_table(SMALL)
    unweighed.loc[0, "mass_g"] = None
    with pytest.raises(ConfigurationError, match="mass-regression needs every object's mass_g; egg has none"):
        cross_validate(unweighed, "mass-regression", folds=3)
    with pytest.raises(ConfigurationError, match="mass-knn needs every object's mass_g; egg has none"):
        cross_validate(unweighed, "mass-knn", folds=3)


def test_write_scores_csv_round_trips(tmp_path: Path) -> None:
    scores = evaluate_baselines(pool_table(SMALL), "median", folds=3)
    path = evaluation.write_scores_csv(scores, tmp_path / "deep" / "scores.csv")
    back = pd.read_csv(path)
    assert list(back.columns) == SCORE_COLUMNS
    assert back.loc[0, "mae_n"] == pytest.approx(scores.loc[0, "mae_n"], abs=1e-4)


# -- the published pool ------------------------------------------------------------------------------------------
def test_on_the_published_pool_the_best_baseline_beats_the_papers_best_vlm(
        tmp_path: Path, published_pool_files: tuple[Path, Path]) -> None:
    csv_path, images = published_pool_files
    import_expforce_csv(tmp_path / "pool", csv_path, images_dir=images)
    table = load_pool_table(tmp_path / "pool")
    assert len(table) == 129
    scores = evaluate_baselines(table, "all", folds=5, k=7, seed=0).set_index("method")["mae_n"]
    # The known figures of the simple baselines (median 0.88 N, the name kNN 0.65 N) ...
    assert scores["median"] == pytest.approx(0.88, abs=0.01)
    assert scores["exp-force-avg"] == pytest.approx(0.65, abs=0.02)
    # ... and the mass baselines below the bar of 0.42 N (the paper's best VLM: 0.43 N).
    assert scores["mass-regression"] == pytest.approx(0.41, abs=0.005)
    assert scores["mass-knn"] == pytest.approx(0.38, abs=0.01)
    assert scores.min() <= 0.42


@settings(max_examples=300, deadline=None)
@given(
    rows=st.integers(1, 6), width=st.integers(1, 40), count=st.integers(1, 45), levels=st.integers(1, 5),
    seed=st.integers(0, 2**32 - 1),
)
def test_top_k_is_the_head_of_a_stable_sort(rows: int, width: int, count: int, levels: int, seed: int) -> None:
    # Few distinct values, so that ties (at the cut above all) are the rule, as with texts that share no term.
    values = np.random.default_rng(seed).integers(0, levels, size=(rows, width)).astype(float) / levels
    expected = np.argsort(-values, axis=1, kind="stable")[:, :count]
    assert np.array_equal(top_k_stable(values, count), expected)
