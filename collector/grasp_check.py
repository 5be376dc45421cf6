"""The real-world check: one grasp at a fixed commanded force, judged against the pool's F* as the paper does.

:class:`~forcepool.collector.fixed_force_lift.FixedForceLift` makes the grasp, driven and logged by the trial
runner like a trial: open, zero, take the pre-grasp image, close until the grasp force has settled at the commanded
force, then lift 50 mm and hold for ``hold_s``, the force held at the command throughout (no tightening on slip:
the force is the one under test). Its outcome is judged by :func:`judge_grasp`:

- **insufficient**: the grasp does not hold: it fails to lift (still slipping at the top of the lift), drops the
  object (the grasp force is lost), or slips during the hold;
- **overestimate**: it holds, but the commanded force F exceeds 3 x F* or F* + 4 N;
- **appropriate**: it holds otherwise;
- **damaged** (simulated rigs only): the grasp force exceeded the fragile object's crush force (the catalog's
  ``crush_force_n``) for more than ``force_confirm_s``; it takes precedence, and the paper's judgement is kept
  beside it.

Each check is recorded in the pool next to the sessions (see forcepool.datasets.grasp_checks).
"""

from __future__ import annotations

import enum
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from forcepool.collector.campaign import measurement_fields, physical_object, utc_now
from forcepool.collector.fixed_force_lift import DID_NOT_HOLD, FixedForceLift, LiftOutcome, LiftResult
from forcepool.collector.interrupts import OperatorInterrupt
from forcepool.collector.log_worker import LogWorker
from forcepool.collector.params import ProtocolParams
from forcepool.collector.trial import StepCallback, TrialRunner
from forcepool.datasets.catalog import CatalogObject
from forcepool.datasets.evaluation import OVERESTIMATE, OVERESTIMATE_FACTOR, OVERESTIMATE_MARGIN_N, judge_force
from forcepool.datasets.grasp_checks import CHECK_FORMAT_VERSION, GraspCheckBuilder
from forcepool.datasets.pool import Pool
from forcepool.datasets.records import GraspCheckRecord
from forcepool.drivers.interfaces import Rig
from forcepool.protocols.errors import ConfigurationError

_log = logging.getLogger(__name__)

class Judgement(str, enum.Enum):
    """The paper's judgement of a commanded force against F*, plus "damaged" on simulated rigs."""

    APPROPRIATE = "appropriate"
    OVERESTIMATE = "overestimate"
    INSUFFICIENT = "insufficient"
    DAMAGED = "damaged"


@dataclass(frozen=True)
class GraspJudgement:
    """A grasp judged: judgement (None when the check could not be judged: no contact, a fault, ...), the paper's
    three-way judgement (None likewise), whether the object was crushed, and why, in words."""

    judgement: Judgement | None
    paper_judgement: Judgement | None
    damaged: bool
    reason: str


def judge_grasp(
    outcome: LiftOutcome,
    commanded_force_n: float,
    f_star_n: float,
    *,
    sustained_peak_force_n: float = 0.0,
    crush_force_n: float | None = None,
    simulated: bool = False,
) -> GraspJudgement:
    """Judge a commanded force by what the grasp did, against F* (see the module docstring)."""
    damaged = bool(simulated and crush_force_n is not None and sustained_peak_force_n > crush_force_n)
    factor_n = OVERESTIMATE_FACTOR * f_star_n
    margin_n = f_star_n + OVERESTIMATE_MARGIN_N
    limit_n = min(factor_n, margin_n)
    limits = f"the lower of {OVERESTIMATE_FACTOR:g} x F* = {factor_n:g} N and F* + {OVERESTIMATE_MARGIN_N:g} N = " \
             f"{margin_n:g} N, F* = {f_star_n:g} N"
    if outcome is LiftOutcome.HELD:
        # The offline judgement's Overestimate rule; a grasp that held is never Insufficient, whatever its force.
        if judge_force(commanded_force_n, f_star_n) == OVERESTIMATE:
            paper: Judgement | None = Judgement.OVERESTIMATE
            reason = f"held, but {commanded_force_n:g} N exceeds {limit_n:g} N ({limits})"
        else:
            paper = Judgement.APPROPRIATE
            reason = f"held at {commanded_force_n:g} N, not above {limit_n:g} N ({limits})"
    elif outcome in DID_NOT_HOLD:
        paper = Judgement.INSUFFICIENT
        reason = {
            LiftOutcome.SLIPPED: "the object slipped during the lift",
            LiftOutcome.NOT_LIFTED: "did not lift the object",
            LiftOutcome.DROPPED: "dropped the object",
            LiftOutcome.SLIPPED_OUT: "the object slipped during the hold",
        }[outcome] + f" at {commanded_force_n:g} N (F* = {f_star_n:g} N)"
    else:
        paper = None
        reason = f"not judged: the check ended {outcome.value}"
    if damaged:
        reason = (f"damaged: the grasp force reached {sustained_peak_force_n:.2f} N, above the crush force "
                  f"{crush_force_n:g} N; " + reason)
        return GraspJudgement(Judgement.DAMAGED, paper, True, reason)
    return GraspJudgement(paper, paper, False, reason)


@dataclass
class GraspCheck:
    """A grasp check as run and recorded: the machine's result, the judgement, and the record's directory."""

    object_id: str
    result: LiftResult
    judgement: GraspJudgement
    f_star_n: float
    record: GraspCheckRecord
    check_dir: Path | None = None


