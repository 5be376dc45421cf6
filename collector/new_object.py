"""An object in no catalog, measured on a hardware rig with only an id and a name.

``collect run --object new_thing --name "..."`` measures an object that a person has just put on a real rig: the
gripper finds its width (the contact gap, kept as the session's ``width_mm_measured``) and the arm weighs it during
the lift (``mass_g_measured``, forcepool.collector.mass_estimate). A simulation cannot do this: it builds the
object from its catalog entry (shape, size, mass, friction), so a simulated rig refuses a new object.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from forcepool.datasets.catalog import OBJECT_ID_RE, Catalog
from forcepool.drivers.interfaces import Rig
from forcepool.protocols.errors import ConfigurationError


@dataclass(frozen=True)
class NewObject:
    """An object known only by its id (a slug, as a catalog's) and its name; everything else is measured."""

    id: str
    name: str

    def to_dict(self) -> dict[str, Any]:
        """The session's snapshot of the object: its id and name (no catalog mass, size or category)."""
        return {"id": self.id, "name": self.name}


def new_object(object_id: str, name: str, catalog: Catalog) -> NewObject:
    """The new object ``object_id`` named ``name``; a ConfigurationError when the id is not a slug, the name is
    empty, or the catalog already holds the id (then it is measured as the catalog's, without --name)."""
    if not OBJECT_ID_RE.match(object_id):
        raise ConfigurationError(f"--object {object_id!r}: an object id is a slug of lower-case letters, digits, '_' "
                                 "and '-'")
    if not name.strip():
        raise ConfigurationError("--name must not be empty")
    if object_id in catalog:
        raise ConfigurationError(f"{object_id!r} is in the catalog already",
                                 hint=f"measure it as the catalog's: collect run --object {object_id} (no --name)")
    return NewObject(object_id, name.strip())


def check_rig_can_measure(rig: Rig, obj: object) -> None:
    """Refuse a new object on a simulated rig, which can only build an object from its catalog entry."""
    if isinstance(obj, NewObject) and rig.simulated:
        raise ConfigurationError(
            f"{obj.id!r} is in no catalog, and the {rig.name!r} rig is simulated: the simulation builds the object "
            "from its catalog entry (shape, size_mm, mass_g, friction)",
            hint="add it to a catalog file and pass --catalog FILE, or measure it on a hardware rig (--rig FILE)",
        )
