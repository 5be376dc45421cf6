"""The `collect` commands that work on the pool's data: `export`, and `pool describe`, `pool import` and
`pool check` (the pool group, forcepool.collector.cli.pool, registers these three)."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any, Optional

import typer
from rich.table import Table

from forcepool.collector.cli.exit_codes import EXIT_OK, EXIT_POOL_ERROR
from forcepool.collector.cli.support import err_console, exits_cleanly, out_console
from forcepool.collector.cli.vlm import (
    ApiKeyOption,
    BaseUrlOption,
    MaxRetriesOption,
    ModelOption,
    PromptOption,
    TimeoutOption,
)
from forcepool.datasets.catalog import load_catalog
from forcepool.datasets.descriptions import describe, describe_from_csv, description_history
from forcepool.datasets.export import FORMATS, export_pool
from forcepool.datasets.import_pool import IMPORT_FORMATS, import_expforce_csv
from forcepool.datasets.pool import Pool
from forcepool.datasets.pool_check import check_pool, repair_pool
from forcepool.protocols.errors import ConfigurationError

__all__ = ["check_command", "describe_command", "export_command", "import_command"]

_PoolOption = typer.Option(Path("pool"), "--pool", help="The pool directory.")
_JsonOption = typer.Option(False, "--json", help="Print one JSON object on stdout and nothing else there.")


def _print_json(data: Any) -> None:
    sys.stdout.write(json.dumps(data, indent=2, default=str, ensure_ascii=False) + "\n")


def _listing(ids: list[str], n: int = 8) -> str:
    return ", ".join(ids[:n]) + (f" and {len(ids) - n} more" if len(ids) > n else "")


def _describe_auto(object_ids: list[str], pool: Path, model: Optional[str], base_url: Optional[str],
                   api_key: Optional[str], timeout_s: float, max_retries: int, prompt: Optional[Path],
                   json_output: bool) -> int:
    """`pool describe --auto [ID...]`: the model describes each object from its pre-grasp image."""
    from forcepool.collector.cli.vlm import endpoint, progress, prompt_file
    from forcepool.datasets.exp_force import ExpForce, describe_pool_objects, objects_to_describe

    predictor = ExpForce.for_pool(pool, endpoint(model, base_url, api_key, timeout_s, max_retries),
                                  prompt_file(prompt))
    objects = objects_to_describe(pool, object_ids)
    with progress(len(objects), "describing") as advance:
        entries = describe_pool_objects(pool, predictor, objects, on_done=advance)
    if json_output:
        _print_json({"model": predictor.endpoint.model, "prompt_version": predictor.prompt.version,
                     "cached": predictor.cache.hits, "asked": predictor.cache.misses, "described": [
                         {"id": e.object_id, "description": e.text, "time": e.time} for e in entries]})
        return EXIT_OK
    for e in entries:
        out_console.print(f"{e.object_id}: {e.text}", markup=False, highlight=False)
    out_console.print(f"described {len(entries)} object(s) with {predictor.endpoint.model} (prompt "
                      f"{predictor.prompt.version}; {predictor.cache.misses} asked, {predictor.cache.hits} from the "
                      "cache)", markup=False, highlight=False)
    return EXIT_OK


def _show_history(object_id: str, pool: Path, json_output: bool) -> int:
    if not Pool(pool).root.exists() or object_id not in Pool(pool).object_ids():
        raise ConfigurationError(f"no sessions of {object_id!r} in {pool}/")
    history = description_history(pool, object_id)
    if json_output:
        _print_json({"id": object_id, "history": [
            {"description": e.text, "time": e.time, "origin": e.origin, "model": e.model,
             "prompt_version": e.prompt_version} for e in history]})
    elif not history:
        out_console.print(f"{object_id}: no description given yet (the catalog's is shown); add one with "
                          "--text", markup=False, highlight=False)
    else:
        table = Table(title=f"descriptions of {object_id}, oldest first (the last is shown)")
        by_model = any(e.model is not None for e in history)  # the model and prompt of a VLM's description
        for column in ("time (UTC)", "description", "origin", *(("model", "prompt") if by_model else ())):
            table.add_column(column)
        for e in history:
            table.add_row(e.time, e.text, e.origin, *((e.model or "", e.prompt_version or "") if by_model else ()))
        out_console.print(table)
    return EXIT_OK


@exits_cleanly
def describe_command(
    object_ids: Optional[list[str]] = typer.Argument(
        None, help="The object's id in the pool (omit with --from-csv; with --auto, none means every object)."),
    text: Optional[str] = typer.Option(None, "--text", help="The new description (one or two sentences)."),
    from_csv: Optional[Path] = typer.Option(
        None, "--from-csv", help="A CSV file with columns id,description: describe many objects at once "
        "(all or nothing).",
    ),
    auto: bool = typer.Option(False, "--auto", help="Ask a vision-language model to describe each object from its "
                              "pre-grasp image (see the --model and endpoint options)."),
    model: Optional[str] = ModelOption,
    base_url: Optional[str] = BaseUrlOption,
    api_key: Optional[str] = ApiKeyOption,
    timeout_s: float = TimeoutOption,
    max_retries: int = MaxRetriesOption,
    prompt: Optional[Path] = PromptOption,
    pool: Path = _PoolOption,
    json_output: bool = _JsonOption,
) -> int:
    """Give an object in the pool a new description, or many from a CSV file, or have a vision-language model
    write them (--auto); without any of these, show the history.

    Descriptions are kept with their history: a new one never replaces an old one on disk, it becomes the latest,
    which is what `collect pool list --json`, `collect export` and load_pool_table show. A model's description
    records the model, the prompt version and the time; its answers are cached in the pool, so a rerun is free.
    """
    ids = list(object_ids or [])
    if sum((from_csv is not None, text is not None, auto)) > 1:
        raise ConfigurationError("give one of ID --text TEXT, --from-csv FILE or --auto, not several")
    if auto:
        return _describe_auto(ids, pool, model, base_url, api_key, timeout_s, max_retries, prompt, json_output)
    if from_csv is not None:
        if ids:
            raise ConfigurationError("give either ID --text TEXT or --from-csv FILE, not both")
        entries = describe_from_csv(pool, from_csv)
        if json_output:
            _print_json({"file": str(from_csv), "described": [
                {"id": e.object_id, "description": e.text, "time": e.time} for e in entries]})
        else:
            out_console.print(f"described {len(entries)} object(s) from {from_csv}: "
                              f"{_listing([e.object_id for e in entries])}", markup=False, highlight=False)
        return EXIT_OK
    if not ids:
        raise ConfigurationError("give an object id (collect pool describe ID --text TEXT), --from-csv FILE or "
                                 "--auto")
    if len(ids) > 1:
        raise ConfigurationError(f"give one object id with --text or for its history, got {len(ids)}")
    object_id = ids[0]
    if text is None:
        return _show_history(object_id, pool, json_output)
    entry = describe(pool, object_id, text)
    if json_output:
        _print_json({"id": entry.object_id, "description": entry.text, "time": entry.time,
                     "n_descriptions": len(description_history(pool, object_id))})
    else:
        out_console.print(f"{entry.object_id}: {entry.text}", markup=False, highlight=False)
    return EXIT_OK


@exits_cleanly
def export_command(
    fmt: str = typer.Option(..., "--format", help=f"The layout: {', '.join(FORMATS)}."),
    out: Path = typer.Option(..., "--out", help="The export directory (new, empty, or a previous export)."),
    pool: Path = _PoolOption,
    folds: Optional[int] = typer.Option(
        None, "--folds", min=2, help="Also write K-fold cross-validation splits (folds/fold-<k>.json)."
    ),
    seed: Optional[int] = typer.Option(
        None, "--seed", min=0, help="Seed of the fold shuffle (with --folds; default 0)."
    ),
    allow_mixed_protocols: bool = typer.Option(
        False, "--allow-mixed-protocols", help="Export sessions measured under different protocol parameters "
        "together (the manifest lists each protocol with its objects).",
    ),
    json_output: bool = _JsonOption,
) -> int:
    """Export the pool for the predictor: jsonl, a Hugging Face imagefolder, or the Exp-Force CSV layout.

    One row per object with an F* (its latest measured session); objects that still need teleoperation are left
    out and counted. Every export has a manifest.json with the units, the protocol parameters and the version.
    """
    if seed is not None and folds is None:
        raise ConfigurationError("--seed shuffles the folds: give --folds K with it")
    summary = export_pool(pool, out, fmt, folds=folds, seed=seed or 0, allow_mixed_protocols=allow_mixed_protocols)
    if json_output:
        _print_json(summary.as_dict())
        return EXIT_OK
    replaced = " (replacing the previous export)" if summary.replaced_previous else ""
    out_console.print(f"exported {len(summary.exported)} object(s) as {fmt} to {summary.out}{replaced}",
                      markup=False, highlight=False)
    notes = [
        (summary.needs_teleop, "left out, no F* yet (need teleoperation)"),
        (summary.aborted, "left out, only interrupted sessions"),
        (summary.left_out_no_image, f"left out, no image ({fmt} needs one)"),
        (summary.without_image, "exported without an image"),
    ]
    for ids, what in notes:
        if ids:
            err_console.print(f"{len(ids)} {what}: {_listing(ids)}", markup=False, highlight=False)
    if summary.mixed_protocols:
        err_console.print("note: the sessions were measured under different protocol parameters "
                          "(see protocols in manifest.json)", markup=False, highlight=False)
    if summary.folds:
        out_console.print(f"{len(summary.folds)} folds in {summary.out / 'folds'}", markup=False, highlight=False)
    return EXIT_OK


@exits_cleanly
def import_command(
    file: Path = typer.Argument(..., help="The published pool's CSV file (columns Object,Image,Mass,Gripping Force)."),
    fmt: str = typer.Option("expforce-csv", "--format", help=f"The file's layout: {', '.join(IMPORT_FORMATS)}."),
    images: Optional[Path] = typer.Option(
        None, "--images", help="Where the Image column's files are (default: the CSV file's directory)."
    ),
    skip_bad: bool = typer.Option(False, "--skip-bad", help="Import the good rows and report the bad ones, instead "
                                  "of importing nothing when a row is bad."),
    catalog: Optional[list[Path]] = typer.Option(
        None, "--catalog", help="A TOML catalog of your own objects, to match rows by id or name (repeatable)."
    ),
    pool: Path = _PoolOption,
    json_output: bool = _JsonOption,
) -> int:
    """Import a pool published in the Exp-Force layout: one session per row, source "imported", no logs.

    Rows whose Object matches a catalog object (id or name) take its id and category; the others get the category
    "unknown". A bad row is an error naming its line, and nothing is imported unless every row is good or
    --skip-bad is given. Importing the same file again adds nothing.
    """
    if fmt not in IMPORT_FORMATS:
        raise ConfigurationError(f"unknown import format {fmt!r}; choose one of {', '.join(IMPORT_FORMATS)}")
    summary = import_expforce_csv(pool, file, images_dir=images, skip_bad=skip_bad,
                                  catalog=load_catalog(list(catalog or [])))
    if json_output:
        _print_json(summary.as_dict())
        return EXIT_OK
    out_console.print(f"imported {len(summary.imported)} object(s) from {file} into {pool}/", markup=False,
                      highlight=False)
    if summary.already_imported:
        err_console.print(f"{len(summary.already_imported)} row(s) already imported from this file, not again: "
                          f"{_listing([oid for _line, oid in summary.already_imported])}", markup=False,
                          highlight=False)
    for bad in summary.skipped:
        err_console.print(f"skipped {file}:{bad.line}: {bad.reason}", markup=False, highlight=False)
    if summary.unknown_category:
        err_console.print(f"{len(summary.unknown_category)} object(s) not in the catalog, category 'unknown': "
                          f"{_listing(summary.unknown_category)}", markup=False, highlight=False)
    if summary.without_image:
        err_console.print(f"{len(summary.without_image)} object(s) without an image: "
                          f"{_listing(summary.without_image)}", markup=False, highlight=False)
    if summary.missing_image:
        folder = summary.missing_image[0][1].parent.absolute()
        err_console.print(f"{len(summary.missing_image)} image file(s) not found in {folder} (--images says where "
                          "they are); the imagefolder export leaves those objects out", markup=False, highlight=False)
    return EXIT_OK


@exits_cleanly
def check_command(
    pool: Path = _PoolOption,
    repair: bool = typer.Option(
        False, "--repair",
        help="Commit the complete sessions left in staging and remove dead staging; committed sessions are never "
        "changed.",
    ),
    json_output: bool = _JsonOption,
) -> int:
    """Check the pool: invalid sessions, missing or unreadable logs and images, and staging leftovers.

    Exits 0 when nothing is wrong (after --repair: when nothing is left wrong), 5 otherwise.
    """
    repaired = repair_pool(pool) if repair else []
    problems = check_pool(pool)
    if json_output:
        _print_json({
            "pool": str(pool), "healthy": not problems,
            "repaired": [{"kind": p.kind, "path": str(p.path), "done": done} for p, done in repaired],
            "problems": [{"kind": p.kind, "path": str(p.path), "detail": p.detail, "repairable": p.repairable}
                         for p in problems],
        })
    else:
        for problem, done in repaired:
            out_console.print(f"repaired {problem.kind}: {problem.path}: {done}", markup=False, highlight=False)
        if problems:
            table = Table(title=f"{len(problems)} problem{'' if len(problems) == 1 else 's'} in {pool}/")
            for column in ("kind", "path", "what is wrong", "--repair"):
                table.add_column(column, overflow="fold")
            for problem in problems:
                table.add_row(problem.kind, str(problem.path), problem.detail,
                              "fixes it" if problem.repairable else "never touches it")
            out_console.print(table)
        else:
            out_console.print(f"{pool}/: no problems", markup=False, highlight=False)
    return EXIT_POOL_ERROR if problems else EXIT_OK
