"""The evaluation harness: score grasp-force predictions against a pool's F*, offline, the way the Exp-Force paper does.

Two uses:

- Score a predictor's output: a CSV of ``id,predicted_force_n`` (one row per object of the pool) is compared with
  each object's measured F* (:func:`read_predictions`, :func:`evaluate_predictions`).
- Score the built-in baselines under K-fold cross-validation (:func:`cross_validate`, :func:`evaluate_baselines`):
  every object is a query exactly once, predicted from the experiences of the other folds only. The folds are the
  export's (:func:`forcepool.datasets.export.kfold_splits`, re-exported here), so the splits `collect export
  --folds K --seed N` writes are the ones `collect evaluate --folds K --seed N` scores.

Metrics (:func:`score`): MAE and RMSE in newtons, and the shares of Appropriate, Overestimate and Insufficient
predictions. Those three outcomes are the Exp-Force paper's real-world judgement of a commanded force, applied
offline against the measured F* (:func:`judge_force`):

- **Insufficient** when the predicted force is below F* (on the rig the grasp would not hold),
- **Overestimate** when it is above 3 x F* or above F* + 4 N (it holds, with more force than needed),
- **Appropriate** otherwise (F* <= predicted <= min(3 F*, F* + 4 N)).

Comparisons allow 1e-9 N of floating-point error, so a prediction equal to F* (or to a bound) up to rounding counts
as equal.

Baselines (:data:`BASELINES`):

- ``median``: the median F* of the fold's pool, whatever the query.
- ``exp-force-avg``: the mean F* of the k experiences most similar to the query by cosine similarity of a TF-IDF
  embedding of name and description (word 1-2-grams and character 3-5-grams, computed with scipy: offline, nothing
  to download). This is Exp-Force's retrieval step without the vision-language model.
- ``random-exp``: the mean F* of k experiences drawn at random from the fold's pool.
- ``mass-regression``: a power law F* = c mass_g^a, a least-squares line on a log-log scale fitted on the fold's
  pool (:class:`PowerLaw`). F* grows less than linearly with mass (heavier objects tend to be grippier), which a
  straight line misses.
- ``mass-knn``: the power law's force at the query's mass, corrected by the k textually nearest experiences' mean
  log deviation from the law (name and description neighbours combined with mass).

Both mass baselines take an object's measured mass (``mass_g_measured``) where the pool table has it, else the
catalog's ``mass_g``.

This module is data only: it imports nothing of drivers, sim or collector.
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from scipy import sparse

from forcepool.datasets.csv_rows import read_csv_table
from forcepool.datasets.export import kfold_splits
from forcepool.protocols.errors import ConfigurationError, PoolError

if TYPE_CHECKING:  # pandas costs a third of a second to import
    import pandas as pd

__all__ = [
    "BASELINES",
    "Baseline",
    "INSUFFICIENT",
    "OVERESTIMATE",
    "APPROPRIATE",
    "OUTCOMES",
    "SCORE_COLUMNS",
    "PowerLaw",
    "Scores",
    "TfidfEmbedder",
    "cross_validate",
    "evaluate_baselines",
    "evaluate_predictions",
    "judge_force",
    "kfold_splits",
    "nearest_experiences",
    "object_text",
    "read_predictions",
    "score",
    "top_k_stable",
    "write_scores_csv",
]

INSUFFICIENT = "insufficient"
OVERESTIMATE = "overestimate"
APPROPRIATE = "appropriate"
#: The paper's three outcomes of a commanded force, in the order its tables give them.
OUTCOMES: tuple[str, ...] = (APPROPRIATE, OVERESTIMATE, INSUFFICIENT)
#: Overestimate above this multiple of F* ...
OVERESTIMATE_FACTOR = 3.0
#: ... or above F* plus this margin in newtons.
OVERESTIMATE_MARGIN_N = 4.0
_TOLERANCE_N = 1e-9
#: Columns of a scores table (one row per method and category), as printed and written to CSV.
SCORE_COLUMNS = ["method", "category", "n", "mae_n", "rmse_n", "appropriate_pct", "overestimate_pct",
                 "insufficient_pct"]
PREDICTION_COLUMNS = ("id", "predicted_force_n")
ALL_CATEGORIES = "all"


# -- the paper's judgement and the metrics ------------------------------------------------------------------------
def judge_force(predicted_force_n: float, f_star_n: float) -> str:
    """The paper's outcome of commanding predicted_force_n to an object of minimum grasp force f_star_n.

    "insufficient" when predicted < F*; "overestimate" when predicted > 3 F* or predicted > F* + 4 N; otherwise
    "appropriate". Equality (within 1e-9 N) counts as not exceeding: predicted == F* is appropriate, and so is
    predicted == 3 F* when 3 F* <= F* + 4 N.
    """
    predicted = float(predicted_force_n)
    f_star = float(f_star_n)
    if predicted < f_star - _TOLERANCE_N:
        return INSUFFICIENT
    if (predicted > OVERESTIMATE_FACTOR * f_star + _TOLERANCE_N
            or predicted > f_star + OVERESTIMATE_MARGIN_N + _TOLERANCE_N):
        return OVERESTIMATE
    return APPROPRIATE


@dataclass(frozen=True)
class Scores:
    """The metrics of a set of predictions: n predictions; MAE and RMSE in newtons; each outcome's share in percent."""

    n: int
    mae_n: float
    rmse_n: float
    appropriate_pct: float
    overestimate_pct: float
    insufficient_pct: float

    def row(self, method: str, category: str = ALL_CATEGORIES) -> dict[str, object]:
        """As one row of a scores table (see SCORE_COLUMNS)."""
        return {"method": method, "category": category, "n": self.n, "mae_n": self.mae_n, "rmse_n": self.rmse_n,
                "appropriate_pct": self.appropriate_pct, "overestimate_pct": self.overestimate_pct,
                "insufficient_pct": self.insufficient_pct}


