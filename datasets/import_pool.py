"""Import a pool published in the Exp-Force layout: a CSV with the columns ``Object,Image,Mass,Gripping Force``.

Each row becomes one session of source ``"imported"`` in the pool: status "measured", F* the row's gripping force
(N), the object's mass the row's (g), no trials and no logs (none were published), and the row's image copied into
the session. The object's id and category come from the catalog when the row's Object matches a catalog object's id
or name (case, spacing and a trailing note in parentheses aside); otherwise the id is a slug of the Object text and
the category is :data:`UNKNOWN_CATEGORY`, which the pool table, the export and the evaluation accept like any other.

Rows are checked before anything is written. A bad row (a missing column, a mass that is not a positive number, a
force that is negative, zero, or not a multiple of :data:`FORCE_STEP_N`, an Image that is not an image file name,
an Object given twice) is reported with its line; nothing is imported unless every row is good, or ``skip_bad`` is set,
which imports the good rows and reports the bad ones. The rows' sessions are committed together as one batch (see
:class:`forcepool.datasets.pool.SessionBatch`): a killed import shows all of its rows or none. A row already
imported from the same file (same content, same line) is not imported twice, so running an import again is safe.

The images are optional: a published table is often shared without its image files. A row whose image file is not
there imports without an image (listed in the summary's ``missing_image``), like a row that names none; the
image-based exports then list the object as not exported.
"""

from __future__ import annotations

import hashlib
import math
import re
import shutil
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from forcepool.datasets.catalog import MAX_FORCE_N, MAX_MASS_G, OBJECT_ID_MAX_CHARS, Catalog, load_catalog
from forcepool.datasets.csv_rows import read_csv_table
from forcepool.datasets.pool import Pool, SessionBatch, SessionBuilder, pool_lock
from forcepool.datasets.records import IMPORTED_SOURCE, ImportOrigin, Session, SessionStatus
from forcepool.protocols.errors import ConfigurationError, PoolError

__all__ = [
    "EXPFORCE_COLUMNS",
    "FORCE_STEP_N",
    "IMPORT_FORMATS",
    "IMPORTED_PROTOCOL",
    "UNKNOWN_CATEGORY",
    "BadRow",
    "ImportRow",
    "ImportSummary",
    "import_expforce_csv",
    "parse_expforce_csv",
]

#: The import formats.
IMPORT_FORMATS: tuple[str, ...] = ("expforce-csv",)
#: The columns of the published Exp-Force CSV (mass in grams, force in newtons).
EXPFORCE_COLUMNS: tuple[str, ...] = ("Object", "Image", "Mass", "Gripping Force")
#: Published forces are F* values: multiples of the protocol's 0.25 N rounding step.
FORCE_STEP_N = 0.25
#: The category of an imported object the catalog does not know.
UNKNOWN_CATEGORY = "unknown"
#: The protocol record of imported sessions: the parameters it was measured under are not published.
IMPORTED_PROTOCOL: dict[str, Any] = {"version": "unknown", "imported_from": "expforce-csv"}
_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".webp", ".tif", ".tiff")
_MAX_REASONS_SHOWN = 5


@dataclass(frozen=True)
class ImportRow:
    """One good row, ready to import.

    Attributes:
        line: the row's line in the CSV file (the header is line 1).
        object_id: the pool id (the catalog's when matched, else a slug of Object).
        object_name: the row's Object text.
        category: the catalog's category, or :data:`UNKNOWN_CATEGORY`.
        mass_g: the published mass in grams.
        f_star_n: the published gripping force F* in newtons.
        image: the image file to copy, or None when the row names none or the file is not there.
        catalog_match: "id" or "name" when the catalog knows the object, else None.
        missing_image: the image file the row names when it is not there (the row imports without it), else None.
    """

    line: int
    object_id: str
    object_name: str
    category: str
    mass_g: float
    f_star_n: float
    image: Path | None
    catalog_match: str | None
    missing_image: Path | None = None


