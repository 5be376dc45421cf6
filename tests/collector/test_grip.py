"""The grip watch confirms the force limit and a lost grip over consecutive samples only."""

from __future__ import annotations

from forcepool.collector.grip import GripWatch
from forcepool.collector.machine_io import Observation
from forcepool.collector.params import ProtocolParams


def _obs(t_s: float, grasp_force_n: float) -> Observation:
    return Observation(t_s, (grasp_force_n / 2, grasp_force_n / 2), False, 50.0, 10.0)


def test_a_force_spike_long_after_an_earlier_one_is_not_the_limit() -> None:
    params = ProtocolParams()
    watch = GripWatch(params)
    over_n, under_n = params.force_limit_n + 1.0, params.force_limit_n - 1.0
    assert not watch.over_limit(_obs(0.000, over_n))  # one sample over: not confirmed yet
    assert not watch.over_limit(_obs(0.002, under_n))  # back under: the confirmation starts again
    assert not watch.over_limit(_obs(1.000, over_n))  # a single sample a second later is not the limit either
    t_s = 1.0
    while t_s - 1.0 < params.force_confirm_s:
        t_s += 0.002
        assert watch.over_limit(_obs(t_s, over_n)) == (t_s - 1.0 >= params.force_confirm_s)


def test_a_dip_long_after_an_earlier_one_is_not_a_drop() -> None:
    params = ProtocolParams()
    watch = GripWatch(params)
    reference_n = 5.0
    low_n = params.drop_force_fraction * reference_n * 0.5
    assert not watch.dropped(_obs(0.000, low_n), reference_n)
    assert not watch.dropped(_obs(0.002, reference_n), reference_n)  # the grip is back
    assert not watch.dropped(_obs(5.000, low_n), reference_n)  # a new single dip, seconds later
    assert watch.dropped(_obs(5.002 + params.drop_confirm_s, low_n), reference_n)  # sustained: dropped