def score(predicted_force_n: Sequence[float] | np.ndarray, f_star_n: Sequence[float] | np.ndarray) -> Scores:
    """Score predictions against the measured F* of the same objects (same order): MAE, RMSE, outcome shares."""
    predicted = np.asarray(predicted_force_n, dtype=float)
    truth = np.asarray(f_star_n, dtype=float)
    if predicted.shape != truth.shape or predicted.ndim != 1:
        raise ConfigurationError(f"predictions and F* must be two lists of one length, got shapes "
                                 f"{predicted.shape} and {truth.shape}")
    if predicted.size == 0:
        raise ConfigurationError("nothing to score: no predictions")
    error = predicted - truth
    outcomes = [judge_force(p, f) for p, f in zip(predicted, truth, strict=True)]
    n = len(outcomes)

    def pct(outcome: str) -> float:
        return 100.0 * outcomes.count(outcome) / n

    return Scores(n=n, mae_n=float(np.mean(np.abs(error))), rmse_n=float(np.sqrt(np.mean(error ** 2))),
                  appropriate_pct=pct(APPROPRIATE), overestimate_pct=pct(OVERESTIMATE),
                  insufficient_pct=pct(INSUFFICIENT))


def _measured_table(pool_table: pd.DataFrame) -> pd.DataFrame:
    if pool_table.empty:
        raise PoolError("the pool has no measured objects (no F*) to evaluate against")
    table = pool_table.sort_values("id").reset_index(drop=True)
    table["category"] = table["category"].fillna("uncategorised").astype(str)
    return table


def _category_order(categories: Sequence[str]) -> list[str]:
    from forcepool.datasets.catalog import CATEGORIES

    present = set(categories)
    return [c for c in CATEGORIES if c in present] + sorted(present - set(CATEGORIES))


def _scores_table(method: str, scored: pd.DataFrame, per_category: bool) -> list[dict[str, object]]:
    rows = [score(scored["predicted_force_n"], scored["f_star_n"]).row(method)]
    if per_category:
        for category in _category_order(list(scored["category"])):
            part = scored[scored["category"] == category]
            rows.append(score(part["predicted_force_n"], part["f_star_n"]).row(method, category))
    return rows