@dataclass(frozen=True)
class BadRow:
    """A row that cannot be imported: its line and why."""

    line: int
    reason: str

    def __str__(self) -> str:
        return f"line {self.line}: {self.reason}"


@dataclass
class ImportSummary:
    """What an import did.

    Attributes:
        file: the CSV file.
        imported: (object_id, session_dir) of each session written, in file order.
        skipped: the bad rows left out (only with skip_bad).
        already_imported: (line, object_id) of rows imported from this same file before, not imported again.
        without_image: ids imported without an image (none named, or the named file not there).
        missing_image: (object_id, image path) of rows whose named image file is not there, imported without it.
        unknown_category: ids the catalog does not know (category "unknown").
    """

    file: Path
    imported: list[tuple[str, Path]] = field(default_factory=list)
    skipped: list[BadRow] = field(default_factory=list)
    already_imported: list[tuple[int, str]] = field(default_factory=list)
    without_image: list[str] = field(default_factory=list)
    missing_image: list[tuple[str, Path]] = field(default_factory=list)
    unknown_category: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON data."""
        return {
            "file": str(self.file), "n_imported": len(self.imported),
            "imported": [{"id": oid, "session": str(d)} for oid, d in self.imported],
            "skipped": [{"line": b.line, "reason": b.reason} for b in self.skipped],
            "already_imported": [{"line": line, "id": oid} for line, oid in self.already_imported],
            "without_image": self.without_image,
            "missing_image": [{"id": oid, "image": str(path)} for oid, path in self.missing_image],
            "unknown_category": self.unknown_category,
        }


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", text.casefold()).strip("_")[:OBJECT_ID_MAX_CHARS].rstrip("_")


def _normal(text: str) -> str:
    return " ".join(text.casefold().replace("_", " ").replace("-", " ").split())


def _names(catalog: Catalog) -> dict[str, str]:
    """Catalog ids by normalised name, also without a trailing note in parentheses ("mustard bottle (YCB 006)" is
    found as "mustard bottle") where that short name is not shared by two objects."""
    full = {_normal(obj.name): obj.id for obj in catalog}
    short: dict[str, set[str]] = {}
    for obj in catalog:
        short.setdefault(_normal(re.sub(r"\s*\([^)]*\)\s*$", "", obj.name)), set()).add(obj.id)
    return {**{name: next(iter(ids)) for name, ids in short.items() if len(ids) == 1 and name}, **full}


def _number(text: str, column: str, unit: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{column} must be a number ({unit}), got {text!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{column} must be finite, got {text!r}")
    return value


def _image(image_text: str, images_dir: Path) -> Path | None:
    """The image file a row names (relative to images_dir), or None when it names none; a name that is not an
    image file's is a bad row, a file that is not there is not (the images are optional)."""
    if not image_text:
        return None
    image = Path(image_text) if Path(image_text).is_absolute() else images_dir / image_text
    if image.suffix.lower() not in _IMAGE_SUFFIXES:
        raise ValueError(f"image {image} is not an image file ({', '.join(_IMAGE_SUFFIXES)})")
    return image


def _check_row(values: dict[str, str], images_dir: Path, catalog: Catalog,
               by_name: dict[str, str]) -> tuple[str, str, str, float, float, Path | None, str | None]:
    name = values["Object"].strip()
    if not name:
        raise ValueError("Object is empty")
    mass_g = _number(values["Mass"].strip(), "Mass", "g")
    if not 0 < mass_g <= MAX_MASS_G:
        raise ValueError(f"Mass must be > 0 g and at most {MAX_MASS_G:g} g, got {values['Mass'].strip()}")
    force_n = _number(values["Gripping Force"].strip(), "Gripping Force", "N")
    if force_n < 0:
        raise ValueError(f"Gripping Force is negative ({force_n:g} N)")
    if force_n == 0:
        raise ValueError("Gripping Force must be > 0 N (F* is at least one 0.25 N step)")
    if force_n > MAX_FORCE_N:
        raise ValueError(f"Gripping Force must be at most {MAX_FORCE_N:g} N, got {force_n:g} N")
    steps = force_n / FORCE_STEP_N
    if abs(steps - round(steps)) > 1e-6:
        raise ValueError(f"Gripping Force {force_n:g} N is not a multiple of {FORCE_STEP_N:g} N")
    image = _image(values["Image"].strip(), images_dir)
    match: str | None = None
    if name in catalog:
        object_id, match = name, "id"
    elif _slug(name) in catalog:
        object_id, match = _slug(name), "id"
    elif _normal(name) in by_name:
        object_id, match = by_name[_normal(name)], "name"
    else:
        object_id = _slug(name)
        if not object_id:
            raise ValueError(f"Object {name!r} has no letters or digits to make an id of")
    category = catalog[object_id].category if match else UNKNOWN_CATEGORY
    return object_id, name, category, mass_g, round(force_n, 6), image, match


