"""``collect pool``: the experience pool: list, show, describe, import, pending, check."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import typer
from rich.table import Table

from forcepool.collector.cli.exit_codes import EXIT_OK
from forcepool.collector.cli.options import JsonOption, PoolOption, print_json
from forcepool.collector.cli.pool_data import check_command, describe_command, import_command
from forcepool.collector.cli.support import err_console, exits_cleanly, out_console
from forcepool.collector.cli.teleop import pending_command
from forcepool.datasets.pool import Pool
from forcepool.datasets.pool_table import load_pool_table
from forcepool.protocols.errors import ConfigurationError

pool_app = typer.Typer(help="The experience pool.", no_args_is_help=True)
_err = err_console
_out = out_console


def _plain(value: Any) -> Any:
    """A pandas cell as plain JSON data: arrays become lists, missing values null."""
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, float) and math.isnan(value):
        return None
    return value


#: Past this many rows `pool list` prints plain columns even on a terminal: rich lays out about 2,000 rows a second.
RICH_TABLE_MAX_ROWS = 200


@pool_app.command("list")
@exits_cleanly
def pool_list(pool: Path = PoolOption, json_output: bool = JsonOption) -> int:
    """List the pool: one row per object's latest successful measurement."""
    table_df = load_pool_table(pool)
    unfinished = Pool(pool).incomplete_sessions()
    if unfinished:
        _err.print(
            f"note: {len(unfinished)} unfinished session(s) in {pool / '.staging'}, left by campaigns that did not end "
            "(their files are kept there, never listed)",
            markup=False,
        )
    if json_output:
        print_json([{k: _plain(v) for k, v in row.items()} for row in table_df.to_dict(orient="records")])
        return EXIT_OK
    count = len(table_df)
    title = f"{count} object{'' if count == 1 else 's'} measured in {pool}/"
    cells = {
        "id": table_df["id"], "category": table_df["category"],
        "mass (g)": [f"{mass_g:g}" for mass_g in table_df["mass_g"]],
        "F* (N)": [f"{f_star_n:.2f}" for f_star_n in table_df["f_star_n"]],
        "verified": ["yes" if verified else "no" for verified in table_df["f_star_verified"]],
        "trial forces (N)": [", ".join(f"{f:.2f}" for f in forces) for forces in table_df["trial_forces_n"]],
        "source": table_df["source"], "sessions": [str(n) for n in table_df["n_sessions"]],
    }
    if _out.is_terminal and count <= RICH_TABLE_MAX_ROWS:
        table = Table(title=title)
        for column in cells:
            table.add_column(column)
        for row in zip(*cells.values(), strict=True):
            table.add_row(*row)
        _out.print(table)
    else:  # a pipe, or too many rows for rich (about half a millisecond a row): plain columns, nothing cut
        import pandas as pd

        print(title)
        print(pd.DataFrame(cells).to_string(index=False, max_colwidth=None) if count else "")
    return EXIT_OK


@pool_app.command("show")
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


pool_app.command("describe")(describe_command)
pool_app.command("import")(import_command)
pool_app.command("pending")(pending_command)
pool_app.command("check")(check_command)
