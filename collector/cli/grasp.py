"""`collect grasp`: the real-world check of a commanded force against the pool's F* (see grasp_check).

A plain function, named in forcepool.collector.cli's COMMANDS.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Optional

import typer

from forcepool.collector.cli.exit_codes import EXIT_DEVICE_FAULT
from forcepool.collector.cli.help_text import reflow
from forcepool.collector.cli.options import (
    CatalogOption,
    ForceLimitOption,
    JsonOption,
    PoolOption,
    ProtocolOption,
    RigOption,
    SeedOption,
    lookup_object,
    object_markup,
    print_json,
    protocol_params,
)
from forcepool.collector.cli.support import err_console, exits_cleanly, out_console
from forcepool.collector.display import CampaignDisplay
from forcepool.collector.fixed_force_lift import LiftOutcome
from forcepool.collector.grasp_check import GraspCheck, Judgement, reference_f_star, run_grasp_check
from forcepool.datasets.pool import Pool
from forcepool.drivers.rig_file import open_rig_spec, resolve_rig_spec
from forcepool.protocols.errors import ConfigurationError

EXIT_APPROPRIATE = 0
EXIT_INSUFFICIENT = 10
EXIT_OVERESTIMATE = 11
EXIT_DAMAGED = 12
EXIT_NOT_JUDGED = 13

JUDGEMENT_EXIT_CODES: dict[Judgement, int] = {
    Judgement.APPROPRIATE: EXIT_APPROPRIATE,
    Judgement.INSUFFICIENT: EXIT_INSUFFICIENT,
    Judgement.OVERESTIMATE: EXIT_OVERESTIMATE,
    Judgement.DAMAGED: EXIT_DAMAGED,
}


def grasp_exit_code(check: GraspCheck) -> int:
    """The exit code of a grasp check: by judgement, 4 after a device fault, 13 when it could not be judged."""
    judgement = check.judgement.judgement
    if judgement is not None:
        return JUDGEMENT_EXIT_CODES[judgement]
    if check.result.outcome is LiftOutcome.DEVICE_FAULT:
        return EXIT_DEVICE_FAULT
    return EXIT_NOT_JUDGED


def _check_json(check: GraspCheck) -> dict[str, Any]:
    record = {k: v for k, v in check.record.stored().items() if k not in ("object", "protocol", "rig")}
    check_dir = check.check_dir
    return {
        **record,
        "object": check.object_id,
        "dir": str(check_dir) if check_dir else None,
        "log": str(check_dir / record["log"]) if check_dir else record["log"],
        "image": str(check_dir / record["image"]) if check_dir and record.get("image") else None,
        "exit_code": grasp_exit_code(check),
    }


@exits_cleanly
def grasp_command(
    object_id: str = typer.Option(..., "--object", help="The catalog id of the object, e.g. mustard."),
    force_n: float = typer.Option(..., "--force-n", help="The commanded grasp force, in newtons (the force to check)."),
    hold_s: float = typer.Option(60.0, "--hold-s", min=0.01, help="How long to hold the object up, in seconds."),
    rig: str = RigOption,
    pool: Path = PoolOption,
    f_star_n: Optional[float] = typer.Option(
        None, "--f-star-n", help="Judge against this F* (N) instead of the pool's latest measured one."
    ),
    force_limit_n: Optional[float] = ForceLimitOption,
    seed: int = SeedOption,
    catalog: Optional[list[Path]] = CatalogOption,
    protocol: Optional[Path] = ProtocolOption,
    json_output: bool = JsonOption,
) -> int:
    """Check a commanded grasp force on the rig, judged against the pool's F* for the object (the paper's test).

    One grasp: close until the grasp force reaches --force-n (then the gap is frozen: no tightening on slip), lift
    50 mm, hold for --hold-s. Insufficient: it fails to lift, or the object slips or drops within the hold.
    Overestimate: it holds, but F > 3 x F* or F > F* + 4 N. Otherwise Appropriate. On simulated rigs, also
    Damaged when a fragile object's crush force (catalog crush_force_n) was exceeded.

    The check is logged like a trial (MCAP) and recorded in POOL/grasp_checks/OBJECT/CHECK_ID/check.json.

    Exit codes: 0 appropriate, 10 insufficient, 11 overestimate, 12 damaged, 13 not judged (no contact, force
    limit, timeout), 2 bad input (a force that is not positive or not below the force limit by its margin, no F*
    in the pool), 4 device fault, 5 pool error,
    130 interrupted.
    """
    obj = lookup_object(catalog, object_id)
    rig_spec = resolve_rig_spec(rig)
    params = protocol_params(protocol, rig_spec, force_limit_n)
    experience_pool = Pool(pool)
    # Refuse before the rig opens: a force that is not a positive number, one the gripper could not hold (it caps
    # the force at the limit, so a target within the limit's margin never settles), or no F* to judge against.
    if not (math.isfinite(force_n) and force_n > 0):
        raise ConfigurationError(f"--force-n must be a positive number of newtons, got {force_n:g}")
    max_force_n = round(params.force_limit_n - params.force_limit_margin_n, 6)
    if force_n > max_force_n + 1e-9:
        raise ConfigurationError(
            f"--force-n {force_n:g} N is above {max_force_n:g} N, the force limit {params.force_limit_n:g} N less its "
            f"margin {params.force_limit_margin_n:g} N: refused"
        )
    reference_f_star(experience_pool, obj.id, f_star_n)
    with open_rig_spec(rig_spec, seed=seed, force_limit_n=params.force_limit_n) as the_rig:
        if json_output:
            check = run_grasp_check(the_rig, obj, params, experience_pool, force_n=force_n, hold_s=hold_s, seed=seed,
                                    f_star_n=f_star_n)
        else:
            err_console.print(f"grasp check of {object_markup(obj)}, at {force_n:g} N, hold {hold_s:g} s, "
                              f"on rig {rig_spec.name!r}")
            with CampaignDisplay(err_console, obj.id, 1, params.lift_height_mm) as display:
                display.trial_started(1)
                check = run_grasp_check(the_rig, obj, params, experience_pool, force_n=force_n, hold_s=hold_s,
                                        seed=seed, f_star_n=f_star_n, on_step=display.step)
    if json_output:
        print_json(_check_json(check))
    else:
        r = check.record.stored()
        judgement = (r["judgement"] or "not judged").upper()
        out_console.print(f"{obj.id} at {force_n:g} N: [bold]{judgement}[/] ({check.judgement.reason})")
        forces = ", ".join(
            f"{name} {r[key]:.3f} N" for name, key in (("reached", "reached_force_n"), ("hold mean", "hold_force_n"),
                                                       ("peak", "sustained_peak_force_n")) if r[key] is not None
        )
        out_console.print(f"outcome {r['outcome']}" + (f" ({r['reason']})" if r["reason"] else "")
                          + f"; {forces}; slips {r['lift_slip_events']} lifting, {r['hold_slip_events']} holding; "
                          f"F* {r['f_star_n']:g} N", markup=False)
        out_console.print(f"check: {check.check_dir}", markup=False)
    return grasp_exit_code(check)


grasp_command.__doc__ = reflow(grasp_command.__doc__ or "")

