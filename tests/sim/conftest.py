"""Fixtures of the sim tests: every rig a test opens is shut down after it, even when the test fails."""

from __future__ import annotations

from typing import Any, Callable, Iterator

import pytest

from forcepool.sim.rig import SimRig, open_sim_rig


@pytest.fixture
def make_rig() -> Iterator[Callable[..., SimRig]]:
    """A factory ``make_rig(seed=0, force_limit_n=10.0, **settings)`` whose rigs are shut down at teardown."""
    rigs: list[SimRig] = []

    def factory(**kwargs: Any) -> SimRig:
        rig = open_sim_rig(**kwargs)
        rigs.append(rig)
        return rig

    yield factory
    for rig in rigs:
        rig.shutdown()