# -- predictions from a file --------------------------------------------------------------------------------------
def read_predictions(path: Path) -> pd.DataFrame:
    """Read a predictions CSV: a header with columns ``id`` and ``predicted_force_n`` (others are ignored), then one
    row per object. Returns a DataFrame with columns id, predicted_force_n (N) and line (the file's line number).

    Raises ConfigurationError naming the file and line (``FILE:LINE: ...``, as the import's errors) for a missing
    file or column, an empty id, a value that is not a finite non-negative number, or an id given twice.
    """
    import pandas as pd

    path = Path(path)
    header, table = read_csv_table(path, PREDICTION_COLUMNS, "predictions file")
    id_at, force_at = header.index("id"), header.index("predicted_force_n")
    rows: list[tuple[str, float, int]] = []
    first_line: dict[str, int] = {}
    for line_number, cells, _values in table:
        where = f"{path}:{line_number}"
        if len(cells) <= max(id_at, force_at):
            raise ConfigurationError(f"{where}: {len(cells)} field(s), expected at least {len(header)}")
        object_id = cells[id_at].strip()
        if not object_id:
            raise ConfigurationError(f"{where}: empty id")
        raw = cells[force_at].strip()
        try:
            force_n = float(raw)
        except ValueError:
            raise ConfigurationError(f"{where}: predicted_force_n {raw!r} of {object_id!r} is not a number") from None
        if not math.isfinite(force_n) or force_n < 0:
            raise ConfigurationError(f"{where}: predicted_force_n of {object_id!r} must be a finite force >= 0 N, "
                                     f"got {raw}")
        if object_id in first_line:
            raise ConfigurationError(f"{where}: {object_id!r} is predicted twice (first on line "
                                     f"{first_line[object_id]})")
        first_line[object_id] = line_number
        rows.append((object_id, force_n, line_number))
    if not rows:
        raise ConfigurationError(f"{path}: no predictions after the header")
    return pd.DataFrame(rows, columns=["id", "predicted_force_n", "line"])


def evaluate_predictions(predictions: pd.DataFrame, pool_table: pd.DataFrame, method: str = "predictions",
                         source: str = "predictions") -> pd.DataFrame:
    """Score predictions (from :func:`read_predictions`) against the pool table (from load_pool_table).

    Every prediction must name a measured object of the pool and every measured object must have a prediction;
    otherwise ConfigurationError naming the line (or the objects without one). source names the predictions in
    those messages (usually the file). Returns the scores table (SCORE_COLUMNS): the row of all objects, then one
    row per category.
    """
    table = _measured_table(pool_table)
    known = set(table["id"])
    for row in predictions.itertuples(index=False):
        if row.id not in known:
            where = f"{source}:{row.line}" if "line" in predictions.columns else source
            raise ConfigurationError(f"{where}: {row.id!r} is not a measured object of the pool "
                                     f"({len(known)} objects have an F*)")
    absent = sorted(known - set(predictions["id"]))
    if absent:
        shown = ", ".join(absent[:10]) + (f" and {len(absent) - 10} more" if len(absent) > 10 else "")
        raise ConfigurationError(f"{source}: no prediction for {len(absent)} measured object(s) of the pool: {shown}")
    scored = table.merge(predictions[["id", "predicted_force_n"]], on="id", how="inner")
    import pandas as pd

    return pd.DataFrame(_scores_table(method, scored, per_category=True), columns=SCORE_COLUMNS)


# -- cross-validation ---------------------------------------------------------------------------------------------
def _folds(ids: Sequence[str], folds: int, seed: int) -> list[dict[str, list[str]]]:
    """The export's K-fold split of the measured ids (so `collect export --folds K --seed N` writes the folds that
    `collect evaluate --folds K --seed N` scores), with the evaluation's own message for too few objects."""
    if isinstance(folds, int) and not isinstance(folds, bool) and folds > len(ids):
        raise ConfigurationError(f"--folds {folds} needs at least {folds} objects with an F*; the pool has "
                                 f"{len(ids)}")
    return kfold_splits(ids, folds, seed)


#: Queries scored at once by the kNN baselines: bounds the dense similarity block (chunk x pool floats).
_QUERY_CHUNK = 256


# -- the text embedding -------------------------------------------------------------------------------------------
_WORD_RE = re.compile(r"[a-z0-9]+")


