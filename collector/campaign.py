"""A campaign: the trials of one object on one rig, F* from their forces verified by fixed-force lifts, and one
session in the pool.

Everything a campaign measures is kept: each trial's log and image, each verification lift's log, and the session
record, whether the object was measured, needs teleoperation, or the campaign was interrupted. The session's
``f_star_n`` is the verified label (forcepool.collector.verification); the paper's rounded median stays beside it as
``f_star_protocol_n``. With the protocol's ``verify`` off, ``f_star_n`` is the paper's label, recorded as not
verified.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import logging
import statistics
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from forcepool.collector.fixed_force_lift import FixedForceLift, LiftOutcome
from forcepool.collector.interrupts import OperatorInterrupt
from forcepool.collector.log_worker import LogWorker
from forcepool.collector.mass_estimate import MassEstimate, session_mass, trial_mass
from forcepool.collector.new_object import NewObject, check_rig_can_measure
from forcepool.collector.params import ProtocolParams, ceil_to_step
from forcepool.collector.trial import StepCallback, TrialRunner
from forcepool.collector.trial_machine import MeasurementMachine, Outcome, TrialMachine
from forcepool.collector.verification import lift_held, verify_label
from forcepool.collector.verification import verification as verification_of
from forcepool.datasets.catalog import CatalogObject
from forcepool.datasets.pool import Pool, SessionBuilder
from forcepool.datasets.records import AUTO_SOURCE, Session, SessionStatus, Trial, Verification, VerificationLift
from forcepool.drivers.interfaces import PhysicalObject, Rig
from forcepool.protocols.errors import PoolError

_log = logging.getLogger(__name__)


#: One trial as recorded in the session (its image and log relative to the session directory).
TrialSummary = Trial


@dataclass
class CampaignResult:
    """The end of a campaign: its status, F* (None unless measured), the trials, and where the session lies."""

    object_id: str
    status: SessionStatus
    f_star_n: float | None
    failure_reason: str | None
    trials: list[TrialSummary] = field(default_factory=list)
    session_dir: Path | None = None
    f_star_protocol_n: float | None = None
    verification: Verification | None = None
    #: The object weighed on the arm (the median over the trials), None when the arm senses no force; beside the
    #: catalog's mass (g).
    mass: MassEstimate | None = None
    catalog_mass_g: float | None = None

    @property
    def verified(self) -> bool:
        """Whether F* was proven by verification lifts."""
        return self.verification is not None and self.verification.verified

    @property
    def width_mm_measured(self) -> float | None:
        """The object's width as the gripper found it: the median of the trials' contact gaps (mm), or None."""
        gaps_mm = [t.contact_gap_mm for t in self.trials if t.contact_gap_mm is not None]
        return round(float(statistics.median(gaps_mm)), 3) if gaps_mm else None

    @property
    def trial_forces_n(self) -> list[float]:
        """The forces of the measured trials, in order."""
        return [t.force_n for t in self.trials if t.force_n is not None]


class CampaignInterrupted(KeyboardInterrupt):
    """An interrupted campaign, raised once its session is recorded; result is what was recorded."""

    def __init__(self, result: CampaignResult) -> None:
        super().__init__(f"{result.object_id}: interrupted")
        self.result = result


def physical_object(obj: CatalogObject) -> PhysicalObject:
    """What the rig needs of a catalog object."""
    return PhysicalObject(
        object_id=obj.id,
        shape=obj.shape,
        size_mm=tuple(float(v) for v in obj.size_mm),
        mass_g=float(obj.mass_g),
        friction=float(obj.friction),
        rgba=(float(obj.rgba[0]), float(obj.rgba[1]), float(obj.rgba[2]), float(obj.rgba[3])) if obj.rgba
        else (0.6, 0.6, 0.6, 1.0),
    )


def aggregate_force_n(forces_n: list[float], params: ProtocolParams) -> float:
    """F*: the trial forces aggregated (median by default) and ceiling-rounded to the protocol's force step."""
    if params.aggregate == "mean":
        combined_n = statistics.fmean(forces_n)
    elif params.aggregate == "max":
        combined_n = max(forces_n)
    else:
        combined_n = float(statistics.median(forces_n))
    return ceil_to_step(combined_n, params.round_step_n)


def measurement_fields(obj: CatalogObject | NewObject, params: ProtocolParams, rig_record: dict[str, Any], seed: int,
                       started_at: str) -> dict[str, Any]:
    """The fields every record of a measurement opens with (a session, a grasp check): the object's catalog
    snapshot, the protocol, the rig, the seed, and when it started and ended (UTC, ISO 8601; it ends now)."""
    return {"object": obj.to_dict(), "protocol": params.as_record(), "rig": rig_record, "seed": seed,
            "started_at": started_at, "ended_at": utc_now()}


