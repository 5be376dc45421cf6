"""The parts the teleop machine (forcepool.collector.teleop.TeleopMachine) is made of, each pure like it:

- :class:`ForceTarget`, the force-holding controller at the operator's target: it validates a new target, says
  when the force has settled (or not in time), and holds a requested lift until it has;
- :class:`LiftJudge`, the lifts: it starts each, judges it (held at the top, slipped, dropped, lowered early,
  aborted) and hands each over once it has ended;
- :class:`ManualGap`, the operator's manual open/close moves: how far one goes, and when it has ended.

They speak through one :class:`Outbox` shared with the machine: log events and messages for the operator, in the
order they happen. Device commands stay with the machine, which owns the commanded gap.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from forcepool.collector.grip import ForceHold, GripWatch
from forcepool.collector.machine_io import Command, Event, Observation
from forcepool.collector.params import ProtocolParams
from forcepool.collector.teleop_commands import CloseGap, Feedback, OpenGap, SetForce, StepForce
from forcepool.collector.teleop_evidence import EPS_N, LiftResult, LiftStatus


@dataclass
class Outbox:
    """What the machine and its parts have to say since the runner last asked: the device commands to send, the
    events for the log and the messages for the operator, each in order."""

    commands: list[Command] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    messages: list[str] = field(default_factory=list)

    def event(self, t_s: float, kind: str, text: str, **fields: Any) -> None:
        """Record an event for the log at t_s (s)."""
        self.events.append(Event(t_s, kind, text, fields))


class ForceTarget:
    """The operator's target grasp force, held by the force-holding controller ``hold`` (in READY and through a
    lift), whether it has settled, and a lift that waits for it to settle.

    Targets lie on the force_step_n grid (N), from min_force_n to max_target_n (the force limit less its margin:
    the gripper caps the force at the limit, so a target there could never settle). A requested lift waits at most
    settle_timeout_s (s) for the force to settle and is then cancelled.
    """

    def __init__(self, hold: ForceHold, params: ProtocolParams, *, force_step_n: float, min_force_n: float,
                 max_target_n: float, settle_timeout_s: float, out: Outbox) -> None:
        self.hold = hold
        self.params = params
        self.force_step_n = force_step_n
        self.min_force_n = min_force_n
        self.max_target_n = max_target_n
        self.settle_timeout_s = settle_timeout_s
        self.out = out
        #: Whether the operator has been told that the force settled (or did not in time) since the target was set.
        self.settle_reported = False
        #: When the pending lift was asked for (s), or None.
        self.lift_requested_s: float | None = None

    @property
    def target_force_n(self) -> float | None:
        """The grasp force held now (None under manual gap control)."""
        return self.hold.target_force_n

    @property
    def settled(self) -> bool:
        """Whether the grasp force has settled at the target."""
        return self.hold.settled

    def set(self, op: SetForce | StepForce, t_s: float) -> Feedback:
        """Take a new target (an absolute one, or a step up or down from the current one), or say why not."""
        step_n = self.force_step_n
        current_n = self.target_force_n
        if isinstance(op, StepForce) and op.up:
            target_n = self.min_force_n if current_n is None else current_n + step_n
        elif isinstance(op, StepForce):
            if current_n is None:
                return Feedback(False, "force -: no target force yet (force N, or +)")
            target_n = current_n - step_n
        else:
            target_n = op.force_n
        target_n = round(target_n, 6)
        if target_n < self.min_force_n - EPS_N:
            return Feedback(False, f"force {target_n:g}: the minimum is {self.min_force_n:g} N")
        if target_n > self.max_target_n + EPS_N:
            p = self.params
            return Feedback(
                False,
                f"force {target_n:g}: above {self.max_target_n:g} N, the force limit {p.force_limit_n:g} N less its "
                f"margin {p.force_limit_margin_n:g} N (the gripper caps the force at the limit, so it could not "
                "settle there), refused",
            )
        # Checked after the range, so that a huge target (1e308) is refused rather than overflowing here.
        if abs(target_n / step_n - round(target_n / step_n)) > 1e-6:
            return Feedback(False, f"force {target_n:g}: targets are on the {step_n:g} N grid")
        self.hold.set_target(target_n, t_s)
        self.settle_reported = False
        return Feedback(True, f"holding the grasp force at {target_n:.2f} N")

    def release(self, t_s: float) -> None:
        """Hold no force from t_s (manual gap control, or the end of the session)."""
        self.hold.set_target(None, t_s)

    def restart_settling(self, t_s: float) -> None:
        """The force must settle at the target again from t_s (after a lift: it may have changed while the object
        hung)."""
        self.hold.restart_settling(t_s)
        self.settle_reported = False

    def request_lift(self, t_s: float) -> Feedback:
        """A lift, to start once the force has settled at the target."""
        target_n = self.target_force_n
        if target_n is None:
            return Feedback(False, "lift: set a target force first (force N, or +)")
        self.lift_requested_s = t_s
        if self.settled:
            return Feedback(True, f"lifting at {target_n:.2f} N")
        return Feedback(
            True, f"lift starts once the force has settled at {target_n:.2f} N (cancelled if it has "
            f"not within {self.settle_timeout_s:g} s; lower cancels it)",
        )

    def settle_step(self, obs: Observation) -> bool:
        """Tell the operator once the force has settled at the target, or has not within the timeout; cancel a
        pending lift that waited longer than that. True when a pending lift may start now."""
        target_n = self.target_force_n
        assert target_n is not None
        messages = self.out.messages
        if self.settled and not self.settle_reported:
            self.settle_reported = True
            messages.append(f"grasp force settled at {target_n:.2f} N")
        timeout_s = self.settle_timeout_s
        if not self.settled and not self.settle_reported and self.hold.waited_s(obs.t_s) > timeout_s:
            self.settle_reported = True
            messages.append(
                f"the grasp force did not settle at {target_n:.2f} N within {timeout_s:g} s "
                f"(it is {obs.grasp_force_n:.2f} N)"
            )
        # A pending lift waits on a timeout of its own, also when it was asked for after the message above.
        requested_s = self.lift_requested_s
        if requested_s is not None and not self.settled and obs.t_s - requested_s > timeout_s:
            self.lift_requested_s = None
            messages.append(
                f"lift cancelled: the grasp force did not settle at {target_n:.2f} N within {timeout_s:g} s of the "
                f"lift (it is {obs.grasp_force_n:.2f} N)"
            )
        return self.lift_requested_s is not None and self.settled


class LiftJudge:
    """The lifts of a session: :attr:`lifts` holds every one, finished or not; :attr:`current` the one in
    progress. A lift holds when the object stayed in the grasp without a slip for hold_s (s) at the top; a slip or
    a lost grip (the shared :class:`GripWatch`) judges it as slipped or dropped, also after it had held."""

    def __init__(self, watch: GripWatch, *, hold_s: float, out: Outbox) -> None:
        self.watch = watch
        self.hold_s = hold_s
        self.out = out
        self.lifts: list[LiftResult] = []
        self.current: LiftResult | None = None
        self._finished: list[LiftResult] = []
        self._t_top_s: float | None = None
        self._hold_forces: list[float] = []

    def start(self, obs: Observation, target_n: float, start_force_n: float) -> LiftResult:
        """A new lift at target_n, from a grasp force settled at start_force_n (N)."""
        lift = LiftResult(len(self.lifts) + 1, target_n, start_force_n, obs.t_s, peak_force_n=obs.grasp_force_n)
        self.lifts.append(lift)
        self.current = lift
        self._hold_forces = []
        self._t_top_s = None
        self.watch.new_lift()
        self.out.event(
            obs.t_s, "lift", f"lift {lift.index} at {target_n:.2f} N (grasp force {start_force_n:.3f} N)",
            lift=lift.index, target_force_n=target_n, force_n=start_force_n,
        )
        self.out.messages.append(f"lift {lift.index}: lifting at {target_n:.2f} N")
        return lift

    def track_peak(self, obs: Observation) -> None:
        """Keep the lift's peak grasp force."""
        if self.current is not None:
            self.current.peak_force_n = max(self.current.peak_force_n, obs.grasp_force_n)

    def reached_top(self, obs: Observation) -> None:
        """The arm is at the lift height: the hold at the top starts."""
        self._t_top_s = obs.t_s

    def hold_at_top(self, obs: Observation) -> None:
        """One sample of the hold at the top; the lift is judged held once the hold has lasted hold_s."""
        lift = self.current
        assert lift is not None
        self._hold_forces.append(obs.grasp_force_n)
        if self._t_top_s is not None and obs.t_s - self._t_top_s >= self.hold_s:
            lift.force_n = sum(self._hold_forces) / len(self._hold_forces)
            self.judge(obs, LiftStatus.HELD, f"held {self.hold_s:g} s at the top without slip")

    def lost_grip(self, obs: Observation) -> bool:
        """Judge the lift as dropped when the grasp force is lost, or as slipped on a slip; True when it was."""
        lift = self.current
        assert lift is not None
        if self.watch.dropped(obs, lift.target_force_n):
            self.judge(obs, LiftStatus.DROPPED, f"grasp force lost ({obs.grasp_force_n:.3f} N) at "
                       f"{obs.height_mm:.1f} mm")
            return True
        if self.watch.new_slip(obs):
            lift.slip_events += 1
            self.out.event(obs.t_s, "slip", f"slip at {obs.grasp_force_n:.3f} N, {obs.height_mm:.1f} mm",
                           force_n=obs.grasp_force_n, height_mm=obs.height_mm, lift=lift.index)
            if lift.slip_at_mm is None:
                lift.slip_at_mm = obs.height_mm
            lift.force_n = None
            self.judge(obs, LiftStatus.SLIPPED, f"slipped at {obs.height_mm:.1f} mm ({obs.grasp_force_n:.3f} N)")
            return True
        return False

    def judge(self, obs: Observation, status: LiftStatus, reason: str) -> None:
        """Give the current lift its status (a lift that had held and slips after is judged again)."""
        lift = self.current
        assert lift is not None
        rejudged = lift.status is LiftStatus.HELD
        lift.status = status
        lift.reason = reason + (" (after it had held the hold time)" if rejudged else "")
        self.out.event(
            obs.t_s, "lift_result", f"lift {lift.index} at {lift.target_force_n:.2f} N: {status.value}: {reason}",
            lift=lift.index, status=status.value, target_force_n=lift.target_force_n, force_n=lift.force_n,
        )
        force = f", {lift.force_n:.3f} N" if lift.force_n is not None else ""
        self.out.messages.append(
            f"lift {lift.index} at {lift.target_force_n:.2f} N: {status.value}{force} ({reason})")

    def end(self, obs: Observation, status: LiftStatus, reason: str) -> LiftResult | None:
        """End the current lift (lowered, or the session ends), judged status for reason if it was not judged yet;
        returns it, or None when no lift was in progress."""
        lift = self.current
        if lift is None:
            return None
        if lift.status is None:
            self.judge(obs, status, reason)
        lift.t_lowered_s = obs.t_s
        self._finished.append(lift)
        self.current = None
        return lift

    def drain_finished(self) -> list[LiftResult]:
        """The lifts that have ended since the last call."""
        finished, self._finished = self._finished, []
        return finished


