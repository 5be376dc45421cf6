"""The physics the protocol relies on, on the real PyBullet world: squeeze-to-force, slip threshold, force ceiling."""

from __future__ import annotations

import itertools

import pytest

from forcepool.drivers.interfaces import PhysicalObject
from forcepool.sim.rig import SimRig

pytestmark = pytest.mark.physics

G_M_S2 = 9.81
SHAPES = {
    "box": ("box", (50.0, 40.0, 80.0)),
    "cylinder": ("cylinder", (60.0, 100.0)),
}
# The grasp force per mm of inter-finger squeeze that the default pad stiffness is tuned for: 0.25 N per 2 mm.
NOMINAL_N_PER_MM = 0.125


def ticks(rig: SimRig, n: int) -> None:
    for _ in range(n):
        rig.clock.tick()


def grasp_force(rig: SimRig) -> float:
    return rig.tactile.read().grasp_force_n


def squeeze_to(rig: SimRig, obj: PhysicalObject, force_n: float) -> float:
    """Hold the commanded gap that gives ``force_n`` on ``obj`` (resting on the table); return the gap."""
    gap_mm = obj.grasp_width_mm - force_n / NOMINAL_N_PER_MM
    rig.gripper.command_gap(gap_mm)
    ticks(rig, 1500)
    for _ in range(2):  # correct for the shape's exact contact compliance
        gap_mm += (grasp_force(rig) - force_n) / NOMINAL_N_PER_MM
        rig.gripper.command_gap(gap_mm)
        ticks(rig, 400)
    return gap_mm


@pytest.mark.parametrize("shape", sorted(SHAPES))
def test_a_2_mm_tightening_adds_about_a_quarter_newton(make_rig, shape: str) -> None:
    rig = make_rig(force_noise_n=0.0)
    kind, size = SHAPES[shape]
    obj = PhysicalObject(shape, kind, size, 200.0, 0.8)
    rig.prepare_trial(obj)
    rig.tactile.zero()
    forces = []
    for squeeze_mm in (2.0, 4.0, 6.0, 10.0):
        rig.gripper.command_gap(obj.grasp_width_mm - squeeze_mm)
        ticks(rig, 1000)
        forces.append(grasp_force(rig))
    steps = [b - a for a, b in itertools.pairwise(forces[:3])]
    for step in steps:
        assert step == pytest.approx(0.25, rel=0.10)
    assert forces[0] == pytest.approx(0.25, rel=0.10)
    assert forces[3] - forces[1] == pytest.approx(0.75, rel=0.10)


# (mass_g, friction): m g / mu from 0.033 N to 11.8 N.
SLIP_GRID = [(5.0, 0.3), (5.0, 1.5), (100.0, 0.5), (300.0, 1.0), (600.0, 0.5), (1500.0, 1.5)]


@pytest.mark.parametrize("ratio", [1.1, 0.9], ids=["above", "below"])
@pytest.mark.parametrize("mass_g,friction", SLIP_GRID)
@pytest.mark.parametrize("shape", sorted(SHAPES))
def test_the_grasp_holds_just_above_m_g_over_mu_and_slips_just_below(
    make_rig, shape: str, mass_g: float, friction: float, ratio: float
) -> None:
    rig = make_rig(force_limit_n=30.0, min_gap_mm=-200.0, gripper_speed_mm_s=100.0, force_noise_n=0.0)
    kind, size = SHAPES[shape]
    obj = PhysicalObject(shape, kind, size, mass_g, friction)
    threshold_n = mass_g * 1e-3 * G_M_S2 / friction
    rig.prepare_trial(obj)
    rig.tactile.zero()
    squeeze_to(rig, obj, ratio * threshold_n)
    # 1 %, or 1 mN for the lightest objects (0.03 N to squeeze to: the last correction step leaves ~0.7 mN)
    assert grasp_force(rig) == pytest.approx(ratio * threshold_n, rel=0.01, abs=0.001)
    z0_mm = rig.world.object_position_mm()[2]

    lift_mm, lift_speed_mm_s = 20.0, 5.0
    rig.arm.move_to_height(lift_mm, lift_speed_mm_s)
    slips = []
    lift_steps = int(lift_mm / lift_speed_mm_s / rig.clock.period_s)
    for _ in range(lift_steps + 250):
        rig.clock.tick()
        slips.append(rig.tactile.read().slip)
    rise_mm = rig.world.object_position_mm()[2] - z0_mm
    assert rig.arm.read_height_mm() == pytest.approx(lift_mm, abs=0.05)
    if ratio > 1.0:
        assert rise_mm > 0.95 * lift_mm, "the object should rise with the carriage"
        assert not any(slips), "no slip, not even as the lift starts"
    else:
        assert abs(rise_mm) < 1.0, "the object should stay on the table"
        assert all(slips[50 : lift_steps - 50]), "slip flagged while the carriage moves"


