"""`collect teleop`, `collect pool pending`, and the offer of teleoperation at the end of `collect run`.

The commands are plain functions: the `collect` group (forcepool.collector.cli) names teleop_command, the pool
group pending_command, and `collect run` calls offer_teleop.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Optional

import typer
from rich.console import Console
from rich.prompt import Confirm
from rich.table import Table

from forcepool.collector.cli.exit_codes import EXIT_DEVICE_FAULT, EXIT_NEEDS_TELEOP, EXIT_OK
from forcepool.collector.cli.help_text import reflow
from forcepool.collector.cli.options import (
    CatalogOption,
    ForceLimitOption,
    JsonOption,
    LiveHostOption,
    LiveOption,
    LivePortOption,
    PoolOption,
    ProtocolOption,
    RigOption,
    SeedOption,
    announce_live_view,
    live_address,
    lookup_object,
    object_markup,
    print_json,
    protocol_params,
)
from forcepool.collector.cli.support import err_console, exits_cleanly, out_console
from forcepool.collector.live_view import LiveAddress
from forcepool.collector.log_worker import LogWorker
from forcepool.collector.pending import pending_objects
from forcepool.collector.teleop import TeleopParams
from forcepool.collector.teleop_display import TeleopDisplay
from forcepool.collector.teleop_input import KEY_HELP, KEYS, operator_input
from forcepool.collector.teleop_record import TeleopStatus
from forcepool.collector.teleop_session import TeleopResult, run_teleop
from forcepool.datasets.pool import Pool
from forcepool.datasets.records import SessionStatus
from forcepool.drivers.rig_file import open_rig_spec, resolve_rig_spec

TELEOP_HELP = f"""Find an object's F* by hand: an interactive session with a live display on the rig.

Set a grasp force (a controller tightens or loosens the gap until the grasp force sits at it), lift 50 mm, see
whether it held, lower, try 0.25 N less, and accept. F* is accepted only after a lift at F* held without slip and a
lift at F* - 0.25 N slipped or dropped (or F* is the 0.25 N minimum); an accept without that evidence is refused
with what is missing, and the session goes on. Both lifts are kept in the session (source "teleop") as trials
with their MCAP logs, the operator's commands as events.

In a terminal, keys: {KEY_HELP}.
Otherwise one command per line on standard input: open [MM], close [MM], force N | force + | force -, lift, lower,
accept [N], wait S, quit; the next line is taken once the last command has finished (a lift once it is judged).
End of input counts as quit.

A session that ends without an accepted F* (quit, end of input, Ctrl-C, a device fault) is recorded as "aborted"
with its lifts, or not at all when no lift was made.

