"""Teleoperation as a pure state machine: the operator's commands and the rig's observations in, device commands out.

This is the paper's manual procedure for the objects the automatic protocol fails on. The operator sets a target
grasp force on the 0.25 N grid (a small force-holding controller tightens or loosens the commanded gap until the
measured grasp force sits at the target), lifts 50 mm, sees whether the object held, lowers, and tries another
force. F* is accepted only with evidence (see :func:`forcepool.collector.teleop_evidence.check_evidence`): a lift at
F* that held without slip, and a lift at F* - 0.25 N that did not hold (it slipped or dropped), unless F* is the
0.25 N minimum.

Like :class:`forcepool.collector.trial_machine.TrialMachine`, :class:`TeleopMachine` does no I/O, never sleeps and never
calls a device: :meth:`TeleopMachine.command` takes one operator command (forcepool.collector.teleop_commands),
:meth:`TeleopMachine.step` takes the latest :class:`Observation` and returns the :class:`Command` objects to send,
and the trial runner (forcepool.collector.trial.TrialRunner) drives it like any machine. The force only changes
between lifts: during a lift it is held at the target (the same controller and grip watch as every fixed-force
lift, see forcepool.collector.grip), so a lift tests one force. The force limit holds throughout: a target within
``force_limit_margin_n`` of it is refused (the gripper caps the force at the limit, so it could never settle there);
a manual close moves at most ``max_close_step_mm`` at a time, ends (the gap commanded to where the fingers are) once
the grasp force reaches the limit less the margin, and is refused from there; and a grasp force above the limit
loosens the grip from where the fingers are.

The machine is made of three parts (forcepool.collector.teleop_parts): the force target and its controller, the
lift judge, and the manual-gap tracker; it owns the phases, the commanded gap and the exit.
"""

from __future__ import annotations

import enum
from typing import ClassVar

from pydantic import Field

from forcepool.collector.grip import ForceHold, GripWatch
from forcepool.collector.machine_io import (
    CaptureImage,
    Command,
    Event,
    MoveArm,
    Observation,
    SetGap,
    StopArm,
    ZeroTactile,
)
from forcepool.collector.params import ForceHoldSettings, ProtocolParams
from forcepool.collector.teleop_commands import (
    Accept,
    CloseGap,
    Feedback,
    Lift,
    Lower,
    OpenGap,
    OperatorCommand,
    Quit,
    SetForce,
    StepForce,
    Wait,
)
from forcepool.collector.teleop_evidence import EPS_N, Evidence, LiftResult, LiftStatus, check_evidence
from forcepool.collector.teleop_parts import ForceTarget, LiftJudge, ManualGap, Outbox
from forcepool.collector.trial_machine import SetDown
from forcepool.protocols.errors import ConfigurationError
from forcepool.protocols.validation import SettingsModel


class TeleopParams(SettingsModel):
    """The knobs of teleoperation (the lift itself, the force limit and the slip and drop detection come from
    :class:`ProtocolParams`). Forces in N, distances in mm, speeds in mm/s, times in s.

    The force-holding controller moves the commanded gap at ``force_gain_mm_per_n_s`` mm/s per newton of force
    error, at most ``max_hold_speed_mm_s``; without contact it closes at ``search_speed_mm_s``. The force counts as
    settled once it has stayed within ``force_tolerance_n`` of the target for ``settle_s``; a lift waits for that at
    most ``settle_timeout_s`` and is then cancelled. A lift holds when the object stayed in the grasp without a slip
    for ``hold_s`` at the top. A manual close moves the commanded gap at most ``max_close_step_mm`` at a time.
    Every one is a positive number.
    """

    what: ClassVar[str] = "teleop parameters"
    noun: ClassVar[str] = "parameter"

    fine_step_mm: float = Field(1.0, gt=0)
    force_step_n: float = Field(0.25, gt=0)
    min_force_n: float = Field(0.25, gt=0)
    force_gain_mm_per_n_s: float = Field(20.0, gt=0)
    max_hold_speed_mm_s: float = Field(20.0, gt=0)
    search_speed_mm_s: float = Field(40.0, gt=0)
    force_tolerance_n: float = Field(0.05, gt=0)
    settle_s: float = Field(0.3, gt=0)
    settle_timeout_s: float = Field(20.0, gt=0)
    hold_s: float = Field(1.0, gt=0)
    gap_still_mm: float = Field(0.05, gt=0)
    gap_still_s: float = Field(0.1, gt=0)
    max_close_step_mm: float = Field(5.0, gt=0)

    def as_record(self) -> dict[str, float]:
        """The parameters as plain data for the session record."""
        return self.model_dump()

    def force_hold(self, params: ProtocolParams) -> ForceHoldSettings:
        """The force-holding controller's settings: teleop's gains and tolerances, the protocol's contact force and
        mean tolerance."""
        return ForceHoldSettings(
            gain_mm_per_n_s=self.force_gain_mm_per_n_s,
            max_speed_mm_s=self.max_hold_speed_mm_s,
            search_speed_mm_s=self.search_speed_mm_s,
            contact_force_n=params.contact_force_n,
            sample_tolerance_n=self.force_tolerance_n,
            mean_tolerance_n=params.hold_mean_tolerance_n,
            settle_s=self.settle_s,
        )


