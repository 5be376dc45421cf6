"""The object weighed on the arm during its trials, on the real simulation: the aim (within 5% or 3 g of the catalog
mass), below resolution, and what the session, the log and the pool table keep."""

from __future__ import annotations

from pathlib import Path

import pytest

from forcepool.collector.campaign import run_campaign
from forcepool.collector.params import ProtocolParams
from forcepool.datasets.catalog import load_catalog
from forcepool.datasets.pool import Pool
from forcepool.datasets.pool_table import load_pool_table
from forcepool.datasets.trial_log import read_trial_log
from forcepool.drivers.registry import open_rig

# The lightest object of 20 g or more, two that weighed 1.7 and 2.6 g high in a single trial before the tare moved
# to the open fingers (both heavy, both boxes or a mug), and the README's mustard bottle.
AIM_OBJECTS = ("foam_brick", "ceramic_mug", "wood_block", "mustard")


def _within_aim(measured_g: float, catalog_g: float) -> bool:
    return abs(measured_g - catalog_g) <= max(3.0, 0.05 * catalog_g)


def test_the_sim_weighs_each_object_within_the_aim_and_the_pool_keeps_it(tmp_path: Path) -> None:
    catalog = load_catalog()
    pool = Pool(tmp_path / "pool")
    params = ProtocolParams(trials=2, verify=False)
    with open_rig("sim", seed=1) as rig:
        results = {object_id: run_campaign(rig, catalog.get(object_id), params, pool, seed=1)
                   for object_id in AIM_OBJECTS}
    table = load_pool_table(pool.root).set_index("id")
    for object_id, result in results.items():
        catalog_g = catalog.get(object_id).mass_g
        assert result.mass is not None and result.mass.mass_g is not None
        assert _within_aim(result.mass.mass_g, catalog_g), (object_id, result.mass.mass_g, catalog_g)
        [session] = pool.sessions(object_id)
        assert session.data.mass_g_measured == result.mass.mass_g
        assert session.data.mass_below_resolution is False
        assert session.object["mass_g"] == catalog_g  # the catalog's mass stays beside the weighed one
        assert [t.mass_g_measured is not None for t in session.trials] == [True, True]
        assert table.loc[object_id, "mass_g_measured"] == result.mass.mass_g
    # The two readings are in the trial's log, as events.
    log = read_trial_log(pool.sessions("mustard")[0].trials[0].log_path)
    phases = [e["fields"]["phase"] for e in log.events if e["kind"] == "arm_force"]
    assert phases == ["tare", "held"]


def test_an_object_below_the_arm_resolution_is_reported_as_such(tmp_path: Path) -> None:
    straw = load_catalog().get("plastic_straw")  # 1 g: 0.0098 N, under the sim's 0.01 N
    pool = Pool(tmp_path / "pool")
    with open_rig("sim", seed=1) as rig:
        assert rig.arm.vertical_force_resolution_n == pytest.approx(0.01)
        result = run_campaign(rig, straw, ProtocolParams(trials=1, verify=False), pool, seed=1)
    assert result.mass is not None and result.mass.below_resolution
    [session] = pool.sessions("plastic_straw")
    assert session.data.mass_g_measured is None and session.data.mass_below_resolution is True
    assert session.data.mass_resolution_g == pytest.approx(1.0197, abs=1e-4)
    assert session.trials[0].mass_below_resolution is True


def test_an_arm_that_senses_no_force_writes_no_mass(tmp_path: Path) -> None:
    pool = Pool(tmp_path / "pool")
    with open_rig("sim", seed=1) as rig:
        # The sim arm made to answer as the Arm interface does for an arm without a force sensor.
        rig.arm.vertical_force_resolution_n = None
        rig.arm.read_vertical_force_n = lambda: None  # type: ignore[method-assign]
        result = run_campaign(rig, load_catalog().get("egg"), ProtocolParams(trials=1, verify=False), pool, seed=1)
    assert result.mass is None
    [session] = pool.sessions("egg")
    assert not {"mass_g_measured", "mass_resolution_g", "mass_below_resolution"} & set(session.record)
    assert "mass_g_measured" not in session.record["trials"][0]
