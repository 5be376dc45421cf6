"""Export the experience pool for a grasp-force predictor, in three layouts.

One row per object with an F* (its latest "measured" session, as :func:`forcepool.datasets.pool.load_pool_table`
gives it), with the latest description and the pre-grasp image:

- ``jsonl``: ``pool.jsonl``, one JSON record per object (id, name, category, mass_g, description, image as a path
  relative to the export, f_star_n, f_star_verified, trial_forces_n, source), the images in ``images/``.
- ``imagefolder``: the Hugging Face ImageFolder layout: the images with ``metadata.jsonl`` beside them (its
  ``file_name`` names the image) and a dataset card, ``README.md``, that declares every column's type, so that
  ``datasets.load_dataset(DIR)`` loads it with no custom code and with the same schema whatever the pool (an
  imported pool's empty trial lists are lists of floats, not of nulls). An object without an image cannot be a
  row there: it is left out and reported.
- ``expforce-csv``: the layout of the published Exp-Force pool: ``pool.csv`` with the columns exactly
  ``Object,Image,Mass,Gripping Force`` (mass in grams, force in newtons), the images beside it. An object without an
  image has an empty ``Image`` and is reported.

Every export also writes ``manifest.json``: the format, the units, the protocol parameters the sessions were
measured under, the tool's version, what was left out and why, and the folds. With ``folds=K`` it writes K-fold
cross-validation splits, ``folds/fold-<k>.json`` (k = 0..K-1), each with a ``query`` and a ``pool`` list of keys
(the ids; the CSV's Object values for expforce-csv): every object is a query exactly once and never in the pool of
its own fold. The split is :func:`kfold_splits` of the ids of every object with an F*, so it is a function of the
seed and that set of ids only, the same in every format and the same that ``collect evaluate --folds K --seed N``
scores. An object with an F* that the format cannot write (an imagefolder object without an image) stays in the
folds, keyed by its id: each fold file lists such keys in ``not_exported``, and the manifest in
``folds.not_exported`` (and ``left_out.no_image``).

Sessions measured under different protocol parameters are not mixed unless asked (``allow_mixed_protocols``):
a pool measured at 5 mm/s and one at 2 mm/s are different experiments. The parameters that only bound a trial
(:data:`TRIAL_BOUND_PARAMETERS`: the force limit, its margin and the per-state timeouts) decide whether a trial
fails, not the F* it measures, so they may differ. The export is written into a temporary directory beside ``out``
and renamed into place; an ``out`` that is not empty is refused unless it holds a previous forcepool export, which
is then replaced.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import random
import secrets
import shutil
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from forcepool.datasets.export_formats import BUILTIN_FORMATS, ExportFormat, export_format
from forcepool.datasets.import_pool import EXPFORCE_COLUMNS
from forcepool.datasets.pool import Pool, SessionRecord, fsync_path, fsync_tree
from forcepool.datasets.pool_table import load_pool_table
from forcepool.datasets.records import SessionStatus
from forcepool.protocols.errors import ConfigurationError, PoolError

__all__ = [
    "EXPFORCE_COLUMNS",
    "FORMATS",
    "MANIFEST_NAME",
    "TRIAL_BOUND_PARAMETERS",
    "ExportSummary",
    "export_pool",
    "kfold_splits",
]

#: The built-in export formats (see forcepool.datasets.export_formats; others come from entry points).
FORMATS: tuple[str, ...] = tuple(BUILTIN_FORMATS)
#: Protocol parameters that may differ between exported sessions without --allow-mixed-protocols.
TRIAL_BOUND_PARAMETERS: tuple[str, ...] = ("force_limit_n", "force_limit_margin_n", "timeouts_s")
MANIFEST_NAME = "manifest.json"
_MAX_PARAMETERS_SHOWN = 6
#: The manifest's "generator" value that marks a directory as a forcepool export (so it may be replaced).
GENERATOR = "forcepool export"
FOLDS_DIR = "folds"
UNITS = {"mass_g": "g", "f_star_n": "N", "trial_forces_n": "N", "Mass": "g", "Gripping Force": "N"}


@dataclass
class ExportSummary:
    """What an export wrote and what it left out.

    Attributes:
        format: one of :data:`FORMATS`.
        out: the export directory.
        exported: ids of the objects written, sorted.
        needs_teleop: ids left out because they have no F* yet (their automatic measurement failed).
        aborted: ids left out because their only sessions were interrupted.
        without_image: ids written without an image (imported sessions with none; jsonl and expforce-csv).
        left_out_no_image: ids left out because the format needs an image (imagefolder).
        mixed_protocols: True when the exported sessions differ in protocol parameters (allowed by the caller).
        folds: the fold files written, relative to out.
        replaced_previous: True when out held a previous export that this one replaced.
    """

    format: str
    out: Path
    exported: list[str] = field(default_factory=list)
    needs_teleop: list[str] = field(default_factory=list)
    aborted: list[str] = field(default_factory=list)
    without_image: list[str] = field(default_factory=list)
    left_out_no_image: list[str] = field(default_factory=list)
    mixed_protocols: bool = False
    folds: list[str] = field(default_factory=list)
    replaced_previous: bool = False

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON data (paths as strings)."""
        return {
            "format": self.format, "out": str(self.out), "exported": self.exported,
            "n_exported": len(self.exported), "needs_teleop": self.needs_teleop, "aborted": self.aborted,
            "without_image": self.without_image, "left_out_no_image": self.left_out_no_image,
            "mixed_protocols": self.mixed_protocols, "folds": self.folds,
            "replaced_previous": self.replaced_previous,
        }


