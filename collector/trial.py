"""Runs one trial: the rig's clock, its devices and the state machine in one loop, with everything logged.

This is the only place where the protocol meets the devices. Device errors become fault observations, so the state
machine decides how to leave; Ctrl-C becomes an abort request, so the arm is lowered and the gripper opened before the
trial ends (see forcepool.collector.interrupts). A second Ctrl-C stops the arm and opens the gripper at once, and
the trial ends there, aborted.

The loop is the one every run on a rig uses, automatic trials, fixed-force lifts and teleoperation alike: a run
that needs more than the machine and its log (teleoperation reads the operator's commands before each step and
writes one log per lift) subclasses :class:`TrialRunner` and fills in its hooks, never the loop.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar, Generic, Protocol, TypeVar

import numpy as np

from forcepool.collector.interrupts import OperatorInterrupt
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
from forcepool.collector.trial_machine import ResultT
from forcepool.drivers.interfaces import ImageCapture, Rig
from forcepool.protocols.errors import DeviceError

_log = logging.getLogger(__name__)

# Gripper and arm state are logged at this rate; the tactile stream at every control step.
STATE_LOG_PERIOD_S = 0.01
# A pre-grasp image being made elsewhere (the simulation renders in a process of its own) is looked for every this
# many steps, without waiting; the run waits for it only as it ends. One not there this many seconds (wall time)
# after the capture is a DeviceTimeoutError: a fault of the trial while the machine runs, a fault event at the end.
CAPTURE_POLL_STEPS = 16
CAPTURE_TIMEOUT_S = 30.0

ResultT_co = TypeVar("ResultT_co", covariant=True)


class TrialLogSink(Protocol):
    """What the runner writes a trial's log through (forcepool.collector.log_worker.QueuedTrialLog is one).

    failure says why the log cannot be written any more (None while it can): the runner then stops the trial in
    order (lower, open) rather than leaving the object up in the air for a log.
    """

    failure: str | None

    def tactile(self, log_t_s: float, device_t_s: float, finger_forces_n: tuple[float, float], slip: bool) -> None: ...
    def gripper_state(self, t_s: float, gap_mm: float, commanded_gap_mm: float) -> None: ...
    def gripper_command(self, t_s: float, gap_mm: float) -> None: ...
    def arm_state(self, t_s: float, height_mm: float) -> None: ...
    def arm_command(self, t_s: float, target_height_mm: float, speed_mm_s: float) -> None: ...
    def arm_stop(self, t_s: float) -> None: ...
    def pregrasp_image(self, t_s: float, rgb: np.ndarray) -> None: ...
    def event(self, t_s: float, kind: str, text: str, **fields: object) -> None: ...


class RunnableMachine(Protocol[ResultT_co]):
    """The one interface the runner drives: a pure machine, observations in, commands and events out.

    forcepool.collector.trial_machine.MeasurementMachine (the trial, the fixed-force lift) and
    forcepool.collector.teleop.TeleopMachine are such machines.
    """

    @property
    def done(self) -> bool:
        """Whether the run has ended."""
        ...

    @property
    def gap_command_mm(self) -> float:
        """The gap last commanded (mm), for the gripper state in the log."""
        ...

    @property
    def result(self) -> ResultT_co:
        """What the run measured."""
        ...

    def step(self, obs: Observation) -> list[Command]:
        """Advance with the latest observation; the commands to send now, in order."""
        ...

    def drain_events(self) -> list[Event]:
        """The events recorded since the last call."""
        ...

    def request_abort(self, reason: str) -> None:
        """End the run in order (stop the lift, lower, open)."""
        ...

    def abandon(self, obs: Observation, reason: str) -> None:
        """End at once, after the runner stopped the devices itself (an emergency stop); no commands follow."""
        ...


@dataclass
class TrialRun(Generic[ResultT]):
    """A finished run: the machine's result and the pre-grasp image (None when the run ended before it).
    stopped_at_once is True when a second interrupt stopped the devices at once and abandoned the machine.
    arm_forces_n holds the arm's vertical force (N) at each phase the machine sampled (SampleArmForce), for an arm
    that senses it."""

    result: ResultT
    image: np.ndarray | None
    stopped_at_once: bool = False
    arm_forces_n: dict[str, float] = field(default_factory=dict)


#: Called with the latest observation and the machine, every few steps (a live display).
StepCallback = Callable[[Observation, Any], None]


def emergency_release(rig: Rig) -> None:
    """Stop the arm and open the gripper now, trying each even when the other fails."""
    for action in (rig.arm.stop, lambda: rig.gripper.command_gap(rig.gripper.open_gap_mm)):
        try:
            action()
        except Exception as error:  # noqa: BLE001 - keep trying the rest of the safe stop
            _log.error("emergency release step failed: %s", error)


class TrialRunner:
    """Drives one run of a machine on a rig. on_step, when given, is called every display_every steps (for a live
    display).

    log is where the run is logged; it may be None at construction when a subclass sets it before the run
    (teleoperation opens one log per lift, and replaces :attr:`log` between steps).

    The hooks, for a subclass (each a no-op here): :meth:`_before_step` after the observation is logged and before
    the machine steps (it may ask to end the run in order), :meth:`_after_step` once the step's commands went out
    and its events are logged, and :meth:`_after_abandon` after a second interrupt abandoned the machine.
    """

    #: Whether the runner logs why it stops a run in order (Ctrl-C, a lost log); teleoperation tells the operator
    #: on its own display instead.
    announces_stops: ClassVar[bool] = True
    #: Whether the pre-grasp image is taken in the loop (Camera.capture) rather than begun there and collected while
    #: the loop goes on (Camera.begin_capture: written to the log with its capture time when it arrives, at the
    #: latest when the run ends). A subclass that reads :attr:`image` or swaps the log during the run sets it.
    captures_in_loop: ClassVar[bool] = False

    def __init__(
        self,
        rig: Rig,
        log: TrialLogSink | None = None,
        on_step: StepCallback | None = None,
        display_every: int = 25,
        interrupt: OperatorInterrupt | None = None,
    ) -> None:
        self.rig = rig
        self.interrupt = interrupt
        self.log = log
        self.on_step = on_step
        self.display_every = max(1, display_every)
        self.image: np.ndarray | None = None
        # The image being made, its capture time (rig clock, s) and when to stop waiting for it (time.monotonic, s).
        self._capture: tuple[ImageCapture, float, float] | None = None
        self.arm_forces_n: dict[str, float] = {}
        self._last: Observation | None = None
        self._fault: str | None = None
        self._last_read_error: str | None = None

    def run(self, machine: RunnableMachine[ResultT]) -> TrialRun[ResultT]:
        """Run the machine (a trial, a fixed-force lift, a teleop session) to its end on the rig and return what it
        measured."""
        clock = self.rig.clock
        state_every = max(1, round(STATE_LOG_PERIOD_S / clock.period_s))
        interrupt, on_step, display_every = self.interrupt, self.on_step, self.display_every
        # The loop runs every control step (500 times a simulated second), so it calls a hook only where a subclass
        # overrides it, checks for a stop inline, and takes the log afresh each step (teleoperation replaces it).
        before_step = self._before_step if type(self)._before_step is not TrialRunner._before_step else None
        after_step = self._after_step if type(self)._after_step is not TrialRunner._after_step else None
        step_index = 0
        abort_requested = False
        while not machine.done:
            try:
                log = self.log
                if log is None:
                    log = self._sink()  # raises: a run needs its log
                if not abort_requested and (
                    (interrupt is not None and interrupt.requested) or log.failure is not None
                ):
                    reason = self._stop_reason()
                    if reason is not None:
                        abort_requested = True
                        machine.request_abort(reason)
                clock.tick()
                obs = self._observe()
                t_s = obs.t_s
                log.tactile(t_s, t_s, obs.finger_forces_n, obs.slip)
                if step_index % state_every == 0:
                    log.gripper_state(t_s, obs.gap_mm, machine.gap_command_mm)
                    log.arm_state(t_s, obs.height_mm)
                if before_step is not None:
                    reason = before_step(obs)
                    if reason is not None and not abort_requested:
                        abort_requested = True
                        machine.request_abort(reason)
                for command in machine.step(obs):
                    self._execute(command, t_s)
                if self._capture is not None and step_index % CAPTURE_POLL_STEPS == 0:
                    self._poll_capture()
                for event in machine.drain_events():
                    log.event(event.t_s, event.kind, event.text, **event.fields)
                if after_step is not None:
                    after_step(obs, step_index)
                if on_step is not None and step_index % display_every == 0:
                    on_step(obs, machine)
                step_index += 1
            except KeyboardInterrupt:
                if abort_requested:
                    _log.warning("interrupted again: stopping the arm and opening the gripper now")
                    emergency_release(self.rig)
                    last = self._last or Observation(clock.now_s(), (0.0, 0.0), False, 0.0, 0.0)
                    machine.abandon(last, "stopped at once by a second interrupt")
                    self._log_events(machine)
                    self._after_abandon(last)
                    self._collect_capture_at_end()
                    return TrialRun(machine.result, self.image, stopped_at_once=True, arm_forces_n=self.arm_forces_n)
                if self.announces_stops:
                    _log.warning("interrupted: stopping the lift, lowering and opening before exit")
                abort_requested = True
                machine.request_abort("interrupted by the operator (Ctrl-C)")
        self._collect_capture_at_end()
        return TrialRun(machine.result, self.image, arm_forces_n=self.arm_forces_n)

    # -- hooks ------------------------------------------------------------------------------------------------------

    def _before_step(self, obs: Observation) -> str | None:
        """Called with every observation before the machine steps; a reason ends the run in order."""
        return None

    def _after_step(self, obs: Observation, step_index: int) -> None:  # noqa: B027 - a plain run adds nothing here
        """Called after every step, once its commands went out and its events are logged."""

    def _after_abandon(self, last: Observation) -> None:  # noqa: B027 - a plain run adds nothing here
        """Called after a second interrupt abandoned the machine (last: the last observation)."""

    # -- the loop's parts -------------------------------------------------------------------------------------------

    def _stop_reason(self) -> str | None:
        """Why the run must end in order now: the operator's interrupt, or a log that cannot be written."""
        if self.interrupt is not None and self.interrupt.requested:
            return self.interrupt.reason
        failure = self._sink().failure
        if failure is not None:
            if self.announces_stops:
                _log.error("the trial log is lost; stopping the trial in order (lower, open)")
            return f"the trial log writer failed: {failure}"
        return None

    def _sink(self) -> TrialLogSink:
        if self.log is None:
            raise RuntimeError("the trial runner has no log: give one, or set runner.log before the run")
        return self.log

    def _log_events(self, machine: RunnableMachine[Any]) -> None:
        log = self._sink()
        for event in machine.drain_events():
            log.event(event.t_s, event.kind, event.text, **event.fields)

    def _observe(self) -> Observation:
        """Read every device; a device error becomes a fault observation built on the last good values."""
        rig = self.rig
        fault, self._fault = self._fault, None
        try:
            reading = rig.tactile.read()
            gap_mm = rig.gripper.read_gap_mm()
            height_mm = rig.arm.read_height_mm()
            obs = Observation(rig.clock.now_s(), reading.finger_forces_n, reading.slip, gap_mm, height_mm, fault)
        except DeviceError as error:
            message = f"{type(error).__name__}: {error}"
            if message != self._last_read_error:  # once per distinct error, not 500 times a second
                _log.error("device read failed: %s", message)
                self._last_read_error = message
            last = self._last
            obs = Observation(
                rig.clock.now_s(),
                last.finger_forces_n if last else (0.0, 0.0),
                False,
                last.gap_mm if last else rig.gripper.open_gap_mm,
                last.height_mm if last else 0.0,
                fault or message,
            )
        self._last = obs
        return obs

    def _execute(self, command: Command, t_s: float) -> None:
        """Send one command; a device error is reported to the machine as a fault at the next step."""
        rig, log = self.rig, self._sink()
        try:
            if isinstance(command, SetGap):
                log.gripper_command(t_s, command.gap_mm)
                rig.gripper.command_gap(command.gap_mm)
            elif isinstance(command, MoveArm):
                log.arm_command(t_s, command.height_mm, command.speed_mm_s)
                rig.arm.move_to_height(command.height_mm, command.speed_mm_s)
            elif isinstance(command, StopArm):
                log.arm_stop(t_s)
                rig.arm.stop()
            elif isinstance(command, ZeroTactile):
                rig.tactile.zero()
            elif isinstance(command, CaptureImage):
                if self.captures_in_loop:
                    self.image = rig.camera.capture()
                    log.pregrasp_image(t_s, self.image)
                else:
                    self._capture = (rig.camera.begin_capture(), t_s, time.monotonic() + CAPTURE_TIMEOUT_S)
                    self._poll_capture()  # a camera that captured synchronously has the image already
            elif isinstance(command, SampleArmForce):
                force_n = rig.arm.read_vertical_force_n()
                if force_n is not None:
                    self.arm_forces_n[command.phase] = force_n
                    log.event(t_s, "arm_force", f"arm force ({command.phase}): {force_n:.4f} N", phase=command.phase,
                              force_n=force_n)
        except DeviceError as error:
            _log.error("%s failed: %s", type(command).__name__, error)
            self._fault = f"{type(command).__name__} failed: {type(error).__name__}: {error}"

    # -- the pre-grasp image made off the loop ----------------------------------------------------------------------

    def _poll_capture(self) -> None:
        """Collect the image being made if it is there (or its process is gone), or if it is overdue (a timeout)."""
        assert self._capture is not None
        capture, _, deadline_s = self._capture
        if capture.done() or time.monotonic() >= deadline_s:
            failure = self._collect_capture()
            if failure is not None:
                self._fault = failure  # the machine sees it at the next step, as a capture that failed at once

    def _collect_capture(self) -> str | None:
        """Wait (until CAPTURE_TIMEOUT_S after the capture) for the image being made and log it with its capture
        time; what went wrong, or None."""
        assert self._capture is not None
        capture, t_s, deadline_s = self._capture
        self._capture = None
        try:
            self.image = capture.result(max(0.0, deadline_s - time.monotonic()))
        except DeviceError as error:
            _log.error("CaptureImage failed: %s", error)
            return f"CaptureImage failed: {type(error).__name__}: {error}"
        self._sink().pregrasp_image(t_s, self.image)
        return None

    def _collect_capture_at_end(self) -> None:
        """Collect an image still being made as the run ends; a failure then is an event in the run's log (the
        machine has ended, so it can no longer become a fault) and the run has no image."""
        if self._capture is None:
            return
        failure = self._collect_capture()
        if failure is not None:
            self._sink().event(self.rig.clock.now_s(), "fault", failure)