def utc_now() -> str:
    """The time now in UTC, ISO 8601 to the millisecond (the sessions' started_at and ended_at)."""
    return dt.datetime.now(dt.timezone.utc).isoformat(timespec="milliseconds")


TrialCallback = Callable[[int, TrialSummary], None]
LiftCallback = Callable[[int, float], None]


def run_campaign(
    rig: Rig,
    obj: CatalogObject | NewObject,
    params: ProtocolParams,
    pool: Pool,
    *,
    seed: int,
    on_step: StepCallback | None = None,
    on_trial_start: Callable[[int], None] | None = None,
    on_trial_end: TrialCallback | None = None,
    on_verification_lift: LiftCallback | None = None,
    log_worker: LogWorker | None = None,
    interrupt: OperatorInterrupt | None = None,
) -> CampaignResult:
    """Measure one object: run params.trials trials (stopping at the first that fails), verify the label with
    fixed-force lifts (unless params.verify is off), and record the session.

    on_verification_lift(index, target_force_n) is called as each verification lift starts. The session is
    committed to the pool however the campaign ends, an interrupt included; a KeyboardInterrupt is re-raised after
    the session is safely written. A run of many objects passes its own ``log_worker`` (one process for all their
    logs) and ``interrupt`` (already installed, so a stop asked between two objects is seen by the next); by default
    the campaign starts and stops its own.
    """
    check_rig_can_measure(rig, obj)
    result = CampaignResult(obj.id, SessionStatus.NEEDS_TELEOP, None, None)
    started_at = utc_now()
    interrupted = False
    log_lost: PoolError | None = None
    with pool.begin_session(obj.id) as session, \
            (contextlib.nullcontext(log_worker) if log_worker else LogWorker()) as log_worker, \
            (contextlib.nullcontext(interrupt) if interrupt else OperatorInterrupt()) as interrupt:
        trials = _TrialRecorder(rig, obj, params, seed, session, log_worker, interrupt, on_step)
        try:
            for index in range(1, params.trials + 1):
                if interrupt.requested:
                    interrupted = True
                    break
                if on_trial_start is not None:
                    on_trial_start(index)
                summary = trials.run(index)
                result.trials.append(summary)
                if trials.stopped_at_once:
                    raise KeyboardInterrupt
                if on_trial_end is not None:
                    on_trial_end(index, summary)
                if summary.status == Outcome.ABORTED.value:
                    interrupted = True
                    break
                if summary.status != Outcome.MEASURED.value:
                    break
            _conclude(result, params, interrupted)
            if result.status == SessionStatus.MEASURED and params.verify:
                interrupted = _verify(result, params, trials, on_verification_lift)
        except KeyboardInterrupt:
            # A second Ctrl-C, or one raised by a callback: keep what was measured so far.
            _log.warning("interrupted; recording the %d finished trials", len(result.trials))
            interrupted = True
        except PoolError as error:
            # A trial's log was lost (the writer died): that trial was stopped in order; keep the ones before it.
            _log.error("%s; recording the %d finished trials", error, len(result.trials))
            log_lost = error
            if result.verification is None and result.f_star_protocol_n is not None:
                result.verification = _unfinished(result.f_star_protocol_n, str(error), trials.lifts)
        _conclude(result, params, interrupted or log_lost is not None)
        if log_lost is not None:
            result.failure_reason = f"a trial log was lost: {log_lost}"
        result.mass = session_mass(trials.mass_estimates)
        result.catalog_mass_g = float(obj.mass_g) if isinstance(obj, CatalogObject) else None
        result.session_dir = session.commit(_session_record(result, obj, params, trials.rig_record, seed, started_at))
    if log_lost is not None:
        raise PoolError(f"{log_lost}; the trials before it are recorded in {result.session_dir}")
    if interrupted:
        raise CampaignInterrupted(result)
    return result


