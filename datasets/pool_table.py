"""The pool as a table: one row per object's latest successful session, with its latest description."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from forcepool.datasets.descriptions import latest_descriptions
from forcepool.datasets.pool import Pool, SessionRecord
from forcepool.datasets.records import SessionStatus
from forcepool.protocols.errors import PoolError

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["POOL_TABLE_COLUMNS", "load_pool_table"]

POOL_TABLE_COLUMNS = ["id", "name", "category", "mass_g", "mass_g_measured", "description", "image_path", "f_star_n",
                      "f_star_verified", "trial_forces_n", "source", "session_id", "started_at", "ended_at",
                      "n_sessions"]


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
    a wrong path).
    """
    import pandas as pd  # a third of a second to import: only the table's readers pay it


    pool = Pool(Path(root))
    if not pool.root.exists():
        raise PoolError(f"{pool.root}: no pool here (the directory does not exist)")
    described = latest_descriptions(pool.root)
    by_object: dict[str, list[SessionRecord]] = {}
    for session in pool.sessions():  # one pass over the pool; oldest first within each object
        by_object.setdefault(session.object_id, []).append(session)
    rows = []
    for object_id in sorted(by_object):
        sessions = by_object[object_id]
        measured = [s for s in sessions if s.status == SessionStatus.MEASURED]
        if not measured:
            continue
        latest = measured[-1]
        obj = latest.object
        trials = latest.trials
        image = latest.image_path
        description = described[object_id].text if object_id in described else obj.get("description", "")
        rows.append({
            "id": object_id, "name": obj.get("name"), "category": obj.get("category"),
            "mass_g": obj.get("mass_g"), "mass_g_measured": latest.data.mass_g_measured, "description": description,
            "image_path": None if image is None else str(image), "f_star_n": latest.f_star_n,
            "f_star_verified": latest.verified,
            "trial_forces_n": [t.force_n for t in trials if t.force_n is not None],
            "source": latest.source, "session_id": latest.session_id, "started_at": latest.started_at,
            "ended_at": latest.ended_at, "n_sessions": len(sessions),
        })
    return pd.DataFrame(rows, columns=POOL_TABLE_COLUMNS)