def _word_features(text: str) -> list[str]:
    words = _WORD_RE.findall(text.lower())
    return words + [f"{a} {b}" for a, b in zip(words, words[1:], strict=False)]


def _char_features(text: str) -> list[str]:
    out: list[str] = []
    for word in _WORD_RE.findall(text.lower()):
        padded = f" {word} "
        for n in (3, 4, 5):
            out.extend(padded[i:i + n] for i in range(max(1, len(padded) - n + 1)))
    return out


class TfidfEmbedder:
    """A TF-IDF embedding of short texts in numpy: word 1-2-grams and character 3-5-grams (within words), each
    block with smoothed IDF and sublinear term frequency, L2-normalised, then concatenated and scaled so that a
    text's vector has unit length. The dot product of two embeddings is their cosine similarity.

    Fitted on the experiences' texts; a query's terms that none of them has are ignored.
    """

    _ANALYZERS: tuple[Callable[[str], list[str]], ...] = (_word_features, _char_features)

    def __init__(self, texts: Sequence[str]) -> None:
        self.vocabularies: list[dict[str, int]] = []
        self.idfs: list[np.ndarray] = []
        # Each fitted text's terms, by analyzer, kept for embed_fitted: analyzing is most of an embedding's cost.
        self._fitted_terms: list[list[list[str]]] = []
        n_docs = len(texts)
        for analyze in self._ANALYZERS:
            vocabulary: dict[str, int] = {}
            document_frequency: list[int] = []
            terms_by_text = [analyze(text) for text in texts]
            for terms in terms_by_text:
                for term in set(terms):
                    if term not in vocabulary:
                        vocabulary[term] = len(vocabulary)
                        document_frequency.append(0)
                    document_frequency[vocabulary[term]] += 1
            self.vocabularies.append(vocabulary)
            self.idfs.append(np.log((1 + n_docs) / (1 + np.asarray(document_frequency, dtype=float))) + 1.0)
            self._fitted_terms.append(terms_by_text)

    def embed(self, texts: Sequence[str]) -> np.ndarray:
        """The (len(texts), dim) matrix of unit-length embeddings (a row of zeros for a text with no known term)."""
        dense: np.ndarray = self.embed_sparse(texts).toarray()
        return dense

    def embed_sparse(self, texts: Sequence[str]) -> sparse.csr_array:
        """:meth:`embed` as a sparse matrix: a text has a few dozen terms of a vocabulary that grows with the pool,
        so the dense matrix of a 10,000-object pool would take gigabytes."""
        return self._embed([[analyze(text) for text in texts] for analyze in self._ANALYZERS])

    def embed_fitted(self) -> sparse.csr_array:
        """:meth:`embed_sparse` of the texts the embedder was fitted on, without analyzing them again."""
        return self._embed(self._fitted_terms)

    def _embed(self, terms_by_analyzer: list[list[list[str]]]) -> sparse.csr_array:
        blocks = []
        for terms_by_text, vocabulary, idf in zip(terms_by_analyzer, self.vocabularies, self.idfs, strict=True):
            rows: list[int] = []
            columns: list[int] = []
            counts: list[int] = []
            for row, terms in enumerate(terms_by_text):
                text_counts: dict[int, int] = {}
                for term in terms:
                    column = vocabulary.get(term)
                    if column is not None:
                        text_counts[column] = text_counts.get(column, 0) + 1
                rows += [row] * len(text_counts)
                columns += text_counts.keys()
                counts += text_counts.values()
            column_index = np.asarray(columns, dtype=np.int64)
            weights = (1.0 + np.log(np.asarray(counts, dtype=float))) * idf[column_index]
            block = sparse.csr_array((weights, (np.asarray(rows, dtype=np.int64), column_index)),
                                     shape=(len(terms_by_text), len(vocabulary)))
            norms = np.sqrt(np.asarray(block.multiply(block).sum(axis=1)).ravel())
            scale = np.divide(1.0, norms, out=np.zeros_like(norms), where=norms > 0)
            blocks.append(sparse.diags_array(scale) @ block)
        stacked: sparse.csr_array = sparse.hstack(blocks, format="csr") / math.sqrt(len(blocks))
        return stacked


