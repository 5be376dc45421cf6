"""``collect run``: measure one object's F* on a rig and add the session to the pool."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Optional

import typer

from forcepool.collector.campaign import CampaignInterrupted, CampaignResult, run_campaign
from forcepool.collector.cli.exit_codes import EXIT_DEVICE_FAULT, EXIT_NEEDS_TELEOP, EXIT_OK
from forcepool.collector.cli.options import (
    CatalogOption,
    JsonOption,
    PoolOption,
    RigOption,
    lookup_object,
    print_json,
    protocol_params,
)
from forcepool.collector.cli.support import err_console, exits_cleanly, out_console
from forcepool.collector.cli.teleop import offer_teleop
from forcepool.collector.display import CampaignDisplay, summary_table
from forcepool.datasets.pool import Pool
from forcepool.datasets.records import SessionStatus
from forcepool.drivers.registry import DEFAULT_FORCE_LIMIT_N
from forcepool.drivers.rig_file import open_rig_spec, resolve_rig_spec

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