@pytest.mark.parametrize("force_limit_n", [4.0, 10.0])
def test_no_command_drives_the_grasp_force_past_the_limit(make_rig, force_limit_n: float) -> None:
    rig = make_rig(force_limit_n=force_limit_n, min_gap_mm=-100.0)
    obj = PhysicalObject("wide", "box", (90.0, 40.0, 60.0), 300.0, 0.8)
    rig.prepare_trial(obj)
    rig.tactile.zero()
    rig.gripper.command_gap(-100.0)  # 190 mm inside the object: 24 N at the spring rate without the ceiling
    peak_n = 0.0
    for _ in range(3000):
        rig.clock.tick()
        peak_n = max(peak_n, grasp_force(rig))
    noise_margin_n = 5 * rig.settings.force_noise_n * 2**0.5
    assert peak_n <= force_limit_n + noise_margin_n
    assert grasp_force(rig) == pytest.approx(force_limit_n, abs=noise_margin_n + 0.02 * force_limit_n)


@pytest.mark.parametrize(
    "obj",
    [
        PhysicalObject("box", "box", (50.0, 40.0, 80.0), 200.0, 0.8),
        PhysicalObject("can", "cylinder", (60.0, 100.0), 300.0, 0.5),
        PhysicalObject("cube", "box", (30.0, 30.0, 30.0), 20.0, 1.0),
    ],
    ids=lambda obj: obj.object_id,
)
def test_stepped_tightening_lands_on_the_first_level_above_the_threshold(make_rig, obj: PhysicalObject) -> None:
    """The protocol as the collector drives it: close to 0.25 N, lift 50 mm at 5 mm/s, 2 mm per slip event."""
    rig = make_rig(force_noise_n=0.0)
    threshold_n = obj.mass_g * 1e-3 * G_M_S2 / obj.friction
    rig.prepare_trial(obj)
    rig.tactile.zero()
    period_s = rig.clock.period_s
    gap_mm = obj.grasp_width_mm + 6.0
    rig.gripper.command_gap(gap_mm)
    while abs(rig.gripper.read_gap_mm() - gap_mm) > 0.5:
        rig.clock.tick()
    while rig.tactile.read().grasp_force_n < 0.25:
        gap_mm -= 5.0 * period_s
        rig.gripper.command_gap(gap_mm)
        rig.clock.tick()
    peak_n = 0.0
    for _ in range(250):
        rig.clock.tick()
        peak_n = max(peak_n, rig.tactile.read().grasp_force_n)
    assert peak_n < 0.25 + 0.1, "closing at 5 mm/s must not overshoot the start force by more than 0.1 N"
    z0_mm = rig.world.object_position_mm()[2]
    rig.arm.move_to_height(50.0, 5.0)
    last_slip_s = -1.0
    while rig.arm.read_height_mm() < 49.99:
        rig.clock.tick()
        reading = rig.tactile.read()
        if reading.slip and reading.t_s - last_slip_s > 0.2:
            gap_mm -= 2.0
            rig.gripper.command_gap(gap_mm)
            last_slip_s = reading.t_s
    ticks(rig, 500)
    final_n = rig.tactile.read().grasp_force_n
    assert not rig.tactile.read().slip
    assert threshold_n <= final_n < threshold_n + 0.25 + 0.05
    # Each 2 mm step comes 0.2 s (1 mm of lift) after the last, so the object slips on the way up, then rides.
    assert rig.world.object_position_mm()[2] - z0_mm > 20.0, "the object is lifted off the table"
