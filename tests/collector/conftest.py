"""A few lines of kinematics standing in for a rig, so the state machine is tested without PyBullet.

This is a test double on purpose: the machine's logic is checked here against a plant whose answers are known
exactly; the real physics is checked in the simulation tests.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from forcepool.collector.machine_io import (
    CaptureImage,
    Command,
    MoveArm,
    Observation,
    SampleArmForce,
    SetGap,
    StopArm,
    ZeroTactile,
)
from forcepool.collector.trial_machine import TrialMachine


@dataclass
class Plant:
    """A gripper closing on an object of width_mm with a linear squeeze stiffness, and an arm that lifts it.

    The object holds (no slip) when the grasp force is at least hold_force_n; below that it slips while the arm
    moves. drop_at_height_mm makes the force vanish there (the object falls out).
    """

    width_mm: float | None = 60.0
    stiffness_n_per_mm: float = 0.125
    hold_force_n: float = 2.0
    open_gap_mm: float = 104.0
    min_gap_mm: float = 0.0
    gripper_speed_mm_s: float = 100.0
    dt_s: float = 0.002
    drop_at_height_mm: float | None = None
    gripper_stuck: bool = False
    t_s: float = 0.0
    gap_mm: float = 104.0
    gap_target_mm: float = 104.0
    height_mm: float = 0.0
    arm_target_mm: float = 0.0
    arm_speed_mm_s: float = 0.0
    dropped: bool = False
    commands: list[tuple[float, Command]] = field(default_factory=list)

    def force_n(self) -> float:
        if self.width_mm is None or self.dropped:
            return 0.0
        return max(0.0, (self.width_mm - self.gap_target_mm) * self.stiffness_n_per_mm)

    def observe(self) -> Observation:
        force = self.force_n()
        moving = abs(self.arm_target_mm - self.height_mm) > 1e-9 and self.arm_speed_mm_s > 0
        slip = moving and 0 < force < self.hold_force_n
        return Observation(self.t_s, (force / 2, force / 2), slip, self.gap_mm, self.height_mm)

    def apply(self, commands: list[Command]) -> None:
        for command in commands:
            self.commands.append((self.t_s, command))
            if isinstance(command, SetGap):
                self.gap_target_mm = command.gap_mm
            elif isinstance(command, MoveArm):
                self.arm_target_mm, self.arm_speed_mm_s = command.height_mm, command.speed_mm_s
            elif isinstance(command, StopArm):
                self.arm_target_mm = self.height_mm
            elif not isinstance(command, (ZeroTactile, CaptureImage, SampleArmForce)):
                raise AssertionError(f"unknown command {command}")

    def advance(self) -> None:
        self.t_s = round(self.t_s + self.dt_s, 9)
        if not self.gripper_stuck:
            limit = self.width_mm if (self.width_mm is not None and not self.dropped) else self.min_gap_mm
            target = max(self.gap_target_mm, limit)
            step = self.gripper_speed_mm_s * self.dt_s
            self.gap_mm += max(-step, min(step, target - self.gap_mm))
        step = self.arm_speed_mm_s * self.dt_s
        self.height_mm += max(-step, min(step, self.arm_target_mm - self.height_mm))
        if self.drop_at_height_mm is not None and self.height_mm >= self.drop_at_height_mm:
            self.dropped = True


def run_to_end(
    machine: TrialMachine, plant: Plant, max_steps: int = 200_000, abort_at_s: float | None = None
) -> Plant:
    """Step machine and plant together until the trial ends."""
    for _ in range(max_steps):
        if abort_at_s is not None and plant.t_s >= abort_at_s:
            machine.request_abort()
            abort_at_s = None
        plant.apply(machine.step(plant.observe()))
        if machine.done:
            return plant
        plant.advance()
    raise AssertionError("the trial did not end")


@pytest.fixture
def make_plant() -> type[Plant]:
    """The plant class, to build one per test."""
    return Plant


@pytest.fixture
def run() -> object:
    """Step a machine and a plant together until the trial ends."""
    return run_to_end
