"""An object in no catalog, measured with only an id and a name: its width from the contact gap, its mass from the
lift. No real rig runs here, so the hardware rig is the real simulation presenting itself as hardware (a test
double): the test places the object, as the operator of a real rig would, and the campaign is told nothing of it."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from forcepool.collector.campaign import physical_object, run_campaign
from forcepool.collector.cli import app
from forcepool.collector.new_object import NewObject, new_object
from forcepool.collector.params import ProtocolParams
from forcepool.datasets.catalog import load_catalog
from forcepool.datasets.pool import Pool
from forcepool.datasets.pool_table import load_pool_table
from forcepool.datasets.records import SessionStatus
from forcepool.drivers.interfaces import PhysicalObject
from forcepool.protocols.errors import ConfigurationError
from forcepool.sim.rig import SimRig
from forcepool.sim.settings import SimSettings


class OperatorPlacedRig(SimRig):
    """The sim rig as a hardware rig: not simulated as far as the campaign knows, and its object placed by hand."""

    name = "bench"
    simulated = False

    def __init__(self, placed: PhysicalObject) -> None:
        super().__init__(SimSettings(), seed=2)
        self.placed = placed

    def prepare_trial(self, obj: PhysicalObject | None) -> None:
        assert obj is None  # the campaign knows nothing of the object
        self.world.place_object(self.placed)


def test_a_new_object_is_measured_with_its_width_and_mass_found_on_the_rig(tmp_path: Path) -> None:
    hidden = physical_object(load_catalog().get("tomato_soup_can"))  # 349 g, 66 mm across
    pool = Pool(tmp_path / "pool")
    with OperatorPlacedRig(hidden) as rig:
        result = run_campaign(rig, NewObject("new_can", "a can off the shelf"), ProtocolParams(trials=2), pool, seed=2)
    assert result.status == SessionStatus.MEASURED and result.verified
    assert result.catalog_mass_g is None
    [session] = pool.sessions("new_can")
    assert session.object == {"id": "new_can", "name": "a can off the shelf"}
    assert session.data.width_mm_measured == pytest.approx(hidden.grasp_width_mm, abs=0.5)
    assert session.data.mass_g_measured == pytest.approx(hidden.mass_g, abs=3.0)
    assert all(t.contact_gap_mm == pytest.approx(hidden.grasp_width_mm, abs=0.5) for t in session.trials)
    [row] = load_pool_table(pool.root).to_dict("records")
    assert row["id"] == "new_can" and row["mass_g_measured"] == session.data.mass_g_measured
    assert row["name"] == "a can off the shelf"


def test_a_simulated_rig_refuses_a_new_object_before_any_session(tmp_path: Path) -> None:
    pool = Pool(tmp_path / "pool")
    with SimRig(SimSettings()) as rig, pytest.raises(ConfigurationError, match="in no catalog.*simulated"):
        run_campaign(rig, NewObject("new_thing", "x"), ProtocolParams(trials=1), pool, seed=0)
    assert pool.sessions("new_thing") == []


def test_a_new_object_needs_a_slug_a_name_and_an_id_no_catalog_has() -> None:
    catalog = load_catalog()
    assert new_object("new_thing", " a thing ", catalog) == NewObject("new_thing", "a thing")
    for object_id, name, message in (("New Thing", "x", "slug"), ("new_thing", " ", "empty"),
                                     ("mustard", "x", "in the catalog already")):
        with pytest.raises(ConfigurationError, match=message):
            new_object(object_id, name, catalog)


def test_collect_run_with_a_name_on_the_sim_is_one_clear_line(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["run", "--object", "new_thing", "--name", "A new thing", "--pool",
                                      str(tmp_path / "pool"), "--json"])
    assert result.exit_code == 2
    assert "'new_thing' is in no catalog, and the 'sim' rig is simulated" in result.output
    assert "Traceback" not in result.output
    assert not (tmp_path / "pool" / "objects" / "new_thing").exists()
