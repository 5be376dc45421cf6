"""The `collect` command line (its exit codes are in forcepool.collector.cli_support and `collect --help`)."""

from __future__ import annotations

import dataclasses
import logging
import math
from pathlib import Path
from typing import Any, Optional

import typer
from rich.table import Table

from forcepool.collector.analysis_cli import evaluate_command, log_app, report_command
from forcepool.collector.calibrate_cli import calibrate_app
from forcepool.collector.campaign import CampaignInterrupted, CampaignResult, run_campaign
from forcepool.collector.cli_options import (
    CatalogOption,
    JsonOption,
    PoolOption,
    RigOption,
    lookup_object,
    print_json,
    protocol_params,
    resolve_force_limit_n,
)
from forcepool.collector.cli_support import (
    EXIT_CODES_HELP,
    EXIT_DEVICE_FAULT,
    EXIT_INTERRUPTED,
    EXIT_NEEDS_TELEOP,
    EXIT_OK,
    err_console,
    exits_cleanly,
    out_console,
)
from forcepool.collector.display import CampaignDisplay, summary_table
from forcepool.collector.doctor import check_rig
from forcepool.collector.emulate_cli import emulate_app
from forcepool.collector.grasp_cli import grasp_command
from forcepool.collector.pool_data_cli import check_command, describe_command, export_command, import_command
from forcepool.collector.teleop_cli import offer_teleop, pending_command, teleop_command
from forcepool.datasets.catalog import load_catalog
from forcepool.datasets.pool import Pool
from forcepool.datasets.pool_table import load_pool_table
from forcepool.datasets.records import SessionStatus
from forcepool.drivers.registry import DEFAULT_FORCE_LIMIT_N
from forcepool.drivers.rig_file import open_rig_spec, resolve_rig_spec
from forcepool.protocols.errors import ConfigurationError

