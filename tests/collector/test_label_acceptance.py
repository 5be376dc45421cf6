"""Label acceptance: on the PyBullet rig, every verified F* is the smallest 0.25 N level at or above m g / mu.

Sixty-three objects (forcepool.datasets.known_need), a third each sphere, cylinder and box, masses 1 g to 1.5 kg,
friction 0.04 to 3, each with its Coulomb need m g / mu at a random point strictly inside a 0.25 N interval and
never within 0.03 N of a level, so the right label is known. Each is a whole campaign through the collector (three
trials, the paper's rounding, then the verification lifts), and its evidence must show the label held and the level
below it did not (or is below the start force). Needs go up to 6 N, for the reason that module gives.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from forcepool.collector.campaign import run_campaign
from forcepool.collector.params import ProtocolParams
from forcepool.datasets.known_need import CLEARANCE_N, STEP_N, KnownNeedObject, known_need_objects
from forcepool.datasets.pool import Pool
from forcepool.datasets.records import FAILED_BELOW_F_STAR, HELD_AT_F_STAR, SessionStatus
from forcepool.drivers.registry import open_rig

pytestmark = pytest.mark.physics

OBJECTS = known_need_objects()


def test_the_objects_cover_the_ranges() -> None:
    assert len(OBJECTS) >= 60
    assert {o.obj.shape for o in OBJECTS} == {"sphere", "cylinder", "box"}
    assert min(o.obj.mass_g for o in OBJECTS) < 5.0 and max(o.obj.mass_g for o in OBJECTS) > 700.0
    assert min(o.obj.friction for o in OBJECTS) < 0.05 and max(o.obj.friction for o in OBJECTS) > 2.0
    assert any(o.need_n < STEP_N for o in OBJECTS)
    for o in OBJECTS:
        distance_n = min(o.need_n % STEP_N, STEP_N - o.need_n % STEP_N)
        assert o.need_n < STEP_N or distance_n >= CLEARANCE_N - 1e-4


@pytest.mark.parametrize("known", OBJECTS, ids=[o.obj.id for o in OBJECTS])
def test_every_verified_label_is_the_smallest_level_that_holds(tmp_path: Path, known: KnownNeedObject) -> None:
    with open_rig("sim", seed=3) as rig:
        result = run_campaign(rig, known.obj, ProtocolParams(), Pool(tmp_path / "pool"), seed=3)
    assert result.status == SessionStatus.MEASURED, result.failure_reason
    verification = result.verification
    assert verification is not None and verification.verified
    expected_n = known.right_label_n
    assert result.f_star_n == pytest.approx(expected_n), (
        f"need {known.need_n:.3f} N: label {result.f_star_n} N, protocol {result.f_star_protocol_n} N, "
        f"lifts {[(lift.target_force_n, lift.outcome) for lift in verification.lifts]}"
    )
    held = [lift for lift in verification.lifts if lift.evidence == HELD_AT_F_STAR]
    failed = [lift for lift in verification.lifts if lift.evidence == FAILED_BELOW_F_STAR]
    assert [lift.target_force_n for lift in held] == [pytest.approx(expected_n)]
    assert held[0].outcome == "held" and (result.session_dir / held[0].log).is_file()
    if expected_n > STEP_N:
        assert [lift.target_force_n for lift in failed] == [pytest.approx(expected_n - STEP_N)]
        assert failed[0].held is False and (result.session_dir / failed[0].log).is_file()
    else:
        assert failed == []
    # No level below the start force is ever tried.
    assert all(lift.target_force_n >= STEP_N - 1e-9 for lift in verification.lifts)
