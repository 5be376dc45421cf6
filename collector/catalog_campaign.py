"""Many objects in one command: each object measured as ``collect run --object`` measures it, one session each.

An object is measured by :func:`measure_object`: the rig opened for it with the run's seed (so every object gets the
same simulated noise as it would in a ``collect run`` of its own, and the same F*), one campaign, the session
committed. What a run of many objects adds is where that happens (in this process, or in job processes, see
forcepool.collector.campaign_jobs), that the log worker and the stop request last for the whole run, and the
per-object outcome with its exit code, so the run exits with the worst of them.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from forcepool.collector.campaign import CampaignInterrupted, CampaignResult, run_campaign
from forcepool.collector.interrupts import OperatorInterrupt
from forcepool.collector.live_view import LiveAddress
from forcepool.collector.log_worker import LogWorker
from forcepool.collector.params import ProtocolParams
from forcepool.datasets._json import json_default
from forcepool.datasets.catalog import CatalogObject
from forcepool.datasets.pool import Pool
from forcepool.datasets.records import SessionStatus
from forcepool.drivers.rig_file import open_rig_spec, resolve_rig_spec
from forcepool.protocols.errors import ConfigurationError, ForcepoolError

__all__ = [
    "ERROR",
    "SKIPPED",
    "CatalogRunResult",
    "CatalogRunSetup",
    "ObjectOutcome",
    "already_measured",
    "campaign_json",
    "exit_code_for",
    "measure_object",
    "measure_here",
    "next_to_measure",
]

_log = logging.getLogger(__name__)

#: The outcome of an object skipped by --skip-measured: it has an F* measured with the same protocol.
SKIPPED = "skipped"
#: The outcome of an object whose campaign could not run (a bad catalog entry, a rig that would not open...).
ERROR = "error"

# The exit code of each way a campaign ends (the README's exit codes).
_EXIT_CODES = {
    SessionStatus.MEASURED: 0, SessionStatus.NEEDS_TELEOP: 3, SessionStatus.DEVICE_FAULT: 4,
    SessionStatus.ABORTED: 130, SKIPPED: 0,
}

TrialEndCallback = Callable[[str, int, str, "float | None"], None]


@dataclass(frozen=True)
class CatalogRunSetup:
    """What measuring any object of a run needs: the ``--rig`` value (a rig name or rig file), the protocol with its
    resolved force limit, the pool's directory and the seed of the simulated noise. ``parallel``: objects are
    measured at the same time by several jobs, which only a simulated rig allows."""

    rig: str
    params: ProtocolParams
    pool_root: Path
    seed: int
    parallel: bool = False
    #: Where the live view is served (--live), or None; only a run of one job at a time has one.
    live: LiveAddress | None = None


@dataclass(frozen=True)
class ObjectOutcome:
    """How one object of a run ended.

    status: a session status (measured, needs_teleop, device_fault, aborted), SKIPPED or ERROR; f_star_n in newtons;
    report: the JSON object ``collect run --object`` prints for it; error: the one-line error of an ERROR.
    """

    object_id: str
    status: str
    exit_code: int
    f_star_n: float | None
    report: dict[str, Any]
    error: str | None = None

    @property
    def interrupted(self) -> bool:
        """Whether the object's campaign was stopped by a signal (the run stops after it)."""
        return self.status == SessionStatus.ABORTED


def exit_code_for(status: str) -> int:
    """The exit code of an object that ended with ``status`` (a session status or SKIPPED)."""
    return _EXIT_CODES[status]


def campaign_json(result: CampaignResult) -> dict[str, Any]:
    """A campaign's result as the JSON object ``collect run --object --json`` prints (absolute paths)."""
    session = result.session_dir
    verification = result.verification
    return {
        "object": result.object_id,
        "status": result.status,
        "f_star_n": result.f_star_n,
        "verified": result.verified,
        "f_star_protocol_n": result.f_star_protocol_n,
        "trial_forces_n": result.trial_forces_n,
        "mass_g_measured": None if result.mass is None else result.mass.mass_g,
        "mass_below_resolution": None if result.mass is None else result.mass.below_resolution,
        "width_mm_measured": result.width_mm_measured,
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
                "mass_g_measured": t.mass_g_measured,
                "log": str(session / t.log) if session else t.log,
                "image": str(session / t.image) if session and t.image else None,
            }
            for t in result.trials
        ],
        "verification": None if verification is None else {
            **verification.stored(),
            "lifts": [
                {**lift.stored(), "log": str(session / lift.log) if session else lift.log}
                for lift in verification.lifts
            ],
        },
    }


def _as_stored(record: Any) -> Any:
    """A record as it reads back from session.json (tuples become lists, paths strings)."""
    return json.loads(json.dumps(record, default=json_default))


def already_measured(pool: Pool, object_id: str, params: ProtocolParams) -> Path | None:
    """The session in which ``object_id`` already has an F* measured with exactly these protocol parameters,
    or None (the --skip-measured test)."""
    if not pool.root.exists():
        return None
    session = pool.latest_successful(object_id)
    if session is None or session.data.protocol != _as_stored(params.as_record()):
        return None
    return session.dir


def next_to_measure(pending: deque[CatalogObject], pool: Pool, params: ProtocolParams, skip_measured: bool,
                    report: Callable[[ObjectOutcome], None]) -> CatalogObject | None:
    """The next of ``pending`` to hand to a job; those --skip-measured leaves out are reported as skipped on the
    way. None when nothing is left."""
    while pending:
        obj = pending.popleft()
        done_in = already_measured(pool, obj.id, params) if skip_measured else None
        if done_in is None:
            return obj
        report(skipped_outcome(obj.id, done_in))
    return None


