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
import math
import re
import tomllib
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from forcepool.protocols.errors import ConfigurationError

__all__ = [
    "CATEGORIES",
    "SHAPES",
    "Catalog",
    "CatalogObject",
    "builtin_catalog_text",
    "load_catalog",
    "parse_catalog_text",
]

#: The six object categories of the Exp-Force paper.
CATEGORIES: tuple[str, ...] = ("fragile-light", "fragile-heavy", "cuboid", "cylinder", "bottle", "odd")
#: Shapes the simulation can build, with the number of sizes each takes.
SHAPES: dict[str, int] = {"box": 3, "cylinder": 2, "sphere": 1}
_SIZE_NAMES: dict[str, str] = {"box": "[x, y, z]", "cylinder": "[diameter, height]", "sphere": "[diameter]"}
#: The physical ranges of what the pool holds about an object: every entry point (catalog, session, import)
#: refuses a mass or a force outside them, so that no absurd value becomes a label or breaks a report.
MAX_MASS_G = 100_000.0
MAX_FORCE_N = 200.0
#: An object id: a slug that is also a folder name in the pool, so it has a length that every file system takes.
OBJECT_ID_MAX_CHARS = 64
OBJECT_ID_RE = re.compile(r"^[a-z0-9][a-z0-9_-]{0,%d}$" % (OBJECT_ID_MAX_CHARS - 1))
_REQUIRED = ("id", "name", "category", "mass_g", "shape", "size_mm", "friction")
_OPTIONAL = ("description", "crush_force_n", "rgba")
_DEFAULT_RGBA: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 1.0)
BUILTIN_NAME = "objects.toml"


@dataclass(frozen=True)
class CatalogObject:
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

    id: str
    name: str
    category: str
    mass_g: float
    shape: str
    size_mm: tuple[float, ...]
    friction: float
    description: str = ""
    crush_force_n: float | None = None
    rgba: tuple[float, float, float, float] = _DEFAULT_RGBA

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
        d = asdict(self)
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
            close = self.closest_ids(object_id)
            hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
            raise ConfigurationError(f"unknown object {object_id!r}{hint}") from None

    def closest_ids(self, unknown_id: str, n: int = 3) -> list[str]:
        """Up to n known ids that look like unknown_id (difflib), best first, for a "did you mean"."""
        return difflib.get_close_matches(unknown_id, list(self._objects), n=n, cutoff=0.5)

    def merged(self, other: Catalog) -> Catalog:
        """A new catalog with other's objects added; an object of other replaces one with the same id."""
        merged = dict(self._objects)
        merged.update(other._objects)
        return Catalog(list(merged.values()))


def _fail(source: str, where: str, message: str) -> ConfigurationError:
    return ConfigurationError(f"{source}: {where}: {message}")


def _number(source: str, where: str, field: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail(source, where, f"field {field!r} must be a number, got {type(value).__name__} {value!r}")
    if not math.isfinite(value):
        raise _fail(source, where, f"field {field!r} must be finite, got {value!r}")
    return float(value)


def _positive(source: str, where: str, field: str, value: Any) -> float:
    number = _number(source, where, field, value)
    if number <= 0:
        raise _fail(source, where, f"field {field!r} must be > 0, got {value!r}")
    return number


def _string(source: str, where: str, field: str, value: Any) -> str:
    if not isinstance(value, str):
        raise _fail(source, where, f"field {field!r} must be a string, got {type(value).__name__} {value!r}")
    return value


def _parse_object(source: str, index: int, table: Any) -> CatalogObject:
    where = f"object #{index}"
    if not isinstance(table, dict):
        raise _fail(source, where, f"must be a table, got {type(table).__name__}")
    if isinstance(table.get("id"), str):
        where = f"object #{index} ({table['id']!r})"
    unknown = sorted(set(table) - set(_REQUIRED) - set(_OPTIONAL))
    if unknown:
        raise _fail(source, where, f"unknown field(s) {', '.join(map(repr, unknown))}; "
                                   f"known fields: {', '.join(_REQUIRED + _OPTIONAL)}")
    for field in _REQUIRED:
        if field not in table:
            raise _fail(source, where, f"missing field {field!r}")

    object_id = _string(source, where, "id", table["id"])
    if not OBJECT_ID_RE.match(object_id):
        raise _fail(source, where, "field 'id' must be a slug of lower-case letters, digits, '_' and '-', "
                                   f"at most {OBJECT_ID_MAX_CHARS} characters")
    name = _string(source, where, "name", table["name"]).strip()
    if not name:
        raise _fail(source, where, "field 'name' must not be empty")
    category = _string(source, where, "category", table["category"])
    if category not in CATEGORIES:
        raise _fail(source, where, f"field 'category' must be one of {', '.join(CATEGORIES)}; got {category!r}")
    mass_g = _positive(source, where, "mass_g", table["mass_g"])
    if mass_g > MAX_MASS_G:
        raise _fail(source, where, f"field 'mass_g' must be at most {MAX_MASS_G:g} g, got {mass_g:g}")
    shape = _string(source, where, "shape", table["shape"])
    if shape not in SHAPES:
        raise _fail(source, where, f"field 'shape' must be one of {', '.join(SHAPES)}; got {shape!r}")
    raw_size = table["size_mm"]
    if not isinstance(raw_size, list):
        raise _fail(source, where, f"field 'size_mm' must be a list of numbers, got {type(raw_size).__name__}")
    if len(raw_size) != SHAPES[shape]:
        raise _fail(source, where, f"field 'size_mm' of a {shape} must be {_SIZE_NAMES[shape]} "
                                   f"({SHAPES[shape]} numbers), got {len(raw_size)}")
    size_mm = tuple(_positive(source, where, f"size_mm[{i}]", v) for i, v in enumerate(raw_size))
    friction = _positive(source, where, "friction", table["friction"])
    description = _string(source, where, "description", table.get("description", ""))
    crush_force_n = None
    if "crush_force_n" in table:
        crush_force_n = _positive(source, where, "crush_force_n", table["crush_force_n"])
    rgba = _DEFAULT_RGBA
    if "rgba" in table:
        raw_rgba = table["rgba"]
        if not isinstance(raw_rgba, list) or len(raw_rgba) != 4:
            raise _fail(source, where, f"field 'rgba' must be a list of 4 numbers in 0..1, got {raw_rgba!r}")
        values = tuple(_number(source, where, f"rgba[{i}]", v) for i, v in enumerate(raw_rgba))
        if any(not 0.0 <= v <= 1.0 for v in values):
            raise _fail(source, where, f"field 'rgba' values must be in 0..1, got {raw_rgba!r}")
        rgba = values  # type: ignore[assignment]
    return CatalogObject(id=object_id, name=name, category=category, mass_g=mass_g, shape=shape,
                         size_mm=size_mm, friction=friction, description=description,
                         crush_force_n=crush_force_n, rgba=rgba)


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
            raise _fail(source, f"object #{index} ({obj.id!r})", "duplicate id in this file")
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
