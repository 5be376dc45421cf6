"""`collect report`, `collect log plot`, `collect evaluate` and `collect predict`: what a pool and its logs show, how
well a force predictor (or a baseline) does against the pool's F*, and Exp-Force's prediction for a new object.

report_command, evaluate_command and predict_command are plain functions and log_app a group, named in
forcepool.collector.cli's COMMANDS.

The work is done in forcepool.datasets.report, .log_plot and .evaluation, which import matplotlib and pandas only
when a command runs, so that `collect` starts fast.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Optional

import typer
from rich.table import Table

from forcepool.collector.cli.exit_codes import EXIT_OK
from forcepool.collector.cli.support import exits_cleanly, out_console
from forcepool.collector.cli.vlm import (
    ApiKeyOption,
    BaseUrlOption,
    MaxRetriesOption,
    ModelOption,
    PromptOption,
    TimeoutOption,
)
from forcepool.protocols.errors import ConfigurationError

if TYPE_CHECKING:
    import pandas as pd

    from forcepool.datasets.exp_force import ExpForce

__all__ = ["evaluate_command", "log_app", "log_plot_command", "predict_command", "report_command"]

log_app = typer.Typer(help="The trial logs (MCAP, one per trial).", no_args_is_help=True)

_out = out_console

_PoolOption = typer.Option(Path("pool"), "--pool", help="The pool directory.")
_JsonOption = typer.Option(False, "--json", help="Print one JSON object on stdout and nothing else there.")


def _print_json(data: Any) -> None:
    sys.stdout.write(json.dumps(data, indent=2, default=str) + "\n")


def _number(value: Any, digits: int = 2) -> str:
    if isinstance(value, float) and math.isnan(value):
        return "-"
    return f"{value:.{digits}f}" if isinstance(value, float) else str(value)


def _records(frame: pd.DataFrame) -> list[dict[str, Any]]:
    """A DataFrame's rows as plain JSON data (NaN as null)."""
    return [{k: (None if isinstance(v, float) and math.isnan(v) else v.item() if hasattr(v, "item") else v)
             for k, v in row.items()} for row in frame.to_dict(orient="records")]


# -- collect report -----------------------------------------------------------------------------------------------
@exits_cleanly
def report_command(
    pool: Path = _PoolOption,
    out: Path = typer.Option(..., "--out", help="The directory to write the figures and tables into."),
    json_output: bool = _JsonOption,
) -> int:
    """Write the pool's report: PNG figures (F* against mass with lines of constant friction coefficient, F* per
    category, the spread of each object's trial forces) and the table per category as CSV and markdown.

    The table (count, F* range, failures of the automatic protocol, teleoperation share) is also printed.
    """
    from forcepool.datasets.report import write_report

    report = write_report(pool, out)
    if json_output:
        _print_json({"out": str(report.out_dir), "figures": {k: str(v) for k, v in report.figures.items()},
                     "files": {k: str(v) for k, v in report.files.items()},
                     "categories": _records(report.categories)})
        return EXIT_OK
    table = Table(title=f"pool {pool}/ per category (forces in N)", show_edge=False, pad_edge=False)
    for index, heading in enumerate(("category", "objects", "measured", "F* range", "failures", "pending",
                                     "teleop %")):
        table.add_column(heading, justify="left" if index == 0 else "right", no_wrap=True)
    for row in report.categories.itertuples(index=False):
        f_star_range = "-" if row.measured == 0 else f"{row.f_star_min_n:.2f}-{row.f_star_max_n:.2f}"
        table.add_row(row.category, str(row.objects), str(row.measured), f_star_range, str(row.failures),
                      str(row.pending), _number(row.teleop_pct, 0), style="bold" if row.category == "all" else None)
    _out.print(table)
    for path in [*report.figures.values(), *report.files.values()]:
        _out.print(f"wrote {path}", markup=False, highlight=False)
    return EXIT_OK


# -- collect log plot ---------------------------------------------------------------------------------------------
@exits_cleanly
def log_plot_command(
    log: Path = typer.Argument(..., help="The trial's MCAP log, e.g. pool/objects/ID/sessions/S/logs/trial-1.mcap."),
    out: Optional[Path] = typer.Option(
        None, "--out", help="The PNG to write (default: <object>-<session>-trial-<n>.png in the current directory)."
    ),
) -> int:
    """Draw one trial as a PNG: grasp force per finger, slip events, tightenings, gap and lift height against time."""
    from forcepool.datasets.log_plot import plot_trial_log

    path = plot_trial_log(log, out)
    _out.print(f"wrote {path}", markup=False, highlight=False)
    return EXIT_OK


log_app.command("plot")(log_plot_command)


