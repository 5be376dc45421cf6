"""The real-world check: one grasp at a fixed commanded force, judged against the pool's F* as the paper does.

:class:`GraspMachine` is a pure state machine with the trial machine's interface, so the trial runner
(forcepool.collector.trial.TrialRunner) drives it unchanged and logs it like a trial: open, zero, take the pre-grasp
image, close until the grasp force reaches the commanded force, then lift 50 mm and hold for ``hold_s`` with the
gap frozen (no tightening on slip: the force is the one under test). Its outcome is judged by :func:`judge_grasp`:

- **insufficient**: the grasp does not hold: it fails to lift (still slipping at the top of the lift), drops the
  object (the grasp force is lost), or slips during the hold;
- **overestimate**: it holds, but the commanded force F exceeds 3 x F* or F* + 4 N;
- **appropriate**: it holds otherwise;
- **damaged** (simulated rigs only): the grasp force exceeded the fragile object's crush force (the catalog's
  ``crush_force_n``) for more than ``force_confirm_s``; it takes precedence, and the paper's judgement is kept
  beside it.

Each check is recorded in the pool, next to the sessions, and never overwritten::

    <pool>/grasp_checks/<object_id>/<check_id>/check.json    the record (see run_grasp_check)
                                               grasp.mcap    the log, like a trial's
                                               pregrasp.png  the pre-grasp image

It is built in ``<pool>/grasp_checks/.staging/<check_id>`` and moved into place with one rename after its files
are fsynced, so a crash leaves no half-written check (the same rule as the pool's sessions).
"""

from __future__ import annotations

import enum
import json
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from forcepool.collector.campaign import physical_object, utc_now
from forcepool.collector.interrupts import OperatorInterrupt
from forcepool.collector.log_worker import LogWorker
from forcepool.collector.params import ProtocolParams
from forcepool.collector.protocol import (
    MoveArm,
    Observation,
    ProtocolMachine,
)
from forcepool.collector.trial import StepCallback, TrialRunner
from forcepool.datasets.catalog import CatalogObject
from forcepool.datasets.evaluation import OVERESTIMATE, OVERESTIMATE_FACTOR, OVERESTIMATE_MARGIN_N, judge_force
from forcepool.datasets.pool import Pool, commit_directory, new_session_id
from forcepool.drivers.interfaces import Rig
from forcepool.protocols.errors import ConfigurationError, PoolError

_log = logging.getLogger(__name__)

CHECKS_DIR = "grasp_checks"
CHECK_FILE = "check.json"
CHECK_FORMAT_VERSION = 1
#: How fast the gap closes per newton still missing to the commanded force (mm/s per N), between the protocol's
#: close speed and its approach speed.
CLOSE_GAIN_MM_PER_N_S = 8.0


class GraspState(str, enum.Enum):
    """The states of a grasp check."""

    OPENING = "opening"
    ZEROING = "zeroing"
    CAPTURING = "capturing"
    APPROACHING = "approaching"
    CLOSING = "closing"
    LIFTING = "lifting"
    HOLDING = "holding"
    LOWERING = "lowering"
    RELEASING = "releasing"
    DONE = "done"


class GraspOutcome(str, enum.Enum):
    """How a grasp check ended. HELD, NOT_LIFTED, DROPPED and SLIPPED_OUT are judged; the others are not."""

    HELD = "held"
    NOT_LIFTED = "not_lifted"
    DROPPED = "dropped"
    SLIPPED_OUT = "slipped_out"
    NO_CONTACT = "no_contact"
    FORCE_LIMIT = "force_limit"
    DEVICE_FAULT = "device_fault"
    TIMEOUT = "timeout"
    ABORTED = "aborted"


_INSUFFICIENT = (GraspOutcome.NOT_LIFTED, GraspOutcome.DROPPED, GraspOutcome.SLIPPED_OUT)


class Judgement(str, enum.Enum):
    """The paper's judgement of a commanded force against F*, plus "damaged" on simulated rigs."""

    APPROPRIATE = "appropriate"
    OVERESTIMATE = "overestimate"
    INSUFFICIENT = "insufficient"
    DAMAGED = "damaged"