def object_text(row: object) -> str:
    """The text an object is retrieved by: its name and description."""
    name = getattr(row, "name", None)
    description = getattr(row, "description", None)
    parts = [str(p) for p in (name, description) if isinstance(p, str) and p.strip()]
    return ". ".join(parts)


# -- baselines ----------------------------------------------------------------------------------------------------
#: A baseline: (pool of experiences, queries, k, random generator) -> predicted forces in N, one per query.
Baseline = Callable[["pd.DataFrame", "pd.DataFrame", int, np.random.Generator], np.ndarray]


def _median_baseline(pool: pd.DataFrame, queries: pd.DataFrame, k: int, rng: np.random.Generator) -> np.ndarray:
    return np.full(len(queries), float(np.median(pool["f_star_n"].to_numpy(dtype=float))))


def nearest_experiences(pool: pd.DataFrame, queries: pd.DataFrame, k: int) -> np.ndarray:
    """The (len(queries), min(k, len(pool))) positions in pool of each query's most similar experiences by the
    TF-IDF cosine similarity of name and description, most similar first (ties to the one that comes first).

    The answer is read-only: the same fold's answer is shared by every baseline that retrieves by text."""
    pool_texts = tuple(object_text(row) for row in pool.itertuples(index=False))
    query_texts = tuple(object_text(row) for row in queries.itertuples(index=False))
    return _text_neighbours(pool_texts, query_texts, min(k, len(pool)))


@functools.lru_cache(maxsize=8)  # a cross-validation's folds: exp-force-avg and mass-knn retrieve alike
def _text_neighbours(pool_texts: tuple[str, ...], query_texts: tuple[str, ...], count: int) -> np.ndarray:
    embedder = TfidfEmbedder(pool_texts)
    experiences = embedder.embed_fitted().T.tocsc()
    queries_embedded = embedder.embed_sparse(query_texts)
    nearest = np.empty((len(query_texts), count), dtype=np.int64)
    for start in range(0, len(query_texts), _QUERY_CHUNK):  # a chunk of the similarity matrix at a time
        similarity = (queries_embedded[start:start + _QUERY_CHUNK] @ experiences).toarray()
        nearest[start:start + _QUERY_CHUNK] = top_k_stable(similarity, count)
    nearest.flags.writeable = False
    return nearest


def top_k_stable(values: np.ndarray, count: int) -> np.ndarray:
    """Per row of values, the positions of its count largest values, largest first, ties to the lower position:
    the first count columns of a stable argsort of -values, found in time linear in the row's length (a whole
    sort of every row was most of an evaluation at 10,000 objects)."""
    rows, width = values.shape
    if count >= width:
        return np.argsort(-values, axis=1, kind="stable")[:, :count]
    kth = np.partition(values, width - count, axis=1)[:, width - count:width - count + 1]  # each row's count-th
    above = values > kth
    tied = values == kth
    wanted_ties = count - above.sum(axis=1, keepdims=True)  # the first of the ties, by position, fill the row
    chosen = above | (tied & (np.cumsum(tied, axis=1) <= wanted_ties))
    positions = np.nonzero(chosen)[1].reshape(rows, count)  # each row's chosen positions, in position order
    order = np.argsort(-np.take_along_axis(values, positions, axis=1), axis=1, kind="stable")
    chosen_positions: np.ndarray = np.take_along_axis(positions, order, axis=1)
    return chosen_positions


def _nearest_baseline(pool: pd.DataFrame, queries: pd.DataFrame, k: int, rng: np.random.Generator) -> np.ndarray:
    forces = pool["f_star_n"].to_numpy(dtype=float)
    means: np.ndarray = forces[nearest_experiences(pool, queries, k)].mean(axis=1)
    return means


def _random_baseline(pool: pd.DataFrame, queries: pd.DataFrame, k: int, rng: np.random.Generator) -> np.ndarray:
    forces = pool["f_star_n"].to_numpy(dtype=float)
    count = min(k, len(pool))
    return np.array([forces[rng.choice(len(forces), size=count, replace=False)].mean() for _ in range(len(queries))])


