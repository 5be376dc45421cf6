"""Physics acceptance: the full protocol on the PyBullet rig finds F* = the smallest 0.25 N level above m g / mu.

Each case is a whole 3-trial campaign (zero, close, lift with slip-driven tightening, settle, median, ceiling, then
the verification lifts), run on the real simulation through the same collector code a hardware rig uses.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from forcepool.collector.campaign import run_campaign
from forcepool.collector.params import ProtocolParams, ceil_to_step
from forcepool.datasets.catalog import CatalogObject
from forcepool.datasets.pool import Pool
from forcepool.datasets.records import SessionStatus
from forcepool.drivers.registry import open_rig

GRAVITY_M_S2 = 9.81
FORCE_LIMIT_N = 14.0

# (shape, size_mm, mass_g, friction): masses 5 g .. 1500 g, friction 0.3 .. 1.5, boxes and cylinders.
CASES = [
    ("box", (50.0, 60.0, 100.0), 5.0, 0.3),
    ("cylinder", (60.0, 120.0), 5.0, 1.5),
    ("box", (60.0, 60.0, 120.0), 60.0, 0.3),
    ("cylinder", (60.0, 120.0), 250.0, 0.6),
    ("box", (50.0, 80.0, 150.0), 500.0, 0.9),
    ("cylinder", (70.0, 150.0), 800.0, 1.2),
    ("box", (60.0, 60.0, 140.0), 1500.0, 1.5),
    ("cylinder", (70.0, 150.0), 1500.0, 1.5),
]


@pytest.mark.physics
@pytest.mark.parametrize(("shape", "size_mm", "mass_g", "friction"), CASES)
def test_campaign_f_star_is_the_smallest_level_at_or_above_m_g_over_mu(
    tmp_path: Path, shape: str, size_mm: tuple[float, ...], mass_g: float, friction: float
) -> None:
    obj = CatalogObject(
        id=f"{shape}-{mass_g:g}g-mu{round(friction * 10)}", name="test object", category="cuboid", mass_g=mass_g,
        shape=shape, size_mm=size_mm, friction=friction,
    )
    params = ProtocolParams(force_limit_n=FORCE_LIMIT_N)
    with open_rig("sim", seed=7, force_limit_n=FORCE_LIMIT_N) as rig:
        result = run_campaign(rig, obj, params, Pool(tmp_path / "pool"), seed=7)
    assert result.status == SessionStatus.MEASURED, result.failure_reason
    expected_n = ceil_to_step(mass_g / 1000.0 * GRAVITY_M_S2 / friction, 0.25)
    assert result.verified
    assert result.f_star_n == pytest.approx(expected_n), (result.f_star_n, expected_n, result.f_star_protocol_n)
