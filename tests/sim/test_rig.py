"""The sim rig's contract: registry, settings, trial placement, shutdown."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from forcepool.drivers.interfaces import PhysicalObject
from forcepool.drivers.registry import open_rig
from forcepool.protocols.errors import ConfigurationError, DeviceError
from forcepool.sim.rig import SimRig, open_sim_rig
from forcepool.sim.settings import SETTING_RANGES, SimSettings

pytestmark = pytest.mark.physics

BOX = PhysicalObject("box", "box", (50.0, 40.0, 80.0), 200.0, 0.8)


def test_registry_opens_the_sim_rig() -> None:
    with open_rig("sim", seed=3, force_limit_n=12.0) as rig:
        assert isinstance(rig, SimRig)
        assert rig.name == "sim"
        assert rig.force_limit_n == 12.0
        assert rig.clock.period_s == pytest.approx(1.0 / 500.0)
        description = rig.describe()
        assert set(description["devices"]) == {"gripper", "tactile", "camera", "arm"}
        assert description["seed"] == 3


def test_a_rig_says_whether_its_physics_is_simulated() -> None:
    """The grasp check judges a crush only where the physics is simulated: the sim and emulated rigs, not hardware."""
    from forcepool.drivers.hardware_rig import HardwareRig
    from forcepool.sim.emulated_rig import EmulatedRig

    assert SimRig.simulated and EmulatedRig.simulated and not HardwareRig.simulated


def test_unknown_setting_is_a_configuration_error() -> None:
    with pytest.raises(ConfigurationError, match="pad_stifness"):
        open_sim_rig(pad_stifness=100.0)


@pytest.mark.parametrize(("name", "value", "match"), [
    ("time_step_s", 0.0, r"time_step_s = 0\.0: must be greater than or equal to 0\.0001"),
    ("time_step_s", 1e-300, "time_step_s = 1e-300: must be"),  # 1e300 steps a second: an overflow, not a simulation
    # PyBullet's int overflows:
    ("solver_iterations", 2**63 - 1, r"solver_iterations = \d+: must be less than or equal to 1000"),
    ("force_noise_n", 1e300, r"force_noise_n = 1e\+300: must be less than or equal to 10"),
    ("gravity_m_s2", -1e300, r"gravity_m_s2 = -1e\+300: must be greater than or equal to 0"),
    ("camera_near_mm", 3000.0, "camera_near_mm .* must be below camera_far_mm"),
])
def test_invalid_setting_value_is_a_configuration_error(name: str, value: float, match: str) -> None:
    with pytest.raises(ConfigurationError, match=match):
        SimSettings(**{name: value})


@settings(max_examples=300, deadline=None, derandomize=True, database=None)
@given(name=st.sampled_from(sorted(SETTING_RANGES)), value=st.one_of(
    st.floats(), st.integers(-(2**64), 2**64), st.sampled_from([2**63 - 1, -(2**63), 1e-300, 1e300]),
    st.booleans(), st.text(max_size=3), st.none()))
def test_any_setting_value_opens_a_working_rig_or_is_one_clear_error(name: str, value: object) -> None:
    """No value reaches PyBullet or the rig that it cannot take: the rig opens and places an object, or the value is
    a ConfigurationError naming the setting."""
    try:
        rig = open_sim_rig(**{name: value})
    except ConfigurationError as error:
        assert name in str(error)
        return
    low, high, _low_included = SETTING_RANGES[name]
    assert low <= value <= high  # type: ignore[operator]
    try:
        rig.prepare_trial(BOX)
    except ConfigurationError as error:  # a valid rig the object does not fit (a gap narrower than the box)
        assert "\n" not in str(error)
    finally:
        rig.shutdown()


def test_settings_override_reaches_the_rig(make_rig) -> None:
    rig = make_rig(gripper_speed_mm_s=80.0, open_gap_mm=100.0)
    assert rig.settings.gripper_speed_mm_s == 80.0
    assert rig.gripper.open_gap_mm == 100.0


def test_prepare_trial_places_the_object_between_the_open_pads(make_rig) -> None:
    rig = make_rig()
    rig.prepare_trial(BOX)
    rig.clock.tick()
    assert rig.gripper.read_gap_mm() == pytest.approx(rig.gripper.open_gap_mm, abs=0.05)
    assert rig.arm.read_height_mm() == pytest.approx(0.0, abs=0.01)
    x, y, z = rig.world.object_position_mm()
    assert (x, y) == (pytest.approx(0.0, abs=0.01), pytest.approx(0.0, abs=0.01))
    assert z == pytest.approx(40.0, abs=0.1)
    assert rig.world.grasp_height_mm == pytest.approx(40.0)
    assert rig.tactile.read().finger_forces_n == (pytest.approx(0.0, abs=0.05), pytest.approx(0.0, abs=0.05))


def test_bad_objects_are_refused(make_rig) -> None:
    rig = make_rig()
    with pytest.raises(ConfigurationError, match="shape"):
        rig.prepare_trial(PhysicalObject("x", "torus", (10.0,), 10.0, 0.5))
    with pytest.raises(ConfigurationError, match="wide"):
        rig.prepare_trial(PhysicalObject("x", "box", (120.0, 40.0, 40.0), 10.0, 0.5))


def test_clock_runs_on_simulated_time(make_rig) -> None:
    rig = make_rig()
    for _ in range(250):
        rig.clock.tick()
    assert rig.clock.now_s() == pytest.approx(0.5)
    assert rig.tactile.read().t_s == pytest.approx(0.5)


def test_arm_moves_at_the_commanded_speed_and_stops(make_rig) -> None:
    rig = make_rig()
    rig.prepare_trial(BOX)
    rig.arm.move_to_height(10.0, 5.0)
    for _ in range(500):  # 1 s
        rig.clock.tick()
    assert rig.arm.read_height_mm() == pytest.approx(5.0 - 0.125, abs=0.1)  # minus the 50 ms ramp-up
    rig.arm.stop()
    for _ in range(100):
        rig.clock.tick()
    held = rig.arm.read_height_mm()
    for _ in range(100):
        rig.clock.tick()
    assert rig.arm.read_height_mm() == pytest.approx(held, abs=0.01)


def test_shutdown_is_safe_twice_and_devices_refuse_afterwards() -> None:
    rig = open_sim_rig()
    rig.shutdown()
    rig.shutdown()
    with pytest.raises(DeviceError):
        rig.clock.tick()
    with pytest.raises(DeviceError):
        rig.tactile.read()
    with pytest.raises(DeviceError):
        rig.gripper.command_gap(50.0)


def test_the_sim_arm_reads_the_weight_it_carries_and_refuses_an_object_in_no_catalog() -> None:
    rig = open_sim_rig()
    try:
        for _ in range(50):
            rig.clock.tick()
        s = rig.settings
        gripper_n = (s.carriage_mass_kg + 2 * s.pad_mass_kg) * s.gravity_m_s2  # the carriage and both pads
        assert rig.arm.read_vertical_force_n() == pytest.approx(gripper_n, rel=1e-4)
        assert rig.arm.vertical_force_resolution_n == pytest.approx(0.01)
        with pytest.raises(ConfigurationError, match="in no catalog"):
            rig.prepare_trial(None)
    finally:
        rig.shutdown()
    with pytest.raises(DeviceError):
        rig.arm.read_vertical_force_n()
