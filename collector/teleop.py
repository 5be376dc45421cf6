"""Teleoperation as a pure state machine: the operator's commands and the rig's observations in, device commands out.

This is the paper's manual procedure for the objects the automatic protocol fails on. The operator sets a target
grasp force on the 0.25 N grid (a small force-holding controller tightens or loosens the commanded gap until the
measured grasp force sits at the target), lifts 50 mm, sees whether the object held, lowers, and tries another
force. F* is accepted only with evidence (see :func:`check_evidence`): a lift at F* that held without slip, and a
lift at F* - 0.25 N that did not hold (it slipped or dropped), unless F* is the 0.25 N minimum.

Like :class:`forcepool.collector.trial_machine.TrialMachine`, :class:`TeleopMachine` does no I/O, never sleeps and never
calls a device: :meth:`TeleopMachine.command` takes one operator command, :meth:`TeleopMachine.step` takes the
latest :class:`Observation` and returns the :class:`Command` objects to send. The force only changes between lifts:
during a lift it is held at the target (the same controller and grip watch as every fixed-force lift, see
forcepool.collector.grip), so a lift tests one force. The force limit holds throughout: a target within
``force_limit_margin_n`` of it is refused (the gripper caps the force at the limit, so it could never settle there);
a manual close moves at most ``max_close_step_mm`` at a time, ends (the gap commanded to where the fingers are) once
the grasp force reaches the limit less the margin, and is refused from there; and a grasp force above the limit
loosens the grip from where the fingers are.

Operator commands (the same words in a terminal's keys and in the line mode, see :data:`KEYS`)::

    open [MM]        open by MM (default: the fine step, 1 mm); manual gap control
    close [MM]       close by MM (default 1 mm, at most max_close_step_mm); manual gap control
    force N|+|-      hold the grasp force at N newtons, or 0.25 N more / less than the current target
    lift             lift 50 mm at 5 mm/s (once the force has settled at the target)
    lower            lower to the grasp pose
    accept [N]       accept F* (default: the lowest force the evidence supports); refused without the evidence
    wait S           do nothing for S seconds of rig time (scripts)
    quit             end without an F* (lowers and opens first)
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any, ClassVar, Sequence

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
from forcepool.collector.trial_machine import SetDown
from forcepool.protocols.errors import ConfigurationError
from forcepool.protocols.validation import SettingsModel

#: The command words, in the order the help lists them.
COMMAND_WORDS = ("open", "close", "force", "lift", "lower", "accept", "wait", "quit")

#: Terminal keys and the command each gives.
KEYS: dict[str, str] = {
    "o": "open",
    "c": "close",
    "O": "open 5",
    "C": "close 5",
    "+": "force +",
    "=": "force +",
    "-": "force -",
    "u": "lift",
    "d": "lower",
    "a": "accept",
    "q": "quit",
}

_EPS_N = 1e-6


@dataclass(frozen=True)
class OperatorCommand:
    """One operator command: a word of :data:`COMMAND_WORDS` and its argument (a number, "+", "-" or None)."""

    word: str
    value: float | str | None = None

    def __str__(self) -> str:
        if self.value is None:
            return self.word
        value = f"{self.value:g}" if isinstance(self.value, float) else self.value
        return f"{self.word} {value}"


def parse_command(text: str) -> OperatorCommand | None:
    """Parse one command line (``force 2.5``, ``force +``, ``lift``, ``wait 0.5``, ...).

    Returns None for a blank line or a comment (``# ...``); raises ConfigurationError for anything else it does not
    understand, naming what it expected.
    """
    line = text.split("#", 1)[0].strip()
    if not line:
        return None
    word, _, rest = line.partition(" ")
    word = word.lower()
    rest = rest.strip()
    if word not in COMMAND_WORDS:
        raise ConfigurationError(f"unknown command {word!r}; commands: {', '.join(COMMAND_WORDS)}")
    if word == "force":
        if rest in ("+", "-"):
            return OperatorCommand(word, rest)
        return OperatorCommand(word, _number(word, rest, required=True))
    if word in ("open", "close", "accept", "wait"):
        value = _number(word, rest, required=word == "wait")
        if value is not None and value <= 0:
            raise ConfigurationError(f"{word}: the value must be positive, got {rest}")
        return OperatorCommand(word, value)
    if rest:
        raise ConfigurationError(f"{word} takes no argument, got {rest!r}")
    return OperatorCommand(word)


def _number(word: str, text: str, *, required: bool) -> float | None:
    if not text:
        if required:
            raise ConfigurationError(f"{word} needs a number" + (" (or + or -)" if word == "force" else ""))
        return None
    try:
        value = float(text)
    except ValueError:
        raise ConfigurationError(f"{word}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise ConfigurationError(f"{word}: {text!r} is not a finite number")
    return value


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


class LiftStatus(str, enum.Enum):
    """How a teleop lift ended. HELD, SLIPPED and DROPPED are evidence; the others are not."""

    HELD = "held"
    SLIPPED = "slipped"
    DROPPED = "dropped"
    INCOMPLETE = "incomplete"  # lowered before the hold at the top was over
    ABORTED = "aborted"  # the session ended (quit, fault, interrupt) during the lift


@dataclass
class LiftResult:
    """One teleop lift: the target force it was made at, what it showed, and when.

    force_n is the mean grasp force over the hold at the top (HELD lifts only); start_force_n the mean grasp force
    over the settled window before the lift; slip_at_mm the height of the first slip.
    """

    index: int
    target_force_n: float
    start_force_n: float
    t_start_s: float
    status: LiftStatus | None = None
    force_n: float | None = None
    slip_events: int = 0
    slip_at_mm: float | None = None
    peak_force_n: float = 0.0
    reason: str | None = None
    t_lowered_s: float | None = None

    @property
    def judged(self) -> bool:
        """Whether the lift has shown whether it holds (HELD, SLIPPED or DROPPED)."""
        return self.status in (LiftStatus.HELD, LiftStatus.SLIPPED, LiftStatus.DROPPED)

    @property
    def failed(self) -> bool:
        """Whether the lift did not hold: it slipped or dropped."""
        return self.status in (LiftStatus.SLIPPED, LiftStatus.DROPPED)


@dataclass(frozen=True)
class Evidence:
    """The outcome of :func:`check_evidence`: ok with the lifts that prove F*, or the reason it is not proven."""

    ok: bool
    f_star_n: float | None
    held: LiftResult | None
    failed: LiftResult | None
    reason: str


def _same_force(a_n: float, b_n: float) -> bool:
    return abs(a_n - b_n) < _EPS_N


def _latest_at(lifts: Sequence[LiftResult], force_n: float) -> LiftResult | None:
    judged = [lift for lift in lifts if lift.judged and _same_force(lift.target_force_n, force_n)]
    return judged[-1] if judged else None


def check_evidence(
    lifts: Sequence[LiftResult], f_star_n: float | None = None, *, step_n: float = 0.25, min_force_n: float = 0.25
) -> Evidence:
    """Whether the lifts prove F* by the paper's manual procedure.

    F* is proven when the latest judged lift at F* held, and the latest judged lift at F* - step_n slipped or
    dropped; at the minimum force (min_force_n) the held lift alone proves it. It is not proven while the latest
    judged lift at any target below F* held: the minimum is then at most that target. With f_star_n None, the lowest
    target force that is proven is taken. Lifts that were lowered early or aborted are no evidence either way.
    """
    if f_star_n is not None:
        return _check_one(lifts, f_star_n, step_n, min_force_n)
    held_targets = sorted({lift.target_force_n for lift in lifts if lift.status is LiftStatus.HELD})
    held_targets = [f for f in held_targets if (latest := _latest_at(lifts, f)) and latest.status is LiftStatus.HELD]
    if not held_targets:
        if any(lift.judged for lift in lifts):
            return Evidence(False, None, None, None, "no lift has held yet: raise the force and lift again")
        return Evidence(False, None, None, None, "no lift yet: set a force, lift, and lower")
    checks = [_check_one(lifts, f, step_n, min_force_n) for f in held_targets]
    for check in checks:
        if check.ok:
            return check
    return checks[0]


def _check_one(lifts: Sequence[LiftResult], f_star_n: float, step_n: float, min_force_n: float) -> Evidence:
    held = _latest_at(lifts, f_star_n)
    if held is None:
        return Evidence(False, f_star_n, None, None, f"no lift at {f_star_n:.2f} N yet")
    if held.status is not LiftStatus.HELD:
        return Evidence(
            False, f_star_n, None, held,
            f"the latest lift at {f_star_n:.2f} N (lift {held.index}) did not hold: {held.status.value}",
        )
    if f_star_n <= min_force_n + _EPS_N:
        return Evidence(
            True, f_star_n, held, None,
            f"lift {held.index} held at the minimum force {f_star_n:.2f} N",
        )
    below_n = round(f_star_n - step_n, 6)
    failed = _latest_at(lifts, below_n)
    if failed is None:
        return Evidence(
            False, f_star_n, held, None,
            f"lift {held.index} held at {f_star_n:.2f} N, but there is no lift at {below_n:.2f} N yet: "
            f"set force {below_n:g}, lift, and show that it does not hold",
        )
    if not failed.failed:
        return Evidence(
            False, f_star_n, held, failed,
            f"the latest lift at {below_n:.2f} N (lift {failed.index}) held too, so F* is lower than "
            f"{f_star_n:.2f} N",
        )
    lower_held = [
        latest for target_n in sorted({lift.target_force_n for lift in lifts if lift.target_force_n < below_n - _EPS_N})
        if (latest := _latest_at(lifts, target_n)) is not None and latest.status is LiftStatus.HELD
    ]
    if lower_held:
        lowest = lower_held[0]
        return Evidence(
            False, f_star_n, held, failed,
            f"the latest lift at {lowest.target_force_n:.2f} N (lift {lowest.index}) held, so F* is at most "
            f"{lowest.target_force_n:.2f} N, not {f_star_n:.2f} N",
        )
    return Evidence(
        True, f_star_n, held, failed,
        f"lift {held.index} held at {f_star_n:.2f} N and lift {failed.index} at {below_n:.2f} N "
        f"{failed.status.value if failed.status else ''}",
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


@dataclass(frozen=True)
class Feedback:
    """The answer to one operator command: whether it was taken, and what to tell the operator."""

    ok: bool
    message: str


class TeleopMachine:
    """The teleoperation state machine (see the module docstring for the commands).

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
        if teleop.min_force_n > self.max_target_n + _EPS_N:
            raise ConfigurationError(
                f"the minimum teleop force {teleop.min_force_n} N is above {self.max_target_n:g} N, the force limit "
                f"{params.force_limit_n} N less its margin {params.force_limit_margin_n} N"
            )
        self.phase = Phase.STARTING
        self.events: list[Event] = []
        self.messages: list[str] = []
        self.lifts: list[LiftResult] = []
        self.accepted: Evidence | None = None
        self.end_reason: str | None = None
        self.fault: str | None = None
        self._gap_command_mm = open_gap_mm
        self._pending: list[Command] = []
        self._finished: list[LiftResult] = []
        self._start_stage = 0
        self._t_stage_s = 0.0
        self._t_prev_s: float | None = None
        self._hold = ForceHold(teleop.force_hold(params), params.force_limit_n, open_gap_mm, min_gap_mm)
        self._watch = GripWatch(params)
        self._settle_reported = False
        self._lift_requested_s: float | None = None
        self._lift: LiftResult | None = None
        self._t_top_s: float | None = None
        self._hold_forces: list[float] = []
        self._set_down = SetDown(params)
        self._wait_until_s: float | None = None
        self._gap_ref_mm: float | None = None
        self._gap_ref_s = 0.0
        self._gap_moving = False
        self._gap_closing = False
        self._quitting = False
        self._obs: Observation | None = None
        self._t_phase_s = 0.0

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
        return self._hold.target_force_n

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
        return self._hold.settled

    @property
    def current_lift(self) -> LiftResult | None:
        """The lift in progress, if any."""
        return self._lift

    @property
    def idle(self) -> bool:
        """Whether the last command has finished (for the line mode, which reads the next command only then)."""
        if self.phase in (Phase.STARTING, Phase.LIFTING, Phase.LOWERING, Phase.RELEASING):
            return False
        if self.phase is Phase.DONE:
            return True
        if self._wait_until_s is not None or self._lift_requested_s is not None:
            return False
        if self.phase is Phase.TOP:
            return self._lift is None or self._lift.judged
        if self.target_force_n is not None:
            return self.settled or self._settle_reported
        return not self._gap_moving

    def evidence(self, f_star_n: float | None = None) -> Evidence:
        """What the lifts so far prove (see :func:`check_evidence`)."""
        return check_evidence(
            self.lifts, f_star_n, step_n=self.teleop.force_step_n, min_force_n=self.teleop.min_force_n
        )

    def drain_events(self) -> list[Event]:
        """The events recorded since the last call (operator commands among them)."""
        events, self.events = self.events, []
        return events

    def drain_messages(self) -> list[str]:
        """What to tell the operator since the last call."""
        messages, self.messages = self.messages, []
        return messages

    def drain_finished_lifts(self) -> list[LiftResult]:
        """The lifts that have ended since the last call (lowered back to the grasp pose, or ended by the session)."""
        finished, self._finished = self._finished, []
        return finished

    def request_quit(self, reason: str) -> None:
        """End the session without an F*: stop, lower, open (an interrupt or a device fault comes here too)."""
        if self._quitting or self.phase is Phase.DONE:
            return
        self._quitting = True
        self.end_reason = reason
        self._lift_requested_s = None
        self._wait_until_s = None
        t_s = self._obs.t_s if self._obs else 0.0
        self._event(t_s, "quit", f"ending: {reason}", reason=reason)
        if self.phase is Phase.STARTING:
            self._enter(Phase.RELEASING, t_s)
        elif self.phase in (Phase.LIFTING, Phase.TOP):
            self._pending.append(StopArm())
            self._start_lowering(t_s)
        elif self.phase is Phase.READY:
            self._enter(Phase.RELEASING, t_s)

    def command(self, op: OperatorCommand) -> Feedback:
        """Take one operator command; the feedback says whether it was taken and why not."""
        t_s = self._obs.t_s if self._obs else 0.0
        feedback = self._command(op, t_s)
        self._event(
            t_s, "operator", f"{op}: {feedback.message}", command=str(op), word=op.word, ok=feedback.ok,
        )
        self.messages.append(("" if feedback.ok else "refused: ") + feedback.message)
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
            self.messages.append(f"device fault: {obs.device_fault}")
            self._event(obs.t_s, "fault", obs.device_fault)
            self.request_quit(f"device fault: {obs.device_fault}")
        if self._lift is not None:
            self._lift.peak_force_n = max(self._lift.peak_force_n, obs.grasp_force_n)
        self._track_gap(obs)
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
        commands, self._pending = self._pending, []
        return commands

    # -- operator commands ----------------------------------------------------------------------------------------

    def _command(self, op: OperatorCommand, t_s: float) -> Feedback:
        if self._quitting or self.phase in (Phase.RELEASING, Phase.DONE):
            return Feedback(False, "the session is ending")
        if op.word == "quit":
            self.request_quit("quit by the operator")
            return Feedback(True, "quitting: lowering and opening first" if self.lifted else "quitting")
        if op.word == "wait":
            assert isinstance(op.value, float)
            self._wait_until_s = t_s + op.value
            return Feedback(True, f"waiting {op.value:g} s")
        if self.phase is Phase.STARTING:
            return Feedback(False, "still opening and zeroing the sensors; try again in a moment")
        if op.word == "lower":
            return self._lower(t_s)
        if self.phase is not Phase.READY:
            return Feedback(False, f"{op.word}: the arm is up; lower first")
        if op.word in ("open", "close"):
            return self._manual_gap(op, t_s)
        if op.word == "force":
            return self._set_force(op, t_s)
        if op.word == "lift":
            if self.target_force_n is None:
                return Feedback(False, "lift: set a target force first (force N, or +)")
            self._lift_requested_s = t_s
            if self.settled:
                return Feedback(True, f"lifting at {self.target_force_n:.2f} N")
            return Feedback(
                True, f"lift starts once the force has settled at {self.target_force_n:.2f} N (cancelled if it has "
                f"not within {self.teleop.settle_timeout_s:g} s; lower cancels it)",
            )
        if op.word == "accept":
            return self._accept(op, t_s)
        raise AssertionError(f"unhandled command {op}")

    def _manual_gap(self, op: OperatorCommand, t_s: float) -> Feedback:
        step_mm = float(op.value) if isinstance(op.value, float) else self.teleop.fine_step_mm
        force_n = self._obs.grasp_force_n if self._obs else 0.0
        capped = ""
        if op.word == "close":
            if force_n >= self.close_stop_n - _EPS_N:
                return Feedback(
                    False,
                    f"close: the grasp force {force_n:.2f} N is within {self.params.force_limit_margin_n:g} N of the "
                    f"force limit {self.params.force_limit_n:g} N",
                )
            if step_mm > self.teleop.max_close_step_mm:
                step_mm = self.teleop.max_close_step_mm
                capped = f", a close moves at most {step_mm:g} mm at a time"
            gap_mm = max(self.min_gap_mm, self._gap_command_mm - step_mm)
        else:
            gap_mm = min(self.open_gap_mm, self._gap_command_mm + step_mm)
        self._release_force_hold()
        self._command_gap(gap_mm)
        self._gap_moving = True
        self._gap_closing = op.word == "close"
        self._gap_ref_mm = None
        return Feedback(True, f"{op.word} to {gap_mm:.1f} mm (manual gap control{capped})")

    def _set_force(self, op: OperatorCommand, t_s: float) -> Feedback:
        step_n = self.teleop.force_step_n
        if op.value == "+":
            target_n = self.teleop.min_force_n if self.target_force_n is None else self.target_force_n + step_n
        elif op.value == "-":
            if self.target_force_n is None:
                return Feedback(False, "force -: no target force yet (force N, or +)")
            target_n = self.target_force_n - step_n
        else:
            assert isinstance(op.value, float)
            target_n = op.value
        target_n = round(target_n, 6)
        if target_n < self.teleop.min_force_n - _EPS_N:
            return Feedback(False, f"force {target_n:g}: the minimum is {self.teleop.min_force_n:g} N")
        if target_n > self.max_target_n + _EPS_N:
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
        self._hold.set_target(target_n, t_s)
        self._settle_reported = False
        return Feedback(True, f"holding the grasp force at {target_n:.2f} N")

    def _lower(self, t_s: float) -> Feedback:
        if self._lift_requested_s is not None:
            self._lift_requested_s = None
            return Feedback(True, "lift cancelled")
        if self.phase in (Phase.LIFTING, Phase.TOP):
            self._pending.append(StopArm())
            self._start_lowering(t_s)
            return Feedback(True, "lowering")
        if self.phase is Phase.LOWERING:
            return Feedback(True, "already lowering")
        return Feedback(False, "lower: the arm is already at the grasp pose")

    def _accept(self, op: OperatorCommand, t_s: float) -> Feedback:
        if self._lift_requested_s is not None:
            return Feedback(False, "accept: a lift is pending; lower (cancel) it first")
        f_star_n = float(op.value) if isinstance(op.value, float) else None
        evidence = self.evidence(f_star_n)
        if not evidence.ok:
            return Feedback(False, f"accept: {evidence.reason}")
        self.accepted = evidence
        self.end_reason = "accepted"
        self._event(
            t_s, "accept", f"F* = {evidence.f_star_n:.2f} N accepted: {evidence.reason}",
            f_star_n=evidence.f_star_n, held_lift=evidence.held.index if evidence.held else None,
            failed_lift=evidence.failed.index if evidence.failed else None,
        )
        self._enter(Phase.RELEASING, t_s)
        return Feedback(True, f"F* = {evidence.f_star_n:.2f} N accepted ({evidence.reason})")

    # -- phases ---------------------------------------------------------------------------------------------------

    def _starting(self, obs: Observation, dt_s: float) -> None:
        if self._start_stage == 0:
            self._command_gap(self.open_gap_mm)
            self._start_stage = 1
            self._t_stage_s = obs.t_s
        elif self._start_stage == 1:
            if obs.gap_mm >= self.open_gap_mm - self.params.gap_tolerance_mm:
                self._pending.append(ZeroTactile())
                self._start_stage = 2
                self._t_stage_s = obs.t_s
            elif obs.t_s - self._t_stage_s > self.params.timeout_s("opening"):
                self.request_quit(f"the gripper did not open within {self.params.timeout_s('opening'):g} s")
        elif obs.t_s - self._t_stage_s >= self.params.zero_duration_s:
            self._pending.append(CaptureImage())
            self._enter(Phase.READY, obs.t_s)
            self.messages.append("ready: set a force (force N, or +), lift, lower, accept")

    def _ready(self, obs: Observation, dt_s: float) -> None:
        target_n = self.target_force_n
        if target_n is None:
            return
        self._hold_gap(obs, dt_s)
        if self.settled and not self._settle_reported:
            self._settle_reported = True
            self.messages.append(f"grasp force settled at {target_n:.2f} N")
        timeout_s = self.teleop.settle_timeout_s
        if not self.settled and not self._settle_reported and self._hold.waited_s(obs.t_s) > timeout_s:
            self._settle_reported = True
            self.messages.append(
                f"the grasp force did not settle at {target_n:.2f} N within {timeout_s:g} s "
                f"(it is {obs.grasp_force_n:.2f} N)"
            )
        # A pending lift waits on a timeout of its own, also when it was asked for after the message above.
        requested_s = self._lift_requested_s
        if requested_s is not None and not self.settled and obs.t_s - requested_s > timeout_s:
            self._lift_requested_s = None
            self.messages.append(
                f"lift cancelled: the grasp force did not settle at {target_n:.2f} N within {timeout_s:g} s of the "
                f"lift (it is {obs.grasp_force_n:.2f} N)"
            )
        if self._lift_requested_s is not None and self.settled:
            self._start_lift(obs, target_n)

    def _hold_gap(self, obs: Observation, dt_s: float) -> None:
        """Hold the target force (forcepool.collector.grip.ForceHold): in READY and through a lift."""
        gap_mm = self._hold.next_gap_mm(obs, dt_s, self._gap_command_mm)
        if gap_mm != self._gap_command_mm:
            self._command_gap(gap_mm)

    def _start_lift(self, obs: Observation, target_n: float) -> None:
        start_force_n = self._hold.settled_force_n
        lift = LiftResult(len(self.lifts) + 1, target_n, start_force_n, obs.t_s, peak_force_n=obs.grasp_force_n)
        self.lifts.append(lift)
        self._lift = lift
        self._lift_requested_s = None
        self._hold_forces = []
        self._t_top_s = None
        self._watch.new_lift()
        self._event(
            obs.t_s, "lift", f"lift {lift.index} at {target_n:.2f} N (grasp force {start_force_n:.3f} N)",
            lift=lift.index, target_force_n=target_n, force_n=start_force_n,
        )
        self.messages.append(f"lift {lift.index}: lifting at {target_n:.2f} N")
        self._pending.append(MoveArm(self.params.lift_height_mm, self.params.lift_speed_mm_s))
        self._enter(Phase.LIFTING, obs.t_s)

    def _lifting(self, obs: Observation, dt_s: float) -> None:
        self._hold_gap(obs, dt_s)
        if self._watch_grip(obs):
            return
        if obs.height_mm >= self.params.lift_height_mm - self.params.height_tolerance_mm:
            self._t_top_s = obs.t_s
            self._enter(Phase.TOP, obs.t_s)
        elif obs.t_s - self._t_phase_s > self.params.timeout_s("lifting"):
            self._pending.append(StopArm())
            self._judge(obs, LiftStatus.INCOMPLETE, f"the lift took longer than {self.params.timeout_s('lifting')} s")
            self._enter(Phase.TOP, obs.t_s)

    def _top(self, obs: Observation, dt_s: float) -> None:
        lift = self._lift
        if lift is None:
            return
        if lift.status is None:
            self._hold_gap(obs, dt_s)
            if self._watch_grip(obs):
                return
            self._hold_forces.append(obs.grasp_force_n)
            if self._t_top_s is not None and obs.t_s - self._t_top_s >= self.teleop.hold_s:
                lift.force_n = sum(self._hold_forces) / len(self._hold_forces)
                self._judge(obs, LiftStatus.HELD, f"held {self.teleop.hold_s:g} s at the top without slip")
        elif lift.status is LiftStatus.HELD:
            # Still up after the hold: a slip now means it did not hold after all.
            self._hold_gap(obs, dt_s)
            self._watch_grip(obs)

    def _lowering(self, obs: Observation, dt_s: float) -> None:
        move = self._set_down.step(obs.height_mm)
        if move is not None:
            self._pending.append(move)
        if obs.height_mm <= self.params.height_tolerance_mm:
            lift = self._lift
            if lift is not None:
                if lift.status is None:
                    if self._quitting:
                        self._judge(obs, LiftStatus.ABORTED, self.end_reason or "the session ended")
                    else:
                        self._judge(obs, LiftStatus.INCOMPLETE, "lowered before the hold at the top was over")
                lift.t_lowered_s = obs.t_s
                self._finished.append(lift)
                self._lift = None
                self.messages.append(f"lift {lift.index} lowered")
            self._event(obs.t_s, "lowered", "at the grasp pose")
            if self._quitting:
                self._enter(Phase.RELEASING, obs.t_s)
            else:
                # Settle at the target again from here: the force may have changed while the object hung.
                self._hold.restart_settling(obs.t_s)
                self._settle_reported = False
                self._enter(Phase.READY, obs.t_s)
        elif obs.t_s - self._t_phase_s > self.params.timeout_s("lowering"):
            self._pending.append(StopArm())
            self.request_quit(f"lowering took longer than {self.params.timeout_s('lowering'):g} s")
            self._finish_lift_on_end(obs)
            self._enter(Phase.RELEASING, obs.t_s)

    def _releasing(self, obs: Observation, dt_s: float) -> None:
        if obs.gap_mm >= self.open_gap_mm - self.params.gap_tolerance_mm or (
            obs.t_s - self._t_phase_s > self.params.timeout_s("releasing")
        ):
            self._finish_lift_on_end(obs)
            self._enter(Phase.DONE, obs.t_s)

    # -- helpers --------------------------------------------------------------------------------------------------

    def _watch_grip(self, obs: Observation) -> bool:
        """Judge the lift as slipped on a slip, or dropped when the grasp force is lost; True when it was judged."""
        lift = self._lift
        assert lift is not None
        if self._watch.dropped(obs, lift.target_force_n):
            self._pending.append(StopArm())
            self._judge(obs, LiftStatus.DROPPED, f"grasp force lost ({obs.grasp_force_n:.3f} N) at "
                        f"{obs.height_mm:.1f} mm")
            self._enter(Phase.TOP, obs.t_s)
            return True
        if self._watch.new_slip(obs):
            lift.slip_events += 1
            self._event(obs.t_s, "slip", f"slip at {obs.grasp_force_n:.3f} N, {obs.height_mm:.1f} mm",
                        force_n=obs.grasp_force_n, height_mm=obs.height_mm, lift=lift.index)
            if lift.slip_at_mm is None:
                lift.slip_at_mm = obs.height_mm
            self._pending.append(StopArm())
            lift.force_n = None
            self._judge(obs, LiftStatus.SLIPPED, f"slipped at {obs.height_mm:.1f} mm ({obs.grasp_force_n:.3f} N)")
            self._enter(Phase.TOP, obs.t_s)
            return True
        return False

    def _judge(self, obs: Observation, status: LiftStatus, reason: str) -> None:
        lift = self._lift
        assert lift is not None
        rejudged = lift.status is LiftStatus.HELD
        lift.status = status
        lift.reason = reason + (" (after it had held the hold time)" if rejudged else "")
        self._event(
            obs.t_s, "lift_result", f"lift {lift.index} at {lift.target_force_n:.2f} N: {status.value}: {reason}",
            lift=lift.index, status=status.value, target_force_n=lift.target_force_n, force_n=lift.force_n,
        )
        force = f", {lift.force_n:.3f} N" if lift.force_n is not None else ""
        self.messages.append(f"lift {lift.index} at {lift.target_force_n:.2f} N: {status.value}{force} ({reason})")

    def _finish_lift_on_end(self, obs: Observation) -> None:
        lift = self._lift
        if lift is None:
            return
        if lift.status is None:
            self._judge(obs, LiftStatus.ABORTED, self.end_reason or "the session ended")
        lift.t_lowered_s = obs.t_s
        self._finished.append(lift)
        self._lift = None

    def _start_lowering(self, t_s: float) -> None:
        """Lower fast to just above where the object will touch the table (where it slipped), then slowly."""
        lift = self._lift
        touchdown_mm = lift.slip_at_mm if lift is not None and lift.slip_at_mm is not None else 0.0
        self._pending.append(self._set_down.start(self._obs.height_mm if self._obs else 0.0, touchdown_mm))
        self._enter(Phase.LOWERING, t_s)

    def _check_force_limit(self, obs: Observation) -> None:
        p = self.params
        if self._watch.over_limit(obs):
            self._watch.reset_limit()
            self._event(obs.t_s, "force_limit", f"grasp force {obs.grasp_force_n:.2f} N above the limit",
                        force_n=obs.grasp_force_n)
            self.messages.append(
                f"grasp force {obs.grasp_force_n:.2f} N is above the force limit {p.force_limit_n:g} N: loosening"
            )
            if self.phase is Phase.READY and self.target_force_n is None:
                # From where the fingers are: the commanded gap may lie far inside the object (a compliant gripper
                # squeezes towards it), and opening from there would keep the grip at the limit for seconds.
                self._gap_moving = False
                self._command_gap(min(self.open_gap_mm, obs.gap_mm + self.teleop.fine_step_mm))

    def _end_close_at_limit(self, obs: Observation) -> None:
        """End a manual close once the grasp force reaches the force limit less its margin: command the measured
        gap, so that the fingers squeeze no further."""
        if not (self._gap_moving and self._gap_closing) or obs.grasp_force_n < self.close_stop_n - _EPS_N:
            return
        self._gap_moving = False
        gap_mm = min(self.open_gap_mm, max(self.min_gap_mm, obs.gap_mm))
        self._command_gap(gap_mm)
        p = self.params
        self._event(obs.t_s, "close_stopped", f"close stopped at {gap_mm:.1f} mm at {obs.grasp_force_n:.2f} N",
                    force_n=obs.grasp_force_n, gap_mm=gap_mm)
        self.messages.append(
            f"close stopped at {gap_mm:.1f} mm: the grasp force {obs.grasp_force_n:.2f} N reached "
            f"{self.close_stop_n:g} N, the force limit {p.force_limit_n:g} N less its margin "
            f"{p.force_limit_margin_n:g} N"
        )

    def _track_gap(self, obs: Observation) -> None:
        """Manual moves end when the gap reaches the command, or stops moving (the fingers on the object)."""
        if not self._gap_moving:
            return
        if abs(obs.gap_mm - self._gap_command_mm) <= self.params.gap_tolerance_mm:
            self._gap_moving = False
            return
        if self._gap_ref_mm is None or abs(obs.gap_mm - self._gap_ref_mm) > self.teleop.gap_still_mm:
            self._gap_ref_mm, self._gap_ref_s = obs.gap_mm, obs.t_s
        elif obs.t_s - self._gap_ref_s >= self.teleop.gap_still_s:
            self._gap_moving = False

    def _release_force_hold(self) -> None:
        self._hold.set_target(None, self._obs.t_s if self._obs else 0.0)

    def _command_gap(self, gap_mm: float) -> None:
        self._gap_command_mm = gap_mm
        self._pending.append(SetGap(gap_mm))

    def _enter(self, phase: Phase, t_s: float) -> None:
        previous = self.phase
        self.phase = phase
        self._t_phase_s = t_s
        self._event(t_s, "transition", f"{previous.value} -> {phase.value}", state_from=previous.value,
                    state_to=phase.value)
        if phase is Phase.RELEASING:
            self._release_force_hold()
            self._command_gap(self.open_gap_mm)

    def _event(self, t_s: float, kind: str, text: str, **fields: Any) -> None:
        self.events.append(Event(t_s, kind, text, fields))