def parse_expforce_csv(
    path: Path, images_dir: Path | None = None, catalog: Catalog | None = None,
) -> tuple[list[ImportRow], list[BadRow]]:
    """Read and check an Exp-Force CSV file; return its good rows and its bad rows (each with its line).

    Image paths are relative to images_dir (default: the CSV file's directory); an empty Image means no image.
    catalog (default: the built-in one) gives ids and categories. A file that cannot be read, is empty or whose
    header lacks a column is a ConfigurationError naming the file and the line (see
    :func:`forcepool.datasets.csv_rows.read_csv_table`).
    """
    path = Path(path)
    images_dir = Path(images_dir) if images_dir is not None else path.parent
    if not images_dir.is_dir():
        raise ConfigurationError(f"--images {images_dir} is not a directory")
    catalog = catalog if catalog is not None else load_catalog()
    by_name = _names(catalog)
    good: list[ImportRow] = []
    bad: list[BadRow] = []
    seen: dict[str, int] = {}
    header, rows = read_csv_table(path, EXPFORCE_COLUMNS, "Exp-Force CSV file")
    for start, cells, values in rows:
        if len(cells) < len(header):
            absent = [c for c in header[len(cells):] if c in EXPFORCE_COLUMNS]
            bad.append(BadRow(start, f"missing column(s) {', '.join(absent) or '(extra)'}: "
                                     f"{len(cells)} field(s), the header has {len(header)}"))
            continue
        if len(cells) > len(header):
            bad.append(BadRow(start, f"{len(cells)} fields, the header has {len(header)}"))
            continue
        try:
            object_id, name, category, mass_g, force_n, image, match = _check_row(values, images_dir, catalog, by_name)
        except ValueError as exc:
            bad.append(BadRow(start, str(exc)))
            continue
        if object_id in seen:
            bad.append(BadRow(start, f"object {object_id!r} is already on line {seen[object_id]}"))
            continue
        seen[object_id] = start
        missing = image if image is not None and not image.is_file() else None
        good.append(ImportRow(start, object_id, name, category, mass_g, force_n, None if missing else image, match,
                              missing))
    return good, bad


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _already_imported(pool: Pool, sha256: str) -> dict[int, str]:
    """Lines of the file with this content already imported into the pool, with their object ids."""
    done: dict[int, str] = {}
    for session in pool.sessions():
        origin = session.data.imported_from
        if session.source == IMPORTED_SOURCE and origin is not None and origin.sha256 == sha256:
            done[origin.line] = session.object_id
    return done


def _snapshot(row: ImportRow, catalog: Catalog) -> dict[str, Any]:
    if row.catalog_match:
        snapshot = catalog[row.object_id].to_dict()
        snapshot["mass_g"] = row.mass_g  # the published object's own mass
        return snapshot
    return {"id": row.object_id, "name": row.object_name, "category": UNKNOWN_CATEGORY, "mass_g": row.mass_g,
            "description": ""}