class _TrialRecorder:
    """Runs the trials of one campaign on its rig, each with its log and pre-grasp image in the session."""

    def __init__(
        self,
        rig: Rig,
        obj: CatalogObject | NewObject,
        params: ProtocolParams,
        seed: int,
        session: SessionBuilder,
        log_worker: LogWorker,
        interrupt: OperatorInterrupt,
        on_step: StepCallback | None,
    ) -> None:
        self.rig = rig
        self.obj = obj
        # None for an object in no catalog: a hardware rig's operator placed it, and the gripper finds its width.
        self.physical = physical_object(obj) if isinstance(obj, CatalogObject) else None
        self.width_mm = None if self.physical is None else self.physical.grasp_width_mm
        self.params = params
        self.seed = seed
        self.session = session
        self.log_worker = log_worker
        self.interrupt = interrupt
        self.on_step = on_step
        self.rig_record = rig.describe()
        self.lifts: list[VerificationLift] = []
        #: The object weighed in each trial that held it still up high (for an arm that senses its force).
        self.mass_estimates: list[MassEstimate] = []
        self._arm_forces_n: dict[str, float] = {}
        #: Set when an interrupt arrived while a finished run's log closed: stop once it is recorded.
        self.stopped_at_once = False
        # Logs stamp rig-clock seconds after this epoch: the wall time at which the rig clock read zero.
        self.epoch_ns = time.time_ns() - round(rig.clock.now_s() * 1e9)

    def run_lift(self, index: int, target_force_n: float) -> VerificationLift:
        """Make verification lift number index at target_force_n (a strict fixed-force lift, no new image)."""
        rig, session, params = self.rig, self.session, self.params
        wall_start_s = time.perf_counter()
        rig.prepare_trial(self.physical)
        machine = FixedForceLift(
            params, target_force_n, params.verify_hold_s, open_gap_mm=rig.gripper.open_gap_mm,
            min_gap_mm=rig.gripper.min_gap_mm, object_width_mm=self.width_mm, strict=True,
            capture_image=False,
        )
        log_path = session.verification_log_path(index)
        metadata = {
            "protocol": params.as_record(),
            "object": self.obj.to_dict(),
            "rig": self.rig_record,
            "trial": {"index": index, "seed": self.seed, "kind": "verification"},
            "verification": {"target_force_n": target_force_n, "hold_s": params.verify_hold_s},
        }
        self._drive(machine, log_path, metadata)
        res = machine.result
        lift = VerificationLift.of(
            f"verification lift {index}",
            index=index,
            target_force_n=target_force_n,
            outcome=res.outcome.value,
            held=lift_held(res.outcome),
            reason=res.reason,
            reached_force_n=res.reached_force_n,
            hold_force_n=res.hold_force_n,
            peak_force_n=res.peak_force_n,
            slip_events=res.slip_events,
            protocol_time_s=round(res.protocol_time_s, 6),
            wall_time_s=round(time.perf_counter() - wall_start_s, 4),
            log=log_path.relative_to(session.root).as_posix(),
            evidence=None,
        )
        self.lifts.append(lift)
        return lift

    def _drive(
        self, machine: MeasurementMachine[Any], log_path: Path, metadata: dict[str, Any],
        image_path: Path | None = None,
    ) -> np.ndarray | None:
        """Run machine on the rig with its log; returns the pre-grasp image (or None).

        An interrupt that arrives once the machine has ended, while its log is being finished, is held until the
        caller has recorded the run (stopped_at_once), so that no finished trial is left out of the session.
        """
        ended = False
        image = None
        try:
            with _discarded_if_lost(log_path, *([image_path] if image_path else [])), \
                    self.log_worker.open(log_path, self.epoch_ns, metadata, image_path=image_path) as log:
                run = TrialRunner(self.rig, log, on_step=self.on_step, interrupt=self.interrupt).run(machine)
                image, self._arm_forces_n = run.image, run.arm_forces_n
                ended = True
        except KeyboardInterrupt:
            if not ended:
                raise
            self.stopped_at_once = True
        return image

    def run(self, index: int) -> TrialSummary:
        """Run trial number index and return its summary."""
        rig, session = self.rig, self.session
        wall_start_s = time.perf_counter()
        rig.prepare_trial(self.physical)
        machine = TrialMachine(
            self.params,
            open_gap_mm=rig.gripper.open_gap_mm,
            min_gap_mm=rig.gripper.min_gap_mm,
            object_width_mm=self.width_mm,
        )
        log_path = session.log_path(index)
        image_path = session.image_path(index)
        metadata = {
            "protocol": self.params.as_record(),
            "object": self.obj.to_dict(),
            "rig": self.rig_record,
            "trial": {"index": index, "seed": self.seed},
        }
        self._arm_forces_n = {}
        image = self._drive(machine, log_path, metadata, image_path)
        res = machine.result
        mass = trial_mass(self._arm_forces_n, rig.arm.vertical_force_resolution_n)
        if mass is not None:
            self.mass_estimates.append(mass)
        return TrialSummary.of(
            f"trial {index} of {self.obj.id!r}",
            index=index,
            status=res.outcome.value,
            force_n=res.force_n,
            slip_events=res.slip_events,
            tightenings=res.tightenings,
            protocol_time_s=round(res.protocol_time_s, 6),
            wall_time_s=round(time.perf_counter() - wall_start_s, 4),
            reason=res.reason,
            start_force_n=res.start_force_n,
            peak_force_n=res.peak_force_n,
            image=image_path.relative_to(session.root).as_posix() if image is not None else None,
            log=log_path.relative_to(session.root).as_posix(),
            **({} if mass is None else {"mass_g_measured": mass.mass_g,
                                        "mass_below_resolution": mass.below_resolution}),
            **({} if res.contact_gap_mm is None else {"contact_gap_mm": round(res.contact_gap_mm, 3)}),
        )


