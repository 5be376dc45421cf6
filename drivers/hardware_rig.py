"""A rig of real devices on wall-clock time, assembled from backends (usually by a rig file)."""

from __future__ import annotations

import logging
import time
from typing import Any

from forcepool.drivers.interfaces import Arm, Camera, Clock, Gripper, PhysicalObject, Rig, TactileSensor
from forcepool.protocols.errors import ConfigurationError, DeviceError

_log = logging.getLogger(__name__)

# How far from the open gap and from the grasp height a trial may start, in mm.
START_GAP_TOLERANCE_MM = 3.0
START_HEIGHT_TOLERANCE_MM = 2.0


class WallClock(Clock):
    """Real time: ``tick`` sleeps until the next period boundary; a step that ran late is counted, not caught up."""

    def __init__(self, period_s: float) -> None:
        """A clock of ``period_s`` seconds per control step, starting now."""
        if not period_s > 0:
            raise ConfigurationError(f"control_period_s must be positive, got {period_s}")
        self._period_s = float(period_s)
        self._start = time.monotonic()
        self._deadline = self._start
        self.overruns = 0

    @property
    def period_s(self) -> float:
        """The control period in s."""
        return self._period_s

    def now_s(self) -> float:
        """Seconds since the clock was made."""
        return time.monotonic() - self._start

    def tick(self) -> None:
        """Wait for the next period boundary; after an overrun, restart the schedule from now."""
        self._deadline += self._period_s
        delay_s = self._deadline - time.monotonic()
        if delay_s > 0:
            time.sleep(delay_s)
        elif delay_s < -self._period_s:
            self.overruns += 1
            self._deadline = time.monotonic()


class HardwareRig(Rig):
    """Real devices (a gripper, tactile fingers, a camera, an arm) on a wall clock, with the rig's force limit.

    The rig owns the devices it is given: leaving it (or :meth:`shutdown`) stops the arm first, then turns the
    gripper's torque off and closes the streams, even after an error.
    """

    def __init__(
        self,
        name: str,
        *,
        gripper: Gripper,
        tactile: TactileSensor,
        camera: Camera,
        arm: Arm,
        force_limit_n: float,
        control_period_s: float = 0.002,
        source: str | None = None,
    ) -> None:
        """Bundle the devices; ``source`` is the rig file they came from, for the record."""
        self.name = name
        self.gripper = gripper
        self.tactile = tactile
        self.camera = camera
        self.arm = arm
        self.force_limit_n = float(force_limit_n)
        self.clock = WallClock(control_period_s)
        self.source = source

    def prepare_trial(self, obj: PhysicalObject | None) -> None:
        """Check the gripper is open and the arm at the grasp pose (the operator has placed the object, which may be
        in no catalog: None)."""
        gap_mm = self.gripper.read_gap_mm()
        if gap_mm < self.gripper.open_gap_mm - START_GAP_TOLERANCE_MM:
            raise DeviceError(
                f"the gripper is not open ({gap_mm:.1f} mm of {self.gripper.open_gap_mm:.1f} mm) before the trial",
                hint="open it (collect teleop, or power-cycle the servos) and place the object between the fingers",
            )
        height_mm = self.arm.read_height_mm()
        if abs(height_mm) > START_HEIGHT_TOLERANCE_MM:
            raise DeviceError(
                f"the arm is {height_mm:.1f} mm from the grasp pose before the trial",
                hint="move the arm back to the grasp pose",
            )

    def describe(self) -> dict[str, object]:
        """The rig, its devices and the rig file it came from."""
        description = super().describe()
        if self.source:
            description["rig_file"] = self.source
        return description


def close_quietly(devices: list[Any]) -> None:
    """Shut down devices already opened when opening a later one failed; errors are logged, not raised."""
    for device in reversed(devices):
        try:
            device.shutdown()
        except Exception as error:  # noqa: BLE001 - the open error is the one to report
            _log.error("shutting down %s after a failed open: %s", type(device).__name__, error)