Exit codes: 0 F* accepted, 2 bad input, 3 ended without an F* (still needs teleoperation), 4 device fault,
5 pool error, 130 interrupted.
"""


def _result_json(result: TeleopResult) -> dict[str, Any]:
    return {
        "object": result.object_id,
        "status": result.status,
        "source": "teleop",
        "f_star_n": result.f_star_n,
        "reason": result.reason,
        "evidence": result.evidence.reason if result.evidence else None,
        "session": str(result.session_dir) if result.session_dir else None,
        "lifts": [
            {
                "index": lift.index,
                "target_force_n": lift.target_force_n,
                "status": lift.status.value if lift.status else None,
                "force_n": lift.force_n,
                "start_force_n": lift.start_force_n,
                "slip_events": lift.slip_events,
                "reason": lift.reason,
            }
            for lift in result.lifts
        ],
        "fault": result.fault,
    }


def teleop_exit_code(result: TeleopResult) -> int:
    """0 when F* was accepted, 4 after a device fault, else 3 (the object still needs teleoperation)."""
    if result.status == TeleopStatus.MEASURED:
        return EXIT_OK
    if result.fault is not None:
        return EXIT_DEVICE_FAULT
    return EXIT_NEEDS_TELEOP


def run_teleop_session(
    console: Console,
    object_id: str,
    rig: str,
    pool: Path,
    *,
    note: str = "",
    force_limit_n: Optional[float] = None,
    seed: int = 0,
    catalog: Optional[list[Path]] = None,
    protocol: Optional[Path] = None,
    hold_s: Optional[float] = None,
    json_output: bool = False,
    live: LiveAddress | None = None,
) -> int:
    """Open the rig, run one teleop session of object_id on it with standard input as the operator, print the
    outcome, and return the exit code (see :func:`teleop_exit_code`). With live, the session is served to Foxglove
    as it runs (see forcepool.collector.live_view)."""
    obj = lookup_object(catalog, object_id)
    rig_spec = resolve_rig_spec(rig)
    params = protocol_params(protocol, rig_spec, force_limit_n)
    teleop = TeleopParams(force_step_n=params.round_step_n, min_force_n=params.start_force_n,
                          **({"hold_s": hold_s} if hold_s is not None else {}))
    experience_pool = Pool(pool)
    source = operator_input(sys.stdin)
    try:
        console.print(
            f"teleoperation of {object_markup(obj)}, on rig {rig_spec.name!r}, "
            f"force limit {params.force_limit_n:g} N; "
            + ("keys: " + KEY_HELP if source.mode == "keys" else "reading one command per line from standard input")
        )
        pending = {p.object_id: p for p in pending_objects(experience_pool)} if experience_pool.root.exists() else {}
        if obj.id in pending:
            console.print(f"{obj.id} needs teleoperation: {pending[obj.id].reason}", markup=False)
        with open_rig_spec(rig_spec, seed=seed, force_limit_n=params.force_limit_n) as the_rig, \
                LogWorker(live) as log_worker:
            announce_live_view(console, log_worker.live_url)
            with TeleopDisplay(console, obj.id, params.lift_height_mm, live=source.mode == "keys"
                               and console.is_terminal) as display:
                result = run_teleop(
                    the_rig, obj, params, experience_pool, source=source, seed=seed, note=note, teleop=teleop,
                    display=display, log_worker=log_worker,
                )
    finally:
        source.close()
    if json_output:
        print_json(_result_json(result))
    else:
        _print_result(result)
    return teleop_exit_code(result)


def _print_result(result: TeleopResult) -> None:
    table = Table(title=f"{result.object_id}: teleop {result.status}")
    for column in ("lift", "target (N)", "result", "force (N)", "slips", "reason"):
        table.add_column(column)
    for lift in result.lifts:
        table.add_row(
            str(lift.index), f"{lift.target_force_n:.2f}", lift.status.value if lift.status else "-",
            f"{lift.force_n:.3f}" if lift.force_n is not None else "-", str(lift.slip_events), lift.reason or "",
        )
    if result.f_star_n is not None:
        table.caption = f"F* = {result.f_star_n:.2f} N accepted: {result.evidence.reason if result.evidence else ''}"
    else:
        table.caption = f"no F*: {result.reason}"
    out_console.print(table)
    if result.session_dir is not None:
        out_console.print(f"session: {result.session_dir}", markup=False)
    else:
        out_console.print("nothing recorded (no lift was made)")


@exits_cleanly
def teleop_command(
    object_id: str = typer.Option(..., "--object", help="The catalog id of the object, e.g. power_drill."),
    rig: str = RigOption,
    pool: Path = PoolOption,
    note: str = typer.Option("", "--note", help="The operator's note, kept in the session record."),
    force_limit_n: Optional[float] = ForceLimitOption,
    seed: int = SeedOption,
    catalog: Optional[list[Path]] = CatalogOption,
    protocol: Optional[Path] = ProtocolOption,
    hold_s: Optional[float] = typer.Option(
        None, "--hold-s", min=0.01, help="How long a lift must hold at the top without slip to count as held (1 s)."
    ),
    json_output: bool = JsonOption,
    live: bool = LiveOption,
    live_host: str = LiveHostOption,
    live_port: int = LivePortOption,
) -> int:
    return run_teleop_session(
        err_console, object_id, rig, pool, note=note, force_limit_n=force_limit_n, seed=seed, catalog=catalog,
        protocol=protocol, hold_s=hold_s, json_output=json_output, live=live_address(live, live_host, live_port),
    )


teleop_command.__doc__ = reflow(TELEOP_HELP)


@exits_cleanly
def pending_command(pool: Path = PoolOption, json_output: bool = JsonOption) -> int:
    """List the objects that still need teleoperation, with the reason the automatic protocol failed on each.

    An object is listed when one of its sessions needs teleoperation and no later session measured it (aborted
    sessions, a teleop session quit without an F* among them, do not count as measured).
    """
    pending = pending_objects(Pool(pool))
    if json_output:
        print_json([p.as_dict() for p in pending])
        return EXIT_OK
    count = len(pending)
    table = Table(title=f"{count} object{'' if count == 1 else 's'} in {pool}/ need{'s' if count == 1 else ''} "
                  "teleoperation")
    for column in ("id", "category", "mass (g)", "failed", "reason", "since", "earlier F* (N)", "next"):
        table.add_column(column)
    for p in pending:
        table.add_row(
            p.object_id, p.category or "", f"{p.mass_g:g}" if p.mass_g is not None else "", p.failed_status or "",
            p.reason or "", f"{p.attempts_since} attempt(s)" if p.attempts_since else "",
            f"{p.previous_f_star_n:.2f}" if p.previous_f_star_n is not None else "", p.next_step,
        )
    out_console.print(table)
    by_hand = [p for p in pending if p.status == SessionStatus.NEEDS_TELEOP]
    if by_hand:
        out_console.print(f"measure one by hand: collect teleop --object {by_hand[0].object_id} --pool {pool}",
                          markup=False)
    if len(by_hand) < len(pending):
        out_console.print("a device failed on the others: check the rig (collect doctor), then collect run again",
                          markup=False)
    return EXIT_OK


def offer_teleop(
    console: Console,
    object_id: str,
    rig: str,
    pool: Path,
    *,
    seed: int = 0,
    force_limit_n: Optional[float] = None,
    catalog: Optional[list[Path]] = None,
    protocol: Optional[Path] = None,
    note: str = "",
) -> int:
    """After `collect run` ended with "needs teleoperation": offer to start teleoperation there and then.

    Only when standard input and standard output are both terminals (otherwise it returns 3 at once, asking
    nothing). Returns the exit code for `collect run`: teleoperation's (0 with an accepted F*), or 3 when declined
    (a no, Enter, or Ctrl-D).
    """
    if not (sys.stdin.isatty() and sys.stdout.isatty()):
        return EXIT_NEEDS_TELEOP
    try:
        start = Confirm.ask(f"start teleoperation of {object_id} now?", console=console, default=False)
    except EOFError:  # Ctrl-D: a no (Ctrl-C goes on as KeyboardInterrupt, to exit 130)
        console.print()
        start = False
    if not start:
        console.print(f"later: collect teleop --object {object_id} --pool {pool}", markup=False)
        return EXIT_NEEDS_TELEOP
    return run_teleop_session(
        console, object_id, rig, pool, note=note, force_limit_n=force_limit_n, seed=seed, catalog=catalog,
        protocol=protocol,
    )


__all__ = ["KEYS", "offer_teleop", "pending_command", "run_teleop_session", "teleop_command", "teleop_exit_code"]