class Phase(str, enum.Enum):
    """Where a teleop session is."""

    STARTING = "starting"  # opening fully, zeroing the tactile sensors, taking the pre-grasp image
    READY = "ready"  # the arm at the grasp pose: the operator sets the gap or the force
    LIFTING = "lifting"
    TOP = "top"  # at the lift height, or stopped on a slip or a drop
    LOWERING = "lowering"
    RELEASING = "releasing"  # ending: opening fully
    DONE = "done"


class _Start(enum.Enum):
    """The steps of STARTING: open fully, zero the tactile sensors (the pre-grasp image comes last)."""

    BEGIN = "begin"
    OPENING = "opening"
    ZEROING = "zeroing"


class TeleopMachine:
    """The teleoperation state machine (see the module docstring, and forcepool.collector.teleop_commands for the
    commands).

    open_gap_mm and min_gap_mm are the gripper's range. :attr:`lifts` holds every lift, finished or not;
    :meth:`drain_finished_lifts` gives each once it has been lowered (or the session ended), so that the runner can
    close its log. :attr:`accepted` is the accepted :class:`Evidence` once the operator has accepted an F*.
    """

    def __init__(
        self,
        params: ProtocolParams,
        teleop: TeleopParams,
        *,
        open_gap_mm: float,
        min_gap_mm: float,
    ) -> None:
        self.params = params
        self.teleop = teleop
        self.open_gap_mm = open_gap_mm
        self.min_gap_mm = min_gap_mm
        if teleop.min_force_n > self.max_target_n + EPS_N:
            raise ConfigurationError(
                f"the minimum teleop force {teleop.min_force_n} N is above {self.max_target_n:g} N, the force limit "
                f"{params.force_limit_n} N less its margin {params.force_limit_margin_n} N"
            )
        self.phase = Phase.STARTING
        self.accepted: Evidence | None = None
        self.end_reason: str | None = None
        self.fault: str | None = None
        self._out = Outbox()
        self._gap_command_mm = open_gap_mm
        self._watch = GripWatch(params)
        hold = ForceHold(teleop.force_hold(params), params.force_limit_n, open_gap_mm, min_gap_mm)
        self._force = ForceTarget(hold, params, force_step_n=teleop.force_step_n, min_force_n=teleop.min_force_n,
                                  max_target_n=self.max_target_n, settle_timeout_s=teleop.settle_timeout_s,
                                  out=self._out)
        self._lifts = LiftJudge(self._watch, hold_s=teleop.hold_s, out=self._out)
        self._gap = ManualGap(open_gap_mm=open_gap_mm, min_gap_mm=min_gap_mm, fine_step_mm=teleop.fine_step_mm,
                              max_close_step_mm=teleop.max_close_step_mm, close_stop_n=self.close_stop_n,
                              gap_tolerance_mm=params.gap_tolerance_mm, gap_still_mm=teleop.gap_still_mm,
                              gap_still_s=teleop.gap_still_s, params=params)
        self._set_down = SetDown(params)
        self._start = _Start.BEGIN
        self._t_start_step_s = 0.0
        self._t_prev_s: float | None = None
        self._t_phase_s = 0.0
        self._wait_until_s: float | None = None
        self._quitting = False
        self._obs: Observation | None = None

    # -- public ---------------------------------------------------------------------------------------------------

    @property
    def done(self) -> bool:
        """Whether the session has ended (the gripper open again)."""
        return self.phase is Phase.DONE

    @property
    def gap_command_mm(self) -> float:
        """The gap last commanded."""
        return self._gap_command_mm

    @property
    def max_target_n(self) -> float:
        """The highest target force taken: the force limit less its margin (the gripper caps the force at the limit,
        so a target there could never settle)."""
        return round(self.params.force_limit_n - self.params.force_limit_margin_n, 6)

    @property
    def close_stop_n(self) -> float:
        """The grasp force at which a manual close ends: the force limit less its margin."""
        return self.max_target_n

    @property
    def target_force_n(self) -> float | None:
        """The grasp force held now (None under manual gap control)."""
        return self._force.target_force_n

    @property
    def mode(self) -> str:
        """"force" while holding a target force, "gap" under manual open/close."""
        return "force" if self.target_force_n is not None else "gap"

    @property
    def lifted(self) -> bool:
        """Whether the arm is off the grasp pose (lifting, at the top, or lowering)."""
        return self.phase in (Phase.LIFTING, Phase.TOP, Phase.LOWERING)

    @property
    def settled(self) -> bool:
        """Whether the grasp force has settled at the target."""
        return self._force.settled

    @property
    def lifts(self) -> list[LiftResult]:
        """Every lift so far, finished or not."""
        return self._lifts.lifts

    @property
    def current_lift(self) -> LiftResult | None:
        """The lift in progress, if any."""
        return self._lifts.current

    @property
    def idle(self) -> bool:
        """Whether the last command has finished (for the line mode, which reads the next command only then)."""
        if self.phase in (Phase.STARTING, Phase.LIFTING, Phase.LOWERING, Phase.RELEASING):
            return False
        if self.phase is Phase.DONE:
            return True
        if self._wait_until_s is not None or self._force.lift_requested_s is not None:
            return False
        if self.phase is Phase.TOP:
            lift = self.current_lift
            return lift is None or lift.judged
        if self.target_force_n is not None:
            return self.settled or self._force.settle_reported
        return not self._gap.moving

    @property
    def result(self) -> Evidence | None:
        """What the session proved: the accepted evidence for F*, or None (not accepted, or not yet)."""
        return self.accepted

    def evidence(self, f_star_n: float | None = None) -> Evidence:
        """What the lifts so far prove (see :func:`check_evidence`)."""
        return check_evidence(
            self.lifts, f_star_n, step_n=self.teleop.force_step_n, min_force_n=self.teleop.min_force_n
        )

    def drain_events(self) -> list[Event]:
        """The events recorded since the last call (operator commands among them)."""
        events, self._out.events = self._out.events, []
        return events

    def drain_messages(self) -> list[str]:
        """What to tell the operator since the last call."""
        messages, self._out.messages = self._out.messages, []
        return messages

    def drain_finished_lifts(self) -> list[LiftResult]:
        """The lifts that have ended since the last call (lowered back to the grasp pose, or ended by the session)."""
        return self._lifts.drain_finished()

    def request_abort(self, reason: str) -> None:
        """End the session without an F*: stop, lower, open (quit, an interrupt or a device fault comes here)."""
        if self._quitting or self.phase is Phase.DONE:
            return
        self._quitting = True
        self.end_reason = reason
        self._force.lift_requested_s = None
        self._wait_until_s = None
        t_s = self._obs.t_s if self._obs else 0.0
        self._out.event(t_s, "quit", f"ending: {reason}", reason=reason)
        if self.phase is Phase.STARTING:
            self._enter(Phase.RELEASING, t_s)
        elif self.phase in (Phase.LIFTING, Phase.TOP):
            self._out.commands.append(StopArm())
            self._start_lowering(t_s)
        elif self.phase is Phase.READY:
            self._enter(Phase.RELEASING, t_s)

    def abandon(self, obs: Observation, reason: str) -> None:
        """End at once, after the runner stopped the arm and opened the gripper itself (a second interrupt): the
        session ends without an F*, and a lift not judged yet is aborted with reason. No commands follow."""
        self.request_abort(reason)
        for lift in self.lifts:
            if lift.status is None:
                lift.status = LiftStatus.ABORTED
                lift.reason = reason

    def command(self, op: OperatorCommand) -> Feedback:
        """Take one operator command; the feedback says whether it was taken and why not."""
        t_s = self._obs.t_s if self._obs else 0.0
        feedback = self._command(op, t_s)
        self._out.event(
            t_s, "operator", f"{op}: {feedback.message}", command=str(op), word=op.word, ok=feedback.ok,
        )
        self._out.messages.append(("" if feedback.ok else "refused: ") + feedback.message)
        return feedback

    def step(self, obs: Observation) -> list[Command]:
        """Advance with the latest observation; returns the commands to send now, in order."""
        dt_s = 0.0 if self._t_prev_s is None else max(0.0, obs.t_s - self._t_prev_s)
        self._t_prev_s = obs.t_s
        self._obs = obs
        if self.phase is Phase.DONE:
            return []
        if obs.device_fault is not None and self.fault is None:
            self.fault = obs.device_fault
            self._out.messages.append(f"device fault: {obs.device_fault}")
            self._out.event(obs.t_s, "fault", obs.device_fault)
            self.request_abort(f"device fault: {obs.device_fault}")
        self._lifts.track_peak(obs)
        self._gap.track(obs, self._gap_command_mm)
        self._end_close_at_limit(obs)
        self._check_force_limit(obs)
        if self._wait_until_s is not None and obs.t_s >= self._wait_until_s:
            self._wait_until_s = None
        handler = {
            Phase.STARTING: self._starting,
            Phase.READY: self._ready,
            Phase.LIFTING: self._lifting,
            Phase.TOP: self._top,
            Phase.LOWERING: self._lowering,
            Phase.RELEASING: self._releasing,
        }[self.phase]
        handler(obs, dt_s)
        commands, self._out.commands = self._out.commands, []
        return commands

    # -- operator commands ----------------------------------------------------------------------------------------

    def _command(self, op: OperatorCommand, t_s: float) -> Feedback:
        if self._quitting or self.phase in (Phase.RELEASING, Phase.DONE):
            return Feedback(False, "the session is ending")
        if isinstance(op, Quit):
            self.request_abort("quit by the operator")
            return Feedback(True, "quitting: lowering and opening first" if self.lifted else "quitting")
        if isinstance(op, Wait):
            self._wait_until_s = t_s + op.duration_s
            return Feedback(True, f"waiting {op.duration_s:g} s")
        if self.phase is Phase.STARTING:
            return Feedback(False, "still opening and zeroing the sensors; try again in a moment")
        if isinstance(op, Lower):
            return self._lower(t_s)
        if self.phase is not Phase.READY:
            return Feedback(False, f"{op.word}: the arm is up; lower first")
        if isinstance(op, (OpenGap, CloseGap)):
            return self._manual_gap(op, t_s)
        if isinstance(op, (SetForce, StepForce)):
            return self._force.set(op, t_s)
        if isinstance(op, Lift):
            return self._force.request_lift(t_s)
        if isinstance(op, Accept):
            return self._accept(op, t_s)
        raise AssertionError(f"unhandled command {op}")

    def _manual_gap(self, op: OpenGap | CloseGap, t_s: float) -> Feedback:
        force_n = self._obs.grasp_force_n if self._obs else 0.0
        feedback, gap_mm = self._gap.target_mm(op, self._gap_command_mm, force_n)
        if gap_mm is not None:
            self._release_force_hold()
            self._command_gap(gap_mm)
            self._gap.start(closing=isinstance(op, CloseGap))
        return feedback

    def _lower(self, t_s: float) -> Feedback:
        if self._force.lift_requested_s is not None:
            self._force.lift_requested_s = None
            return Feedback(True, "lift cancelled")
        if self.phase in (Phase.LIFTING, Phase.TOP):
            self._out.commands.append(StopArm())
            self._start_lowering(t_s)
            return Feedback(True, "lowering")
        if self.phase is Phase.LOWERING:
            return Feedback(True, "already lowering")
        return Feedback(False, "lower: the arm is already at the grasp pose")

    def _accept(self, op: Accept, t_s: float) -> Feedback:
        if self._force.lift_requested_s is not None:
            return Feedback(False, "accept: a lift is pending; lower (cancel) it first")
        evidence = self.evidence(op.f_star_n)
        if not evidence.ok:
            return Feedback(False, f"accept: {evidence.reason}")
        self.accepted = evidence
        self.end_reason = "accepted"
        self._out.event(
            t_s, "accept", f"F* = {evidence.f_star_n:.2f} N accepted: {evidence.reason}",
            f_star_n=evidence.f_star_n, held_lift=evidence.held.index if evidence.held else None,
            failed_lift=evidence.failed.index if evidence.failed else None,
        )
        self._enter(Phase.RELEASING, t_s)
        return Feedback(True, f"F* = {evidence.f_star_n:.2f} N accepted ({evidence.reason})")

    # -- phases ---------------------------------------------------------------------------------------------------

    def _starting(self, obs: Observation, dt_s: float) -> None:
        if self._start is _Start.BEGIN:
            self._command_gap(self.open_gap_mm)
            self._start = _Start.OPENING
            self._t_start_step_s = obs.t_s
        elif self._start is _Start.OPENING:
            if obs.gap_mm >= self.open_gap_mm - self.params.gap_tolerance_mm:
                self._out.commands.append(ZeroTactile())
                self._start = _Start.ZEROING
                self._t_start_step_s = obs.t_s
            elif obs.t_s - self._t_start_step_s > self.params.timeout_s("opening"):
                self.request_abort(f"the gripper did not open within {self.params.timeout_s('opening'):g} s")
        elif obs.t_s - self._t_start_step_s >= self.params.zero_duration_s:
            self._out.commands.append(CaptureImage())
            self._enter(Phase.READY, obs.t_s)
            self._out.messages.append("ready: set a force (force N, or +), lift, lower, accept")

    def _ready(self, obs: Observation, dt_s: float) -> None:
        target_n = self.target_force_n
        if target_n is None:
            return
        self._hold_gap(obs, dt_s)
        if self._force.settle_step(obs):
            self._start_lift(obs, target_n)

    def _hold_gap(self, obs: Observation, dt_s: float) -> None:
        """Hold the target force (forcepool.collector.grip.ForceHold): in READY and through a lift."""
        gap_mm = self._force.hold.next_gap_mm(obs, dt_s, self._gap_command_mm)
        if gap_mm != self._gap_command_mm:
            self._command_gap(gap_mm)

    def _start_lift(self, obs: Observation, target_n: float) -> None:
        self._force.lift_requested_s = None
        self._lifts.start(obs, target_n, self._force.hold.settled_force_n)
        self._out.commands.append(MoveArm(self.params.lift_height_mm, self.params.lift_speed_mm_s))
        self._enter(Phase.LIFTING, obs.t_s)

    def _lifting(self, obs: Observation, dt_s: float) -> None:
        self._hold_gap(obs, dt_s)
        if self._lost_grip(obs):
            return
        if obs.height_mm >= self.params.lift_height_mm - self.params.height_tolerance_mm:
            self._lifts.reached_top(obs)
            self._enter(Phase.TOP, obs.t_s)
        elif obs.t_s - self._t_phase_s > self.params.timeout_s("lifting"):
            self._out.commands.append(StopArm())
            self._lifts.judge(obs, LiftStatus.INCOMPLETE,
                              f"the lift took longer than {self.params.timeout_s('lifting')} s")
            self._enter(Phase.TOP, obs.t_s)

    def _top(self, obs: Observation, dt_s: float) -> None:
        lift = self.current_lift
        if lift is None:
            return
        if lift.status is None:
            self._hold_gap(obs, dt_s)
            if self._lost_grip(obs):
                return
            self._lifts.hold_at_top(obs)
        elif lift.status is LiftStatus.HELD:
            # Still up after the hold: a slip now means it did not hold after all.
            self._hold_gap(obs, dt_s)
            self._lost_grip(obs)

    def _lowering(self, obs: Observation, dt_s: float) -> None:
        move = self._set_down.step(obs.height_mm)
        if move is not None:
            self._out.commands.append(move)
        if obs.height_mm <= self.params.height_tolerance_mm:
            if self._quitting:
                lift = self._lifts.end(obs, LiftStatus.ABORTED, self.end_reason or "the session ended")
            else:
                lift = self._lifts.end(obs, LiftStatus.INCOMPLETE, "lowered before the hold at the top was over")
            if lift is not None:
                self._out.messages.append(f"lift {lift.index} lowered")
            self._out.event(obs.t_s, "lowered", "at the grasp pose")
            if self._quitting:
                self._enter(Phase.RELEASING, obs.t_s)
            else:
                # Settle at the target again from here: the force may have changed while the object hung.
                self._force.restart_settling(obs.t_s)
                self._enter(Phase.READY, obs.t_s)
        elif obs.t_s - self._t_phase_s > self.params.timeout_s("lowering"):
            self._out.commands.append(StopArm())
            self.request_abort(f"lowering took longer than {self.params.timeout_s('lowering'):g} s")
            self._end_lift(obs)
            self._enter(Phase.RELEASING, obs.t_s)

    def _releasing(self, obs: Observation, dt_s: float) -> None:
        if obs.gap_mm >= self.open_gap_mm - self.params.gap_tolerance_mm or (
            obs.t_s - self._t_phase_s > self.params.timeout_s("releasing")
        ):
            self._end_lift(obs)
            self._enter(Phase.DONE, obs.t_s)

    # -- helpers --------------------------------------------------------------------------------------------------

    def _lost_grip(self, obs: Observation) -> bool:
        """A slip or a lost grip judges the lift (see LiftJudge.lost_grip): stop the arm, and wait at the top."""
        if not self._lifts.lost_grip(obs):
            return False
        self._out.commands.append(StopArm())
        self._enter(Phase.TOP, obs.t_s)
        return True

    def _end_lift(self, obs: Observation) -> None:
        """The session ends with a lift in progress: it is aborted (unless judged already) and handed over."""
        self._lifts.end(obs, LiftStatus.ABORTED, self.end_reason or "the session ended")

    def _start_lowering(self, t_s: float) -> None:
        """Lower fast to just above where the object will touch the table (where it slipped), then slowly."""
        lift = self.current_lift
        touchdown_mm = lift.slip_at_mm if lift is not None and lift.slip_at_mm is not None else 0.0
        self._out.commands.append(self._set_down.start(self._obs.height_mm if self._obs else 0.0, touchdown_mm))
        self._enter(Phase.LOWERING, t_s)

    def _check_force_limit(self, obs: Observation) -> None:
        p = self.params
        if self._watch.over_limit(obs):
            self._watch.reset_limit()
            self._out.event(obs.t_s, "force_limit", f"grasp force {obs.grasp_force_n:.2f} N above the limit",
                            force_n=obs.grasp_force_n)
            self._out.messages.append(
                f"grasp force {obs.grasp_force_n:.2f} N is above the force limit {p.force_limit_n:g} N: loosening"
            )
            if self.phase is Phase.READY and self.target_force_n is None:
                # From where the fingers are: the commanded gap may lie far inside the object (a compliant gripper
                # squeezes towards it), and opening from there would keep the grip at the limit for seconds.
                self._gap.stop()
                self._command_gap(min(self.open_gap_mm, obs.gap_mm + self.teleop.fine_step_mm))

    def _end_close_at_limit(self, obs: Observation) -> None:
        """End a manual close once the grasp force reaches the force limit less its margin: command the measured
        gap, so that the fingers squeeze no further."""
        if not self._gap.closed_to_limit(obs):
            return
        self._gap.stop()
        gap_mm = min(self.open_gap_mm, max(self.min_gap_mm, obs.gap_mm))
        self._command_gap(gap_mm)
        p = self.params
        self._out.event(obs.t_s, "close_stopped", f"close stopped at {gap_mm:.1f} mm at {obs.grasp_force_n:.2f} N",
                        force_n=obs.grasp_force_n, gap_mm=gap_mm)
        self._out.messages.append(
            f"close stopped at {gap_mm:.1f} mm: the grasp force {obs.grasp_force_n:.2f} N reached "
            f"{self.close_stop_n:g} N, the force limit {p.force_limit_n:g} N less its margin "
            f"{p.force_limit_margin_n:g} N"
        )

    def _release_force_hold(self) -> None:
        self._force.release(self._obs.t_s if self._obs else 0.0)

    def _command_gap(self, gap_mm: float) -> None:
        self._gap_command_mm = gap_mm
        self._out.commands.append(SetGap(gap_mm))

    def _enter(self, phase: Phase, t_s: float) -> None:
        previous = self.phase
        self.phase = phase
        self._t_phase_s = t_s
        self._out.event(t_s, "transition", f"{previous.value} -> {phase.value}", state_from=previous.value,
                        state_to=phase.value)
        if phase is Phase.RELEASING:
            self._release_force_hold()
            self._command_gap(self.open_gap_mm)
