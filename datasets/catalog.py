"""The object catalog: the everyday objects forcepool can measure, with mass, shape, size and friction.

The built-in catalog is ``objects.toml`` next to this module. Users add or override objects with their own TOML
files of the same form (an object with the same ``id`` replaces the built-in one)::

    [[object]]
    id = "mustard"                 # slug: lower-case letters, digits, '_' and '-'
    name = "mustard bottle"
    category = "bottle"            # fragile-light, fragile-heavy, cuboid, cylinder, bottle, odd
    mass_g = 603.0
    shape = "box"                  # box, cylinder, sphere
    size_mm = [50.0, 85.0, 175.0]  # box [x, y, z]; cylinder [diameter, height]; sphere [diameter]
    friction = 0.7                 # Coulomb coefficient against the pads, > 0
    description = "..."            # optional
    crush_force_n = 25.0           # optional, fragile objects
    rgba = [1.0, 0.9, 0.1, 1.0]    # optional, 4 floats in 0..1

x (the first size) is the width between the fingers. Every mistake in a file is one :class:`ConfigurationError`
naming the file, the object and the field.
"""

from __future__ import annotations

import difflib
import re
import tomllib
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal, get_args

from pydantic import Field, PositiveFloat, field_validator, model_validator

from forcepool.protocols.errors import ConfigurationError
from forcepool.protocols.validation import ListAsTuple, SettingsModel, validate_model

__all__ = [
    "CATEGORIES",
    "SHAPES",
    "Catalog",
    "CatalogObject",
    "builtin_catalog_text",
    "closest_ids",
    "did_you_mean",
    "load_catalog",
    "parse_catalog_text",
]

#: The six object categories of the Exp-Force paper.
Category = Literal["fragile-light", "fragile-heavy", "cuboid", "cylinder", "bottle", "odd"]
CATEGORIES: tuple[str, ...] = get_args(Category)
#: Shapes the simulation can build, with the number of sizes each takes.
Shape = Literal["box", "cylinder", "sphere"]
SHAPES: dict[str, int] = {"box": 3, "cylinder": 2, "sphere": 1}
_SIZE_NAMES: dict[str, str] = {"box": "[x, y, z]", "cylinder": "[diameter, height]", "sphere": "[diameter]"}
#: The physical ranges of what the pool holds about an object: every entry point (catalog, session, import)
#: refuses a mass or a force outside them, so that no absurd value becomes a label or breaks a report.
MAX_MASS_G = 100_000.0
MAX_FORCE_N = 200.0
#: An object id: a slug that is also a folder name in the pool, so it has a length that every file system takes.
OBJECT_ID_MAX_CHARS = 64
OBJECT_ID_RE = re.compile(r"^[a-z0-9][a-z0-9_-]{0,%d}$" % (OBJECT_ID_MAX_CHARS - 1))
_DEFAULT_RGBA: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 1.0)
BUILTIN_NAME = "objects.toml"


class CatalogObject(SettingsModel):
    """One object of the catalog.

    Attributes:
        id: slug naming the object (``"mustard"``).
        name: human-readable name.
        category: one of :data:`CATEGORIES`.
        mass_g: mass in grams.
        shape: ``"box"``, ``"cylinder"`` or ``"sphere"``.
        size_mm: box (x, y, z); cylinder (diameter, height); sphere (diameter,), in millimetres; x is the width
            between the fingers.
        friction: Coulomb friction coefficient against the gripper pads (dimensionless, > 0).
        description: one short sentence.
        crush_force_n: grasp force in newtons at which a fragile object is damaged, or None.
        rgba: colour for rendering, 4 floats in 0..1.
    """

    what: ClassVar[str] = "catalog object"
    noun: ClassVar[str] = "field"

    id: str
    name: str
    category: Category
    mass_g: float = Field(gt=0, le=MAX_MASS_G)
    shape: Shape
    size_mm: Annotated[tuple[PositiveFloat, ...], ListAsTuple]
    friction: float = Field(gt=0)
    description: str = ""
    crush_force_n: float | None = Field(None, gt=0)
    rgba: Annotated[tuple[float, ...], ListAsTuple] = _DEFAULT_RGBA

    @field_validator("id")
    @classmethod
    def _slug(cls, object_id: str) -> str:
        if not OBJECT_ID_RE.match(object_id):
            raise ValueError("must be a slug of lower-case letters, digits, '_' and '-', at most "
                             f"{OBJECT_ID_MAX_CHARS} characters")
        return object_id

    @field_validator("name")
    @classmethod
    def _named(cls, name: str) -> str:
        if not name.strip():
            raise ValueError("must not be empty")
        return name.strip()

    @field_validator("rgba")
    @classmethod
    def _colour(cls, rgba: tuple[float, ...]) -> tuple[float, ...]:
        if len(rgba) != 4 or any(not 0.0 <= value <= 1.0 for value in rgba):
            raise ValueError("must be 4 numbers in 0..1")
        return rgba

    @model_validator(mode="after")
    def _sized_for_its_shape(self) -> CatalogObject:
        if len(self.size_mm) != SHAPES[self.shape]:
            raise ValueError(f"size_mm of a {self.shape} must be {_SIZE_NAMES[self.shape]} ({SHAPES[self.shape]} "
                             f"numbers), got {len(self.size_mm)}")
        return self

    @property
    def grasp_width_mm(self) -> float:
        """Width between the fingers when grasped, in millimetres (the first size)."""
        return self.size_mm[0]

    @property
    def hold_force_n(self) -> float:
        """The ideal two-finger grasp force that just holds the object, m g / friction, in newtons."""
        return self.mass_g / 1000.0 * 9.81 / self.friction

    @property
    def fragile(self) -> bool:
        """True for the two fragile categories."""
        return self.category.startswith("fragile")

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready snapshot of this object (lists instead of tuples), as stored in a pool session."""
        d = self.model_dump()
        d["size_mm"] = list(self.size_mm)
        d["rgba"] = list(self.rgba)
        return d


class Catalog:
    """A set of :class:`CatalogObject` by id, in file order. Iterating yields the objects."""

    def __init__(self, objects: Sequence[CatalogObject] = ()) -> None:
        self._objects: dict[str, CatalogObject] = {}
        for obj in objects:
            self._objects[obj.id] = obj

    def __iter__(self) -> Iterator[CatalogObject]:
        return iter(self._objects.values())

    def __len__(self) -> int:
        return len(self._objects)

    def __contains__(self, object_id: object) -> bool:
        return object_id in self._objects

    def __getitem__(self, object_id: str) -> CatalogObject:
        return self.get(object_id)

    def ids(self) -> list[str]:
        """All object ids, in catalog order."""
        return list(self._objects)

    def get(self, object_id: str) -> CatalogObject:
        """The object with this id; an unknown id is a ConfigurationError that suggests close ids."""
        try:
            return self._objects[object_id]
        except KeyError:
            raise ConfigurationError(f"unknown object {object_id!r}{did_you_mean(object_id, self._objects)}") from None

    def closest_ids(self, unknown_id: str, n: int = 3) -> list[str]:
        """Up to n known ids that look like unknown_id (difflib), best first, for a "did you mean"."""
        return closest_ids(unknown_id, self._objects, n)

    def merged(self, other: Catalog) -> Catalog:
        """A new catalog with other's objects added; an object of other replaces one with the same id."""
        merged = dict(self._objects)
        merged.update(other._objects)
        return Catalog(list(merged.values()))