def _outcome(result: CampaignResult) -> ObjectOutcome:
    return ObjectOutcome(result.object_id, result.status, exit_code_for(result.status), result.f_star_n,
                         campaign_json(result))


def error_outcome(object_id: str, error: ForcepoolError) -> ObjectOutcome:
    """The outcome of an object whose campaign raised ``error`` (logged; the run goes on with the next)."""
    _log.error("%s: %s", object_id, error)
    report = {"object": object_id, "status": ERROR, "f_star_n": None, "error": str(error)}
    return ObjectOutcome(object_id, ERROR, error.exit_code, None, report, error=str(error))


def skipped_outcome(object_id: str, session_dir: Path) -> ObjectOutcome:
    """The outcome of an object --skip-measured left alone: it has an F* from this protocol in ``session_dir``."""
    report = {"object": object_id, "status": SKIPPED, "f_star_n": None, "session": str(session_dir)}
    return ObjectOutcome(object_id, SKIPPED, exit_code_for(SKIPPED), None, report)


def session_outcome(pool: Pool, object_id: str, session_id: str) -> ObjectOutcome:
    """The outcome of an object read back from its committed session (a job that died after committing it)."""
    [session] = [s for s in pool.sessions(object_id) if s.session_id == session_id]
    report = {"object": object_id, "status": session.status.value, "f_star_n": session.f_star_n,
              "session": str(session.dir)}
    return ObjectOutcome(object_id, session.status.value, exit_code_for(session.status), session.f_star_n, report)


def measure_object(setup: CatalogRunSetup, obj: CatalogObject, log_worker: LogWorker, interrupt: OperatorInterrupt,
                   on_trial_end: TrialEndCallback | None = None) -> ObjectOutcome:
    """Measure one object of a run on a rig opened for it; an error of its own is its outcome, not raised.

    on_trial_end(object_id, index, status, force_n) is called as each trial ends. A stop asked before the campaign
    starts, or during it, gives the outcome ``aborted`` (what was measured is recorded).
    """
    if interrupt.requested:
        raise KeyboardInterrupt
    trial_end = None
    if on_trial_end is not None:
        def trial_end(index: int, summary: Any) -> None:
            on_trial_end(obj.id, index, summary.status, summary.force_n)

    try:
        rig_spec = resolve_rig_spec(setup.rig)
        with open_rig_spec(rig_spec, seed=setup.seed, force_limit_n=setup.params.force_limit_n) as rig:
            if setup.parallel and not rig.simulated:
                raise ConfigurationError(f"rig {rig_spec.name!r} is not simulated: a real rig measures one object at "
                                         "a time (use --jobs 1)")
            result = run_campaign(rig, obj, setup.params, Pool(setup.pool_root), seed=setup.seed,
                                  on_trial_end=trial_end, log_worker=log_worker, interrupt=interrupt)
    except CampaignInterrupted as interrupted:
        return _outcome(interrupted.result)
    except ForcepoolError as error:
        return error_outcome(obj.id, error)
    return _outcome(result)


ProgressCallback = Callable[[ObjectOutcome], None]


@dataclass
class CatalogRunResult:
    """The objects that ended, in the order they ended, and whether a stop signal cut the run short (objects not
    in ``outcomes`` were then not started)."""

    outcomes: list[ObjectOutcome] = dataclasses.field(default_factory=list)
    stopped: bool = False

    def add(self, outcome: ObjectOutcome, on_outcome: ProgressCallback | None) -> None:
        """Record an object's outcome and tell on_outcome."""
        self.outcomes.append(outcome)
        if outcome.interrupted:
            self.stopped = True
        if on_outcome is not None:
            on_outcome(outcome)


def measure_here(setup: CatalogRunSetup, objects: list[CatalogObject], *, skip_measured: bool,
                 on_outcome: ProgressCallback | None = None,
                 on_trial_end: TrialEndCallback | None = None,
                 on_live_url: Callable[[str], None] | None = None) -> CatalogRunResult:
    """Measure ``objects`` one after another in this process, with one log worker for all.

    A stop (Ctrl-C, SIGTERM, SIGHUP) ends the object being measured in order and measures no more. on_outcome is
    called as each object ends; on_live_url with the live view's URL once it is served (setup.live).
    """
    pool = Pool(setup.pool_root)
    run = CatalogRunResult()
    with LogWorker(setup.live) as log_worker, OperatorInterrupt() as interrupt:
        if log_worker.live_url is not None and on_live_url is not None:
            on_live_url(log_worker.live_url)
        pending = deque(objects)
        while (obj := next_to_measure(pending, pool, setup.params, skip_measured,
                                      lambda skipped: run.add(skipped, on_outcome))) is not None:
            try:
                outcome = measure_object(setup, obj, log_worker, interrupt, on_trial_end)
            except KeyboardInterrupt:
                run.stopped = True
                break
            run.add(outcome, on_outcome)
            if run.stopped or interrupt.requested:
                run.stopped = True
                break
    return run


def check_parallel_rig(rig: str, jobs: int) -> None:
    """Refuse jobs > 1 on a rig of real devices: one rig measures one object at a time."""
    if jobs > 1 and resolve_rig_spec(rig).registered is None:
        raise ConfigurationError(
            f"--jobs {jobs}: rig file {rig} names real devices, which measure one object at a time (use --jobs 1)"
        )
