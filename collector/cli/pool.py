"""``collect pool list`` and ``collect pool show``: the pool's table and one object's sessions."""

from __future__ import annotations

from pathlib import Path

import typer

import forcepool.collector.cli.support as support
from forcepool.collector.cli.exit_codes import EXIT_OK
from forcepool.collector.cli.options import JsonOption, PoolOption, print_json
from forcepool.collector.cli.support import exits_cleanly, print_table
from forcepool.datasets.catalog import did_you_mean
from forcepool.datasets.pool import Pool
from forcepool.datasets.pool_table import pool_table_rows
from forcepool.protocols.errors import ConfigurationError


@exits_cleanly
def pool_list(pool: Path = PoolOption, json_output: bool = JsonOption) -> int:
    """List the pool: one row per object's latest successful measurement."""
    rows = pool_table_rows(pool)
    unfinished = Pool(pool).incomplete_sessions()
    if unfinished:
        support.err_console.print(
            f"note: {len(unfinished)} unfinished session(s) in {pool / '.staging'}, left by campaigns that did not end "
            "(their files are kept there, never listed)",
            markup=False,
        )
    if json_output:
        print_json(rows)
        return EXIT_OK
    count = len(rows)
    title = f"{count} object{'' if count == 1 else 's'} measured in {pool}/"
    cells = {
        "id": [row["id"] for row in rows], "category": [str(row["category"]) for row in rows],
        "mass (g)": [f"{row['mass_g']:g}" if row["mass_g"] is not None else "-" for row in rows],
        "F* (N)": [f"{row['f_star_n']:.2f}" for row in rows],
        "verified": ["yes" if row["f_star_verified"] else "no" for row in rows],
        "trial forces (N)": [", ".join(f"{f:.2f}" for f in row["trial_forces_n"]) for row in rows],
        "source": [row["source"] for row in rows], "sessions": [str(row["n_sessions"]) for row in rows],
    }
    print_table(title, cells, numeric=("mass (g)", "F* (N)", "sessions"))
    return EXIT_OK


@exits_cleanly
def pool_show(
    object_id: str = typer.Argument(..., help="The object's id."),
    pool: Path = PoolOption,
    json_output: bool = JsonOption,
) -> int:
    """Show every session of one object, oldest first, with its trials."""
    out = support.out_console
    sessions = Pool(pool).sessions(object_id)
    if not sessions:
        hint = did_you_mean(object_id, Pool(pool).object_ids())  # the same "did you mean" as run and describe
        raise ConfigurationError(f"no sessions of {object_id!r} in {pool}/{hint}")
    if json_output:
        print_json({"object": object_id, "sessions": [{**s.record, "dir": str(s.dir)} for s in sessions]})
        return EXIT_OK
    for s in sessions:
        f_star = f"{s.f_star_n:.2f} N" if s.f_star_n is not None else "none"
        if s.f_star_n is not None:
            f_star += " (verified)" if s.verified else " (not verified)"
        protocol_n = s.data.f_star_protocol_n
        if protocol_n is not None and protocol_n != s.f_star_n:
            f_star += f", protocol {protocol_n:.2f} N"
        out.print(f"[bold]{s.session_id}[/]  {s.status}  F* {f_star}  source {s.source}  {s.started_at}")
        if s.data.failure_reason:
            out.print(f"  reason: {s.data.failure_reason}", markup=False)
        if s.data.mass_resolution_g is not None:
            weighed = f"{s.data.mass_g_measured:.1f} g" if s.data.mass_g_measured is not None \
                else f"below the {s.data.mass_resolution_g:.1f} g resolution"
            catalog_g = s.object.get("mass_g")
            catalog = "in no catalog" if catalog_g is None else f"catalog {catalog_g} g"
            out.print(f"  mass: weighed {weighed}, {catalog}", markup=False)
        if s.data.width_mm_measured is not None:
            out.print(f"  width: {s.data.width_mm_measured:.1f} mm at contact", markup=False)
        for t in s.trials:
            force = f"{t.force_n:.3f} N" if t.force_n is not None else "-"
            log = t.log_path.relative_to(s.dir)
            out.print(f"  trial {t.index}: {t.status}  {force}  slips {t.slip_events}  {log}", markup=False)
        for lift in s.data.verification.lifts if s.data.verification else []:
            role = f"  ({lift.evidence.replace('_', ' ')})" if lift.evidence else ""
            out.print(f"  verification lift {lift.index}: {lift.outcome} at {lift.target_force_n:.2f} N  "
                      f"{lift.log}{role}", markup=False)
        out.print(f"  in {s.dir}", markup=False)
    return EXIT_OK