# -- collect evaluate ---------------------------------------------------------------------------------------------
def _scores_table(scores: pd.DataFrame, title: str, first: str) -> Table:
    """A rich table of scores rows, labelled by their method or their category (first)."""
    table = Table(title=title, caption="MAE and RMSE in N; shares of the predictions in %", show_edge=False,
                  pad_edge=False)
    for index, heading in enumerate((first, "n", "MAE", "RMSE", "Appropriate", "Overestimate", "Insufficient")):
        table.add_column(heading, justify="left" if index == 0 else "right", no_wrap=True)
    for row in scores.itertuples(index=False):
        table.add_row(row.method if first == "method" else row.category, str(row.n), f"{row.mae_n:.3f}",
                      f"{row.rmse_n:.3f}", f"{row.appropriate_pct:.1f}", f"{row.overestimate_pct:.1f}",
                      f"{row.insufficient_pct:.1f}", style="bold" if first == "category" and row.category == "all"
                      else None)
    return table


def _exp_force(pool: Path, model: Optional[str], base_url: Optional[str], api_key: Optional[str], timeout_s: float,
               max_retries: int, prompt: Optional[Path], embeddings_model: Optional[str],
               embeddings_base_url: Optional[str]) -> ExpForce:
    """The Exp-Force predictor of the options, with its answers cached in the pool."""
    from forcepool.collector.cli.vlm import endpoint, prompt_file
    from forcepool.datasets.exp_force import ExpForce

    embeddings = None if embeddings_model is None else endpoint(
        embeddings_model, embeddings_base_url or base_url, api_key, timeout_s, max_retries)
    return ExpForce.for_pool(pool, endpoint(model, base_url, api_key, timeout_s, max_retries), prompt_file(prompt),
                             embeddings)


_EmbeddingsModelOption = typer.Option(
    None, "--embeddings-model", help="Retrieve by an OpenAI-compatible embeddings endpoint's model instead of the "
    "offline TF-IDF of name and description.")
_EmbeddingsUrlOption = typer.Option(None, "--embeddings-base-url",
                                    help="The embeddings endpoint, if not the chat one (--base-url).")
_METHODS = ("exp-force",)


def _score_baselines(pool: Path, baseline: Optional[str], method: Optional[str], folds: int, k: int, seed: int,
                     per_category: bool, predictor: Callable[[], ExpForce]) -> pd.DataFrame:
    from forcepool.collector.cli.vlm import progress
    from forcepool.datasets.evaluation import evaluate_baselines
    from forcepool.datasets.exp_force import exp_force_method
    from forcepool.datasets.pool_table import load_pool_table

    if method is not None and method not in _METHODS:
        raise ConfigurationError(f"unknown method {method!r}; the methods are {', '.join(_METHODS)}")
    table = load_pool_table(pool)
    if method is None:
        return evaluate_baselines(table, baseline or [], folds=folds, k=k, seed=seed, per_category=per_category)
    exp_force = predictor()
    with progress(len(table), f"{method}, {folds} folds") as advance:
        return evaluate_baselines(table, baseline or [], folds=folds, k=k, seed=seed, per_category=per_category,
                                  methods={method: exp_force_method(exp_force, on_done=advance)})


@exits_cleanly
def evaluate_command(
    predictions: Optional[Path] = typer.Option(
        None, "--predictions", help="A CSV with columns id,predicted_force_n (N), one row per measured object."
    ),
    baseline: Optional[str] = typer.Option(
        None, "--baseline",
        help="Score a built-in baseline under K-fold cross-validation: median, exp-force-avg, random-exp, "
        "mass-regression (log-log), mass-knn, or all.",
    ),
    method: Optional[str] = typer.Option(
        None, "--method", help="Cross-validate a predictor that asks a vision-language model: exp-force (with the "
        "same folds and metrics as the baselines; alone or beside --baseline)."),
    folds: int = typer.Option(5, "--folds", help="Cross-validation folds (baselines)."),
    k: int = typer.Option(7, "--k", help="Experiences per prediction (exp-force-avg, random-exp, mass-knn, "
                          "exp-force)."),
    seed: int = typer.Option(
        0, "--seed", min=0, help="Seed of the fold split and of random-exp (same seed, same scores)."
    ),
    per_category: bool = typer.Option(False, "--per-category", help="Also score baselines per category."),
    model: Optional[str] = ModelOption,
    base_url: Optional[str] = BaseUrlOption,
    api_key: Optional[str] = ApiKeyOption,
    timeout_s: float = TimeoutOption,
    max_retries: int = MaxRetriesOption,
    prompt: Optional[Path] = PromptOption,
    embeddings_model: Optional[str] = _EmbeddingsModelOption,
    embeddings_base_url: Optional[str] = _EmbeddingsUrlOption,
    pool: Path = _PoolOption,
    csv_out: Optional[Path] = typer.Option(None, "--csv", help="Also write the table as CSV to this file."),
    json_output: bool = _JsonOption,
) -> int:
    """Score grasp-force predictions against the pool's F*: MAE and RMSE, and the shares of Appropriate,
    Overestimate and Insufficient predictions by the paper's definition, applied offline.

    Insufficient: predicted < F*. Overestimate: predicted > 3 F* or > F* + 4 N. Appropriate: otherwise. With
    --predictions, scores a predictor's CSV overall and per category; with --baseline (and --method exp-force),
    scores built-in baselines (and Exp-Force against a model endpoint) under K-fold cross-validation (every object
    a query exactly once, never in its own fold's pool).
    """
    from forcepool.datasets.evaluation import evaluate_predictions, read_predictions, write_scores_csv
    from forcepool.datasets.pool_table import load_pool_table

    if (predictions is None) == (baseline is None and method is None):
        raise ConfigurationError("give either --predictions FILE or --baseline NAME / --method NAME (one of them)")
    if predictions is not None:
        predicted = read_predictions(predictions)  # the file's own errors first, before the pool is read
        scores = evaluate_predictions(predicted, load_pool_table(pool), method=predictions.name,
                                      source=str(predictions))
        title, first = f"{predictions} against pool {pool}/", "category"
    else:
        scores = _score_baselines(pool, baseline, method, folds, k, seed, per_category, lambda: _exp_force(
            pool, model, base_url, api_key, timeout_s, max_retries, prompt, embeddings_model, embeddings_base_url))
        what = "baselines" if method is None else method if baseline is None else f"baselines and {method}"
        title = f"{what} on pool {pool}/: {folds}-fold cross-validation, k = {k}, seed {seed}"
        first = "method"
    if csv_out is not None:
        write_scores_csv(scores, csv_out)
    if json_output:
        _print_json({"scores": _records(scores), "csv": str(csv_out) if csv_out else None})
        return EXIT_OK
    overall = scores[scores["category"] == "all"]
    _out.print(_scores_table(overall if first == "method" else scores, title, first))
    if first == "method" and per_category:
        for method_name, rows in scores[scores["category"] != "all"].groupby("method", sort=False):
            _out.print(_scores_table(rows, f"{method_name} per category", "category"))
    if csv_out is not None:
        _out.print(f"wrote {csv_out}", markup=False, highlight=False)
    return EXIT_OK


