"""One measurement trial as a pure state machine.

Given the latest :class:`Observation` (which carries its own time), :meth:`TrialMachine.step` returns the commands to
send. It does no I/O, never sleeps and never calls a device, so the same code runs on the simulation and on hardware,
and every transition can be tested without either. Every transition, slip event, tightening and outcome is recorded as
an :class:`Event` for the log.

The trial, in states: opening -> zeroing -> capturing -> approaching -> closing -> lifting -> settling -> lowering ->
releasing -> done. A failure (no contact, dropped, not lifted, force limit, device fault, timeout, aborted) stops the
arm and leaves through lowering (when lifted) and releasing, so the object is always put down and let go.

:class:`MeasurementMachine` holds what every such machine shares (the interface the trial runner drives, faults, aborts,
timeouts, the common states and the exit); :class:`TrialMachine` is the trial on it, and the grasp check
(forcepool.collector.grasp_check) is another.
"""

from __future__ import annotations

import enum
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable, ClassVar, Generic, TypeVar

from forcepool.collector.grip import ForceHold, GripWatch
from forcepool.collector.machine_io import (
    CaptureImage,
    Command,
    Event,
    MoveArm,
    Observation,
    SampleArmForce,
    SetGap,
    StopArm,
    ZeroTactile,
)
from forcepool.collector.params import ProtocolParams
from forcepool.collector.tightening import tightening_rule
from forcepool.datasets.records import SessionStatus


class State(str, enum.Enum):
    """The named states of a trial."""

    OPENING = "opening"
    ZEROING = "zeroing"
    CAPTURING = "capturing"
    APPROACHING = "approaching"
    CLOSING = "closing"
    LIFTING = "lifting"
    SETTLING = "settling"
    LOWERING = "lowering"
    RELEASING = "releasing"
    DONE = "done"


class Outcome(str, enum.Enum):
    """How a trial ended. Only MEASURED gives a trial force."""

    MEASURED = SessionStatus.MEASURED.value  # the word a measured session is stored with, too
    NO_CONTACT = "no_contact"
    DROPPED = "dropped"
    NOT_LIFTED = "not_lifted"
    FORCE_LIMIT = "force_limit"
    DEVICE_FAULT = "device_fault"
    TIMEOUT = "timeout"
    ABORTED = "aborted"


@dataclass(frozen=True)
class TrialResult:
    """The end of one trial. force_n is set only when outcome is MEASURED."""

    outcome: Outcome
    force_n: float | None
    slip_events: int
    tightenings: int
    protocol_time_s: float
    reason: str | None
    start_force_n: float | None
    peak_force_n: float
    #: The measured gap (mm) when the close settled at the start force: the object's width between the fingers.
    contact_gap_mm: float | None = None


class SetDown:
    """Lowering in two speeds: fast (lower_speed_mm_s) down to set_down_margin_mm above where the object will touch
    the table, then at set_down_speed_mm_s to the grasp pose, so that the impact does not drive the measured grasp
    force past the limit. Shared by every machine that lowers a grasped object."""

    def __init__(self, params: ProtocolParams) -> None:
        self.params = params
        self._slow_from_mm: float | None = None

    def start(self, height_mm: float, touchdown_height_mm: float) -> MoveArm:
        """The first move of a lowering from height_mm; the object touches down at touchdown_height_mm (mm)."""
        p = self.params
        slow_from_mm = max(0.0, touchdown_height_mm) + p.set_down_margin_mm
        if height_mm > slow_from_mm:
            self._slow_from_mm = slow_from_mm
            return MoveArm(slow_from_mm, p.lower_speed_mm_s)
        self._slow_from_mm = None
        return MoveArm(0.0, p.set_down_speed_mm_s)

    def step(self, height_mm: float) -> MoveArm | None:
        """The slow move once the fast part is over (once), else None."""
        slow_from_mm = self._slow_from_mm
        if slow_from_mm is None or height_mm > slow_from_mm + self.params.height_tolerance_mm:
            return None
        self._slow_from_mm = None
        return MoveArm(0.0, self.params.set_down_speed_mm_s)


