"""Weighing the object on the arm: its mass from the vertical force the arm carries, per trial and per session.

A trial samples the arm's vertical force twice (see forcepool.collector.trial_machine): the tare, once the
tactile sensors are zeroed with the fingers open and free (the arm carries the gripper alone), and the held force,
when the trial force is taken (the object held still up high, slipping no more). The difference is the object's
weight; divided by g it is the mass. A difference below the arm's resolution (``Arm.vertical_force_resolution_n``)
is reported as below resolution, not as a number. The session's mass is the median over its trials.
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass

from forcepool.collector.machine_io import SampleArmForce

#: Standard gravity (m/s^2), the g that turns a weight in N into a mass. The built-in simulation uses 9.81, so its
#: masses read 0.03% high; the local g of a lab differs from it by at most 0.3%.
STANDARD_GRAVITY_M_S2 = 9.80665


@dataclass(frozen=True)
class MassEstimate:
    """One weighing: mass_g (g) or None when the weight was below the arm's resolution (resolution_g, g)."""

    mass_g: float | None
    resolution_g: float

    @property
    def below_resolution(self) -> bool:
        """Whether the object was too light for the arm to tell from nothing."""
        return self.mass_g is None

    def text(self) -> str:
        """The estimate in words: ``603.0 g``, or ``below the 1.0 g resolution``."""
        if self.mass_g is None:
            return f"below the {self.resolution_g:.1f} g resolution"
        return f"{self.mass_g:.1f} g"


def weigh(tare_n: float, held_n: float, resolution_n: float) -> MassEstimate:
    """The mass from the arm's vertical force with the fingers free (tare_n, N) and with the object held (held_n,
    N), at the arm's resolution (resolution_n, N). A weight below the resolution (a negative one included: the arm
    carries less with the object than without, which no object does) is below resolution."""
    weight_n = held_n - tare_n
    resolution_g = resolution_n / STANDARD_GRAVITY_M_S2 * 1000.0
    if weight_n < resolution_n:
        return MassEstimate(None, resolution_g)
    return MassEstimate(round(weight_n / STANDARD_GRAVITY_M_S2 * 1000.0, 3), resolution_g)


def trial_mass(arm_forces_n: dict[str, float], resolution_n: float | None) -> MassEstimate | None:
    """A trial's estimate from the forces its run sampled (TrialRun.arm_forces_n), or None when the arm senses no
    force or the trial never held the object still up high (it failed before its trial force)."""
    tare_n = arm_forces_n.get(SampleArmForce.TARE)
    held_n = arm_forces_n.get(SampleArmForce.HELD)
    if resolution_n is None or tare_n is None or held_n is None:
        return None
    return weigh(tare_n, held_n, resolution_n)


def session_mass(estimates: list[MassEstimate]) -> MassEstimate | None:
    """The session's mass: the median of its trials' estimates (one below resolution counts as the lightest), below
    resolution when that median is; None when no trial weighed the object."""
    if not estimates:
        return None
    resolution_g = max(e.resolution_g for e in estimates)
    median_g = statistics.median(0.0 if e.mass_g is None else e.mass_g for e in estimates)
    if median_g < resolution_g:
        return MassEstimate(None, resolution_g)
    return MassEstimate(round(median_g, 3), resolution_g)