@contextlib.contextmanager
def _discarded_if_lost(*paths: Path) -> Iterator[None]:
    """Remove a trial's partial files when its log is lost (PoolError), so that no unreadable log is committed."""
    try:
        yield
    except PoolError:
        for path in paths:
            path.unlink(missing_ok=True)
        raise


def _session_record(
    result: CampaignResult, obj: CatalogObject | NewObject, params: ProtocolParams, rig_record: dict[str, Any],
    seed: int, started_at: str,
) -> Session:
    """The session record of a concluded campaign."""
    where = f"the session of {obj.id!r}"
    verification = result.verification
    return Session.of(
        where,
        **measurement_fields(obj, params, rig_record, seed, started_at),
        source=AUTO_SOURCE,
        status=result.status,
        f_star_n=result.f_star_n,
        f_star_protocol_n=result.f_star_protocol_n,
        verified=result.verified,
        failure_reason=result.failure_reason,
        trials=result.trials,
        verification=verification,
        **_measured_fields(result),
    )


def _measured_fields(result: CampaignResult) -> dict[str, Any]:
    """The session's weighed mass (none for an arm that senses no force) and the width the gripper found (none when
    no trial closed on the object); sessions from before have neither."""
    fields: dict[str, Any] = {}
    mass = result.mass
    if mass is not None:
        fields.update(mass_g_measured=mass.mass_g, mass_resolution_g=round(mass.resolution_g, 4),
                      mass_below_resolution=mass.below_resolution)
    if result.width_mm_measured is not None:
        fields["width_mm_measured"] = result.width_mm_measured
    return fields


def _unfinished(f_star_protocol_n: float, reason: str, lifts: list[VerificationLift]) -> Verification:
    """A verification that stopped before it ended (an interrupt, a lost log), with the lifts made so far."""
    return verification_of(f_star_protocol_n, reason, lifts, ended=LiftOutcome.ABORTED.value)


def _verify(
    result: CampaignResult, params: ProtocolParams, trials: "_TrialRecorder", on_lift: LiftCallback | None
) -> bool:
    """Verify the protocol's label with fixed-force lifts; returns whether the operator interrupted them."""

    def lift(index: int, target_force_n: float) -> VerificationLift:
        if trials.interrupt.requested:
            raise KeyboardInterrupt
        if on_lift is not None:
            on_lift(index, target_force_n)
        done = trials.run_lift(index, target_force_n)
        if trials.stopped_at_once:
            raise KeyboardInterrupt
        return done

    assert result.f_star_protocol_n is not None
    try:
        result.verification = verify_label(result.f_star_protocol_n, params, lift)
    except KeyboardInterrupt:
        result.verification = _unfinished(result.f_star_protocol_n, "interrupted by the operator", trials.lifts)
        return True
    return result.verification.ended == LiftOutcome.ABORTED.value


def _conclude(result: CampaignResult, params: ProtocolParams, interrupted: bool) -> None:
    """Set the campaign's status and F* from its trials and, once verified, from the verification."""
    failed = [t for t in result.trials if t.status != Outcome.MEASURED.value]
    verification = result.verification
    result.f_star_n = None
    if interrupted:
        result.status = SessionStatus.ABORTED
        result.failure_reason = "interrupted by the operator"
    elif failed:
        result.status = SessionStatus.DEVICE_FAULT if failed[0].status == Outcome.DEVICE_FAULT.value \
            else SessionStatus.NEEDS_TELEOP
        result.failure_reason = f"trial {failed[0].index}: {failed[0].status}: {failed[0].reason}"
    elif len(result.trials) == params.trials:
        result.status = SessionStatus.MEASURED
        result.f_star_protocol_n = aggregate_force_n(result.trial_forces_n, params)
        if verification is not None and not verification.verified:
            result.status = SessionStatus.DEVICE_FAULT if verification.ended == LiftOutcome.DEVICE_FAULT.value \
                else SessionStatus.NEEDS_TELEOP
            result.failure_reason = f"the label {result.f_star_protocol_n:g} N could not be verified: " \
                                    f"{verification.reason}"
        elif verification is not None:
            result.f_star_n = verification.f_star_n
        elif not params.verify:
            result.f_star_n = result.f_star_protocol_n
