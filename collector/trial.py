"""Runs one trial: the rig's clock, its devices and the state machine in one loop, with everything logged.

This is the only place where the protocol meets the devices. Device errors become fault observations, so the state
machine decides how to leave; Ctrl-C becomes an abort request, so the arm is lowered and the gripper opened before the
trial ends (see forcepool.collector.interrupts). A second Ctrl-C stops the arm and opens the gripper at once, and
the trial ends there, aborted.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, Callable, Generic, Protocol

import numpy as np

from forcepool.collector.interrupts import OperatorInterrupt
from forcepool.collector.machine_io import CaptureImage, Command, MoveArm, Observation, SetGap, StopArm, ZeroTactile
from forcepool.collector.trial_machine import MeasurementMachine, ResultT
from forcepool.drivers.interfaces import Rig
from forcepool.protocols.errors import DeviceError

_log = logging.getLogger(__name__)

# Gripper and arm state are logged at this rate; the tactile stream at every control step.
STATE_LOG_PERIOD_S = 0.01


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


@dataclass
class TrialRun(Generic[ResultT]):
    """A finished run: the machine's result and the pre-grasp image (None when the run ended before it)."""

    result: ResultT
    image: np.ndarray | None


#: Called with the latest observation and the machine, every few steps (a live display).
StepCallback = Callable[[Observation, MeasurementMachine[Any]], None]


class TrialRunner:
    """Drives one trial on a rig. on_step, when given, is called every display_every steps (for a live display)."""

    def __init__(
        self,
        rig: Rig,
        log: TrialLogSink,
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
        self._last: Observation | None = None
        self._fault: str | None = None
        self._last_read_error: str | None = None

    def run(self, machine: MeasurementMachine[ResultT]) -> TrialRun[ResultT]:
        """Run the machine (a trial, a fixed-force lift) to its end on the rig and return what it measured."""
        clock = self.rig.clock
        state_every = max(1, round(STATE_LOG_PERIOD_S / clock.period_s))
        step_index = 0
        abort_requested = False
        while not machine.done:
            try:
                if self.interrupt is not None and self.interrupt.requested and not abort_requested:
                    abort_requested = True
                    machine.request_abort(self.interrupt.reason)
                if self.log.failure is not None and not abort_requested:
                    abort_requested = True
                    _log.error("the trial log is lost; stopping the trial in order (lower, open)")
                    machine.request_abort(f"the trial log writer failed: {self.log.failure}")
                clock.tick()
                obs = self._observe()
                self.log.tactile(clock.now_s(), obs.t_s, obs.finger_forces_n, obs.slip)
                if step_index % state_every == 0:
                    self.log.gripper_state(obs.t_s, obs.gap_mm, machine.gap_command_mm)
                    self.log.arm_state(obs.t_s, obs.height_mm)
                for command in machine.step(obs):
                    self._execute(command, obs.t_s)
                for event in machine.drain_events():
                    self.log.event(event.t_s, event.kind, event.text, **event.fields)
                if self.on_step is not None and step_index % self.display_every == 0:
                    self.on_step(obs, machine)
                step_index += 1
            except KeyboardInterrupt:
                if abort_requested:
                    _log.warning("interrupted again: stopping the arm and opening the gripper now")
                    self._emergency_release()
                    last = self._last or Observation(clock.now_s(), (0.0, 0.0), False, 0.0, 0.0)
                    machine.abandon(last, "stopped at once by a second interrupt")
                    for event in machine.drain_events():
                        self.log.event(event.t_s, event.kind, event.text, **event.fields)
                    break
                _log.warning("interrupted: stopping the lift, lowering and opening before exit")
                abort_requested = True
                machine.request_abort("interrupted by the operator (Ctrl-C)")
        return TrialRun(machine.result, self.image)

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
        rig = self.rig
        try:
            if isinstance(command, SetGap):
                self.log.gripper_command(t_s, command.gap_mm)
                rig.gripper.command_gap(command.gap_mm)
            elif isinstance(command, MoveArm):
                self.log.arm_command(t_s, command.height_mm, command.speed_mm_s)
                rig.arm.move_to_height(command.height_mm, command.speed_mm_s)
            elif isinstance(command, StopArm):
                self.log.arm_stop(t_s)
                rig.arm.stop()
            elif isinstance(command, ZeroTactile):
                rig.tactile.zero()
            elif isinstance(command, CaptureImage):
                self.image = rig.camera.capture()
                self.log.pregrasp_image(t_s, self.image)
        except DeviceError as error:
            _log.error("%s failed: %s", type(command).__name__, error)
            self._fault = f"{type(command).__name__} failed: {type(error).__name__}: {error}"

    def _emergency_release(self) -> None:
        for action in (self.rig.arm.stop, lambda: self.rig.gripper.command_gap(self.rig.gripper.open_gap_mm)):
            try:
                action()
            except Exception as error:  # noqa: BLE001 - keep trying the rest of the safe stop
                _log.error("emergency release step failed: %s", error)
