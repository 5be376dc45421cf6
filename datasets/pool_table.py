"""The pool as a table: one row per object's latest successful session, with its latest description."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from forcepool.datasets.descriptions import latest_descriptions
from forcepool.datasets.pool import Pool
from forcepool.datasets.pool_files import OBJECTS_DIR, SESSIONS_DIR
from forcepool.datasets.pool_index import table_fields_by_object
from forcepool.protocols.errors import PoolError

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["POOL_TABLE_COLUMNS", "load_pool_table", "pool_table_rows"]

POOL_TABLE_COLUMNS = ["id", "name", "category", "mass_g", "mass_g_measured", "description", "image_path", "f_star_n",
                      "f_star_verified", "trial_forces_n", "source", "session_id", "started_at", "ended_at",
                      "n_sessions"]


def pool_table_rows(root: Path) -> list[dict[str, Any]]:
    """The pool table as plain rows (dicts keyed by POOL_TABLE_COLUMNS), sorted by id; see :func:`load_pool_table`.
    For readers that need no DataFrame (pandas takes a third of a second to import)."""
    pool = Pool(Path(root))
    if not pool.root.exists():
        raise PoolError(f"{pool.root}: no pool here (the directory does not exist)")
    described = latest_descriptions(pool.root)
    objects_dir = os.path.join(pool.root, OBJECTS_DIR)
    rows = []
    for object_id, sessions in table_fields_by_object(pool).items():  # sorted by id, oldest first within each
        measured = [s for s in sessions if s.measured]
        if not measured:
            continue
        latest = measured[-1]
        directory = f"{objects_dir}{os.sep}{object_id}{os.sep}{SESSIONS_DIR}{os.sep}{latest.session_id}"
        rows.append({
            "id": object_id, "name": latest.name, "category": latest.category, "mass_g": latest.mass_g,
            "mass_g_measured": latest.mass_g_measured,
            "description": described[object_id].text if object_id in described else latest.description,
            "image_path": None if latest.image is None else f"{directory}{os.sep}{latest.image}",
            "f_star_n": latest.f_star_n, "f_star_verified": latest.f_star_verified,
            "trial_forces_n": list(latest.trial_forces_n), "source": latest.source,
            "session_id": latest.session_id, "started_at": latest.started_at, "ended_at": latest.ended_at,
            "n_sessions": len(sessions),
        })
    return rows


def load_pool_table(root: Path) -> pd.DataFrame:
    """One row per object's latest successful ("measured") session, sorted by id.

    Columns (see POOL_TABLE_COLUMNS): id, name, category (one of the catalog's, or "unknown" for an imported object
    the catalog does not know), mass_g (the catalog's), mass_g_measured (weighed on the arm, the session's median
    in g; None where the arm senses no force, the mass was below its resolution, or the session predates it),
    description (the latest one given with ``collect pool describe``, else the
    session's catalog snapshot's), image_path (absolute path of the first trial's image, or an imported session's
    image; str or None), f_star_n (N), f_star_verified (whether lifts prove it, see SessionRecord.verified),
    trial_forces_n (the trials' forces in N; empty for an imported session),
    source, session_id, started_at, ended_at, n_sessions (all sessions of the object, whatever their status). An
    empty pool gives an empty DataFrame with these columns; a root that does not exist is a PoolError (most likely
    a wrong path). The sessions are read through the pool's index (forcepool.datasets.pool_index).
    """
    import pandas as pd  # a third of a second to import: only the table's readers pay it

    return pd.DataFrame(pool_table_rows(root), columns=POOL_TABLE_COLUMNS)
