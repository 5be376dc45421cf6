"""The export formats, one class each, found by name like the device backends.

A format says where the images go, what one object's record holds, how a fold file names an object and how its
records are written; :func:`forcepool.datasets.export.export_pool` does the rest (choosing the sessions, copying the
images, the folds, the manifest, the atomic replace) for every format alike. Another package adds a format through
the entry point group ``forcepool.export_formats`` (``name = "package.module:FormatClass"``).
"""

from __future__ import annotations

import abc
import csv
import importlib
import json
from collections import Counter
from collections.abc import Sequence
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, ClassVar

from forcepool.datasets.import_pool import EXPFORCE_COLUMNS
from forcepool.protocols.errors import ConfigurationError

__all__ = ["ENTRY_POINT_GROUP", "ExportFormat", "available_formats", "export_format"]

ENTRY_POINT_GROUP = "forcepool.export_formats"
JSONL_NAME = "pool.jsonl"
METADATA_NAME = "metadata.jsonl"
CSV_NAME = "pool.csv"
_FIELDS = ("id", "name", "category", "mass_g", "description")
_LABELS = ("f_star_n", "f_star_verified", "trial_forces_n", "source")


class ExportFormat(abc.ABC):
    """One layout of an export. ``rows`` are the pool table's rows as the export prepares them (id, name,
    category, mass_g, description, f_star_n, f_star_verified, trial_forces_n, source)."""

    #: The name ``collect export --format`` takes.
    name: ClassVar[str]
    #: The folder the images go into, relative to the export (None: its top).
    images_dir: ClassVar[str | None] = None
    #: Whether an object without an image is left out (else it is exported without one).
    needs_image: ClassVar[bool] = False
    #: What a fold file calls the field that names an object.
    key_field: ClassVar[str] = "id"

    def prepare(self, rows: Sequence[dict[str, Any]]) -> None:
        """Take the rows about to be written: refuse (ConfigurationError) what this format cannot hold."""
        return None

    def key(self, row: dict[str, Any]) -> str:
        """The value that names row's object in this format (and in its fold files)."""
        return str(row["id"])

    @abc.abstractmethod
    def record(self, row: dict[str, Any], image: str | None) -> dict[str, Any]:
        """The record of one object, its image at the relative path image (or None)."""

    @abc.abstractmethod
    def write(self, folder: Path, records: list[dict[str, Any]]) -> None:
        """Write the records' file(s) into folder (the images are there already)."""


def _write_jsonl(path: Path, records: Sequence[dict[str, Any]]) -> None:
    with open(path, "w", encoding="utf-8") as handle:
        for record in records:
            handle.write(json.dumps(record, ensure_ascii=False, allow_nan=False) + "\n")


class JsonlFormat(ExportFormat):
    """``pool.jsonl``, one JSON object per line, images in ``images/``."""

    name = "jsonl"
    images_dir = "images"

    def record(self, row: dict[str, Any], image: str | None) -> dict[str, Any]:
        return {**{k: row[k] for k in _FIELDS}, "image": image, **{k: row[k] for k in _LABELS}}

    def write(self, folder: Path, records: list[dict[str, Any]]) -> None:
        _write_jsonl(folder / JSONL_NAME, records)


#: The Hugging Face ``datasets`` feature of each imagefolder column, declared so that every export loads with the
#: same schema: inferred from the rows, an imported pool's empty ``trial_forces_n`` lists (and a pool where no
#: object has a mass) would come out as nulls.
IMAGEFOLDER_FEATURES: tuple[tuple[str, dict[str, str]], ...] = (
    ("image", {"dtype": "image"}), ("id", {"dtype": "string"}), ("name", {"dtype": "string"}),
    ("category", {"dtype": "string"}), ("mass_g", {"dtype": "float64"}), ("description", {"dtype": "string"}),
    ("f_star_n", {"dtype": "float64"}), ("f_star_verified", {"dtype": "bool"}),
    ("trial_forces_n", {"sequence": "float64"}), ("source", {"dtype": "string"}),
)
CARD_NAME = "README.md"


