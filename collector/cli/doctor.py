"""``collect doctor``: check each device of a rig, with a hint for each failure."""

from __future__ import annotations

import dataclasses
from typing import Optional

import typer
from rich.table import Table

from forcepool.collector.cli.exit_codes import EXIT_DEVICE_FAULT, EXIT_OK
from forcepool.collector.cli.options import JsonOption, RigOption, print_json, resolve_force_limit_n
from forcepool.collector.cli.support import exits_cleanly, out_console
from forcepool.collector.doctor import check_rig
from forcepool.drivers.registry import DEFAULT_FORCE_LIMIT_N
from forcepool.drivers.rig_file import resolve_rig_spec

_out = out_console


@exits_cleanly
def doctor(
    rig: str = RigOption,
    force_limit_n: Optional[float] = typer.Option(
        None, "--force-limit-n",
        help=f"The force limit to open the gripper with, in N (default {DEFAULT_FORCE_LIMIT_N:g}).",
    ),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of simulated noise, for simulated rigs."),
    json_output: bool = JsonOption,
) -> int:
    """Check each device of a rig: found or not, model and firmware, stream rate, last error, and what to try.

    Exits 0 when every device is healthy, 4 when any is not.
    """
    rig_spec = resolve_rig_spec(rig)
    limit_n = resolve_force_limit_n(rig_spec, force_limit_n, DEFAULT_FORCE_LIMIT_N)
    checks = check_rig(rig_spec, seed=seed, force_limit_n=limit_n)
    healthy = all(check.healthy for check in checks)
    if json_output:
        print_json({"rig": rig_spec.name, "healthy": healthy, "devices": [dataclasses.asdict(c) for c in checks]})
    else:
        table = Table(title=f"rig {rig_spec.name}: {'every device healthy' if healthy else 'NOT healthy'}")
        for column in ("device", "backend", "status", "model", "details", "stream (Hz)"):
            table.add_column(column)
        for check in checks:
            table.add_row(
                check.kind, check.backend, "ok" if check.healthy else "[red]FAILED[/]", check.model, check.details,
                f"{check.rate_hz:.0f}" if check.rate_hz is not None else "",
            )
        _out.print(table)
        for check in checks:
            if check.error:
                _out.print(f"{check.kind}: {check.error}", markup=False, highlight=False)
            if check.hint:
                _out.print(f"  hint: {check.hint}", markup=False, highlight=False)
    return EXIT_OK if healthy else EXIT_DEVICE_FAULT
