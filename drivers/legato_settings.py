"""The settings of one LEGATO gripper (the keys of its ``[gripper]`` table in a rig file) and its linkage's
gap-from-angle calibration. The driver itself is :mod:`forcepool.drivers.legato`."""

from __future__ import annotations

import math
from typing import ClassVar, Literal

from pydantic import Field, model_validator

from forcepool.protocols import xm430
from forcepool.protocols.validation import SettingsModel

WHAT = "LEGATO gripper"

#: The longest Bus Watchdog period the XM430 takes (its register holds 1..127 units), in ms.
MAX_WATCHDOG_MS = 127 * xm430.BUS_WATCHDOG_UNIT_MS


class LegatoSettings(SettingsModel):
    """How one LEGATO gripper is wired and calibrated.

    port: a pyserial URL (``/dev/serial/by-id/...``, an emulator's ``/dev/pts/N``). baud: bits per second (the
    XM430 knows the rates of :data:`forcepool.protocols.xm430.BAUD_RATES_BPS`). left_id, right_id: the servo IDs;
    left_open_sign, right_open_sign: +1 or -1, the direction of increasing position counts that opens that finger.
    gap_a_mm, gap_b_mm: the calibration gap = a sin(theta) + b. open_angle_deg: the finger angle when fully open;
    min_angle_deg: the smallest commanded angle (negative: the compliant fingers squeeze past contact, so the
    smallest gap may be negative). goal_current_ceiling_ma: the most current either servo may push with.
    finger_force_n_per_ma: the pad force per mA of motor current, to turn the rig's force limit into a current.
    profile_velocity: the servo's Profile Velocity (0.229 rpm units; 0 is its top speed). timeout_s: how long to
    wait for a reply; retries: how often to repeat a transaction that got no good reply. watchdog_ms: the Bus
    Watchdog period while moving (0 disables it). reboot_on_fault: reboot a servo with a hardware error at once
    (the fault is still raised).
    """

    what: ClassVar[str] = WHAT

    port: str = Field(min_length=1)
    baud: int = Field(1_000_000, gt=0)
    left_id: int = Field(1, ge=0, le=252)
    right_id: int = Field(2, ge=0, le=252)
    left_open_sign: Literal[1, -1] = 1
    right_open_sign: Literal[1, -1] = -1
    gap_a_mm: float = Field(160.0, gt=0)
    gap_b_mm: float = -9.5
    open_angle_deg: float = Field(45.0, gt=0, le=90)
    min_angle_deg: float = Field(-35.0, ge=-90)
    goal_current_ceiling_ma: float = Field(320.0, gt=0)
    finger_force_n_per_ma: float = Field(0.02, gt=0)
    profile_velocity: int = Field(51, ge=0, le=32767)
    timeout_s: float = Field(0.05, gt=0)
    retries: int = Field(3, ge=0, le=20)
    watchdog_ms: float = Field(100.0, ge=0, le=MAX_WATCHDOG_MS)
    reboot_on_fault: bool = False

    @model_validator(mode="after")
    def _check_pairs(self) -> LegatoSettings:
        if self.left_id == self.right_id:
            raise ValueError(f"right_id = {self.right_id}: must differ from left_id")
        if not self.min_angle_deg < self.open_angle_deg:
            raise ValueError(f"min_angle_deg = {self.min_angle_deg}: must be below open_angle_deg "
                             f"({self.open_angle_deg})")
        return self

    def gap_mm(self, theta_rad: float) -> float:
        """The gap between the fingers at finger angle ``theta_rad`` (0 closed, positive opening), in mm."""
        return self.gap_a_mm * math.sin(theta_rad) + self.gap_b_mm

    def angle_rad(self, gap_mm: float) -> float:
        """The finger angle that gives ``gap_mm`` (the inverse of :meth:`gap_mm`, clamped to +/-90 degrees)."""
        ratio = (gap_mm - self.gap_b_mm) / self.gap_a_mm
        return math.asin(max(-1.0, min(1.0, ratio)))
