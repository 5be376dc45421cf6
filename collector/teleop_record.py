"""The pool record of a teleop session, and what is recorded when a session ends on an error.

The status is "measured" with F* once the operator accepted it with the evidence (see
:func:`forcepool.collector.teleop_evidence.check_evidence`), and "aborted" when the session ended otherwise (quit,
end of input, Ctrl-C, a device fault, an error) after at least one lift: the lifts are kept, with the reason.
"""

from __future__ import annotations

import logging
from typing import Any

from forcepool.collector.campaign import utc_now
from forcepool.collector.params import ProtocolParams
from forcepool.collector.teleop import TeleopMachine, TeleopParams
from forcepool.collector.teleop_input import OperatorInput
from forcepool.collector.teleop_loop import SOURCE, _TeleopLoop
from forcepool.datasets.catalog import CatalogObject
from forcepool.datasets.pool import SessionBuilder
from forcepool.datasets.records import SessionStatus

_log = logging.getLogger(__name__)


class TeleopStatus:
    """How a teleop session ended."""

    MEASURED = SessionStatus.MEASURED  # F* accepted with the evidence; session recorded
    ABORTED = SessionStatus.ABORTED  # ended without an F* after at least one lift; session recorded with the lifts
    NOTHING_RECORDED = "nothing_recorded"  # ended before the first lift; no session


def _session_record(
    obj: CatalogObject,
    params: ProtocolParams,
    teleop: TeleopParams,
    seed: int,
    note: str,
    started_at: str,
    machine: TeleopMachine,
    loop: _TeleopLoop,
    source: OperatorInput,
    status: str,
    reason: str | None,
) -> dict[str, Any]:
    """The session record of the lifts loop has recorded (F* and the evidence from the machine's accept)."""
    accepted = machine.accepted if status == TeleopStatus.MEASURED else None
    roles = {}
    if accepted is not None:
        if accepted.held is not None:
            roles[accepted.held.index] = "held_at_f_star"
        if accepted.failed is not None:
            roles[accepted.failed.index] = "failed_below_f_star"
    trials = [{**trial, "evidence": roles.get(trial["index"])} for trial in loop.trials]
    return {
        "object": obj.to_dict(),
        "protocol": params.as_record(),
        "rig": loop.rig_record,
        "seed": seed,
        "started_at": started_at,
        "ended_at": utc_now(),
        "source": SOURCE,
        "status": status,
        "f_star_n": accepted.f_star_n if accepted else None,
        "failure_reason": reason,
        "note": note,
        "trials": trials,
        "teleop": {
            "evidence": None if accepted is None else {
                "held_trial": accepted.held.index if accepted.held else None,
                "failed_trial": accepted.failed.index if accepted.failed else None,
                "text": accepted.reason,
            },
            "rule": "F* accepted only after a lift at F* held without slip and a lift at F* - "
                    f"{teleop.force_step_n:g} N slipped or dropped, or F* is the {teleop.min_force_n:g} N minimum",
            "input": source.mode,
            "operator_commands": loop.operator_commands,
            "params": teleop.as_record(),
            "fault": machine.fault,
        },
    }


def _record_after_error(
    obj: CatalogObject,
    params: ProtocolParams,
    teleop: TeleopParams,
    seed: int,
    note: str,
    started_at: str,
    machine: TeleopMachine,
    loop: _TeleopLoop | None,
    session: SessionBuilder,
    source: OperatorInput,
    error: BaseException,
) -> None:
    """Record the lifts finished before error as an aborted session, or log clearly that nothing was recorded."""
    staging = session.staging_dir
    if loop is None or not loop.trials:
        _log.error("nothing was recorded for %s (no lift was finished); the session's files stay in %s", obj.id,
                   staging)
        return
    reason = f"ended on an error: {type(error).__name__}: {error}"
    record = _session_record(obj, params, teleop, seed, note, started_at, machine, loop, source,
                             TeleopStatus.ABORTED, reason)
    try:
        session_dir = session.commit(record)
    except Exception as commit_error:  # noqa: BLE001 - the original error is the one to raise
        _log.error("nothing was recorded for %s: the session of %d lift(s) could not be committed (%s); its files "
                   "stay in %s", obj.id, len(loop.trials), commit_error, staging)
        return
    _log.error("recorded the %d lift(s) of %s so far as an aborted session in %s (staged in %s)", len(loop.trials),
               obj.id, session_dir, staging)