@dataclass(frozen=True)
class GraspResult:
    """The end of a grasp check. Forces in N.

    reached_force_n: the grasp force when the commanded force was reached (None if never); hold_force_n: the mean
    grasp force over the hold (HELD only); peak_force_n: the highest sample; sustained_peak_force_n: the highest
    force held for force_confirm_s (what a crush is judged on, not one ringing sample); lift_slip_events and
    hold_slip_events: slip events during the lift and during the hold; held_s: how long the hold lasted.
    """

    outcome: GraspOutcome
    target_force_n: float
    reached_force_n: float | None
    hold_force_n: float | None
    peak_force_n: float
    sustained_peak_force_n: float
    lift_slip_events: int
    hold_slip_events: int
    held_s: float
    protocol_time_s: float
    reason: str | None

    @property
    def slip_events(self) -> int:
        """Every slip event of the check."""
        return self.lift_slip_events + self.hold_slip_events


class GraspMachine(ProtocolMachine):
    """The grasp check as a state machine on the trial's base (forcepool.collector.protocol.ProtocolMachine), so
    TrialRunner drives it like a trial.

    target_force_n is the commanded grasp force (at most params.force_limit_n); hold_s how long to hold at the top.
    """

    states = GraspState
    outcomes = GraspOutcome
    what = "grasp check"

    def __init__(
        self,
        params: ProtocolParams,
        target_force_n: float,
        hold_s: float,
        *,
        open_gap_mm: float,
        min_gap_mm: float,
        object_width_mm: float | None = None,
    ) -> None:
        if not (math.isfinite(target_force_n) and target_force_n > 0):
            raise ConfigurationError(f"the commanded force must be a positive number of newtons, got {target_force_n}")
        if target_force_n > params.force_limit_n:
            raise ConfigurationError(
                f"the commanded force {target_force_n:g} N is above the force limit {params.force_limit_n:g} N"
            )
        if not (math.isfinite(hold_s) and hold_s > 0):
            raise ConfigurationError(f"the hold must be a positive number of seconds, got {hold_s}")
        super().__init__(params, open_gap_mm=open_gap_mm, min_gap_mm=min_gap_mm, object_width_mm=object_width_mm)
        self.target_force_n = float(target_force_n)
        self.hold_s = float(hold_s)
        self._above_since_s: float | None = None
        self._low_since_s: float | None = None
        self._over_since_s: float | None = None
        self._last_slip_event_s = -math.inf
        self._last_slip_height_mm: float | None = None
        self._lift_slips = 0
        self._hold_slips = 0
        self._reached_force_n: float | None = None
        self._hold_forces: list[float] = []
        self._window: list[tuple[float, float]] = []
        self._peak_n = 0.0
        self._sustained_peak_n = 0.0
        self._held_s = 0.0

    # -- the trial machine's interface ----------------------------------------------------------------------------

    @property
    def result(self) -> GraspResult:
        """The result; only once done."""
        return super().result

    @property
    def slip_events(self) -> int:
        """Slip events so far."""
        return self._lift_slips + self._hold_slips

    def abandon(self, obs: Observation, reason: str) -> None:
        """End at once after the caller stopped the devices itself (an emergency stop)."""
        if self.done:
            return
        if self._outcome is None:
            self._outcome = GraspOutcome.ABORTED
            self._reason = reason
        self._pending.clear()
        self._finish(obs, self._reason)

    def _observe(self, obs: Observation) -> None:
        self._track_peak(obs)

    def _timeout_s(self, state: GraspState) -> float:
        return self.hold_s + 10.0 if state is GraspState.HOLDING else self._timeouts_s[state]

    # -- states ---------------------------------------------------------------------------------------------------

    def _approaching(self, obs: Observation, dt_s: float) -> None:
        p = self.params
        if obs.grasp_force_n >= p.contact_force_n:
            self._enter(GraspState.CLOSING, obs)
            return
        if self.object_width_mm is None:
            self._enter(GraspState.CLOSING, obs)
            return
        target_mm = max(self.min_gap_mm, min(self.open_gap_mm, self.object_width_mm + p.approach_margin_mm))
        if self._gap_command_mm > target_mm:
            self._command_gap(max(target_mm, self._gap_command_mm - p.approach_speed_mm_s * dt_s))
        elif obs.gap_mm <= target_mm + p.gap_tolerance_mm:
            self._enter(GraspState.CLOSING, obs)

    def _closing(self, obs: Observation, dt_s: float) -> None:
        p = self.params
        force_n = obs.grasp_force_n
        if force_n >= self.target_force_n:
            if self._above_since_s is None:
                self._above_since_s = obs.t_s
            if obs.t_s - self._above_since_s >= p.force_confirm_s:
                self._reached_force_n = force_n
                self._event(obs, "force_reached", f"commanded force reached: {force_n:.3f} N at "
                            f"{self._gap_command_mm:.2f} mm commanded", force_n=force_n, gap_mm=self._gap_command_mm)
                self._pending.append(MoveArm(p.lift_height_mm, p.lift_speed_mm_s))
                self._enter(GraspState.LIFTING, obs)
            return
        self._above_since_s = None
        if self._gap_command_mm <= self.min_gap_mm and obs.gap_mm <= self.min_gap_mm + p.gap_tolerance_mm:
            self._fail(GraspOutcome.NO_CONTACT, f"closed to the minimum gap at {force_n:.3f} N, below the commanded "
                       f"{self.target_force_n:g} N", obs)
            return
        width_mm = self.object_width_mm
        if width_mm is not None and force_n < p.contact_force_n and obs.gap_mm < width_mm - p.contact_search_mm:
            self._fail(GraspOutcome.NO_CONTACT, f"closed to {obs.gap_mm:.1f} mm, {p.contact_search_mm:g} mm inside "
                       f"the object's width ({width_mm:g} mm), without contact", obs)
            return
        speed_mm_s = min(p.approach_speed_mm_s,
                         max(p.close_speed_mm_s, CLOSE_GAIN_MM_PER_N_S * (self.target_force_n - force_n)))
        self._command_gap(max(self.min_gap_mm, self._gap_command_mm - speed_mm_s * dt_s))

    def _lifting(self, obs: Observation, dt_s: float) -> None:
        if self._check_grip(obs, lifting=True):
            return
        p = self.params
        if obs.height_mm < p.lift_height_mm - p.height_tolerance_mm:
            return
        last_mm = self._last_slip_height_mm
        if last_mm is not None and obs.height_mm - last_mm < p.min_clear_lift_mm:
            self._fail(GraspOutcome.NOT_LIFTED, f"still slipping at the top of the lift ({self._lift_slips} slip "
                       f"events): the object did not leave the table", obs)
            return
        self._enter(GraspState.HOLDING, obs)

    def _holding(self, obs: Observation, dt_s: float) -> None:
        if self._check_grip(obs, lifting=False):
            return
        self._hold_forces.append(obs.grasp_force_n)
        self._held_s = obs.t_s - self._t_state_s
        if self._held_s >= self.hold_s:
            self._outcome = GraspOutcome.HELD
            mean_n = sum(self._hold_forces) / len(self._hold_forces)
            self._event(obs, "outcome", f"held {self.hold_s:g} s at {mean_n:.3f} N", outcome="held", force_n=mean_n)
            self._enter(GraspState.LOWERING, obs)

    _handlers = {
        GraspState.OPENING: ProtocolMachine._opening,
        GraspState.ZEROING: ProtocolMachine._zeroing,
        GraspState.CAPTURING: ProtocolMachine._capturing,
        GraspState.APPROACHING: _approaching,
        GraspState.CLOSING: _closing,
        GraspState.LIFTING: _lifting,
        GraspState.HOLDING: _holding,
        GraspState.LOWERING: ProtocolMachine._lowering,
        GraspState.RELEASING: ProtocolMachine._releasing,
    }

    # -- helpers --------------------------------------------------------------------------------------------------

    def _check_grip(self, obs: Observation, *, lifting: bool) -> bool:
        """Count slips (no tightening), and detect a lost grip, a slip in the hold, or the force limit."""
        p = self.params
        force_n = obs.grasp_force_n
        if force_n <= p.force_limit_n:
            self._over_since_s = None
        elif self._over_since_s is None:
            self._over_since_s = obs.t_s
        if self._over_since_s is not None and obs.t_s - self._over_since_s >= p.force_confirm_s:
            self._fail(GraspOutcome.FORCE_LIMIT, f"grasp force {force_n:.2f} N exceeds the limit {p.force_limit_n} N",
                       obs)
            return True
        if force_n < p.drop_force_fraction * self.target_force_n:
            if self._low_since_s is None:
                self._low_since_s = obs.t_s
            if obs.t_s - self._low_since_s >= p.drop_confirm_s:
                self._fail(GraspOutcome.DROPPED, f"grasp force lost ({force_n:.3f} N) at {obs.height_mm:.1f} mm",
                           obs)
                return True
        else:
            self._low_since_s = None
        if obs.slip:
            self._last_slip_height_mm = obs.height_mm
            if obs.t_s - self._last_slip_event_s >= p.slip_refractory_s:
                self._last_slip_event_s = obs.t_s
                if lifting:
                    self._lift_slips += 1
                else:
                    self._hold_slips += 1
                self._event(obs, "slip", f"slip at {force_n:.3f} N, {obs.height_mm:.1f} mm (no tightening)",
                            force_n=force_n, height_mm=obs.height_mm)
                if not lifting:
                    self._fail(GraspOutcome.SLIPPED_OUT, f"slipped {obs.t_s - self._t_state_s:.2f} s into the hold "
                               f"at {force_n:.3f} N", obs)
                    return True
        return False

    def _track_peak(self, obs: Observation) -> None:
        force_n = obs.grasp_force_n
        self._peak_n = max(self._peak_n, force_n)
        window = self._window
        window.append((obs.t_s, force_n))
        while window and obs.t_s - window[0][0] > self.params.force_confirm_s:
            window.pop(0)
        if window and obs.t_s - window[0][0] >= self.params.force_confirm_s * 0.999:
            self._sustained_peak_n = max(self._sustained_peak_n, min(f for _, f in window))

    def _finish(self, obs: Observation, reason: str | None) -> None:
        self._reason = reason
        self._enter(GraspState.DONE, obs)
        outcome = self._outcome or GraspOutcome.TIMEOUT
        hold = self._hold_forces
        self._result = GraspResult(
            outcome=outcome,
            target_force_n=self.target_force_n,
            reached_force_n=self._reached_force_n,
            hold_force_n=sum(hold) / len(hold) if hold and outcome is GraspOutcome.HELD else None,
            peak_force_n=self._peak_n,
            sustained_peak_force_n=self._sustained_peak_n,
            lift_slip_events=self._lift_slips,
            hold_slip_events=self._hold_slips,
            held_s=round(self._held_s, 6),
            protocol_time_s=obs.t_s - (self._t_start_s or 0.0),
            reason=self._reason,
        )