def dataset_card(image_suffixes: Sequence[str]) -> str:
    """The export's dataset card (README.md): YAML front matter that ``datasets.load_dataset(DIR)`` reads, with
    the features declared and the data files named (the images and metadata.jsonl, not the fold files), then what
    the columns mean and their units."""
    patterns = [f"*{suffix}" for suffix in sorted(set(image_suffixes))] + [METADATA_NAME]
    # Each entry is written as JSON, which is YAML too: no YAML writer is needed for a fixed shape.
    features = "".join(f"  - {json.dumps({'name': name, **kind})}\n" for name, kind in IMAGEFOLDER_FEATURES)
    return (
        "---\nconfigs:\n- config_name: default\n  drop_labels: true\n"
        f"  data_files:\n  - split: train\n    path: {json.dumps(patterns)}\n  features:\n{features}---\n\n"
        "# forcepool experience pool\n\n"
        "One row per object: its pre-grasp image, id, name, category, mass (`mass_g`, grams), description, the "
        "minimum grasp force F* (`f_star_n`, newtons), whether lifts verified it (`f_star_verified`), the forces of "
        "its trials (`trial_forces_n`, newtons; empty for an imported pool) and where F* came from (`source`). "
        "`manifest.json` holds the protocol and what was left out.\n\n"
        "Load it with `datasets.load_dataset(\"path/to/this/folder\", split=\"train\")`, which reads the "
        "features above.\n"
    )


class ImagefolderFormat(ExportFormat):
    """A Hugging Face imagefolder: the images and ``metadata.jsonl`` side by side, and a dataset card declaring
    the features (:data:`IMAGEFOLDER_FEATURES`); objects need an image."""

    name = "imagefolder"
    needs_image = True

    def record(self, row: dict[str, Any], image: str | None) -> dict[str, Any]:
        return {"file_name": image, **{k: row[k] for k in _FIELDS}, **{k: row[k] for k in _LABELS}}

    def write(self, folder: Path, records: list[dict[str, Any]]) -> None:
        _write_jsonl(folder / METADATA_NAME, records)
        suffixes = [Path(str(record["file_name"])).suffix.lower() for record in records]
        (folder / CARD_NAME).write_text(dataset_card(suffixes), encoding="utf-8")


class ExpforceCsvFormat(ExportFormat):
    """The Exp-Force paper's ``pool.csv`` (Object, Image, Mass, Gripping Force), images beside it; every object
    needs a mass. Objects are named by name, or "name (id)" where two share one."""

    name = "expforce-csv"
    key_field = "Object"

    def __init__(self) -> None:
        self._names: dict[str, str] = {}

    def prepare(self, rows: Sequence[dict[str, Any]]) -> None:
        massless = [row["id"] for row in rows if row["mass_g"] is None]
        if massless:
            shown = ", ".join(massless[:5]) + (f" and {len(massless) - 5} more" if len(massless) > 5 else "")
            raise ConfigurationError(f"expforce-csv needs every object's mass; no mass_g in the session of {shown}",
                                     hint="export as jsonl, which allows a null mass")
        shared = Counter(row["name"] for row in rows)
        self._names = {row["id"]: row["name"] if shared[row["name"]] == 1 else f"{row['name']} ({row['id']})"
                       for row in rows}

    def key(self, row: dict[str, Any]) -> str:
        return self._names[row["id"]]

    def record(self, row: dict[str, Any], image: str | None) -> dict[str, Any]:
        return {"Object": self.key(row), "Image": image or "", "Mass": repr(row["mass_g"]),
                "Gripping Force": repr(row["f_star_n"])}

    def write(self, folder: Path, records: list[dict[str, Any]]) -> None:
        with open(folder / CSV_NAME, "w", encoding="utf-8", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(EXPFORCE_COLUMNS))
            writer.writeheader()
            writer.writerows(records)


BUILTIN_FORMATS: dict[str, type[ExportFormat]] = {
    cls.name: cls for cls in (JsonlFormat, ImagefolderFormat, ExpforceCsvFormat)}


def available_formats() -> dict[str, str]:
    """Every format name, built-in and from entry points, with its ``module:Class`` target."""
    found = {name: f"{cls.__module__}:{cls.__name__}" for name, cls in BUILTIN_FORMATS.items()}
    for entry in entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(entry.name, entry.value)
    return found


def export_format(name: str) -> ExportFormat:
    """The format called name; a ConfigurationError listing the known ones otherwise."""
    formats = available_formats()
    if name not in formats:
        raise ConfigurationError(f"unknown export format {name!r}; choose one of {', '.join(formats)}")
    if name in BUILTIN_FORMATS:
        return BUILTIN_FORMATS[name]()
    module_name, _, attribute = formats[name].partition(":")
    try:
        cls = getattr(importlib.import_module(module_name), attribute)
    except (ImportError, AttributeError) as error:
        raise ConfigurationError(f"export format {name!r} ({formats[name]}) cannot be loaded: {error}") from error
    made = cls()
    if not isinstance(made, ExportFormat):
        raise ConfigurationError(f"export format {name!r} ({formats[name]}) is not an ExportFormat")
    return made