class ManualGap:
    """The operator's manual gap moves. A move opens or closes by a step (the fine step fine_step_mm unless the
    command names one); a close moves at most max_close_step_mm and is refused once the grasp force is at
    close_stop_n (N). A move ends when the gap reaches the command (within gap_tolerance_mm), or stops moving (by
    less than gap_still_mm for gap_still_s: the fingers are on the object)."""

    def __init__(self, *, open_gap_mm: float, min_gap_mm: float, fine_step_mm: float, max_close_step_mm: float,
                 close_stop_n: float, gap_tolerance_mm: float, gap_still_mm: float, gap_still_s: float,
                 params: ProtocolParams) -> None:
        self.open_gap_mm = open_gap_mm
        self.min_gap_mm = min_gap_mm
        self.fine_step_mm = fine_step_mm
        self.max_close_step_mm = max_close_step_mm
        self.close_stop_n = close_stop_n
        self.gap_tolerance_mm = gap_tolerance_mm
        self.gap_still_mm = gap_still_mm
        self.gap_still_s = gap_still_s
        self.params = params
        #: Whether a manual move is under way, and whether it closes.
        self.moving = False
        self.closing = False
        self._ref_mm: float | None = None
        self._ref_s = 0.0

    def target_mm(self, op: OpenGap | CloseGap, gap_command_mm: float, force_n: float) -> tuple[Feedback, float | None]:
        """Where a move from gap_command_mm goes, with the answer to the operator; None when it is refused."""
        step_mm = op.step_mm if op.step_mm is not None else self.fine_step_mm
        capped = ""
        if isinstance(op, CloseGap):
            if force_n >= self.close_stop_n - EPS_N:
                p = self.params
                return Feedback(
                    False,
                    f"close: the grasp force {force_n:.2f} N is within {p.force_limit_margin_n:g} N of the "
                    f"force limit {p.force_limit_n:g} N",
                ), None
            if step_mm > self.max_close_step_mm:
                step_mm = self.max_close_step_mm
                capped = f", a close moves at most {step_mm:g} mm at a time"
            gap_mm = max(self.min_gap_mm, gap_command_mm - step_mm)
        else:
            gap_mm = min(self.open_gap_mm, gap_command_mm + step_mm)
        return Feedback(True, f"{op.word} to {gap_mm:.1f} mm (manual gap control{capped})"), gap_mm

    def start(self, closing: bool) -> None:
        """A move has been commanded."""
        self.moving = True
        self.closing = closing
        self._ref_mm = None

    def stop(self) -> None:
        """The move is over (ended by the machine: at the force limit, or loosened from above it)."""
        self.moving = False

    def closed_to_limit(self, obs: Observation) -> bool:
        """Whether a close under way has brought the grasp force to close_stop_n."""
        return self.moving and self.closing and obs.grasp_force_n >= self.close_stop_n - EPS_N

    def track(self, obs: Observation, gap_command_mm: float) -> None:
        """End the move when the gap has reached the command, or has stopped moving."""
        if not self.moving:
            return
        if abs(obs.gap_mm - gap_command_mm) <= self.gap_tolerance_mm:
            self.moving = False
            return
        if self._ref_mm is None or abs(obs.gap_mm - self._ref_mm) > self.gap_still_mm:
            self._ref_mm, self._ref_s = obs.gap_mm, obs.t_s
        elif obs.t_s - self._ref_s >= self.gap_still_s:
            self.moving = False
