"""The force limit holds on the measured grasp force in every state, setting the object down included.

Set down at the lowering speed (40 mm/s), a heavy object's impact on the table drove the measured force past a
10 N limit by up to 1.3 N for a few milliseconds (a pad's inertia on top of its capped spring), too briefly for the
6 ms over-the-limit rule. Lowering now slows to the set-down speed 10 mm above where the object will touch down.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from forcepool.collector.campaign import run_campaign
from forcepool.collector.params import ProtocolParams
from forcepool.datasets.catalog import load_catalog
from forcepool.datasets.pool import Pool
from forcepool.datasets.trial_log import read_trial_log
from forcepool.drivers.registry import open_rig

pytestmark = pytest.mark.physics

FORCE_LIMIT_N = 10.0
#: The measured force may read this far above the true one from sensor noise alone: 5 sigma of the sum of two
#: fingers' 0.01 N noise.
NOISE_BAND_N = 5 * 0.01 * 2**0.5


@pytest.mark.parametrize("object_id", ["bleach_cleanser", "wood_block", "power_drill", "mustard"])
def test_the_logged_grasp_force_never_passes_the_limit(tmp_path: Path, object_id: str) -> None:
    obj = load_catalog().get(object_id)
    with open_rig("sim", seed=0, force_limit_n=FORCE_LIMIT_N) as rig:
        result = run_campaign(rig, obj, ProtocolParams(force_limit_n=FORCE_LIMIT_N), Pool(tmp_path / "pool"), seed=0)
    logs = [result.session_dir / t.log for t in result.trials]
    logs += [result.session_dir / lift.log for lift in (result.verification.lifts if result.verification else [])]
    assert logs
    for log_path in logs:
        log = read_trial_log(log_path)
        assert log.complete
        assert log.tactile["grasp_force_n"].max() <= FORCE_LIMIT_N + NOISE_BAND_N, log_path
        # Each finger stays within its half of the limit too (its actuator's cap).
        assert log.tactile[["left_force_n", "right_force_n"]].max().max() <= FORCE_LIMIT_N / 2 + NOISE_BAND_N