#: The result a machine builds when it ends (TrialResult, LiftResult, ...).
ResultT = TypeVar("ResultT")


def _no_handler(machine: Any, obs: Observation, dt_s: float) -> None:
    """The handler of DONE, which has none: a machine that is done is not stepped."""


class MeasurementMachine(Generic[ResultT]):
    """What the trial and the grasp check share: a pure state machine that opens, zeroes, captures the pre-grasp
    image, does its own grasp and lift, and always leaves through lowering and releasing.

    This base owns the machine's interface (step, done, result, request_abort, abandon, drain_events, state,
    gap_command_mm), the per-step handling of device faults, abort requests and state timeouts, the common states
    (opening, zeroing, capturing, lowering, releasing), the commands sent on entering them, and the exit after a
    failure. A subclass names its ``states`` (an enum with at least OPENING, ZEROING, CAPTURING, APPROACHING,
    LOWERING, RELEASING and DONE) and ``outcomes`` (with DEVICE_FAULT, ABORTED and TIMEOUT), gives ``_handlers``
    for its states, and builds its result in :meth:`_finish`. With capture_image False the machine goes from
    zeroing straight to approaching (a verification lift needs no new pre-grasp image).
    """

    states: ClassVar[Any]
    outcomes: ClassVar[Any]
    what: ClassVar[str] = "run"
    _handlers: ClassVar[dict[Any, Callable[..., None]]]

    def __init__(
        self,
        params: ProtocolParams,
        *,
        open_gap_mm: float,
        min_gap_mm: float,
        object_width_mm: float | None = None,
        capture_image: bool = True,
    ) -> None:
        self.params = params
        self.capture_image = capture_image
        self.open_gap_mm = open_gap_mm
        self.min_gap_mm = min_gap_mm
        self.object_width_mm = object_width_mm
        self._timeouts_s = {state: params.timeout_s(state.value) for state in self.states}
        self.state: Any = None
        # The current state's handler and timeout, and whether it is DONE, looked up once on entering it: an enum
        # member's hash is a Python call, too dear to pay in dict lookups every control step.
        self._handler: Callable[..., None] = _no_handler
        self._state_timeout_s = 0.0
        self._done = False
        self.events: list[Event] = []
        self._pending: list[Command] = []
        self._outcome: Any = None
        self._reason: str | None = None
        self._t_start_s: float | None = None
        self._t_state_s = 0.0
        self._t_prev_s = 0.0
        self._gap_command_mm = open_gap_mm
        self._abort_reason: str | None = None
        self._result: ResultT | None = None
        self._set_down = SetDown(params)

    # -- public ---------------------------------------------------------------------------------------------------

    @property
    def done(self) -> bool:
        """Whether the run has ended (the gripper is open again, or the exit could not continue)."""
        return self._done

    @property
    def result(self) -> ResultT:
        """The run's result; only once done."""
        if self._result is None:
            raise RuntimeError(f"the {self.what} has not ended yet")
        return self._result

    @property
    def slip_events(self) -> int:
        """The slip events counted so far (a subclass that watches for slip counts them)."""
        return 0

    @property
    def gap_command_mm(self) -> float:
        """The gap last commanded."""
        return self._gap_command_mm

    def request_abort(self, reason: str = "aborted by the operator") -> None:
        """Abort at the next step: stop the lift, lower, open, then end."""
        self._abort_reason = reason

    def abandon(self, obs: Observation, reason: str) -> None:
        """End at once, wherever it is, after the caller stopped the devices itself (an emergency stop); each
        machine says what its result is then."""
        raise NotImplementedError

    def drain_events(self) -> list[Event]:
        """The events recorded since the last call (read them, do not keep the list: an empty one is reused)."""
        events = self.events
        if events:
            self.events = []
        return events

    def step(self, obs: Observation) -> list[Command]:
        """Advance the machine with the latest observation; returns the commands to send now, in order."""
        if self.state is None:
            self._t_start_s = self._t_prev_s = obs.t_s
            self._enter(self.states.OPENING, obs)
        if self._done:
            return []
        self._observe(obs)
        t_s = obs.t_s
        dt_s = t_s - self._t_prev_s
        if dt_s < 0.0:
            dt_s = 0.0
        self._t_prev_s = t_s

        if obs.device_fault is not None and self._outcome is None:
            self._fail(self.outcomes.DEVICE_FAULT, obs.device_fault, obs)
        elif self._abort_reason is not None and self._outcome is None:
            self._fail(self.outcomes.ABORTED, self._abort_reason, obs)
        elif t_s - self._t_state_s > self._state_timeout_s:
            self._on_timeout(obs)
        else:
            self._handler(self, obs, dt_s)
        commands = self._pending
        if not commands:
            return commands  # nothing to send: the empty list is reused rather than built anew every step
        self._pending = []
        return commands

    # -- what a subclass adds -------------------------------------------------------------------------------------

    def _observe(self, obs: Observation) -> None:  # noqa: B027 - a machine that tracks nothing keeps this default
        """Called with every observation before its state's handler (peak forces and the like)."""

    def _on_enter(self, state: Any) -> None:  # noqa: B027 - a machine with no state of its own keeps this default
        """Called on entering ``state``, after the common entry commands."""

    def _timeout_s(self, state: Any) -> float:
        """How long ``state`` may last, in s."""
        return self._timeouts_s[state]

    def _touchdown_height_mm(self) -> float:
        """The arm height (mm) at which the lifted object will touch the table on the way down: where it last
        slipped while the arm rose (it stayed on the table until then), else the grasp pose."""
        return 0.0

    def _finish(self, obs: Observation, reason: str | None) -> None:
        """Enter DONE and build the result."""
        raise NotImplementedError

    # -- the common states ----------------------------------------------------------------------------------------

    def _opening(self, obs: Observation, dt_s: float) -> None:
        if obs.gap_mm >= self.open_gap_mm - self.params.gap_tolerance_mm:
            self._enter(self.states.ZEROING, obs)

    def _zeroing(self, obs: Observation, dt_s: float) -> None:
        if obs.t_s - self._t_state_s >= self.params.zero_duration_s:
            self._enter(self.states.CAPTURING if self.capture_image else self.states.APPROACHING, obs)

    def _capturing(self, obs: Observation, dt_s: float) -> None:
        # The capture command went out on entry; the runner executes it before the next observation.
        self._enter(self.states.APPROACHING, obs)

    def _lowering(self, obs: Observation, dt_s: float) -> None:
        move = self._set_down.step(obs.height_mm)
        if move is not None:
            self._pending.append(move)
        if obs.height_mm <= self.params.height_tolerance_mm:
            self._enter(self.states.RELEASING, obs)

    def _releasing(self, obs: Observation, dt_s: float) -> None:
        if obs.gap_mm >= self.open_gap_mm - self.params.gap_tolerance_mm:
            self._finish(obs, self._reason)

    # -- helpers --------------------------------------------------------------------------------------------------

    def _enter(self, state: Any, obs: Observation) -> None:
        previous = self.state
        self.state = state
        self._t_state_s = obs.t_s
        self._done = state is self.states.DONE
        self._handler = _no_handler if self._done else self._handlers[state]  # a state without one is a bug: loud
        self._state_timeout_s = self._timeout_s(state)
        self._event(
            obs, "transition", f"{previous.value if previous else 'start'} -> {state.value}",
            state_from=previous.value if previous else None, state_to=state.value,
        )
        states = self.states
        if state is states.OPENING or state is states.RELEASING:
            self._command_gap(self.open_gap_mm)
        elif state is states.ZEROING:
            self._pending.append(ZeroTactile())
        elif state is states.CAPTURING:
            self._pending.append(CaptureImage())
        elif state is states.LOWERING:
            self._pending.append(self._set_down.start(obs.height_mm, self._touchdown_height_mm()))
        self._on_enter(state)

    def _command_gap(self, gap_mm: float) -> None:
        self._gap_command_mm = gap_mm
        self._pending.append(SetGap(gap_mm))

    def _event(self, obs: Observation, kind: str, text: str, **fields: Any) -> None:
        self.events.append(Event(obs.t_s, kind, text, fields))

    def _fail(self, outcome: Any, reason: str, obs: Observation) -> None:
        self._outcome = outcome
        self._reason = reason
        self._event(obs, "outcome", f"{outcome.value}: {reason}", outcome=outcome.value, reason=reason)
        self._pending.append(StopArm())
        if obs.height_mm > self.params.height_tolerance_mm:
            self._enter(self.states.LOWERING, obs)
        else:
            self._enter(self.states.RELEASING, obs)

    def _on_timeout(self, obs: Observation) -> None:
        reason = f"{self.state.value} took longer than {self._timeout_s(self.state):.1f} s"
        if self._outcome is None:
            self._fail(self.outcomes.TIMEOUT, reason, obs)
        else:
            # Already leaving after an outcome and the exit itself is stuck: stop and end here.
            self._pending.append(StopArm())
            self._finish(obs, f"{self._reason}; then {reason}" if self._reason else reason)