def kfold_splits(keys: Sequence[str], k: int, seed: int = 0) -> list[dict[str, list[str]]]:
    """K-fold cross-validation splits of keys: a list of K dicts with "query" and "pool" lists (each sorted).

    The keys are sorted, shuffled with ``random.Random(seed)`` and dealt round-robin into K folds, so every key is a
    query in exactly one fold, never in the pool of that fold, and the result depends only on the set of keys,
    k and the seed. Fold sizes differ by at most one. k must be between 2 and the number of keys.
    """
    unique = sorted(set(keys))
    if len(unique) != len(keys):
        raise ConfigurationError("k-fold splits need distinct keys")
    if isinstance(k, bool) or not isinstance(k, int) or k < 2:
        raise ConfigurationError(f"--folds must be a whole number >= 2, got {k!r}")
    if k > len(unique):
        raise ConfigurationError(f"--folds {k} needs at least {k} objects; the export has {len(unique)}")
    shuffled = list(unique)
    random.Random(seed).shuffle(shuffled)
    queries: list[list[str]] = [[] for _ in range(k)]
    for position, key in enumerate(shuffled):
        queries[position % k].append(key)
    return [{"query": sorted(q), "pool": sorted(set(unique) - set(q))} for q in queries]


def _protocol_key(protocol: dict[str, Any]) -> str:
    comparable = {k: v for k, v in protocol.items() if k not in TRIAL_BOUND_PARAMETERS}
    return json.dumps(comparable, sort_keys=True, default=str)


def _check_protocols(sessions: dict[str, SessionRecord], allow_mixed: bool) -> tuple[bool, list[dict[str, Any]]]:
    """Group the sessions by protocol; refuse differing groups unless allowed. Returns (mixed, groups)."""
    groups: dict[str, dict[str, Any]] = {}
    exact: dict[str, dict[str, Any]] = {}
    for object_id, session in sorted(sessions.items()):
        protocol = dict(session.data.protocol)
        groups.setdefault(_protocol_key(protocol), {"parameters": protocol, "objects": []})["objects"].append(
            object_id)
        exact.setdefault(json.dumps(protocol, sort_keys=True, default=str),
                         {"parameters": protocol, "objects": []})["objects"].append(object_id)
    mixed = len(groups) > 1
    if mixed and not allow_mixed:
        differing = []
        parameters = [g["parameters"] for g in groups.values()]
        names = sorted({name for p in parameters for name in p} - set(TRIAL_BOUND_PARAMETERS))
        for name in names:
            values: dict[str, list[str]] = {}
            for group in groups.values():
                value = json.dumps(group["parameters"].get(name, "(unset)"), default=str)
                values.setdefault(value, []).extend(group["objects"])
            if len(values) > 1:
                shown = "; ".join(f"{value} ({_few(ids)})" for value, ids in values.items())
                differing.append(f"{name}: {shown}")
        shown = " | ".join(differing[:_MAX_PARAMETERS_SHOWN])
        if len(differing) > _MAX_PARAMETERS_SHOWN:
            shown += f" | and {len(differing) - _MAX_PARAMETERS_SHOWN} more parameter(s)"
        raise ConfigurationError(
            "the sessions were measured under different protocol parameters: " + shown,
            hint="export the objects of one protocol (re-measure the others), or pass --allow-mixed-protocols "
                 "to export them together; the manifest then lists each protocol with its objects",
        )
    return mixed, list(exact.values())


