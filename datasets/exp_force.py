"""Exp-Force against a pool: describe objects with a vision-language model, retrieve the experiences most like a
query, and ask the model for the query's minimum grip force with those experiences as in-context examples.

- :func:`objects_to_describe` and :func:`describe_pool_objects`: the descriptor step for objects already in the
  pool (``collect pool describe --auto``); each description is added to the pool's description history with the
  model, the prompt version and the time.
- :func:`predict_force`: one query (an image, an optional name and mass) against the pool (``collect predict``).
- :func:`exp_force_method`: the same predictor as a cross-validation method (``collect evaluate --method
  exp-force``), scored with the baselines' folds and metrics.

Retrieval is offline by default (the TF-IDF of name and description that the exp-force-avg baseline uses), or an
OpenAI-compatible embeddings endpoint's cosine similarity. Every model answer is cached under the pool.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from forcepool.datasets.descriptions import DescriptionEntry, add_descriptions
from forcepool.datasets.evaluation import Baseline, nearest_experiences, object_text, top_k_stable
from forcepool.datasets.vlm_client import CACHE_DIR, AnswerCache, VlmEndpoint
from forcepool.datasets.vlm_prompts import Experience, ForceAnswer, Prompt, parse_force_answer
from forcepool.protocols.errors import ConfigurationError

if TYPE_CHECKING:
    import openai
    import pandas as pd

__all__ = ["ExpForce", "Prediction", "describe_pool_objects", "exp_force_method", "objects_to_describe",
           "predict_force"]


@dataclass
class ExpForce:
    """What the predictor needs: the model to ask, the prompt, the cache of answers (under the pool), and an
    embeddings endpoint for retrieval (None: the offline TF-IDF)."""

    endpoint: VlmEndpoint
    prompt: Prompt
    cache: AnswerCache
    embeddings: VlmEndpoint | None = None
    _client: openai.OpenAI | None = field(default=None, repr=False)
    _embeddings_client: openai.OpenAI | None = field(default=None, repr=False)

    @classmethod
    def for_pool(cls, pool_root: Path, endpoint: VlmEndpoint, prompt: Prompt,
                 embeddings: VlmEndpoint | None = None) -> ExpForce:
        """The predictor with its answers cached in the pool (``<pool>/.vlm-cache``)."""
        return cls(endpoint, prompt, AnswerCache(Path(pool_root) / CACHE_DIR), embeddings)

    def chat(self, messages: list[dict[str, Any]]) -> str:
        """The model's (cached) answer; one client for every request."""
        if self._client is None:
            self._client = self.endpoint.client()
        return self.endpoint.chat(messages, self.cache, prompt_version=self.prompt.version, client=self._client)

    def describe(self, image: Path) -> str:
        """The grasp-relevant description of the object in image."""
        return self.chat(self.prompt.describe_messages(image)).strip()

    def nearest(self, pool: pd.DataFrame, queries: pd.DataFrame, k: int) -> np.ndarray:
        """The positions in pool of each query's k most similar experiences by name and description."""
        if self.embeddings is None:
            return nearest_experiences(pool, queries, k)
        if self._embeddings_client is None:
            self._embeddings_client = self.embeddings.client()
        pool_texts = [object_text(row) for row in pool.itertuples(index=False)]
        query_texts = [object_text(row) for row in queries.itertuples(index=False)]
        vectors = self.embeddings.embed([*pool_texts, *query_texts], self.cache, client=self._embeddings_client)
        similarity = vectors[len(pool_texts):] @ vectors[:len(pool_texts)].T
        return top_k_stable(similarity, min(k, len(pool)))

    def answer(self, experiences: Sequence[Experience], query: Experience) -> ForceAnswer:
        """The model's F* of the query given the experiences."""
        return parse_force_answer(self.chat(self.prompt.predict_messages(experiences, query)), self.endpoint.model)


def _experience(row: Any) -> Experience:
    """A pool table row as an experience (its mass the rig's measured one where the table has it)."""
    image = getattr(row, "image_path", None)
    measured_g = getattr(row, "mass_g_measured", None)
    usable = isinstance(measured_g, float | int) and math.isfinite(measured_g) and measured_g > 0
    mass_g = measured_g if usable else getattr(row, "mass_g", None)
    return Experience(object_id=str(row.id), name=str(row.name or row.id),
                      mass_g=None if mass_g is None or not math.isfinite(float(mass_g)) else float(mass_g),
                      description=str(row.description or ""), image=Path(image) if isinstance(image, str) else None,
                      f_star_n=float(row.f_star_n) if row.f_star_n is not None else math.nan)