# -- collect predict ----------------------------------------------------------------------------------------------
@exits_cleanly
def predict_command(
    image: Path = typer.Option(..., "--image", help="The object's pre-grasp image (PNG or JPEG, top-down)."),
    name: Optional[str] = typer.Option(None, "--name", help="What the object is, if known (helps retrieval)."),
    mass_g: Optional[float] = typer.Option(None, "--mass-g", min=0.0, help="The object's mass in g, if known."),
    description: Optional[str] = typer.Option(
        None, "--description", help="The object's description (default: the model writes one from the image)."),
    k: int = typer.Option(7, "--k", min=1, help="Experiences retrieved and shown to the model."),
    model: Optional[str] = ModelOption,
    base_url: Optional[str] = BaseUrlOption,
    api_key: Optional[str] = ApiKeyOption,
    timeout_s: float = TimeoutOption,
    max_retries: int = MaxRetriesOption,
    prompt: Optional[Path] = PromptOption,
    embeddings_model: Optional[str] = _EmbeddingsModelOption,
    embeddings_base_url: Optional[str] = _EmbeddingsUrlOption,
    pool: Path = _PoolOption,
    json_output: bool = _JsonOption,
) -> int:
    """Predict an object's minimum grip force F-hat from one image with Exp-Force against the pool: the model
    describes it, the k most similar experiences are retrieved, and the model answers with them as examples.

    Prints F-hat, the retrieved experiences and the model's reasoning. Answers are cached in the pool.
    """
    from forcepool.datasets.exp_force import predict_force
    from forcepool.datasets.pool_table import load_pool_table

    predictor = _exp_force(pool, model, base_url, api_key, timeout_s, max_retries, prompt, embeddings_model,
                           embeddings_base_url)
    result = predict_force(load_pool_table(pool), predictor, image, name=name, mass_g=mass_g,
                           description=description, k=k)
    if json_output:
        _print_json({"image": str(image), "name": name, "mass_g": mass_g, "force_n": result.force_n,
                     "description": result.description, "reasoning": result.reasoning,
                     "model": predictor.endpoint.model, "prompt_version": predictor.prompt.version,
                     "retrieval": "tfidf" if predictor.embeddings is None else predictor.embeddings.model,
                     "neighbours": [{"id": n.object_id, "name": n.name, "mass_g": n.mass_g, "f_star_n": n.f_star_n,
                                     "description": n.description} for n in result.neighbours]})
        return EXIT_OK
    _out.print(f"F-hat = {result.force_n:.2f} N for {name or image.name} ({predictor.endpoint.model}, prompt "
               f"{predictor.prompt.version})", markup=False, highlight=False)
    _out.print(f"description: {result.description}", markup=False, highlight=False)
    table = Table(title=f"the {len(result.neighbours)} experiences retrieved, most similar first", show_edge=False,
                  pad_edge=False)
    for index, heading in enumerate(("id", "name", "mass (g)", "F* (N)")):
        table.add_column(heading, justify="left" if index < 2 else "right")
    for n in result.neighbours:
        table.add_row(n.object_id, n.name, "-" if n.mass_g is None else f"{n.mass_g:g}", f"{n.f_star_n:.2f}")
    _out.print(table)
    _out.print(f"reasoning: {result.reasoning}", markup=False, highlight=False)
    return EXIT_OK