app = typer.Typer(
    help="Measure minimum grasp forces (F*) and collect them into an experience pool. " + EXIT_CODES_HELP,
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
objects_app = typer.Typer(help="The object catalog.", no_args_is_help=True)
pool_app = typer.Typer(help="The experience pool.", no_args_is_help=True)
app.add_typer(objects_app, name="objects")
app.add_typer(pool_app, name="pool")


_err = err_console
_out = out_console

def _campaign_json(result: CampaignResult) -> dict[str, Any]:
    session = result.session_dir
    verification = result.verification
    return {
        "object": result.object_id,
        "status": result.status,
        "f_star_n": result.f_star_n,
        "verified": result.verified,
        "f_star_protocol_n": result.f_star_protocol_n,
        "trial_forces_n": result.trial_forces_n,
        "failure_reason": result.failure_reason,
        "session": str(session) if session else None,
        "trials": [
            {
                "index": t.index,
                "status": t.status,
                "force_n": t.force_n,
                "slip_events": t.slip_events,
                "tightenings": t.tightenings,
                "protocol_time_s": t.protocol_time_s,
                "wall_time_s": t.wall_time_s,
                "reason": t.reason,
                "log": str(session / t.log) if session else t.log,
                "image": str(session / t.image) if session and t.image else None,
            }
            for t in result.trials
        ],
        "verification": None if verification is None else {
            **verification.as_record(),
            "lifts": [
                {**dataclasses.asdict(lift), "log": str(session / lift.log) if session else lift.log}
                for lift in verification.lifts
            ],
        },
    }


@app.command()
@exits_cleanly
def run(
    object_id: str = typer.Option(..., "--object", help="The catalog id of the object to measure, e.g. mustard."),
    trials: Optional[int] = typer.Option(None, "--trials", min=1, help="Trials per object (default 3)."),
    protocol: Optional[Path] = typer.Option(
        None, "--protocol", help="A TOML file of protocol parameters (start_force_n, lift_speed_mm_s, ...)."
    ),
    catalog: Optional[list[Path]] = CatalogOption,
    pool: Path = PoolOption,
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of the simulated sensor noise (same seed, same result)."),
    rig: str = RigOption,
    force_limit_n: Optional[float] = typer.Option(
        None, "--force-limit-n",
        help="The grasp force no command may exceed, in newtons (default: the rig file's, else the protocol "
        f"file's, else {DEFAULT_FORCE_LIMIT_N:g}); never above a rig file's own limit.",
    ),
    verify: Optional[bool] = typer.Option(
        None, "--verify/--no-verify",
        help="Verify the label with fixed-force lifts (the default, or the protocol file's verify), or keep the "
        "paper's rounded median alone.",
    ),
    json_output: bool = JsonOption,
) -> int:
    """Measure one object's minimum grasp force F* and add the session to the pool.

    Runs the protocol's trials (default 3) and takes the median trial force rounded up to 0.25 N (the paper's
    label, kept as f_star_protocol_n). Then it verifies the label with fixed-force lifts: it lifts one 0.25 N level
    lower while that holds, and confirms the label itself holds (stepping up if it does not), so that F* is the
    smallest level that held with the level below it slipping; each lift's log is kept as evidence. The session
    (trial and verification logs, pre-grasp images, forces) goes into the pool. An object whose trials do not all
    succeed, or whose label cannot be verified, is recorded as needing teleoperation, with the reason, and gets no
    F*; one where a device failed is recorded as a device fault (check the rig, then measure it again).
    """
    obj = lookup_object(catalog, object_id)
    rig_spec = resolve_rig_spec(rig)
    params = protocol_params(protocol, rig_spec, force_limit_n)
    if trials is not None:
        params = params.with_overrides(trials=trials)
    if verify is not None:
        params = params.with_overrides(verify=verify)
    experience_pool = Pool(pool)
    with open_rig_spec(rig_spec, seed=seed, force_limit_n=params.force_limit_n) as the_rig:
        if json_output:
            try:
                result = run_campaign(the_rig, obj, params, experience_pool, seed=seed)
            except CampaignInterrupted as interrupted:  # stdout still gets the JSON of what was recorded
                print_json(_campaign_json(interrupted.result))
                raise
        else:
            _err.print(f"measuring [bold]{obj.name}[/] ({obj.id}, {obj.mass_g:g} g) on rig {rig_spec.name!r}")
            with CampaignDisplay(_err, obj.id, params.trials, params.lift_height_mm) as display:
                result = run_campaign(
                    the_rig, obj, params, experience_pool, seed=seed,
                    on_step=display.step, on_trial_start=display.trial_started, on_trial_end=display.trial_ended,
                    on_verification_lift=display.lift_started,
                )
    if json_output:
        print_json(_campaign_json(result))
    else:
        _out.print(summary_table(result))
        _out.print(f"session: {result.session_dir}")
    if result.status == SessionStatus.MEASURED:
        return EXIT_OK
    if result.status == SessionStatus.DEVICE_FAULT:
        if not json_output:
            _err.print(f"{obj.id}: a device failed: {result.failure_reason} (check the rig with collect doctor, then "
                       "measure it again)", markup=False)
        return EXIT_DEVICE_FAULT
    if not json_output:
        _err.print(f"{obj.id} needs teleoperation: {result.failure_reason}", markup=False)
    if not json_output:  # in a terminal, offer to measure it by hand there and then
        return offer_teleop(
            _err, obj.id, rig, pool, seed=seed, force_limit_n=params.force_limit_n, catalog=catalog, protocol=protocol
        )
    return EXIT_NEEDS_TELEOP


@objects_app.command("list")
@exits_cleanly
def objects_list(catalog: Optional[list[Path]] = CatalogOption, json_output: bool = JsonOption) -> int:
    """List the objects in the catalog (built-in plus --catalog files)."""
    objects = list(load_catalog(list(catalog or [])))
    if json_output:
        print_json([obj.to_dict() for obj in objects])
        return EXIT_OK
    table = Table(title=f"{len(objects)} objects")
    for column in ("id", "name", "category", "mass (g)", "shape", "size (mm)", "friction"):
        table.add_column(column)
    for obj in objects:
        size = " x ".join(f"{v:g}" for v in obj.size_mm)
        table.add_row(obj.id, obj.name, obj.category, f"{obj.mass_g:g}", obj.shape, size, f"{obj.friction:g}")
    _out.print(table)
    return EXIT_OK


def _plain(value: Any) -> Any:
    """A pandas cell as plain JSON data: arrays become lists, missing values null."""
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, float) and math.isnan(value):
        return None
    return value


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
    table = Table(title=f"{count} object{'' if count == 1 else 's'} measured in {pool}/")
    for column in ("id", "category", "mass (g)", "F* (N)", "verified", "trial forces (N)", "source", "sessions"):
        table.add_column(column)
    for row in table_df.itertuples(index=False):
        forces = ", ".join(f"{f:.2f}" for f in row.trial_forces_n)
        table.add_row(
            row.id, row.category, f"{row.mass_g:g}", f"{row.f_star_n:.2f}", "yes" if row.f_star_verified else "no",
            forces, row.source, str(row.n_sessions)
        )
    _out.print(table)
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
        protocol_n = s.record.get("f_star_protocol_n")
        if protocol_n is not None and protocol_n != s.f_star_n:
            f_star += f", protocol {protocol_n:.2f} N"
        _out.print(f"[bold]{s.session_id}[/]  {s.status}  F* {f_star}  source {s.source}  {s.started_at}")
        if s.record.get("failure_reason"):
            _out.print(f"  reason: {s.record['failure_reason']}", markup=False)
        for t in s.trials:
            force = f"{t.force_n:.3f} N" if t.force_n is not None else "-"
            log = t.log_path.relative_to(s.dir)
            _out.print(f"  trial {t.index}: {t.status}  {force}  slips {t.slip_events}  {log}", markup=False)
        for lift in (s.record.get("verification") or {}).get("lifts", []):
            role = f"  ({lift['evidence'].replace('_', ' ')})" if lift.get("evidence") else ""
            _out.print(f"  verification lift {lift['index']}: {lift['outcome']} at {lift['target_force_n']:.2f} N  "
                       f"{lift['log']}{role}", markup=False)
        _out.print(f"  in {s.dir}", markup=False)
    return EXIT_OK


@app.command()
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


# The commands defined in their own modules, in the order `collect --help` lists them after the ones above.
app.command("teleop")(teleop_command)
app.command("grasp")(grasp_command)
app.command("export")(export_command)
pool_app.command("describe")(describe_command)
pool_app.command("import")(import_command)
pool_app.command("pending")(pending_command)
pool_app.command("check")(check_command)
app.command("report")(report_command)
app.add_typer(log_app, name="log")
app.command("evaluate")(evaluate_command)
app.add_typer(emulate_app, name="emulate")
app.add_typer(calibrate_app, name="calibrate")


def main() -> None:
    """Entry point of the `collect` console script."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        app()
    except KeyboardInterrupt:  # before a command's own handling is in place (start-up, imports)
        err_console.print("interrupted")
        raise SystemExit(EXIT_INTERRUPTED) from None


if __name__ == "__main__":
    main()