def _masses_g(table: pd.DataFrame) -> np.ndarray:
    """Each object's mass in g: the one weighed on the rig (``mass_g_measured``) where the table has it, else the
    catalog's (``mass_g``); NaN where neither is known."""
    catalog_g: np.ndarray = table["mass_g"].to_numpy(dtype=float)
    if "mass_g_measured" not in table.columns:
        return catalog_g
    measured_g = table["mass_g_measured"].to_numpy(dtype=float)
    mass_g: np.ndarray = np.where(np.isfinite(measured_g) & (measured_g > 0), measured_g, catalog_g)
    return mass_g


def _query_masses_g(queries: pd.DataFrame, baseline: str) -> np.ndarray:
    mass_g = _masses_g(queries)
    unweighed = queries["id"][~(np.isfinite(mass_g) & (mass_g > 0))].tolist()
    if unweighed:
        raise ConfigurationError(f"{baseline} needs every object's mass_g; {', '.join(unweighed)} has none")
    return mass_g


#: Forces below this are taken as this in the logarithm of the log-log fit (an F* of 0 N has none).
_LOG_FORCE_FLOOR_N = 0.01


@dataclass(frozen=True)
class PowerLaw:
    """F* = scale_n * mass_g ** exponent: a least-squares line through (log mass_g, log F*) of the experiences."""

    exponent: float
    scale_n: float

    @classmethod
    def fit(cls, pool: pd.DataFrame) -> PowerLaw:
        """Fit on the experiences with a known mass (a pool of one mass only gives the geometric mean F*)."""
        mass_g = _masses_g(pool)
        log_force = np.log(np.maximum(pool["f_star_n"].to_numpy(dtype=float), _LOG_FORCE_FLOOR_N))
        known = np.isfinite(mass_g) & (mass_g > 0)
        if np.unique(mass_g[known]).size < 2:  # no slope to fit
            return cls(0.0, float(np.exp(log_force[known].mean() if known.any() else log_force.mean())))
        design = np.column_stack([np.log(mass_g[known]), np.ones(int(known.sum()))])
        (exponent, log_scale), *_ = np.linalg.lstsq(design, log_force[known], rcond=None)
        return cls(float(exponent), float(np.exp(log_scale)))

    def force_n(self, mass_g: np.ndarray) -> np.ndarray:
        """The fitted force in N at each mass in g."""
        predicted: np.ndarray = self.scale_n * np.power(mass_g, self.exponent)
        return predicted


def _mass_regression_baseline(pool: pd.DataFrame, queries: pd.DataFrame, k: int,
                              rng: np.random.Generator) -> np.ndarray:
    return PowerLaw.fit(pool).force_n(_query_masses_g(queries, "mass-regression"))


def _mass_knn_baseline(pool: pd.DataFrame, queries: pd.DataFrame, k: int, rng: np.random.Generator) -> np.ndarray:
    """The power law's force at the query's mass, times the geometric mean of how far the k textually nearest
    experiences lie above or below the law: the neighbours say how grippy the kind of object is, the mass how
    heavy this one is. Equivalently, the geometric mean of the neighbours' F*, each carried to the query's mass
    along the law."""
    query_mass_g = _query_masses_g(queries, "mass-knn")
    law = PowerLaw.fit(pool)
    pool_mass_g = _masses_g(pool)
    known = np.isfinite(pool_mass_g) & (pool_mass_g > 0)
    forces = np.maximum(pool["f_star_n"].to_numpy(dtype=float), _LOG_FORCE_FLOOR_N)
    # An experience without a mass says nothing of its place against the law: it counts as on it.
    log_residual = np.zeros(len(pool))
    log_residual[known] = np.log(forces[known]) - np.log(law.force_n(pool_mass_g[known]))
    nearest = nearest_experiences(pool, queries, k)
    predicted: np.ndarray = law.force_n(query_mass_g) * np.exp(log_residual[nearest].mean(axis=1))
    return predicted


#: The built-in baselines by name (see the module docstring).
BASELINES: dict[str, Baseline] = {
    "median": _median_baseline,
    "exp-force-avg": _nearest_baseline,
    "random-exp": _random_baseline,
    "mass-regression": _mass_regression_baseline,
    "mass-knn": _mass_knn_baseline,
}


