"""A teleoperation session on a rig: the operator's input, the rig clock, the teleop machine, the logs and the pool.

This module runs a session from start to end (:func:`run_teleop`); its parts are the operator's input
(forcepool.collector.teleop_input), the live display (forcepool.collector.teleop_display), the loop, which is the
trial runner's driving a :class:`~forcepool.collector.teleop.TeleopMachine` (forcepool.collector.teleop_loop), and
the session record (forcepool.collector.teleop_record).

What is recorded, in one pool session with source "teleop":

- each lift is a trial, with its MCAP log: the log runs from the end of the previous lift (or the start of the
  session) until this lift is lowered again, so it holds the operator's commands (events of kind "operator") and
  the force setting that led to the lift; the first one also holds the pre-grasp image;
- the status is "measured" with F* once the operator accepted it with the evidence (see
  :func:`forcepool.collector.teleop_evidence.check_evidence`), and "aborted" when the session ended otherwise
  (quit, end of input, Ctrl-C, a device fault) after at least one lift: the lifts are kept, with the reason;
- a session that ends before its first lift records nothing (its staging directory is removed);
- a session that ends on an error (the rig's preparation, the log writer, a bug) stops the arm and opens the gripper
  at once, records the lifts finished so far as "aborted" with the error as the reason (or logs that nothing was
  recorded, and where its staging directory is), and re-raises the error.

The session is committed atomically like every session (forcepool.datasets.pool), so a crash at any instant leaves
no half-written session in the pool.
"""

from __future__ import annotations

import contextlib
import logging
import shutil
from dataclasses import dataclass
from pathlib import Path

from forcepool.collector.campaign import physical_object, utc_now
from forcepool.collector.interrupts import OperatorInterrupt
from forcepool.collector.log_worker import LogWorker
from forcepool.collector.params import ProtocolParams
from forcepool.collector.teleop import TeleopMachine, TeleopParams
from forcepool.collector.teleop_display import TeleopDisplay
from forcepool.collector.teleop_evidence import Evidence, LiftResult, LiftStatus
from forcepool.collector.teleop_input import OperatorInput
from forcepool.collector.teleop_loop import TeleopContext, _TeleopLoop
from forcepool.collector.teleop_record import TeleopStatus, record_after_error, session_record
from forcepool.collector.trial import emergency_release
from forcepool.datasets.catalog import CatalogObject
from forcepool.datasets.pool import Pool, SessionBuilder
from forcepool.drivers.interfaces import Rig

_log = logging.getLogger(__name__)


@dataclass
class TeleopResult:
    """The end of a teleop session: its status (:class:`TeleopStatus`), F* when accepted, the lifts, and where the
    session lies (None when nothing was recorded)."""

    object_id: str
    status: str
    f_star_n: float | None
    reason: str | None
    lifts: list[LiftResult]
    evidence: Evidence | None
    session_dir: Path | None
    fault: str | None = None
    interrupted: bool = False


def _discard(session: SessionBuilder, pool_existed: bool) -> None:
    """Remove a session that recorded nothing, and the staging folder and pool root if this made them."""
    shutil.rmtree(session.staging_dir, ignore_errors=True)
    if pool_existed:
        return
    for folder in (session.staging_dir.parent, session.pool.root):
        try:
            folder.rmdir()  # only when empty
        except OSError:
            break


def run_teleop(
    rig: Rig,
    obj: CatalogObject,
    params: ProtocolParams,
    pool: Pool,
    *,
    source: OperatorInput,
    seed: int = 0,
    note: str = "",
    teleop: TeleopParams | None = None,
    display: TeleopDisplay | None = None,
    display_every: int = 25,
    log_worker: LogWorker | None = None,
) -> TeleopResult:
    """Run one teleop session of obj on rig and record it in pool (see the module docstring for what is kept).

    A first Ctrl-C ends the session in order (lower, open) and records it; a second stops the arm and opens the
    gripper at once. Either way the lifts so far are recorded, and KeyboardInterrupt is re-raised afterwards. Any
    other error stops the arm and opens the gripper at once, records the lifts so far, and is re-raised.
    """
    teleop = teleop or TeleopParams(force_step_n=params.round_step_n, min_force_n=params.start_force_n)
    machine = TeleopMachine(params, teleop, open_gap_mm=rig.gripper.open_gap_mm, min_gap_mm=rig.gripper.min_gap_mm)
    pool_existed = pool.root.exists()
    ctx = TeleopContext(rig, obj, params, teleop, seed, note, utc_now(), source, pool.begin_session(obj.id))
    interrupt_hard = False
    loop: _TeleopLoop | None = None
    released = False
    try:
        with (contextlib.nullcontext(log_worker) if log_worker else LogWorker()) as log_worker, \
                OperatorInterrupt() as interrupt:
            try:
                rig.prepare_trial(physical_object(obj))
                loop = _TeleopLoop(ctx, machine, log_worker, interrupt, display, display_every)
                interrupt_hard = loop.run_session()
                loop.finish()
            except BaseException as error:
                released = True
                _release_after_error(rig, machine, loop, error)
                raise
            interrupted = interrupt.requested or interrupt_hard
    except BaseException as error:
        if not released:  # the log writer or the interrupt handler failed to start or stop
            emergency_release(rig)
        record_after_error(ctx, machine, loop, error)
        raise
    return _recorded(ctx, machine, loop, pool_existed, interrupted)


def _recorded(ctx: TeleopContext, machine: TeleopMachine, loop: _TeleopLoop, pool_existed: bool,
              interrupted: bool) -> TeleopResult:
    """Commit the session of a run that ended in order (or discard it when no lift was made), and say how it
    ended; an interrupted run re-raises KeyboardInterrupt once it is recorded."""
    obj = ctx.obj
    accepted = machine.accepted
    reason = None if accepted else (machine.end_reason or "ended without an accepted F*")
    if not loop.trials:
        _discard(ctx.session, pool_existed)
        result = TeleopResult(obj.id, TeleopStatus.NOTHING_RECORDED, None, reason, machine.lifts, None, None,
                              machine.fault, interrupted)
    else:
        status = TeleopStatus.MEASURED if accepted else TeleopStatus.ABORTED
        record = session_record(ctx, machine, loop, status, reason)
        session_dir = ctx.session.commit(record)
        result = TeleopResult(obj.id, status, accepted.f_star_n if accepted else None, reason, machine.lifts,
                              accepted, session_dir, machine.fault, interrupted)
    if interrupted:
        raise KeyboardInterrupt
    return result


def _release_after_error(rig: Rig, machine: TeleopMachine, loop: _TeleopLoop | None, error: BaseException) -> None:
    """After an error in the session: the safe stop at once, then finish the log of the lift in progress (kept as
    aborted) or drop the tail's, as far as the log writer still can."""
    _log.error("the teleop session ended on an error (%s: %s): stopping the arm and opening the gripper",
               type(error).__name__, error)
    emergency_release(rig)
    if loop is None:
        return
    lift = machine.current_lift
    try:
        if lift is not None:
            if lift.status is None:
                lift.status = LiftStatus.ABORTED
                lift.reason = f"the session ended on an error: {type(error).__name__}: {error}"
            loop.close_segment(lift)
        else:
            loop.finish()
    except Exception as close_error:  # noqa: BLE001 - the original error is the one to raise
        what = f"lift {lift.index}" if lift is not None else "the tail after the last lift"
        _log.error("the log of %s could not be finished: %s", what, close_error)
