"""Weighing an object from the arm's vertical force: the numbers, below resolution, the session's median."""

from __future__ import annotations

import pytest

from forcepool.collector.machine_io import SampleArmForce
from forcepool.collector.mass_estimate import (
    STANDARD_GRAVITY_M_S2,
    MassEstimate,
    session_mass,
    trial_mass,
    weigh,
)

G = STANDARD_GRAVITY_M_S2


def test_the_mass_is_the_weight_held_less_the_tare_over_g() -> None:
    estimate = weigh(tare_n=5.886, held_n=5.886 + 0.603 * G, resolution_n=0.01)
    assert estimate.mass_g == pytest.approx(603.0, abs=1e-3)
    assert not estimate.below_resolution
    assert estimate.text() == "603.0 g"


@pytest.mark.parametrize("weight_n", [0.0, 0.0099, -0.5])
def test_a_weight_below_the_resolution_is_not_a_number(weight_n: float) -> None:
    estimate = weigh(tare_n=5.0, held_n=5.0 + weight_n, resolution_n=0.01)
    assert estimate.mass_g is None and estimate.below_resolution
    assert estimate.text() == "below the 1.0 g resolution"


def test_a_trial_is_weighed_only_with_both_samples_and_a_resolution() -> None:
    both = {SampleArmForce.TARE: 1.0, SampleArmForce.HELD: 1.0 + 0.1 * G}
    assert trial_mass(both, 0.01) == MassEstimate(100.0, 0.01 / G * 1000.0)
    assert trial_mass({SampleArmForce.TARE: 1.0}, 0.01) is None  # the trial failed before the hold
    assert trial_mass(both, None) is None  # an arm that senses no force


def test_the_session_mass_is_the_median_and_below_resolution_counts_as_the_lightest() -> None:
    resolution_g = 1.0
    below = MassEstimate(None, resolution_g)
    assert session_mass([MassEstimate(10.0, resolution_g), MassEstimate(12.0, resolution_g),
                         MassEstimate(11.0, resolution_g)]) == MassEstimate(11.0, resolution_g)
    assert session_mass([below, MassEstimate(5.0, resolution_g), MassEstimate(6.0, resolution_g)]) \
        == MassEstimate(5.0, resolution_g)
    assert session_mass([below, below, MassEstimate(5.0, resolution_g)]) == below
    assert session_mass([]) is None