def _record(row: ImportRow, builder: SessionBuilder, catalog: Catalog, now: str, csv_path: Path,
            sha256: str) -> Session:
    """The session record of one row, its image copied into the staged session."""
    image: str | None = None
    if row.image is not None:
        (builder.root / "images").mkdir()
        target = builder.root / "images" / f"object{row.image.suffix.lower()}"
        shutil.copyfile(row.image, target)
        image = target.relative_to(builder.root).as_posix()
    where = f"{csv_path}:{row.line}"
    origin = ImportOrigin.of(where, format="expforce-csv", file=str(csv_path.absolute()), sha256=sha256, line=row.line,
                          object=row.object_name, image=_named_image(row),
                          catalog_match=row.catalog_match)
    return Session.of(
        where, object=_snapshot(row, catalog), protocol=dict(IMPORTED_PROTOCOL), rig={"name": "unknown"}, seed=0,
        started_at=now, ended_at=now, source=IMPORTED_SOURCE, status=SessionStatus.MEASURED, f_star_n=row.f_star_n,
        failure_reason=None, trials=[], image=image, imported_from=origin,
    )


def _named_image(row: ImportRow) -> str | None:
    """The image file the row named, copied or not."""
    named = row.image if row.image is not None else row.missing_image
    return None if named is None else str(named)


def _reasons(bad: list[BadRow]) -> str:
    shown = "; ".join(str(b) for b in bad[:_MAX_REASONS_SHOWN])
    more = len(bad) - _MAX_REASONS_SHOWN
    return shown + (f"; and {more} more bad row(s)" if more > 0 else "")


def import_expforce_csv(
    pool_root: Path,
    csv_path: Path,
    *,
    images_dir: Path | None = None,
    skip_bad: bool = False,
    catalog: Catalog | None = None,
) -> ImportSummary:
    """Import an Exp-Force CSV file into the pool at pool_root: one "imported" session per good row.

    Without skip_bad, any bad row is a ConfigurationError naming the file and every bad line (up to five, then a
    count), and nothing is imported. With skip_bad the good rows are imported and the bad ones are in the summary's
    ``skipped``. Rows this file's content already brought into the pool are listed in ``already_imported`` and not
    imported again. Raises PoolError when a session cannot be written; nothing is imported then.
    """
    csv_path = Path(csv_path)
    catalog = catalog if catalog is not None else load_catalog()
    good, bad = parse_expforce_csv(csv_path, images_dir, catalog)
    if bad and not skip_bad:
        raise ConfigurationError(f"{csv_path}: {len(bad)} bad row(s), nothing imported: {_reasons(bad)}",
                                 hint="fix the rows, or pass --skip-bad to import the good ones")
    if not good:
        raise ConfigurationError(f"{csv_path}: no good row to import"
                                 + (f" ({len(bad)} bad: {_reasons(bad)})" if bad else ""))
    pool = Pool(Path(pool_root))
    summary = ImportSummary(file=csv_path.absolute(), skipped=bad)
    sha256 = _sha256(csv_path)
    # One import at a time: the duplicate check and the commits must not interleave with another import's.
    with pool_lock(pool.root):
        done = _already_imported(pool, sha256)
        todo = []
        for row in good:
            if row.line in done:
                summary.already_imported.append((row.line, done[row.line]))
            else:
                todo.append(row)

        now = datetime.now(timezone.utc).isoformat(timespec="milliseconds")
        batch = SessionBatch(pool)
        staged: list[tuple[SessionBuilder, Session]] = []
        try:
            for row in todo:  # stage every session (images copied), then commit them all at once
                builder = batch.begin_session(row.object_id)
                staged.append((builder, _record(row, builder, catalog, now, csv_path, sha256)))
            committed = batch.commit(staged)
        except (OSError, PoolError) as exc:
            batch.discard()
            raise PoolError(f"{pool.root}: cannot import, nothing imported: {exc}") from None
        for row, session_dir in zip(todo, committed, strict=True):
            summary.imported.append((row.object_id, session_dir))
            if row.image is None:
                summary.without_image.append(row.object_id)
            if row.missing_image is not None:
                summary.missing_image.append((row.object_id, row.missing_image))
            if row.catalog_match is None:
                summary.unknown_category.append(row.object_id)
    return summary
