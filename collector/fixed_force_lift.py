"""One fixed-force lift: close to a grasp force, hold it there, lift the full height, hold at the top, judge.

This is the one lift that tests a single force, used by the grasp check (forcepool.collector.grasp_check, a long
hold judged against F*) and by label verification (forcepool.collector.verification, a short hold at each 0.25 N
level). :class:`FixedForceLift` is a pure state machine on the trial's base
(forcepool.collector.trial_machine.MeasurementMachine), so the trial runner drives and logs it like a trial:

open, zero, (take the pre-grasp image), approach, close until the grasp force has settled at the target (the
force-holding controller of forcepool.collector.grip), lift at the protocol's speed (ramped up over
``lift_ramp_s`` so that the object's inertia does not add to its weight), hold ``hold_s`` at the top, lower,
release. The force is held at the target the whole time, never tightened on a slip: the force is the one under
test. (Holding it matters: a cylinder that rolls a little in the grasp wedges itself and raises the force at a
frozen gap by up to 40 %, so it would seem to hold at a force below its need.)

Outcomes: HELD (no slip event in the lift or the hold), SLIPPED (a slip event during the lift, when ``strict``),
NOT_LIFTED (still slipping at the top of the lift), DROPPED (the grasp force lost), SLIPPED_OUT (a slip event in the
hold); NO_CONTACT, FORCE_LIMIT, DEVICE_FAULT, TIMEOUT and ABORTED show nothing about the force.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass

from forcepool.collector.grip import ForceHold, GripWatch
from forcepool.collector.machine_io import MoveArm, Observation
from forcepool.collector.params import ProtocolParams
from forcepool.collector.trial_machine import MeasurementMachine
from forcepool.protocols.errors import ConfigurationError

#: How many speed steps the lift's ramp takes (each a MoveArm at a higher speed).
RAMP_STEPS = 10


class LiftState(str, enum.Enum):
    """The states of a fixed-force lift."""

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


class LiftOutcome(str, enum.Enum):
    """How a fixed-force lift ended. HELD, SLIPPED, NOT_LIFTED, DROPPED and SLIPPED_OUT say whether the force
    holds; the others do not."""

    HELD = "held"
    SLIPPED = "slipped"
    NOT_LIFTED = "not_lifted"
    DROPPED = "dropped"
    SLIPPED_OUT = "slipped_out"
    NO_CONTACT = "no_contact"
    FORCE_LIMIT = "force_limit"
    DEVICE_FAULT = "device_fault"
    TIMEOUT = "timeout"
    ABORTED = "aborted"


#: The outcomes of a force that did not hold.
DID_NOT_HOLD = (LiftOutcome.SLIPPED, LiftOutcome.NOT_LIFTED, LiftOutcome.DROPPED, LiftOutcome.SLIPPED_OUT)


@dataclass(frozen=True)
class LiftResult:
    """The end of a fixed-force lift. Forces in N.

    reached_force_n: the mean grasp force over the settled window before the lift (None if it never settled);
    hold_force_n: the mean grasp force over the hold (HELD only); peak_force_n: the highest sample;
    sustained_peak_force_n: the highest force held for force_confirm_s (what a crush is judged on, not one ringing
    sample); lift_slip_events and hold_slip_events: slip events during the lift and during the hold; held_s: how
    long the hold lasted.
    """

    outcome: LiftOutcome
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
        """Every slip event of the lift."""
        return self.lift_slip_events + self.hold_slip_events

    @property
    def judged(self) -> bool:
        """Whether the lift showed whether the force holds."""
        return self.outcome is LiftOutcome.HELD or self.outcome in DID_NOT_HOLD


class FixedForceLift(MeasurementMachine["LiftResult"]):
    """A fixed-force lift as a state machine (see the module docstring).

    target_force_n: the grasp force to hold (at most the force limit less its margin); hold_s: how long to hold
    at the top; strict: a slip event during the lift ends it as SLIPPED (verification) instead of being counted
    until the top (the grasp check, which judges only a lift still slipping at the top as not lifted).
    """

    states = LiftState
    outcomes = LiftOutcome
    what = "fixed-force lift"

    def __init__(
        self,
        params: ProtocolParams,
        target_force_n: float,
        hold_s: float,
        *,
        open_gap_mm: float,
        min_gap_mm: float,
        object_width_mm: float | None = None,
        strict: bool = False,
        capture_image: bool = True,
    ) -> None:
        if not (math.isfinite(target_force_n) and target_force_n > 0):
            raise ConfigurationError(f"the commanded force must be a positive number of newtons, got {target_force_n}")
        if target_force_n > params.force_limit_n:
            raise ConfigurationError(
                f"the commanded force {target_force_n:g} N is above the force limit {params.force_limit_n:g} N"
            )
        if not (math.isfinite(hold_s) and hold_s > 0):
            raise ConfigurationError(f"the hold must be a positive number of seconds, got {hold_s}")
        super().__init__(params, open_gap_mm=open_gap_mm, min_gap_mm=min_gap_mm, object_width_mm=object_width_mm,
                         capture_image=capture_image)
        self.target_force_n = float(target_force_n)
        self.hold_s = float(hold_s)
        self.strict = strict
        self._watch = GripWatch(params)
        self._hold = ForceHold(params.force_hold(params.close_speed_mm_s), params.force_limit_n, open_gap_mm,
                               min_gap_mm)
        self._last_slip_height_mm: float | None = None
        self._lift_slips = 0
        self._hold_slips = 0
        self._ramp_step = 0
        self._reached_force_n: float | None = None
        self._hold_forces: list[float] = []
        # The samples of the last force_confirm_s, their times and grasp forces (the sustained peak's window).
        self._window_times_s: deque[float] = deque()
        self._window_forces_n: deque[float] = deque()
        self._peak_n = 0.0
        self._sustained_peak_n = 0.0
        self._held_s = 0.0

    # -- the machine's interface ----------------------------------------------------------------------------------

    @property
    def result(self) -> LiftResult:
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
            self._outcome = LiftOutcome.ABORTED
            self._reason = reason
        self._pending.clear()
        self._finish(obs, self._reason)

    def _observe(self, obs: Observation) -> None:
        self._track_peak(obs)

    def _on_enter(self, state: LiftState) -> None:
        if state is LiftState.CLOSING:
            self._hold.set_target(self.target_force_n, self._t_state_s)
        elif state in (LiftState.LOWERING, LiftState.RELEASING):
            self._hold.set_target(None, self._t_state_s)

    def _touchdown_height_mm(self) -> float:
        return self._last_slip_height_mm or 0.0

    def _timeout_s(self, state: LiftState) -> float:
        if state is LiftState.HOLDING:
            return self.hold_s + 10.0
        if state is LiftState.LIFTING:
            return self.params.timeout_s("lifting") + self.params.lift_ramp_s
        return self._timeouts_s[state]

    # -- states ---------------------------------------------------------------------------------------------------

    def _approaching(self, obs: Observation, dt_s: float) -> None:
        p = self.params
        if obs.grasp_force_n >= p.contact_force_n or self.object_width_mm is None:
            self._enter(LiftState.CLOSING, obs)
            return
        target_mm = max(self.min_gap_mm, min(self.open_gap_mm, self.object_width_mm + p.approach_margin_mm))
        if self._gap_command_mm > target_mm:
            self._command_gap(max(target_mm, self._gap_command_mm - p.approach_speed_mm_s * dt_s))
        elif obs.gap_mm <= target_mm + p.gap_tolerance_mm:
            self._enter(LiftState.CLOSING, obs)

    def _closing(self, obs: Observation, dt_s: float) -> None:
        p = self.params
        force_n = obs.grasp_force_n
        if self._hold.settled:
            self._reached_force_n = self._hold.settled_force_n
            self._event(obs, "force_reached", f"commanded force reached: {self._reached_force_n:.3f} N (mean of the "
                        f"last {p.hold_settle_s:g} s) at {self._gap_command_mm:.2f} mm commanded",
                        force_n=self._reached_force_n, gap_mm=self._gap_command_mm)
            self._ramp_step = 1
            self._pending.append(MoveArm(p.lift_height_mm, self._ramp_speed_mm_s()))
            self._enter(LiftState.LIFTING, obs)
            return
        if self._gap_command_mm <= self.min_gap_mm and obs.gap_mm <= self.min_gap_mm + p.gap_tolerance_mm:
            self._fail(LiftOutcome.NO_CONTACT, f"closed to the minimum gap at {force_n:.3f} N, below the commanded "
                       f"{self.target_force_n:g} N", obs)
            return
        width_mm = self.object_width_mm
        if width_mm is not None and force_n < p.contact_force_n and obs.gap_mm < width_mm - p.contact_search_mm:
            self._fail(LiftOutcome.NO_CONTACT, f"closed to {obs.gap_mm:.1f} mm, {p.contact_search_mm:g} mm inside "
                       f"the object's width ({width_mm:g} mm), without contact", obs)
            return
        self._hold_gap(obs, dt_s)

    def _lifting(self, obs: Observation, dt_s: float) -> None:
        self._hold_gap(obs, dt_s)
        if self._check_grip(obs, lifting=True):
            return
        p = self.params
        if self._ramp_step < RAMP_STEPS and obs.t_s - self._t_state_s >= self._ramp_step * p.lift_ramp_s / RAMP_STEPS:
            self._ramp_step += 1
            self._pending.append(MoveArm(p.lift_height_mm, self._ramp_speed_mm_s()))
        if obs.height_mm < p.lift_height_mm - p.height_tolerance_mm:
            return
        last_mm = self._last_slip_height_mm
        if last_mm is not None and obs.height_mm - last_mm < p.min_clear_lift_mm:
            self._fail(LiftOutcome.NOT_LIFTED, f"still slipping at the top of the lift ({self._lift_slips} slip "
                       f"events): the object did not leave the table", obs)
            return
        self._enter(LiftState.HOLDING, obs)

    def _holding(self, obs: Observation, dt_s: float) -> None:
        self._hold_gap(obs, dt_s)
        if self._check_grip(obs, lifting=False):
            return
        self._hold_forces.append(obs.grasp_force_n)
        self._held_s = obs.t_s - self._t_state_s
        if self._held_s >= self.hold_s:
            self._outcome = LiftOutcome.HELD
            mean_n = sum(self._hold_forces) / len(self._hold_forces)
            self._event(obs, "outcome", f"held {self.hold_s:g} s at {mean_n:.3f} N", outcome="held", force_n=mean_n)
            self._enter(LiftState.LOWERING, obs)

    _handlers = {
        LiftState.OPENING: MeasurementMachine._opening,
        LiftState.ZEROING: MeasurementMachine._zeroing,
        LiftState.CAPTURING: MeasurementMachine._capturing,
        LiftState.APPROACHING: _approaching,
        LiftState.CLOSING: _closing,
        LiftState.LIFTING: _lifting,
        LiftState.HOLDING: _holding,
        LiftState.LOWERING: MeasurementMachine._lowering,
        LiftState.RELEASING: MeasurementMachine._releasing,
    }

    # -- helpers --------------------------------------------------------------------------------------------------

    def _ramp_speed_mm_s(self) -> float:
        return self.params.lift_speed_mm_s * self._ramp_step / RAMP_STEPS

    def _hold_gap(self, obs: Observation, dt_s: float) -> None:
        gap_mm = self._hold.next_gap_mm(obs, dt_s, self._gap_command_mm)
        if gap_mm != self._gap_command_mm:
            self._command_gap(gap_mm)

    def _check_grip(self, obs: Observation, *, lifting: bool) -> bool:
        """Count slips (no tightening), and detect a lost grip, a slip that ends the lift, or the force limit."""
        p = self.params
        force_n = obs.grasp_force_n
        watch = self._watch
        if watch.over_limit(obs):
            self._fail(LiftOutcome.FORCE_LIMIT, f"grasp force {force_n:.2f} N exceeds the limit {p.force_limit_n} N",
                       obs)
            return True
        if watch.dropped(obs, self.target_force_n):
            self._fail(LiftOutcome.DROPPED, f"grasp force lost ({force_n:.3f} N) at {obs.height_mm:.1f} mm", obs)
            return True
        if lifting and obs.height_mm < p.height_tolerance_mm:
            # The arm has not risen yet: what the slip window holds is the grasp settling on the table, not the
            # lift (a light cylinder rocking on its rim flagged slips at 0.0 mm); a real slip goes on as it rises.
            return False
        if obs.slip:
            self._last_slip_height_mm = obs.height_mm
        if not watch.new_slip(obs):
            return False
        if lifting:
            self._lift_slips += 1
        else:
            self._hold_slips += 1
        self._event(obs, "slip", f"slip at {force_n:.3f} N, {obs.height_mm:.1f} mm (no tightening)",
                    force_n=force_n, height_mm=obs.height_mm)
        if not lifting:
            self._fail(LiftOutcome.SLIPPED_OUT, f"slipped {obs.t_s - self._t_state_s:.2f} s into the hold at "
                       f"{force_n:.3f} N", obs)
            return True
        if self.strict:
            self._fail(LiftOutcome.SLIPPED, f"slipped at {obs.height_mm:.1f} mm into the lift at {force_n:.3f} N",
                       obs)
            return True
        return False

    def _track_peak(self, obs: Observation) -> None:
        t_s, force_n = obs.t_s, obs.grasp_force_n
        if force_n > self._peak_n:
            self._peak_n = force_n
        confirm_s = self.params.force_confirm_s
        times_s, forces_n = self._window_times_s, self._window_forces_n
        times_s.append(t_s)
        forces_n.append(force_n)
        while times_s and t_s - times_s[0] > confirm_s:
            times_s.popleft()
            forces_n.popleft()
        if times_s and t_s - times_s[0] >= confirm_s * 0.999:
            sustained_n = min(forces_n)
            if sustained_n > self._sustained_peak_n:
                self._sustained_peak_n = sustained_n

    def _finish(self, obs: Observation, reason: str | None) -> None:
        self._reason = reason
        self._enter(LiftState.DONE, obs)
        outcome = self._outcome or LiftOutcome.TIMEOUT
        hold = self._hold_forces
        self._result = LiftResult(
            outcome=outcome,
            target_force_n=self.target_force_n,
            reached_force_n=self._reached_force_n,
            hold_force_n=sum(hold) / len(hold) if hold and outcome is LiftOutcome.HELD else None,
            peak_force_n=self._peak_n,
            sustained_peak_force_n=self._sustained_peak_n,
            lift_slip_events=self._lift_slips,
            hold_slip_events=self._hold_slips,
            held_s=round(self._held_s, 6),
            protocol_time_s=obs.t_s - (self._t_start_s or 0.0),
            reason=self._reason,
        )