def _few(ids: Sequence[str], n: int = 4) -> str:
    shown = ", ".join(ids[:n])
    return shown + (f" and {len(ids) - n} more" if len(ids) > n else "")


def _our_manifest(directory: Path) -> dict[str, Any] | None:
    try:
        manifest = json.loads((directory / MANIFEST_NAME).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return manifest if isinstance(manifest, dict) and manifest.get("generator") == GENERATOR else None


def _tree(directory: Path) -> list[str]:
    """Every file and folder under directory, as sorted paths relative to it (folders end with /)."""
    entries = []
    for path in sorted(directory.rglob("*")):
        relative = path.relative_to(directory).as_posix()
        entries.append(relative + "/" if path.is_dir() and not path.is_symlink() else relative)
    return entries


def _first_stray(out: Path, manifest: dict[str, Any]) -> str | None:
    """The first file or folder in a previous export that its manifest does not list (None when there is none)."""
    files = manifest.get("files")
    if not isinstance(files, list):
        return MANIFEST_NAME + " (an older export that does not list its files)"
    listed = {str(f) for f in files}
    folders = {parent.as_posix() + "/" for f in listed for parent in Path(f).parents if parent != Path(".")}
    for entry in _tree(out):
        if entry not in listed and entry not in folders:
            return entry
    return None


def _check_out(out: Path) -> bool:
    """Whether out holds a previous export to replace; refuse anything else that is not empty. An out that cannot
    be looked at (no permission) is a PoolError."""
    try:
        return _check_out_contents(out)
    except OSError as exc:
        raise PoolError(f"cannot write the export to {out}: {exc}") from None


def _check_out_contents(out: Path) -> bool:
    if not out.exists():
        return False
    if not out.is_dir():
        raise ConfigurationError(f"--out {out} is a file, not a directory")
    if not any(out.iterdir()):
        return False
    manifest = _our_manifest(out)
    if manifest is not None:
        # Replacing an export removes only what it wrote itself, as its manifest lists.
        stray = _first_stray(out, manifest)
        if stray is not None:
            raise ConfigurationError(
                f"--out {out} holds {stray}, which the export there did not write: refusing to replace it",
                hint="move it out of the way, or give another --out",
            )
        return True
    raise ConfigurationError(
        f"--out {out} is not empty and holds no forcepool export (no {MANIFEST_NAME} of ours): refusing to write "
        "into it", hint="give a new or empty directory, or remove this one first",
    )


def _version() -> str:
    try:
        return importlib.metadata.version("forcepool")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def _mass_or_none(value: Any) -> float | None:
    try:
        mass = float(value)
    except (TypeError, ValueError):
        return None
    return mass if mass == mass else None  # NaN: no mass in the snapshot


def _image_name(object_id: str, source: Path) -> str:
    return object_id + source.suffix.lower()


def _write_folds(out: Path, splits: list[dict[str, list[str]]], keys: dict[str, str], fmt: ExportFormat, folds: int,
                 seed: int | None, summary: ExportSummary) -> None:
    """Write one folds/fold-<k>.json per split, naming objects by the format's key; listed in summary.folds."""
    (out / FOLDS_DIR).mkdir()
    exported = set(summary.exported)
    for k, split in enumerate(splits):
        name = f"{FOLDS_DIR}/fold-{k}.json"
        members = split["query"] + split["pool"]
        document = {"fold": k, "folds": folds, "seed": seed,
                    "key": fmt.key_field,
                    "query": [keys.get(i, i) for i in split["query"]],
                    "pool": [keys.get(i, i) for i in split["pool"]],
                    "not_exported": sorted(keys.get(i, i) for i in members if i not in exported)}
        (out / name).write_text(json.dumps(document, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
        summary.folds.append(name)


def export_pool(
    pool_root: Path,
    out: Path,
    fmt: str,
    *,
    folds: int | None = None,
    seed: int = 0,
    allow_mixed_protocols: bool = False,
) -> ExportSummary:
    """Export the pool at pool_root into the directory out, in format fmt (one of :data:`FORMATS`).

    folds: write that many cross-validation splits (>= 2), shuffled by seed. allow_mixed_protocols: export sessions
    measured under different protocol parameters together (otherwise a ConfigurationError naming the differing
    parameters). Objects without an F* are left out and counted in the summary; see the module docstring for the
    layouts. Raises ConfigurationError for a bad format, a bad --folds, or an out that is neither empty nor a
    previous export; PoolError for an unreadable pool or a failed write (the previous export, if any, stays).
    """
    layout = export_format(fmt)
    out = Path(out).absolute()
    table = load_pool_table(Path(pool_root))
    pool = Pool(Path(pool_root))
    summary = ExportSummary(format=fmt, out=out)

    exported_sessions = _exported_sessions(pool, table, summary)
    if not exported_sessions:
        raise ConfigurationError(f"{pool.root}: no object with an F* to export"
                                 + (f" ({len(summary.needs_teleop)} need teleoperation)" if summary.needs_teleop
                                    else ""))
    summary.mixed_protocols, protocols = _check_protocols(exported_sessions, allow_mixed_protocols)
    replacing = _check_out(out)

    rows = _rows(table)

    # The folds split every object with an F*, whatever the format and whether the format could write it: the id
    # universe of `collect evaluate --folds K --seed N` (load_pool_table's rows), so both give the same folds.
    splits = kfold_splits([r["id"] for r in rows], folds, seed) if folds is not None else None
    tmp = out.parent / f".{out.name}.forcepool-tmp-{secrets.token_hex(4)}"
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp.mkdir()
        keys = _write_format(tmp, layout, rows, summary)
        if splits is not None and folds is not None:
            _write_folds(tmp, splits, keys, layout, folds, seed, summary)
        manifest = _manifest(tmp, fmt, pool, protocols, rows, folds, seed, summary)
        (tmp / MANIFEST_NAME).write_text(json.dumps(manifest, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
        fsync_tree(tmp)
        _move_into_place(tmp, out, replacing)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise PoolError(f"cannot write the export to {out}: {exc}") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    summary.replaced_previous = replacing
    return summary


def _exported_sessions(pool: Pool, table: Any, summary: ExportSummary) -> dict[str, SessionRecord]:
    """The session each row of the pool table exports, by object id; objects without one are counted in summary."""
    by_object: dict[str, list[SessionRecord]] = {}
    for session in pool.sessions():
        by_object.setdefault(session.object_id, []).append(session)
    exported: dict[str, SessionRecord] = {}
    for row in table.itertuples(index=False):
        exported[row.id] = next(s for s in by_object[row.id] if s.session_id == row.session_id)
    for object_id, sessions in sorted(by_object.items()):
        if object_id not in exported:
            statuses = {s.status for s in sessions}
            (summary.needs_teleop if SessionStatus.NEEDS_TELEOP in statuses else summary.aborted).append(object_id)
    return exported


def _rows(table: Any) -> list[dict[str, Any]]:
    """The pool table's rows as the writers take them (names, categories and descriptions never missing)."""
    return [{
        "id": row.id, "name": row.name if isinstance(row.name, str) else row.id,
        "category": row.category if isinstance(row.category, str) else "unknown",
        "mass_g": _mass_or_none(row.mass_g),
        "description": row.description if isinstance(row.description, str) else "",
        "image_source": Path(row.image_path) if isinstance(row.image_path, str) else None,
        "f_star_n": float(row.f_star_n), "f_star_verified": bool(row.f_star_verified),
        "trial_forces_n": [float(f) for f in row.trial_forces_n],
        "source": row.source, "session_id": row.session_id,
    } for row in table.itertuples(index=False)]


def _manifest(tmp: Path, fmt: str, pool: Pool, protocols: list[dict[str, Any]], rows: list[dict[str, Any]],
              folds: int | None, seed: int, summary: ExportSummary) -> dict[str, Any]:
    """The export's manifest, listing every file written into tmp so far and itself."""
    return {
        "generator": GENERATOR, "format": fmt, "forcepool_version": _version(),
        "created_at": datetime.now(timezone.utc).isoformat(timespec="seconds").replace("+00:00", "Z"),
        "pool": str(pool.root), "units": UNITS,
        "protocol": protocols[0]["parameters"] if len(protocols) == 1 else None,
        "protocols": protocols, "mixed_protocols": summary.mixed_protocols,
        "trial_bound_parameters": list(TRIAL_BOUND_PARAMETERS),
        "count": len(summary.exported), "objects": summary.exported,
        "left_out": {"needs_teleop": summary.needs_teleop, "aborted": summary.aborted,
                     "no_image": summary.left_out_no_image},
        "without_image": summary.without_image,
        "folds": {"k": folds, "seed": seed, "files": summary.folds,
                  "not_exported": summary.left_out_no_image} if folds is not None else None,
        "sessions": {r["id"]: r["session_id"] for r in rows if r["id"] in summary.exported},
        # Every file of the export: a later export into the same folder replaces these and nothing else.
        "files": sorted([entry for entry in _tree(tmp) if not entry.endswith("/")] + [MANIFEST_NAME]),
    }


def _write_format(tmp: Path, fmt: ExportFormat, rows: list[dict[str, Any]], summary: ExportSummary) -> dict[str, str]:
    """Write the format's files into tmp; fill summary.exported and the image lists; return each exported id's key
    in the format (the id, or the CSV's Object value)."""
    fmt.prepare(rows)
    images_dir = tmp / fmt.images_dir if fmt.images_dir else tmp
    images_dir.mkdir(exist_ok=True)
    records: list[dict[str, Any]] = []
    keys: dict[str, str] = {}
    for row in rows:
        source = row["image_source"]
        image: str | None = None
        if source is not None:
            name = _image_name(row["id"], source)
            shutil.copyfile(source, images_dir / name)
            image = (images_dir / name).relative_to(tmp).as_posix()
        elif fmt.needs_image:
            summary.left_out_no_image.append(row["id"])
            continue
        else:
            summary.without_image.append(row["id"])
        summary.exported.append(row["id"])
        records.append(fmt.record(row, image))
        keys[row["id"]] = fmt.key(row)
    if not summary.exported:
        raise ConfigurationError("no object to export: none of the objects with an F* has an image, which "
                                 f"{fmt.name} needs ({_few(summary.left_out_no_image)})")
    fmt.write(tmp, records)
    return keys


def _move_into_place(tmp: Path, out: Path, replacing: bool) -> None:
    """Rename tmp to out. A previous export is first renamed aside and removed once the new one is in place, so
    at every instant out holds the whole old export or the whole new one (or, after a crash between the two
    renames, the old one waits beside it under a hidden name)."""
    if not replacing:
        if out.exists():
            out.rmdir()  # empty (checked): rename cannot replace a directory in every case
        os.rename(tmp, out)
        fsync_path(out.parent, directory=True)
        return
    old = out.parent / f".{out.name}.forcepool-old-{secrets.token_hex(4)}"
    os.rename(out, old)
    try:
        os.rename(tmp, out)
    except OSError:
        os.rename(old, out)
        raise
    fsync_path(out.parent, directory=True)
    shutil.rmtree(old, ignore_errors=True)
