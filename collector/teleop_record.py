"""The pool record of a teleop session, and what is recorded when a session ends on an error.

The status is "measured" with F* once the operator accepted it with the evidence (see
:func:`forcepool.collector.teleop_evidence.check_evidence`), and "aborted" when the session ended otherwise (quit,
end of input, Ctrl-C, a device fault, an error) after at least one lift: the lifts are kept, with the reason.
"""

from __future__ import annotations

import logging

from forcepool.collector.campaign import measurement_fields
from forcepool.collector.teleop import TeleopMachine
from forcepool.collector.teleop_loop import SOURCE, TeleopContext, _TeleopLoop
from forcepool.datasets.records import (
    FAILED_BELOW_F_STAR,
    HELD_AT_F_STAR,
    Session,
    SessionStatus,
    TeleopEvidence,
    TeleopRecord,
    Trial,
)

_log = logging.getLogger(__name__)


class TeleopStatus:
    """How a teleop session ended."""

    MEASURED = SessionStatus.MEASURED  # F* accepted with the evidence; session recorded
    ABORTED = SessionStatus.ABORTED  # ended without an F* after at least one lift; session recorded with the lifts
    NOTHING_RECORDED = "nothing_recorded"  # ended before the first lift; no session


def session_record(ctx: TeleopContext, machine: TeleopMachine, loop: _TeleopLoop, status: str,
                   reason: str | None) -> Session:
    """The session record of the lifts loop has recorded (F* and the evidence from the machine's accept)."""
    obj, teleop = ctx.obj, ctx.teleop
    accepted = machine.accepted if status == TeleopStatus.MEASURED else None
    roles = {}
    if accepted is not None:
        if accepted.held is not None:
            roles[accepted.held.index] = HELD_AT_F_STAR
        if accepted.failed is not None:
            roles[accepted.failed.index] = FAILED_BELOW_F_STAR
    where = f"the teleop session of {obj.id!r}"
    trials = [Trial.of(where, **trial.stored(), evidence=roles.get(trial.index)) for trial in loop.trials]
    evidence = None if accepted is None else TeleopEvidence.of(
        where, held_trial=accepted.held.index if accepted.held else None,
        failed_trial=accepted.failed.index if accepted.failed else None, text=accepted.reason)
    return Session.of(
        where, **measurement_fields(obj, ctx.params, loop.rig_record, ctx.seed, ctx.started_at), source=SOURCE,
        status=status,
        f_star_n=accepted.f_star_n if accepted else None, failure_reason=reason, note=ctx.note, trials=trials,
        teleop=TeleopRecord.of(
            where, evidence=evidence,
            rule="F* accepted only after a lift at F* held without slip and a lift at F* - "
                 f"{teleop.force_step_n:g} N slipped or dropped, or F* is the {teleop.min_force_n:g} N minimum",
            input=ctx.source.mode, operator_commands=loop.operator_commands, params=teleop.as_record(),
            fault=machine.fault,
        ),
    )


def record_after_error(ctx: TeleopContext, machine: TeleopMachine, loop: _TeleopLoop | None,
                       error: BaseException) -> None:
    """Record the lifts finished before error as an aborted session, or log clearly that nothing was recorded."""
    obj, session = ctx.obj, ctx.session
    staging = session.staging_dir
    if loop is None or not loop.trials:
        _log.error("nothing was recorded for %s (no lift was finished); the session's files stay in %s", obj.id,
                   staging)
        return
    reason = f"ended on an error: {type(error).__name__}: {error}"
    record = session_record(ctx, machine, loop, TeleopStatus.ABORTED, reason)
    try:
        session_dir = session.commit(record)
    except Exception as commit_error:  # noqa: BLE001 - the original error is the one to raise
        _log.error("nothing was recorded for %s: the session of %d lift(s) could not be committed (%s); its files "
                   "stay in %s", obj.id, len(loop.trials), commit_error, staging)
        return
    _log.error("recorded the %d lift(s) of %s so far as an aborted session in %s (staged in %s)", len(loop.trials),
               obj.id, session_dir, staging)