def _baseline(name: str | Baseline) -> Baseline:
    if callable(name):
        return name
    try:
        return BASELINES[name]
    except KeyError:
        raise ConfigurationError(f"unknown baseline {name!r}; the baselines are {', '.join(BASELINES)} "
                                 "(or all)") from None


def cross_validate(pool_table: pd.DataFrame, baseline: str | Baseline, folds: int = 5, k: int = 7,
                   seed: int = 0) -> pd.DataFrame:
    """Predict every measured object's force with a baseline (a name of BASELINES, or any function of that
    signature, such as Exp-Force's, forcepool.datasets.exp_force.exp_force_method) under K-fold cross-validation.

    Each object is predicted once, from the experiences of the other folds (the export's kfold_splits with folds
    and seed); k is the number of experiences exp-force-avg, random-exp and mass-knn draw on (fewer if the fold's
    pool is smaller). Deterministic for a seed. Returns one row per object: id, category, mass_g, f_star_n,
    predicted_force_n (N) and fold (0-based), sorted by id.
    """
    import pandas as pd

    predict = _baseline(baseline)
    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        raise ConfigurationError(f"k (experiences per prediction) must be an integer >= 1, got {k!r}")
    table = _measured_table(pool_table).set_index("id", drop=False)
    parts = []
    for fold, split in enumerate(_folds(list(table["id"]), folds, seed)):
        pool_ids, query_ids = split["pool"], split["query"]
        experiences = table.loc[pool_ids]
        queries = table.loc[query_ids]
        rng = np.random.default_rng([seed, fold])
        predicted = np.asarray(predict(experiences, queries, k, rng), dtype=float)
        parts.append(pd.DataFrame({"id": query_ids, "category": queries["category"].to_numpy(),
                                   "mass_g": queries["mass_g"].to_numpy(dtype=float),
                                   "f_star_n": queries["f_star_n"].to_numpy(dtype=float),
                                   "predicted_force_n": predicted, "fold": fold}))
    return pd.concat(parts, ignore_index=True).sort_values("id").reset_index(drop=True)


def evaluate_baselines(pool_table: pd.DataFrame, baselines: Sequence[str] | str = "all", folds: int = 5, k: int = 7,
                       seed: int = 0, per_category: bool = False,
                       methods: Mapping[str, Baseline] | None = None) -> pd.DataFrame:
    """Score baselines under K-fold cross-validation (see :func:`cross_validate`).

    baselines is a name, a list of names, or "all" (an empty list: none). methods are further methods by name
    (Exp-Force's), scored after the baselines with the same folds. Returns the scores table (SCORE_COLUMNS), one
    row per method over all objects (the paper's table), followed by per-category rows when per_category is set.
    """
    import pandas as pd

    names: list[str | Baseline] = list(BASELINES) if baselines == "all" else [baselines] if isinstance(
        baselines, str) else list(baselines)
    labels = [str(name) for name in names] + list(methods or {})
    rows: list[dict[str, object]] = []
    category_rows: list[dict[str, object]] = []
    for label, name in zip(labels, [*names, *(methods or {}).values()], strict=True):
        predicted = cross_validate(pool_table, name, folds=folds, k=k, seed=seed)
        method_rows = _scores_table(label, predicted, per_category=per_category)
        rows.append(method_rows[0])
        category_rows.extend(method_rows[1:])
    return pd.DataFrame(rows + category_rows, columns=SCORE_COLUMNS)


def write_scores_csv(scores: pd.DataFrame, path: Path) -> Path:
    """Write a scores table as CSV (SCORE_COLUMNS; forces in N to 4 decimals, shares in percent to 2)."""
    path = Path(path)
    out = scores.copy()
    out[["mae_n", "rmse_n"]] = out[["mae_n", "rmse_n"]].round(4)
    out[["appropriate_pct", "overestimate_pct", "insufficient_pct"]] = out[
        ["appropriate_pct", "overestimate_pct", "insufficient_pct"]].round(2)
    try:
        if path.parent != Path(""):
            path.parent.mkdir(parents=True, exist_ok=True)
        out.to_csv(path, index=False, columns=SCORE_COLUMNS)
    except OSError as exc:
        raise ConfigurationError(f"{path}: cannot write the scores CSV: {exc}") from None
    return path