@dataclass(frozen=True)
class GraspJudgement:
    """A grasp judged: judgement (None when the check could not be judged: no contact, a fault, ...), the paper's
    three-way judgement (None likewise), whether the object was crushed, and why, in words."""

    judgement: Judgement | None
    paper_judgement: Judgement | None
    damaged: bool
    reason: str


def judge_grasp(
    outcome: GraspOutcome,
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
    if outcome is GraspOutcome.HELD:
        # The offline judgement's Overestimate rule; a grasp that held is never Insufficient, whatever its force.
        if judge_force(commanded_force_n, f_star_n) == OVERESTIMATE:
            paper: Judgement | None = Judgement.OVERESTIMATE
            reason = f"held, but {commanded_force_n:g} N exceeds {limit_n:g} N ({limits})"
        else:
            paper = Judgement.APPROPRIATE
            reason = f"held at {commanded_force_n:g} N, not above {limit_n:g} N ({limits})"
    elif outcome in _INSUFFICIENT:
        paper = Judgement.INSUFFICIENT
        reason = {
            GraspOutcome.NOT_LIFTED: "did not lift the object",
            GraspOutcome.DROPPED: "dropped the object",
            GraspOutcome.SLIPPED_OUT: "the object slipped during the hold",
        }[outcome] + f" at {commanded_force_n:g} N (F* = {f_star_n:g} N)"
    else:
        paper = None
        reason = f"not judged: the check ended {outcome.value}"
    if damaged:
        reason = (f"damaged: the grasp force reached {sustained_peak_force_n:.2f} N, above the crush force "
                  f"{crush_force_n:g} N; " + reason)
        return GraspJudgement(Judgement.DAMAGED, paper, True, reason)
    return GraspJudgement(paper, paper, False, reason)


def is_simulated(rig: Rig) -> bool:
    """Whether the rig's physics is the built-in simulation (where a crush can be judged from the catalog)."""
    return type(rig).__module__.startswith("forcepool.sim.")


@dataclass
class GraspCheck:
    """A grasp check as run and recorded: the machine's result, the judgement, and the record's directory."""

    object_id: str
    result: GraspResult
    judgement: GraspJudgement
    f_star_n: float
    record: dict[str, Any] = field(default_factory=dict)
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


class _CheckBuilder:
    """A grasp check's directory built in staging and moved into place atomically (like a pool session)."""

    def __init__(self, pool_root: Path, object_id: str) -> None:
        self.check_id = new_session_id()
        self.staging_dir = pool_root / CHECKS_DIR / ".staging" / self.check_id
        self.final_dir = pool_root / CHECKS_DIR / object_id / self.check_id
        try:
            self.staging_dir.mkdir(parents=True, exist_ok=False)
        except OSError as error:
            raise PoolError(f"{self.staging_dir}: cannot create the grasp check's staging directory: {error}") from None
        self.log_path = self.staging_dir / "grasp.mcap"
        self.image_path = self.staging_dir / "pregrasp.png"

    def commit(self, record: dict[str, Any]) -> Path:
        try:
            text = json.dumps(record, indent=2, allow_nan=False, default=str)
        except (TypeError, ValueError) as error:
            raise PoolError(f"grasp check {self.check_id}: the record cannot be stored as JSON: {error}") from None
        try:
            (self.staging_dir / CHECK_FILE).write_text(text + "\n", encoding="utf-8")
            commit_directory(self.staging_dir, self.final_dir, "grasp check")
        except OSError as error:
            raise PoolError(f"grasp check {self.check_id}: cannot commit it: {error}") from None
        return self.final_dir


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
    machine = GraspMachine(
        params, force_n, hold_s, open_gap_mm=rig.gripper.open_gap_mm, min_gap_mm=rig.gripper.min_gap_mm,
        object_width_mm=physical.grasp_width_mm,
    )
    simulated = is_simulated(rig)
    rig_record = rig.describe()
    started_at = utc_now()
    builder = _CheckBuilder(pool.root, obj.id)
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
            run = TrialRunner(rig, log, on_step=on_step, interrupt=interrupt).run(machine)  # type: ignore[arg-type]
            result: GraspResult = run.result  # type: ignore[assignment]
            judgement = judge_grasp(
                result.outcome, force_n, reference_n, sustained_peak_force_n=result.sustained_peak_force_n,
                crush_force_n=obj.crush_force_n, simulated=simulated,
            )
            log.event(rig.clock.now_s(), "judgement", judgement.reason,
                      judgement=judgement.judgement.value if judgement.judgement else None)
        interrupted = interrupt.requested or result.outcome is GraspOutcome.ABORTED
    record: dict[str, Any] = {
        "format_version": CHECK_FORMAT_VERSION,
        "check_id": builder.check_id,
        "object": obj.to_dict(),
        "protocol": params.as_record(),
        "rig": rig_record,
        "seed": seed,
        "started_at": started_at,
        "ended_at": utc_now(),
        "commanded_force_n": force_n,
        "hold_s": hold_s,
        "f_star_n": reference_n,
        "f_star_session": reference_session,
        "outcome": result.outcome.value,
        "reason": result.reason,
        "judgement": judgement.judgement.value if judgement.judgement else None,
        "paper_judgement": judgement.paper_judgement.value if judgement.paper_judgement else None,
        "damaged": judgement.damaged,
        "judgement_reason": judgement.reason,
        "crush_force_n": obj.crush_force_n,
        "simulated": simulated,
        "reached_force_n": result.reached_force_n,
        "hold_force_n": result.hold_force_n,
        "peak_force_n": result.peak_force_n,
        "sustained_peak_force_n": result.sustained_peak_force_n,
        "lift_slip_events": result.lift_slip_events,
        "hold_slip_events": result.hold_slip_events,
        "held_s": result.held_s,
        "protocol_time_s": round(result.protocol_time_s, 6),
        "thresholds": {"overestimate_factor": OVERESTIMATE_FACTOR, "overestimate_margin_n": OVERESTIMATE_MARGIN_N},
        "log": builder.log_path.name,
        "image": builder.image_path.name if run.image is not None else None,
    }
    check_dir = builder.commit(record)
    if interrupted:
        raise KeyboardInterrupt
    return GraspCheck(obj.id, result, judgement, reference_n, record, check_dir)


def grasp_checks(pool: Pool, object_id: str | None = None) -> list[dict[str, Any]]:
    """The recorded grasp checks (of one object, or all), oldest first, each its check.json with "dir" added."""
    root = pool.root / CHECKS_DIR
    if not root.is_dir():
        return []
    folders = [root / object_id] if object_id is not None else sorted(
        p for p in root.iterdir() if p.is_dir() and not p.name.startswith("."))
    records = []
    for folder in folders:
        if not folder.is_dir():
            continue
        for check_dir in sorted(p for p in folder.iterdir() if p.is_dir()):
            path = check_dir / CHECK_FILE
            try:
                record = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, ValueError) as error:
                raise PoolError(f"{path}: cannot read the grasp check: {error}") from None
            records.append({**record, "dir": str(check_dir)})
    records.sort(key=lambda r: str(r.get("check_id")))
    return records
