"""Objects rest on the table in a stable pose: long thin ones lie on their side, everything else stands upright."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from forcepool.collector.campaign import run_campaign
from forcepool.collector.params import ProtocolParams
from forcepool.datasets.catalog import load_catalog
from forcepool.datasets.pool import Pool
from forcepool.datasets.records import SessionStatus
from forcepool.drivers.interfaces import PhysicalObject
from forcepool.drivers.registry import open_rig
from forcepool.sim._pybullet import pb
from forcepool.sim.emulated_rig import EmulatedRig, open_emulated_rig
from forcepool.sim.rig import SimRig

pytestmark = pytest.mark.physics

STRAW_RGBA = (0.90, 0.20, 0.55, 1.0)
STRAW = PhysicalObject("plastic_straw", "cylinder", (6.0, 200.0), 1.0, 0.5, STRAW_RGBA)
CAN = PhysicalObject("can", "cylinder", (60.0, 120.0), 250.0, 0.6)
# The catalog objects whose upright height is more than 5 times the smallest side of their footprint (the potato
# chip, 3 x 50 x 40 mm, is over it, but on its side it would be as unstable: it stays).
CATALOG_LYING = {"plastic_straw", "large_marker"}


def ticks(rig: SimRig, n: int) -> None:
    for _ in range(n):
        rig.clock.tick()


def object_pose(rig: SimRig | EmulatedRig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The object's centre (mm above the table top) and its body's y and z axes in the world frame."""
    world = rig.world
    position, orientation = pb.getBasePositionAndOrientation(world.object_id, physicsClientId=world.client_id)
    rotation = np.array(pb.getMatrixFromQuaternion(orientation)).reshape(3, 3)
    return np.array(position) * 1e3, rotation[:, 1], rotation[:, 2]


@pytest.mark.parametrize(
    ("obj", "lying", "height_mm"),
    [
        (STRAW, True, 6.0),
        (CAN, False, 120.0),
        (PhysicalObject("rod", "cylinder", (20.0, 100.0), 50.0, 0.5), False, 100.0),  # exactly 5 diameters: stands
        (PhysicalObject("rod", "cylinder", (20.0, 101.0), 50.0, 0.5), True, 20.0),
        (PhysicalObject("bar", "box", (40.0, 60.0, 250.0), 300.0, 0.6), True, 60.0),
        (PhysicalObject("slab", "box", (60.0, 30.0, 170.0), 300.0, 0.6), True, 30.0),  # footprint's min is y here
        (PhysicalObject("tall", "box", (50.0, 60.0, 240.0), 300.0, 0.6), False, 240.0),
        (PhysicalObject("flake", "box", (3.0, 50.0, 40.0), 1.0, 0.6), False, 40.0),  # as unstable on its side
        (PhysicalObject("ball", "sphere", (40.0,), 50.0, 0.6), False, 40.0),
    ],
    ids=lambda v: v.object_id if isinstance(v, PhysicalObject) else None,
)
def test_the_rule_lays_down_what_is_more_than_5_times_taller_than_its_footprint(
    obj: PhysicalObject, lying: bool, height_mm: float
) -> None:
    assert obj.lying is lying
    assert obj.height_mm == height_mm
    assert obj.grasp_width_mm == obj.size_mm[0], "the width between the fingers is x in either pose"


def test_the_catalog_objects_that_lie_are_the_long_thin_ones() -> None:
    lying = {
        obj.id
        for obj in load_catalog([])
        if PhysicalObject(obj.id, obj.shape, tuple(obj.size_mm), obj.mass_g, obj.friction).lying
    }
    assert lying == CATALOG_LYING


def test_the_straw_lies_on_its_side_along_y_and_stays_put(make_rig) -> None:
    rig = make_rig()
    rig.prepare_trial(STRAW)
    assert rig.world.grasp_height_mm == pytest.approx(3.0), "the pads are centred on the lying straw"
    position, y_axis, z_axis = object_pose(rig)
    assert position == pytest.approx((0.0, 0.0, 3.0), abs=0.05)
    assert abs(z_axis[1]) == pytest.approx(1.0, abs=1e-6), "the straw's axis runs along y"
    ticks(rig, round(2.0 / rig.clock.period_s))
    later, _, z_axis_later = object_pose(rig)
    assert later == pytest.approx(position, abs=0.1), "it neither rolls nor sinks"
    assert abs(z_axis_later[1]) > 0.9999
    assert np.abs(pb.getBaseVelocity(rig.world.object_id, physicsClientId=rig.world.client_id)).max() < 1e-3


def test_the_wrist_camera_sees_the_lying_straw_between_the_pads(make_rig) -> None:
    rig = make_rig()
    rig.prepare_trial(STRAW)
    image = rig.camera.capture().astype(int)
    assert image.shape == (480, 640, 3)
    # The straw runs up the image through the centre (the view's up is +y); the table is beside it.
    for row in (120, 240, 360):
        red, green, blue = image[row, 320]
        assert red > green + 80 and blue > green + 30, (row, image[row, 320])  # pink, shaded
    red, green, blue = image[240, 360]
    assert red - green < 50, image[240, 360]  # the wooden table


def test_an_ordinary_cylinder_still_stands(make_rig) -> None:
    rig = make_rig()
    rig.prepare_trial(CAN)
    assert not CAN.lying
    assert rig.world.grasp_height_mm == pytest.approx(60.0)
    position, _, z_axis = object_pose(rig)
    assert position == pytest.approx((0.0, 0.0, 60.0), abs=0.05)
    assert z_axis == pytest.approx((0.0, 0.0, 1.0), abs=1e-6), "its axis is vertical"
    ticks(rig, round(2.0 / rig.clock.period_s))
    later, _, z_axis_later = object_pose(rig)
    assert later == pytest.approx(position, abs=0.1)
    assert z_axis_later[2] > 0.9999


def test_a_lying_box_has_its_z_edge_along_y_and_its_y_edge_vertical(make_rig) -> None:
    rig = make_rig()
    bar = PhysicalObject("bar", "box", (40.0, 60.0, 250.0), 300.0, 0.6)
    rig.prepare_trial(bar)
    assert rig.world.grasp_height_mm == pytest.approx(30.0)
    ticks(rig, round(1.0 / rig.clock.period_s))
    position, y_axis, z_axis = object_pose(rig)
    assert position == pytest.approx((0.0, 0.0, 30.0), abs=0.1)
    assert abs(y_axis[2]) > 0.9999 and abs(z_axis[1]) > 0.9999


def test_the_emulated_rig_lays_the_straw_down_too() -> None:
    with open_emulated_rig(seed=0) as rig:
        rig.prepare_trial(STRAW)
        position, _, z_axis = object_pose(rig)
        assert rig.world.grasp_height_mm == pytest.approx(3.0)
    assert position == pytest.approx((0.0, 0.0, 3.0), abs=0.05)
    assert abs(z_axis[1]) == pytest.approx(1.0, abs=1e-6)


def test_the_catalog_straw_is_measured_end_to_end(tmp_path: Path) -> None:
    straw = load_catalog([]).get("plastic_straw")
    with open_rig("sim", seed=0) as rig:
        result = run_campaign(rig, straw, ProtocolParams(trials=1), Pool(tmp_path / "pool"), seed=0)
    assert [trial.status for trial in result.trials] == ["measured"], result.failure_reason
    assert result.status == SessionStatus.MEASURED
    # m g / mu is 0.02 N: the grasp holds at the protocol's first force level.
    assert result.f_star_n == pytest.approx(0.25)