def closest_ids(unknown_id: str, known_ids: Iterable[str], n: int = 3) -> list[str]:
    """Up to n of known_ids that look like unknown_id (difflib), best first."""
    return difflib.get_close_matches(unknown_id, list(known_ids), n=n, cutoff=0.5)


def did_you_mean(unknown_id: str, known_ids: Iterable[str]) -> str:
    """The "; did you mean 'a', 'b'?" that an unknown id's error ends with, or "" when no known id is close; every
    command that takes an object id (run, describe, pool show) says it the same way."""
    close = closest_ids(unknown_id, known_ids)
    return f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""


def _fail(source: str, where: str, message: str) -> ConfigurationError:
    return ConfigurationError(f"{source}: {where}: {message}")


def _object_where(index: int, object_id: Any) -> str:
    """Which object of a file an error is about, as its author counts them: "[[object]] 2 ('mug')", from 1."""
    return f"[[object]] {index + 1}" + (f" ({object_id!r})" if isinstance(object_id, str) else "")


def _parse_object(source: str, index: int, table: Any) -> CatalogObject:
    where = _object_where(index, table.get("id") if isinstance(table, dict) else None)
    return validate_model(CatalogObject, table, f"{source}: {where}", noun="field")


def parse_catalog_text(text: str, source: str = "<string>") -> Catalog:
    """Parse catalog TOML text; source names the file in error messages. Raises ConfigurationError."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigurationError(f"{source}: not valid TOML: {exc}") from None
    unknown = sorted(set(data) - {"object"})
    if unknown:
        raise ConfigurationError(f"{source}: unknown top-level key(s) {', '.join(map(repr, unknown))}; "
                                 "a catalog holds only [[object]] tables")
    tables = data.get("object", [])
    if not isinstance(tables, list):
        raise ConfigurationError(f"{source}: 'object' must be an array of tables ([[object]])")
    objects: list[CatalogObject] = []
    seen: set[str] = set()
    for index, table in enumerate(tables):
        obj = _parse_object(source, index, table)
        if obj.id in seen:
            raise _fail(source, _object_where(index, obj.id), "duplicate id in this file")
        seen.add(obj.id)
        objects.append(obj)
    return Catalog(objects)


def builtin_catalog_text() -> str:
    """The text of the built-in objects.toml shipped with forcepool.datasets."""
    # Beside this module, not through importlib.resources: forcepool.datasets is a namespace package, and Python
    # 3.11's resource reader fails on the path an editable install gives one.
    return Path(__file__).with_name(BUILTIN_NAME).read_text(encoding="utf-8")


def load_catalog(extra_files: Sequence[Path] = ()) -> Catalog:
    """The built-in catalog plus user catalog files, in order; a later object replaces one with the same id.

    Raises ConfigurationError naming the file, the object (id or index) and the field for any bad entry, and
    for a file that cannot be read.
    """
    return parse_catalog_text(builtin_catalog_text(), source=f"built-in {BUILTIN_NAME}").merged(
        load_catalog_files(extra_files))


def load_catalog_files(files: Sequence[Path]) -> Catalog:
    """The objects of user catalog files alone (no built-in ones), in order; a later object replaces one with the
    same id. Errors as :func:`load_catalog`."""
    catalog = Catalog()
    for path in files:
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigurationError(f"{path}: cannot read catalog file: {exc}") from None
        catalog = catalog.merged(parse_catalog_text(text, source=str(path)))
    return catalog
