"""``collect pool list`` and ``collect pool show``: the pool's table and one object's sessions."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from forcepool.collector.cli.exit_codes import EXIT_OK
from forcepool.collector.cli.options import JsonOption, PoolOption, print_json
from forcepool.collector.cli.support import err_console, exits_cleanly, out_console
from forcepool.datasets.pool import Pool
from forcepool.datasets.pool_table import pool_table_rows
from forcepool.protocols.errors import ConfigurationError

_err = err_console
_out = out_console


#: Past this many rows `pool list` prints plain columns even on a terminal: rich lays out about 2,000 rows a second.
RICH_TABLE_MAX_ROWS = 200


@exits_cleanly
def pool_list(pool: Path = PoolOption, json_output: bool = JsonOption) -> int:
    """List the pool: one row per object's latest successful measurement."""
    rows = pool_table_rows(pool)
    unfinished = Pool(pool).incomplete_sessions()
    if unfinished:
        _err.print(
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
    if _out.is_terminal and count <= RICH_TABLE_MAX_ROWS:
        table = Table(title=title)
        for column in cells:
            table.add_column(column)
        for cells_of_row in zip(*cells.values(), strict=True):
            table.add_row(*cells_of_row)
        _out.print(table)
    else:  # a pipe, or too many rows for rich (about half a millisecond a row): plain columns, nothing cut
        print(title)
        if count:
            print(plain_columns(cells))
    return EXIT_OK


def plain_columns(cells: dict[str, list[str]]) -> str:
    """Columns of text under their headers, two spaces apart, numbers right-aligned, nothing cut."""
    numeric = {"mass (g)", "F* (N)", "sessions"}
    widths = {header: max(len(header), *(len(cell) for cell in column)) for header, column in cells.items()}

    def line(values: list[str]) -> str:
        return "  ".join(value.rjust(widths[h]) if h in numeric else value.ljust(widths[h])
                         for h, value in zip(cells, values, strict=True)).rstrip()

    return "\n".join([line(list(cells)), *(line(list(row)) for row in zip(*cells.values(), strict=True))])


@exits_cleanly
def pool_show(
    object_id: str = typer.Argument(..., help="The object's id."),
    pool: Path = PoolOption,
    json_output: bool = JsonOption,
) -> int:
    """Show every session of one object, oldest first, with its trials."""
    sessions = Pool(pool).sessions(object_id)
    if not sessions:
        raise ConfigurationError(f"no sessions of {object_id!r} in {pool}/")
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
        _out.print(f"[bold]{s.session_id}[/]  {s.status}  F* {f_star}  source {s.source}  {s.started_at}")
        if s.data.failure_reason:
            _out.print(f"  reason: {s.data.failure_reason}", markup=False)
        if s.data.mass_resolution_g is not None:
            weighed = f"{s.data.mass_g_measured:.1f} g" if s.data.mass_g_measured is not None \
                else f"below the {s.data.mass_resolution_g:.1f} g resolution"
            catalog_g = s.object.get("mass_g")
            catalog = "in no catalog" if catalog_g is None else f"catalog {catalog_g} g"
            _out.print(f"  mass: weighed {weighed}, {catalog}", markup=False)
        if s.data.width_mm_measured is not None:
            _out.print(f"  width: {s.data.width_mm_measured:.1f} mm at contact", markup=False)
        for t in s.trials:
            force = f"{t.force_n:.3f} N" if t.force_n is not None else "-"
            log = t.log_path.relative_to(s.dir)
            _out.print(f"  trial {t.index}: {t.status}  {force}  slips {t.slip_events}  {log}", markup=False)
        for lift in s.data.verification.lifts if s.data.verification else []:
            role = f"  ({lift.evidence.replace('_', ' ')})" if lift.evidence else ""
            _out.print(f"  verification lift {lift.index}: {lift.outcome} at {lift.target_force_n:.2f} N  "
                       f"{lift.log}{role}", markup=False)
        _out.print(f"  in {s.dir}", markup=False)
    return EXIT_OK