class TrialMachine(MeasurementMachine["TrialResult"]):
    """The state machine of one trial.

    object_width_mm, when known, lets the gripper close fast to just short of the object before closing slowly;
    open_gap_mm and min_gap_mm are the gripper's range.
    """

    states = State
    outcomes = Outcome
    what = "trial"

    def __init__(
        self,
        params: ProtocolParams,
        *,
        open_gap_mm: float,
        min_gap_mm: float,
        object_width_mm: float | None = None,
    ) -> None:
        super().__init__(params, open_gap_mm=open_gap_mm, min_gap_mm=min_gap_mm, object_width_mm=object_width_mm)
        self._force_n: float | None = None
        self._tightenings = 0
        self._height_at_last_slip_mm = 0.0
        self._lift_extended = False
        self._start_force_n: float | None = None
        self._contact_gap_mm: float | None = None
        self._peak_force_n = 0.0
        self._above_since_s: float | None = None
        self._settle_samples: deque[tuple[float, float]] = deque()
        self._watch = GripWatch(params)
        self._tightening = tightening_rule(params)
        # The close settles at the start force; it never opens faster than it closes.
        self._hold = ForceHold(params.force_hold(params.close_speed_mm_s, params.close_speed_mm_s),
                               params.force_limit_n, open_gap_mm, min_gap_mm)

    # -- public ---------------------------------------------------------------------------------------------------

    @property
    def slip_events(self) -> int:
        """Slip events counted so far."""
        return self._watch.slip_events

    def abandon(self, obs: Observation, reason: str) -> None:
        """End the trial at once, wherever it is, after the caller stopped the devices itself (an emergency stop).

        The outcome is ABORTED unless the trial already had one; no commands follow.
        """
        if self.done:
            return
        if self._outcome is None:
            self._outcome = Outcome.ABORTED
            self._event(obs, "outcome", f"aborted: {reason}", outcome=Outcome.ABORTED.value, reason=reason)
        self._pending.clear()
        self._finish(obs, f"{self._reason}; then {reason}" if self._reason else reason)

    def _observe(self, obs: Observation) -> None:
        if obs.grasp_force_n > self._peak_force_n:
            self._peak_force_n = obs.grasp_force_n

    def _on_enter(self, state: State) -> None:
        self._above_since_s = None
        if state is State.CAPTURING:
            # Zeroing is over: the fingers are open and free and the arm is still, so the arm carries the gripper
            # alone. This is the tare of the weighing, not the closed grasp on the table: there the pads' friction
            # carries an indeterminate part of the object's weight (up to 10 g on the built-in catalog).
            self._pending.append(SampleArmForce(SampleArmForce.TARE))
        elif state is State.CLOSING:
            self._hold.set_target(self.params.start_force_n, self._t_state_s)
        elif state is State.LIFTING:
            self._pending.append(MoveArm(self.params.lift_height_mm, self.params.lift_speed_mm_s))

    # -- states ---------------------------------------------------------------------------------------------------

    def _approaching(self, obs: Observation, dt_s: float) -> None:
        target_mm = self._approach_target_mm()
        if self._confirmed(obs, self.params.contact_force_n):
            self._event(obs, "contact", f"contact during approach at {obs.gap_mm:.1f} mm", gap_mm=obs.gap_mm)
            self._enter(State.CLOSING, obs)
            return
        if self._gap_command_mm > target_mm:
            self._command_gap(max(target_mm, self._gap_command_mm - self.params.approach_speed_mm_s * dt_s))
        elif obs.gap_mm <= target_mm + self.params.gap_tolerance_mm:
            self._enter(State.CLOSING, obs)

    def _closing(self, obs: Observation, dt_s: float) -> None:
        force_n = obs.grasp_force_n
        hold = self._hold
        if hold.settled:
            self._start_force_n = hold.settled_force_n
            self._contact_gap_mm = obs.gap_mm
            self._event(
                obs, "start_force", f"start force reached: {self._start_force_n:.3f} N (mean of the last "
                f"{self.params.hold_settle_s:g} s)", force_n=self._start_force_n, gap_mm=obs.gap_mm,
            )
            self._enter(State.LIFTING, obs)
            return
        at_minimum = self._gap_command_mm <= self.min_gap_mm
        if at_minimum and obs.gap_mm <= self.min_gap_mm + self.params.gap_tolerance_mm:
            self._fail(
                Outcome.NO_CONTACT,
                f"closed to the minimum gap ({self.min_gap_mm:.1f} mm) at {force_n:.3f} N, "
                f"below the start force {self.params.start_force_n} N",
                obs,
            )
            return
        width_mm = self.object_width_mm
        if width_mm is not None and obs.gap_mm < width_mm - self.params.contact_search_mm:
            self._fail(
                Outcome.NO_CONTACT,
                f"closed to {obs.gap_mm:.1f} mm, {self.params.contact_search_mm:g} mm inside the object's width "
                f"({width_mm:g} mm), at {force_n:.3f} N: no object between the fingers",
                obs,
            )
            return
        gap_mm = hold.next_gap_mm(obs, dt_s, self._gap_command_mm)
        if gap_mm != self._gap_command_mm:
            self._command_gap(gap_mm)

    def _lifting(self, obs: Observation, dt_s: float) -> None:
        if self._check_grip(obs):
            return
        p = self.params
        clear = obs.height_mm - self._height_at_last_slip_mm >= p.min_clear_lift_mm
        if obs.height_mm < p.lift_height_mm - p.height_tolerance_mm:
            return
        if clear:
            if self._lift_extended:
                self._pending.append(StopArm())
            self._enter(State.SETTLING, obs)
        elif not self._lift_extended:
            self._lift_extended = True
            self._event(
                obs, "extend_lift",
                f"lift goes on: only {obs.height_mm - self._height_at_last_slip_mm:.1f} mm since the last slip",
            )
            self._pending.append(MoveArm(p.lift_height_mm + p.max_extra_lift_mm, p.lift_speed_mm_s))
        elif obs.height_mm >= p.lift_height_mm + p.max_extra_lift_mm - p.height_tolerance_mm:
            self._fail(
                Outcome.NOT_LIFTED,
                f"still slipping {p.lift_height_mm + p.max_extra_lift_mm:g} mm up: the object did not leave the "
                "table",
                obs,
            )

    def _settling(self, obs: Observation, dt_s: float) -> None:
        if self._check_grip(obs):
            return
        window_start_s = max(self._t_state_s, self._watch.last_slip_event_s)
        samples = self._settle_samples  # in time order, and the window's start never goes back: drop from the left
        while samples and samples[0][0] < window_start_s:
            samples.popleft()
        samples.append((obs.t_s, obs.grasp_force_n))
        if obs.t_s - window_start_s >= self.params.settle_time_s:
            self._force_n = sum(f for _, f in samples) / len(samples)
            self._outcome = Outcome.MEASURED
            self._event(
                obs, "outcome", f"trial force {self._force_n:.3f} N after {self._watch.slip_events} slip events",
                outcome=Outcome.MEASURED.value, force_n=self._force_n,
            )
            self._pending.append(SampleArmForce(SampleArmForce.HELD))  # held still up high, slipping no more
            self._enter(State.LOWERING, obs)

    _handlers = {
        State.OPENING: MeasurementMachine._opening,
        State.ZEROING: MeasurementMachine._zeroing,
        State.CAPTURING: MeasurementMachine._capturing,
        State.APPROACHING: _approaching,
        State.CLOSING: _closing,
        State.LIFTING: _lifting,
        State.SETTLING: _settling,
        State.LOWERING: MeasurementMachine._lowering,
        State.RELEASING: MeasurementMachine._releasing,
    }

    # -- helpers --------------------------------------------------------------------------------------------------

    def _check_grip(self, obs: Observation) -> bool:
        """Answer slips with tightenings and detect a lost grip or the force limit. True when the trial failed."""
        p = self.params
        force_n = obs.grasp_force_n
        watch = self._watch
        if watch.over_limit(obs):
            self._fail(Outcome.FORCE_LIMIT, f"grasp force {force_n:.2f} N exceeds the limit {p.force_limit_n} N", obs)
            return True
        if watch.dropped(obs, p.start_force_n):
            self._fail(Outcome.DROPPED, f"grasp force lost ({force_n:.3f} N) at {obs.height_mm:.1f} mm", obs)
            return True
        if watch.new_slip(obs):
            self._height_at_last_slip_mm = obs.height_mm
            self._event(obs, "slip", f"slip {watch.slip_events} at {force_n:.3f} N", force_n=force_n)
            if force_n + p.force_limit_margin_n > p.force_limit_n:
                self._fail(
                    Outcome.FORCE_LIMIT,
                    f"still slipping at {force_n:.2f} N, within {p.force_limit_margin_n} N of the limit "
                    f"{p.force_limit_n} N",
                    obs,
                )
                return True
            if self._gap_command_mm <= self.min_gap_mm:
                self._fail(Outcome.FORCE_LIMIT, "still slipping with the gripper fully closed", obs)
                return True
            self._tightenings += 1
            self._command_gap(max(self.min_gap_mm, self._tightening.tightened_gap_mm(self._gap_command_mm, obs)))
            self._event(
                obs, "tighten", f"tighten to {self._gap_command_mm:.2f} mm",
                gap_mm=self._gap_command_mm, tightenings=self._tightenings,
            )
        return False

    def _confirmed(self, obs: Observation, threshold_n: float) -> bool:
        """Whether the grasp force has been at or above threshold_n for force_confirm_s (a sample per call)."""
        if obs.grasp_force_n < threshold_n:
            self._above_since_s = None
            return False
        if self._above_since_s is None:
            self._above_since_s = obs.t_s
        return obs.t_s - self._above_since_s >= self.params.force_confirm_s

    def _touchdown_height_mm(self) -> float:
        return self._height_at_last_slip_mm

    def _approach_target_mm(self) -> float:
        if self.object_width_mm is None:
            return self._gap_command_mm
        return max(self.min_gap_mm, min(self.open_gap_mm, self.object_width_mm + self.params.approach_margin_mm))

    def _finish(self, obs: Observation, reason: str | None) -> None:
        self._enter(State.DONE, obs)
        outcome = self._outcome or Outcome.TIMEOUT
        self._result = TrialResult(
            outcome=outcome,
            force_n=self._force_n if outcome is Outcome.MEASURED else None,
            slip_events=self._watch.slip_events,
            tightenings=self._tightenings,
            protocol_time_s=obs.t_s - (self._t_start_s or 0.0),
            reason=reason,
            start_force_n=self._start_force_n,
            peak_force_n=self._peak_force_n,
            contact_gap_mm=self._contact_gap_mm,
        )