# -- the descriptor step ------------------------------------------------------------------------------------------
def objects_to_describe(pool_root: Path, object_ids: Sequence[str] = ()) -> list[tuple[str, Path]]:
    """The (id, pre-grasp image) of each object to describe: the ids given (each must be measured and have an
    image, else a ConfigurationError), or every measured object that has an image."""
    from forcepool.datasets.pool_table import load_pool_table

    table = load_pool_table(Path(pool_root)).set_index("id", drop=False)
    if object_ids:
        unknown = [i for i in object_ids if i not in table.index]
        if unknown:
            raise ConfigurationError(f"no measured object {unknown[0]!r} in {pool_root}: only measured or imported "
                                     "objects can be described")
        chosen = table.loc[list(dict.fromkeys(object_ids))]
        blind = [str(i) for i, image in zip(chosen["id"], chosen["image_path"], strict=True) if image is None]
        if blind:
            raise ConfigurationError(f"{blind[0]} has no pre-grasp image in {pool_root} to describe it from")
    else:
        chosen = table[table["image_path"].notna()]
        if chosen.empty:
            raise ConfigurationError(f"no measured object with a pre-grasp image in {pool_root} to describe")
    return [(str(i), Path(image)) for i, image in zip(chosen["id"], chosen["image_path"], strict=True)]


def describe_pool_objects(pool_root: Path, predictor: ExpForce, objects: Sequence[tuple[str, Path]],
                          on_done: Callable[[str], None] | None = None) -> list[DescriptionEntry]:
    """Describe objects of the pool (from :func:`objects_to_describe`) from their pre-grasp images with the model,
    and add the descriptions to the history in one batch (origin ``vlm``, with the model and the prompt version),
    once every object is described. on_done is called with each object's id once it is (a progress bar)."""
    items: list[tuple[str, str]] = []
    for object_id, image in objects:
        items.append((object_id, predictor.describe(image)))
        if on_done is not None:
            on_done(object_id)
    return add_descriptions(pool_root, items, origin="vlm", model=predictor.endpoint.model,
                            prompt_version=predictor.prompt.version)


# -- one query ----------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Prediction:
    """Exp-Force's answer for one query: the predicted force F-hat in N, the model's reasoning, the query's
    description, and the retrieved experiences (most similar first)."""

    force_n: float
    reasoning: str
    description: str
    neighbours: list[Experience]


def predict_force(pool_table: pd.DataFrame, predictor: ExpForce, image: Path, *, name: str | None = None,
                  mass_g: float | None = None, description: str | None = None, k: int = 7) -> Prediction:
    """Predict the minimum grip force of the object in image against the pool's measured experiences: describe it
    (unless description is given), retrieve the k nearest by name and description, ask the model."""
    import pandas as pd

    if pool_table.empty:
        raise ConfigurationError("the pool has no measured objects (no F*) to predict from")
    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        raise ConfigurationError(f"k (experiences per prediction) must be an integer >= 1, got {k!r}")
    image = Path(image)
    if not image.is_file():
        raise ConfigurationError(f"{image}: no such image")
    text = description if description is not None else predictor.describe(image)
    query = Experience(object_id="query", name=name or "the new object", mass_g=mass_g, description=text,
                       image=image, f_star_n=math.nan)
    pool = pool_table.sort_values("id").reset_index(drop=True)
    queries = pd.DataFrame([{"id": "query", "name": name or "", "description": text}])
    neighbours = [_experience(row) for row in pool.iloc[predictor.nearest(pool, queries, k)[0]].itertuples()]
    answer = predictor.answer(neighbours, query)
    return Prediction(force_n=answer.force_n, reasoning=answer.reasoning, description=text, neighbours=neighbours)


# -- cross-validation ---------------------------------------------------------------------------------------------
def exp_force_method(predictor: ExpForce, on_done: Callable[[str], None] | None = None) -> Baseline:
    """Exp-Force as a cross-validation method (see forcepool.datasets.evaluation.cross_validate): each query is
    its pool row's image, name, mass and description, predicted from the k nearest experiences of the fold's
    pool. on_done is called with each query's id (a progress bar)."""

    def predict(pool: pd.DataFrame, queries: pd.DataFrame, k: int, rng: np.random.Generator) -> np.ndarray:
        nearest = predictor.nearest(pool, queries, k)
        experiences = [_experience(row) for row in pool.itertuples(index=False)]
        forces = np.empty(len(queries))
        for index, row in enumerate(queries.itertuples(index=False)):
            query = _experience(row)  # its F* is never shown to the model
            forces[index] = predictor.answer([experiences[i] for i in nearest[index]], query).force_n
            if on_done is not None:
                on_done(query.object_id)
        return forces

    return predict