def reference_f_star(pool: Pool, object_id: str, f_star_n: float | None = None) -> tuple[float, str | None]:
    """The F* to judge against and the session it comes from: the pool's latest measured session of object_id,
    or f_star_n when given (then the session is None). No F* is a ConfigurationError with what to do."""
    if f_star_n is not None:
        if not (math.isfinite(f_star_n) and f_star_n > 0):
            raise ConfigurationError(f"--f-star-n must be a positive number of newtons, got {f_star_n}")
        return float(f_star_n), None
    session = pool.latest_successful(object_id) if pool.root.exists() else None
    if session is None or session.f_star_n is None:
        raise ConfigurationError(
            f"no F* of {object_id!r} in {pool.root} to judge against",
            hint=f"measure it first (collect run --object {object_id}, or collect teleop), or give --f-star-n",
        )
    return session.f_star_n, session.session_id


def run_grasp_check(
    rig: Rig,
    obj: CatalogObject,
    params: ProtocolParams,
    pool: Pool,
    *,
    force_n: float,
    hold_s: float = 60.0,
    seed: int = 0,
    f_star_n: float | None = None,
    on_step: StepCallback | None = None,
) -> GraspCheck:
    """Grasp obj once at force_n, lift, hold for hold_s, judge against F* and record the check in the pool.

    F* is the pool's (latest measured session) unless f_star_n is given. The record (check.json) holds the object,
    protocol, rig, seed, times, the commanded force, F* and where it came from, the outcome and its reason, the
    judgement (appropriate, overestimate, insufficient, damaged, or null when not judged), the paper's judgement,
    the forces (reached, hold mean, peak, sustained peak), the slip events, and the log and image paths relative to
    the check's directory. A Ctrl-C ends the check in order (lower, open), records it, and re-raises
    KeyboardInterrupt.
    """
    reference_n, reference_session = reference_f_star(pool, obj.id, f_star_n)
    physical = physical_object(obj)
    machine = FixedForceLift(
        params, force_n, hold_s, open_gap_mm=rig.gripper.open_gap_mm, min_gap_mm=rig.gripper.min_gap_mm,
        object_width_mm=physical.grasp_width_mm,
    )
    simulated = rig.simulated
    rig_record = rig.describe()
    started_at = utc_now()
    builder = GraspCheckBuilder(pool.root, obj.id)
    epoch_ns = time.time_ns() - round(rig.clock.now_s() * 1e9)
    metadata = {
        "protocol": params.as_record(),
        "object": obj.to_dict(),
        "rig": rig_record,
        "trial": {"index": 1, "seed": seed, "kind": "grasp_check"},
        "grasp_check": {"commanded_force_n": force_n, "hold_s": hold_s, "f_star_n": reference_n},
    }
    with LogWorker() as log_worker, OperatorInterrupt() as interrupt:
        rig.prepare_trial(physical)
        with log_worker.open(builder.log_path, epoch_ns, metadata, image_path=builder.image_path) as log:
            run = TrialRunner(rig, log, on_step=on_step, interrupt=interrupt).run(machine)
            result = run.result
            judgement = judge_grasp(
                result.outcome, force_n, reference_n, sustained_peak_force_n=result.sustained_peak_force_n,
                crush_force_n=obj.crush_force_n, simulated=simulated,
            )
            log.event(rig.clock.now_s(), "judgement", judgement.reason,
                      judgement=judgement.judgement.value if judgement.judgement else None)
        interrupted = interrupt.requested or result.outcome is LiftOutcome.ABORTED
    record = GraspCheckRecord.of(
        f"grasp check {builder.check_id} of {obj.id!r}",
        format_version=CHECK_FORMAT_VERSION,
        check_id=builder.check_id,
        **measurement_fields(obj, params, rig_record, seed, started_at),
        commanded_force_n=force_n,
        hold_s=hold_s,
        f_star_n=reference_n,
        f_star_session=reference_session,
        **_outcome_record(result, judgement),
        crush_force_n=obj.crush_force_n,
        simulated=simulated,
        thresholds={"overestimate_factor": OVERESTIMATE_FACTOR, "overestimate_margin_n": OVERESTIMATE_MARGIN_N},
        log=builder.log_path.name,
        image=builder.image_path.name if run.image is not None else None,
    )
    check_dir = builder.commit(record)
    if interrupted:
        raise KeyboardInterrupt
    return GraspCheck(obj.id, result, judgement, reference_n, record, check_dir)


def _outcome_record(result: LiftResult, judgement: GraspJudgement) -> dict[str, Any]:
    """The check record's fields of what the grasp did and how it was judged."""
    return {
        "outcome": result.outcome.value,
        "reason": result.reason,
        "judgement": judgement.judgement.value if judgement.judgement else None,
        "paper_judgement": judgement.paper_judgement.value if judgement.paper_judgement else None,
        "damaged": judgement.damaged,
        "judgement_reason": judgement.reason,
        "reached_force_n": result.reached_force_n,
        "hold_force_n": result.hold_force_n,
        "peak_force_n": result.peak_force_n,
        "sustained_peak_force_n": result.sustained_peak_force_n,
        "lift_slip_events": result.lift_slip_events,
        "hold_slip_events": result.hold_slip_events,
        "held_s": result.held_s,
        "protocol_time_s": round(result.protocol_time_s, 6),
    }
