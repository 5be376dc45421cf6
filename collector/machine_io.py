"""What a measurement machine reads and returns, with no I/O: the :class:`Observation` of one control step in, the
commands for the rig and the :class:`Event` records for the log out. The trial, the fixed-force lift and
teleoperation speak it; the runner turns it into device calls.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Union

__all__ = [
    "CaptureImage", "Command", "Event", "MoveArm", "Observation", "SampleArmForce", "SetGap", "StopArm", "ZeroTactile",
]


@dataclass(slots=True, init=False)
class Observation:
    """What the rig reports at one control step.

    finger_forces_n: normal force per finger (left, right); slip: the tactile slip flag; gap_mm: the measured gap;
    height_mm: the arm height above the grasp pose; device_fault: a description when a device failed this step;
    grasp_force_n: the sum of both fingers' normal forces.

    Read-only by contract, but not a frozen dataclass: the control loop builds one every step, and a frozen
    dataclass costs microseconds more to build (each field goes through object.__setattr__). The grasp force is
    summed once here because the machines read it several times a step.
    """

    t_s: float
    finger_forces_n: tuple[float, float]
    slip: bool
    gap_mm: float
    height_mm: float
    device_fault: str | None
    grasp_force_n: float

    def __init__(
        self, t_s: float, finger_forces_n: tuple[float, float], slip: bool, gap_mm: float, height_mm: float,
        device_fault: str | None = None,
    ) -> None:
        self.t_s = t_s
        self.finger_forces_n = finger_forces_n
        self.slip = slip
        self.gap_mm = gap_mm
        self.height_mm = height_mm
        self.device_fault = device_fault
        self.grasp_force_n = finger_forces_n[0] + finger_forces_n[1]


@dataclass(frozen=True)
class SetGap:
    """Command the gripper to this gap."""

    gap_mm: float


@dataclass(frozen=True)
class MoveArm:
    """Move the arm to this height at this speed."""

    height_mm: float
    speed_mm_s: float


@dataclass(frozen=True)
class StopArm:
    """Stop the arm where it is."""


@dataclass(frozen=True)
class ZeroTactile:
    """Take the tactile sensors' current reading as their zero."""


@dataclass(frozen=True)
class CaptureImage:
    """Take the pre-grasp image."""


@dataclass(frozen=True)
class SampleArmForce:
    """Read the vertical force the arm carries now and keep it under ``phase`` (``tare``: the fingers open and
    free; ``held``: the object held still up high); the difference weighs the object."""

    phase: str

    #: The phases the trial samples.
    TARE: ClassVar[str] = "tare"
    HELD: ClassVar[str] = "held"


Command = Union[SetGap, MoveArm, StopArm, ZeroTactile, CaptureImage, SampleArmForce]


@dataclass(frozen=True)
class Event:
    """Something worth logging: kind is transition, slip, tighten, contact, start_force or outcome (the runner logs
    arm_force itself, for each SampleArmForce reading)."""

    t_s: float
    kind: str
    text: str
    fields: dict[str, Any] = field(default_factory=dict)
