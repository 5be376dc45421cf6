"""How a trial answers a slip: the tightening rule, which turns the commanded gap into the next, tighter one.

The paper's rule (:class:`GapStep`) closes the commanded inter-finger gap by a fixed step: 2 mm, which on the
compliant fin-ray fingers raises the grasp force by about 0.25 N, the labels' force step (the simulated pads are
tuned to the same ratio, see forcepool.sim.settings). A different rule (a force step through the calibration, a
step that shrinks as the slips slow) is a new class here with the same method, chosen in :func:`tightening_rule`;
the trial machine only asks the rule for the next gap and keeps it within the gripper's range.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from forcepool.collector.machine_io import Observation
from forcepool.collector.params import ProtocolParams

__all__ = ["GapStep", "TighteningRule", "tightening_rule"]


class TighteningRule(Protocol):
    """The next commanded gap (mm) after a slip seen in ``obs`` while the gap was commanded to ``gap_command_mm``."""

    def tightened_gap_mm(self, gap_command_mm: float, obs: Observation) -> float:
        """The gap to command now, in mm (the machine clamps it to the gripper's smallest gap)."""
        ...


@dataclass(frozen=True)
class GapStep:
    """Close the commanded gap by ``step_mm`` at every slip, whatever the force."""

    step_mm: float

    def tightened_gap_mm(self, gap_command_mm: float, obs: Observation) -> float:
        """The gap ``step_mm`` tighter than the one commanded."""
        return gap_command_mm - self.step_mm


def tightening_rule(params: ProtocolParams) -> TighteningRule:
    """The tightening rule of a protocol: the paper's fixed gap step of ``tighten_step_mm``."""
    return GapStep(params.tighten_step_mm)
