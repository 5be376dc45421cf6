"""The Franka arm against a fake franky (no Franka runs here).

The fake sits at franky's API boundary: Robot, CartesianMotion, Affine, ReferenceType, RelativeDynamicsFactor, the
dynamics limits, RobotMode, the robot state with its error flags, and franky's exception types. It simulates the
end effector's z moving at the commanded velocity on a fake clock (``world.advance``), raises a reflex or the user
stop on demand, refuses to set limits while a motion runs (as franky does), and records every call.
"""

from __future__ import annotations

import enum
import math
import sys
import types
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

from forcepool.drivers.franka_arm import FrankaArmSettings, flags_from_message, open_franka_arm
from forcepool.protocols.errors import ConfigurationError, DeviceError, DeviceFaultError

HOST = "172.16.0.2"
START_Z_M = 0.30
REFLEX_MESSAGE = 'libfranka: Move command aborted: motion aborted by reflex! ["cartesian_reflex"]'
USER_STOP_MESSAGE = "libfranka: Move command aborted: User Stop pressed!"
COMMUNICATION_MESSAGE = (
    'libfranka: Move command aborted: motion aborted by reflex! ["communication_constraints_violation"]'
)


class RobotMode(enum.Enum):
    Other = 0
    Idle = 1
    Move = 2
    Guiding = 3
    Reflex = 4
    UserStopped = 5
    AutomaticErrorRecovery = 6


class ReferenceType(enum.Enum):
    Relative = 0
    Absolute = 1


class ControlException(Exception):
    pass


class CommandException(Exception):
    pass


class NetworkException(Exception):
    pass


class InvalidOperationException(Exception):
    pass


class Errors:
    """franka::Errors: one bool attribute per flag."""

    def __init__(self, flags: tuple[str, ...] = ()) -> None:
        self.flags = tuple(flags)
        for name in flags:
            setattr(self, name, True)

    def __getattr__(self, name: str) -> bool:
        if name.startswith("__"):
            raise AttributeError(name)
        return False

    def __bool__(self) -> bool:
        return bool(self.flags)


@dataclass
class FakeArmWorld:
    """The simulated robot: its z on a fake clock, the motion in progress, faults to raise, and the calls made."""

    z_m: float = START_Z_M
    t_s: float = 0.0
    in_control: bool = False
    target_z_m: float = START_Z_M
    velocity_m_s: float = 0.0
    mode: RobotMode = RobotMode.Idle
    current_errors: Errors = field(default_factory=Errors)
    last_motion_errors: Errors = field(default_factory=Errors)
    pending_error: BaseException | None = None
    scheduled_fault: tuple[float, BaseException, RobotMode, tuple[str, ...]] | None = None
    reachable: bool = True
    calls: list[tuple[Any, ...]] = field(default_factory=list)
    velocity_limit_m_s: float = 3.0
    ignores_stop: bool = False
    dynamics_velocity: float = 1.0
    #: What hangs from the end effector (kg) and the external force estimate's own offset in z (N).
    load_kg: float = 0.0
    wrench_offset_z_n: float = 0.0

    def external_wrench(self) -> list[float]:
        """O_F_ext_hat_K as libfranka reports it: the wrench acting on the robot, in the base frame (a hanging load's
        weight pulls down: negative z)."""
        return [0.1, -0.2, -self.load_kg * 9.81 + self.wrench_offset_z_n, 0.0, 0.0, 0.0]

    def advance(self, dt_s: float) -> None:
        """Let dt_s of robot time pass: the end effector moves toward its target at the commanded velocity."""
        end = self.t_s + dt_s
        step = 0.001
        while self.t_s < end - 1e-12:
            self.t_s = min(end, self.t_s + step)
            if not self.in_control:
                continue
            if self.scheduled_fault is not None and self.z_m - START_Z_M >= self.scheduled_fault[0] - 1e-9:
                _, error, mode, flags = self.scheduled_fault
                self.fault_now(error, mode, flags)
                continue
            remaining = self.target_z_m - self.z_m
            move = math.copysign(min(abs(remaining), self.velocity_m_s * step), remaining)
            self.z_m += move
            if abs(self.target_z_m - self.z_m) < 1e-12:
                self.in_control = False
                self.mode = RobotMode.Idle

    def fault_at_height(self, height_mm: float, error: BaseException, mode: RobotMode, flags: tuple[str, ...]) -> None:
        """Abort the motion once the end effector has risen height_mm above its start."""
        self.scheduled_fault = (height_mm / 1000.0, error, mode, flags)

    def fault_now(self, error: BaseException, mode: RobotMode, flags: tuple[str, ...]) -> None:
        """The robot aborts the motion now: it stops, enters mode, and the next poll or join raises error."""
        self.scheduled_fault = None
        self.in_control = False
        self.mode = mode
        self.current_errors = Errors(flags)
        self.last_motion_errors = Errors(flags)
        self.pending_error = error

    def called(self, name: str) -> list[tuple[Any, ...]]:
        return [call for call in self.calls if call[0] == name]


class Affine:
    def __init__(self, translation: Any = (0.0, 0.0, 0.0), quaternion: Any = (0.0, 0.0, 0.0, 1.0)) -> None:
        self.translation = np.asarray(translation, dtype=float)
        self.quaternion = np.asarray(quaternion, dtype=float)


class RelativeDynamicsFactor:
    def __init__(self, velocity: float = 1.0, acceleration: float = 1.0, jerk: float = 1.0) -> None:
        self.velocity = velocity
        self.acceleration = acceleration
        self.jerk = jerk


class CartesianMotion:
    def __init__(self, target: Affine, reference_type: ReferenceType = ReferenceType.Absolute) -> None:
        self.target = target
        self.reference_type = reference_type


def make_fake_franky(world: FakeArmWorld) -> types.ModuleType:
    """A stand-in for franky at its API boundary, driving ``world``."""
    franky = types.ModuleType("franky")
    franky.__version__ = "fake"

    class DoubleDynamicsLimit:
        def __init__(self, maximum: float) -> None:
            self.max = maximum

        def set(self, value: float) -> None:
            if world.in_control:
                raise InvalidOperationException("cannot set translational velocity limit while robot is in control")
            world.calls.append(("translation_velocity_limit.set", value))
            world.velocity_limit_m_s = value

        def get(self) -> float:
            return world.velocity_limit_m_s

    class Robot:
        def __init__(self, fci_hostname: str) -> None:
            world.calls.append(("Robot", fci_hostname))
            if not world.reachable:
                raise NetworkException("libfranka: Connection timeout")
            self.translation_velocity_limit = DoubleDynamicsLimit(3.0)
            self._factor = RelativeDynamicsFactor()

        @property
        def relative_dynamics_factor(self) -> RelativeDynamicsFactor:
            return self._factor

        @relative_dynamics_factor.setter
        def relative_dynamics_factor(self, factor: RelativeDynamicsFactor) -> None:
            world.calls.append(("relative_dynamics_factor", factor))
            self._factor = factor
            world.dynamics_velocity = factor.velocity

        def set_collision_behavior(self, *thresholds: Any) -> None:
            world.calls.append(("set_collision_behavior", *thresholds))

        def move(self, motion: CartesianMotion, asynchronous: bool = False) -> None:
            world.calls.append(("move", motion, asynchronous))
            if world.current_errors:
                raise ControlException("libfranka: Move command rejected: robot is in error")
            assert motion.reference_type is ReferenceType.Absolute
            world.target_z_m = float(motion.target.translation[2])
            world.velocity_m_s = world.velocity_limit_m_s * world.dynamics_velocity
            world.in_control = True
            world.mode = RobotMode.Move

        def stop(self) -> None:
            world.calls.append(("stop",))
            if world.ignores_stop:
                return
            world.in_control = False  # the fake decelerates at once
            world.target_z_m = world.z_m
            if world.mode is RobotMode.Move:
                world.mode = RobotMode.Idle

        def join_motion(self) -> bool:
            world.calls.append(("join_motion",))
            if world.ignores_stop:
                return False
            assert not world.in_control, "join_motion would block the test: the fake only joins a stopped motion"
            self._raise_pending()
            return True

        def poll_motion(self) -> bool:
            self._raise_pending()
            return not world.in_control

        def _raise_pending(self) -> None:
            if world.pending_error is not None:
                error, world.pending_error = world.pending_error, None
                raise error

        def recover_from_errors(self) -> bool:
            world.calls.append(("recover_from_errors",))
            if world.mode is RobotMode.UserStopped:
                return False
            world.current_errors = Errors()
            world.mode = RobotMode.Idle
            return True

        @property
        def has_errors(self) -> bool:
            return bool(world.current_errors)

        @property
        def is_in_control(self) -> bool:
            return world.in_control

        @property
        def state(self) -> Any:
            return types.SimpleNamespace(
                robot_mode=world.mode,
                current_errors=world.current_errors,
                last_motion_errors=world.last_motion_errors,
                O_F_ext_hat_K=world.external_wrench(),
            )

        @property
        def current_pose(self) -> Any:
            return types.SimpleNamespace(end_effector_pose=Affine([0.4, -0.1, world.z_m], [1.0, 0.0, 0.0, 0.0]))

        @property
        def current_cartesian_velocity(self) -> Any:
            speed = world.velocity_m_s if world.in_control else 0.0
            twist = types.SimpleNamespace(linear=np.array([0.0, 0.0, speed]), angular=np.zeros(3))
            return types.SimpleNamespace(end_effector_twist=twist)

    franky.Robot = Robot
    franky.Affine = Affine
    franky.CartesianMotion = CartesianMotion
    franky.ReferenceType = ReferenceType
    franky.RelativeDynamicsFactor = RelativeDynamicsFactor
    franky.RobotMode = RobotMode
    franky.ControlException = ControlException
    franky.CommandException = CommandException
    franky.NetworkException = NetworkException
    franky.InvalidOperationException = InvalidOperationException
    return franky


@pytest.fixture
def world(monkeypatch: pytest.MonkeyPatch) -> FakeArmWorld:
    """Insert a fake ``franky`` into sys.modules (this is a fake, not the vendor library) and return its world."""
    fake_world = FakeArmWorld()
    monkeypatch.setitem(sys.modules, "franky", make_fake_franky(fake_world))
    return fake_world


def reflex() -> tuple[BaseException, RobotMode, tuple[str, ...]]:
    return ControlException(REFLEX_MESSAGE), RobotMode.Reflex, ("cartesian_reflex",)


# --- opening ---


def test_missing_library_says_which_extra_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "franky", None)
    with pytest.raises(ConfigurationError) as caught:
        open_franka_arm(host=HOST)
    assert "pip install 'forcepool[franka]'" in str(caught.value)


def test_collision_thresholds_and_dynamics_are_set_at_open(world: FakeArmWorld) -> None:
    arm = open_franka_arm(host=HOST, upper_force_threshold_n=15.0, relative_dynamics_factor=0.2)
    try:
        assert world.called("Robot") == [("Robot", HOST)]
        [(_, lower_torque, upper_torque, lower_force, upper_force)] = world.called("set_collision_behavior")
        assert lower_torque == [20.0] * 7 and upper_torque == [20.0] * 7
        assert lower_force == [10.0] * 6 and upper_force == [15.0] * 6
        [(_, factor)] = world.called("relative_dynamics_factor")
        assert (factor.velocity, factor.acceleration, factor.jerk) == (1.0, 0.2, 0.2)
    finally:
        arm.shutdown()


def test_loose_thresholds_are_refused_without_the_override(world: FakeArmWorld) -> None:
    with pytest.raises(ConfigurationError, match="too loose") as caught:
        open_franka_arm(host=HOST, lower_torque_threshold_nm=100.0, upper_torque_threshold_nm=150.0)
    assert "allow_loose_collision_thresholds" in (caught.value.hint or "")
    assert world.called("Robot") == []  # refused before connecting
    arm = open_franka_arm(
        host=HOST,
        upper_torque_threshold_nm=150.0,
        upper_force_threshold_n=120.0,
        allow_loose_collision_thresholds=True,
    )
    try:
        [(_, _, upper_torque, _, upper_force)] = world.called("set_collision_behavior")
        assert upper_torque == [150.0] * 7 and upper_force == [120.0] * 6
    finally:
        arm.shutdown()


@pytest.mark.parametrize(
    "settings",
    [
        {"lower_force_threshold_n": 20.0, "upper_force_threshold_n": 10.0},
        {"upper_torque_threshold_nm": 0.0},
        {"max_speed_mm_s": -1.0},
        {"relative_dynamics_factor": 1.5},
        {"max_auto_recoveries": -1},
        {"auto_recover": "yes"},
        {"host": ""},
    ],
)
def test_bad_settings_are_configuration_errors(settings: dict[str, Any]) -> None:
    with pytest.raises(ConfigurationError):
        FrankaArmSettings.from_settings({"host": HOST, **settings})


def test_unknown_setting_names_it_and_lists_known_keys() -> None:
    with pytest.raises(ConfigurationError) as caught:
        FrankaArmSettings.from_settings({"host": HOST, "max_speed": 5})
    message = str(caught.value)
    assert "'max_speed'" in message
    for key in ("host", "max_speed_mm_s", "relative_dynamics_factor", "upper_force_threshold_n", "auto_recover"):
        assert key in message


def test_host_is_required() -> None:
    with pytest.raises(ConfigurationError, match="host"):
        FrankaArmSettings.from_settings({})


def test_unreachable_robot_is_a_device_error_with_a_hint(world: FakeArmWorld) -> None:
    world.reachable = False
    with pytest.raises(DeviceError, match="cannot connect to 172.16.0.2") as caught:
        open_franka_arm(host=HOST)
    assert "FCI" in (caught.value.hint or "")


# --- moves ---


def test_heights_are_relative_to_the_pose_at_open_and_to_zero_height(world: FakeArmWorld) -> None:
    arm = open_franka_arm(host=HOST)
    try:
        assert arm.read_height_mm() == pytest.approx(0.0)
        arm.move_to_height(50.0, 5.0)
        world.advance(11.0)
        assert arm.read_height_mm() == pytest.approx(50.0)
        assert world.z_m == pytest.approx(START_Z_M + 0.05)
        arm.zero_height()
        assert arm.read_height_mm() == pytest.approx(0.0)
        arm.move_to_height(-10.0, 5.0)
        world.advance(3.0)
        assert arm.read_height_mm() == pytest.approx(-10.0)
        assert world.z_m == pytest.approx(START_Z_M + 0.04)
    finally:
        arm.shutdown()


def test_a_move_is_vertical_absolute_asynchronous_and_at_the_commanded_speed(world: FakeArmWorld) -> None:
    arm = open_franka_arm(host=HOST)
    try:
        arm.move_to_height(50.0, 5.0)
        [(_, motion, asynchronous)] = world.called("move")
        assert asynchronous is True
        assert motion.reference_type is ReferenceType.Absolute
        assert motion.target.translation.tolist() == pytest.approx([0.4, -0.1, START_Z_M + 0.05])
        assert motion.target.quaternion.tolist() == [1.0, 0.0, 0.0, 0.0]  # orientation kept
        assert world.called("translation_velocity_limit.set") == [("translation_velocity_limit.set", 0.005)]
        world.advance(2.0)  # returns at once; the arm moves on the robot's clock: 5 mm/s for 2 s
        assert arm.read_height_mm() == pytest.approx(10.0, abs=0.01)
    finally:
        arm.shutdown()


def test_speed_is_capped_at_max_speed(world: FakeArmWorld) -> None:
    arm = open_franka_arm(host=HOST, max_speed_mm_s=10.0)
    try:
        arm.move_to_height(50.0, 400.0)
        assert world.called("translation_velocity_limit.set") == [("translation_velocity_limit.set", 0.010)]
        world.advance(1.0)
        assert arm.read_height_mm() == pytest.approx(10.0, abs=0.01)
        assert arm.stats()["speed_caps"] == 1
        assert arm.stats()["speed_mm_s"] == 10.0
    finally:
        arm.shutdown()


@pytest.mark.parametrize("height_mm, speed_mm_s", [(10.0, 0.0), (10.0, -5.0), (math.nan, 5.0), (10.0, math.inf)])
def test_bad_move_arguments_are_refused(world: FakeArmWorld, height_mm: float, speed_mm_s: float) -> None:
    arm = open_franka_arm(host=HOST)
    try:
        with pytest.raises(ConfigurationError):
            arm.move_to_height(height_mm, speed_mm_s)
        assert world.called("move") == []
    finally:
        arm.shutdown()


def test_stop_holds_the_current_height(world: FakeArmWorld) -> None:
    arm = open_franka_arm(host=HOST)
    try:
        arm.move_to_height(50.0, 5.0)
        world.advance(4.0)
        arm.stop()
        assert world.called("stop") and not world.in_control
        held = arm.read_height_mm()
        world.advance(5.0)
        assert arm.read_height_mm() == pytest.approx(held) == pytest.approx(20.0, abs=0.01)
        arm.stop()  # stopping a stopped arm is harmless
    finally:
        arm.shutdown()


def test_a_new_move_during_a_move_stops_it_before_setting_the_new_speed(world: FakeArmWorld) -> None:
    arm = open_franka_arm(host=HOST)
    try:
        arm.move_to_height(50.0, 5.0)
        world.advance(2.0)
        arm.move_to_height(0.0, 10.0)  # the fake refuses limit changes while in control, as franky does
        assert world.called("translation_velocity_limit.set")[-1] == ("translation_velocity_limit.set", 0.010)
        world.advance(2.0)
        assert arm.read_height_mm() == pytest.approx(0.0, abs=0.01)
    finally:
        arm.shutdown()


# --- faults ---


def test_a_reflex_surfaces_on_the_next_call_as_a_fault_naming_its_flags(world: FakeArmWorld) -> None:
    arm = open_franka_arm(host=HOST, auto_recover=False)
    try:
        world.fault_at_height(20.0, *reflex())
        arm.move_to_height(50.0, 5.0)
        world.advance(10.0)
        with pytest.raises(DeviceFaultError) as caught:
            arm.read_height_mm()
        assert caught.value.bits == ["cartesian_reflex"]
        assert "cartesian_reflex" in str(caught.value)
        assert "recover()" in (caught.value.hint or "")
        assert not world.in_control  # stopped
        assert arm.read_height_mm() == pytest.approx(20.0, abs=0.01)  # reading is still allowed
        with pytest.raises(DeviceFaultError, match="refused until recover"):
            arm.move_to_height(0.0, 5.0)
        assert len(world.called("move")) == 1
        arm.stop()  # the arm is already stopped: no error
        arm.recover()
        arm.move_to_height(0.0, 5.0)
        assert len(world.called("move")) == 2
    finally:
        arm.shutdown()


def test_a_reflex_is_recovered_automatically_once_the_arm_stands_still(world: FakeArmWorld) -> None:
    arm = open_franka_arm(host=HOST)
    try:
        world.fault_at_height(20.0, *reflex())
        arm.move_to_height(50.0, 5.0)
        world.advance(10.0)
        with pytest.raises(DeviceFaultError) as caught:
            arm.stop()  # the fault is still raised once: the trial it interrupted failed
        assert caught.value.bits == ["cartesian_reflex"]
        assert "cleared automatically" in (caught.value.hint or "")
        assert world.called("recover_from_errors") == [("recover_from_errors",)]
        assert arm.stats()["auto_recoveries"] == 1
        arm.move_to_height(0.0, 5.0)  # the next trial can go on
        world.advance(5.0)
        assert arm.read_height_mm() == pytest.approx(0.0, abs=0.01)
    finally:
        arm.shutdown()


def test_auto_recovery_is_limited_per_session(world: FakeArmWorld) -> None:
    arm = open_franka_arm(host=HOST, max_auto_recoveries=2)
    try:
        for expected_recoveries in (1, 2, 2):
            world.fault_at_height(arm.read_height_mm() + 5.0, *reflex())
            arm.move_to_height(arm.read_height_mm() + 50.0, 5.0)
            world.advance(2.0)
            with pytest.raises(DeviceFaultError):
                arm.read_height_mm()
            assert len(world.called("recover_from_errors")) == expected_recoveries
        assert arm.stats()["auto_recoveries_left"] == 0
        with pytest.raises(DeviceFaultError, match="refused until recover"):
            arm.move_to_height(0.0, 5.0)
    finally:
        arm.shutdown()


def test_no_auto_recovery_while_the_arm_moves(world: FakeArmWorld) -> None:
    arm = open_franka_arm(host=HOST)
    try:
        arm.move_to_height(50.0, 5.0)
        world.advance(1.0)
        # a reflex reported while the robot still reports motion (and would not stop): no recovery attempt
        world.pending_error = ControlException(REFLEX_MESSAGE)
        world.last_motion_errors = Errors(("cartesian_reflex",))
        world.current_errors = Errors(("cartesian_reflex",))
        world.ignores_stop = True
        with pytest.raises(DeviceFaultError) as caught:
            arm.read_height_mm()
        assert caught.value.bits == ["cartesian_reflex"]
        assert world.called("recover_from_errors") == []
    finally:
        world.ignores_stop = False
        arm.shutdown()


def test_user_stop_is_never_recovered_automatically(world: FakeArmWorld) -> None:
    arm = open_franka_arm(host=HOST)
    try:
        world.fault_at_height(10.0, CommandException(USER_STOP_MESSAGE), RobotMode.UserStopped, ())
        arm.move_to_height(50.0, 5.0)
        world.advance(5.0)
        with pytest.raises(DeviceFaultError) as caught:
            arm.read_height_mm()
        assert "user_stopped" in caught.value.bits
        assert "user stop" in (caught.value.hint or "")
        assert world.called("recover_from_errors") == []
        with pytest.raises(DeviceFaultError):
            arm.move_to_height(0.0, 5.0)
        with pytest.raises(DeviceFaultError, match="still in error"):
            arm.recover()  # the fake, like the robot, stays user-stopped until a person releases it
        world.mode = RobotMode.Idle  # a person released the user stop
        arm.recover()
        arm.move_to_height(0.0, 5.0)
    finally:
        arm.shutdown()


def test_a_reflex_naming_a_communication_violation_is_not_recovered(world: FakeArmWorld) -> None:
    arm = open_franka_arm(host=HOST)
    try:
        world.fault_at_height(
            5.0, ControlException(COMMUNICATION_MESSAGE), RobotMode.Reflex, ("communication_constraints_violation",)
        )
        arm.move_to_height(50.0, 5.0)
        world.advance(2.0)
        with pytest.raises(DeviceFaultError) as caught:
            arm.read_height_mm()
        assert caught.value.bits == ["communication_constraints_violation"]
        assert "PREEMPT_RT" in (caught.value.hint or "")
        assert world.called("recover_from_errors") == []
    finally:
        arm.shutdown()


def test_a_move_rejected_at_once_is_a_fault(world: FakeArmWorld) -> None:
    arm = open_franka_arm(host=HOST, auto_recover=False)
    try:
        world.current_errors = Errors(("joint_reflex",))
        with pytest.raises(DeviceFaultError) as caught:
            arm.move_to_height(10.0, 5.0)
        assert caught.value.bits == ["joint_reflex"]
        assert "rejected" in str(caught.value)
        assert arm.stats()["faults"] == 1
    finally:
        arm.shutdown()


def test_flags_are_parsed_from_libfranka_messages() -> None:
    assert flags_from_message(REFLEX_MESSAGE) == ["cartesian_reflex"]
    assert flags_from_message('aborted by reflex! ["joint_reflex", "cartesian_reflex"]') == [
        "joint_reflex",
        "cartesian_reflex",
    ]
    assert flags_from_message("aborted by reflex! [communication_constraints_violation]") == [
        "communication_constraints_violation"
    ]
    assert flags_from_message(USER_STOP_MESSAGE) == []


def test_an_arm_in_reflex_at_open_is_recovered_or_refused(world: FakeArmWorld) -> None:
    world.current_errors = Errors(("cartesian_reflex",))
    world.mode = RobotMode.Reflex
    with pytest.raises(DeviceFaultError, match="in error") as caught:
        open_franka_arm(host=HOST, auto_recover=False)
    assert caught.value.bits == ["cartesian_reflex"]
    arm = open_franka_arm(host=HOST)
    try:
        assert arm.stats()["auto_recoveries"] == 1
        assert not world.current_errors
    finally:
        arm.shutdown()


# --- description and shutdown ---


def test_info_and_stats(world: FakeArmWorld) -> None:
    arm = open_franka_arm(host=HOST)
    try:
        info = arm.info()
        assert (info.kind, info.backend) == ("arm", "franka")
        assert info.details["host"] == HOST
        assert info.details["force_thresholds_n"] == "10/10"
        assert set(arm.stats()) >= {"moves", "faults", "auto_recoveries", "last_error"}
    finally:
        arm.shutdown()


def test_shutdown_stops_the_arm_and_is_safe_twice(world: FakeArmWorld) -> None:
    arm = open_franka_arm(host=HOST)
    arm.move_to_height(50.0, 5.0)
    world.advance(1.0)
    arm.shutdown()
    assert not world.in_control
    assert len(world.called("stop")) == 1
    arm.shutdown()
    assert len(world.called("stop")) == 1
    with pytest.raises(DeviceError, match="after shutdown"):
        arm.read_height_mm()


# --- weighing ---


def test_the_vertical_force_is_the_weight_the_external_wrench_estimate_carries(world: FakeArmWorld) -> None:
    from forcepool.collector.machine_io import SampleArmForce
    from forcepool.collector.mass_estimate import trial_mass

    world.wrench_offset_z_n = 1.7  # the estimate's own bias: the tare cancels it
    arm = open_franka_arm(host=HOST, vertical_force_resolution_n=0.4)
    try:
        assert arm.vertical_force_resolution_n == 0.4
        tare_n = arm.read_vertical_force_n()
        world.load_kg = 0.3
        held_n = arm.read_vertical_force_n()
        assert tare_n is not None and held_n is not None
        assert held_n - tare_n == pytest.approx(0.3 * 9.81)
        mass = trial_mass({SampleArmForce.TARE: tare_n, SampleArmForce.HELD: held_n}, arm.vertical_force_resolution_n)
        assert mass is not None and mass.mass_g == pytest.approx(300.0, rel=1e-3)
        world.load_kg = 0.03  # 0.29 N: under the 0.4 N resolution
        light = trial_mass({SampleArmForce.TARE: tare_n, SampleArmForce.HELD: arm.read_vertical_force_n() or 0.0},
                           arm.vertical_force_resolution_n)
        assert light is not None and light.below_resolution
    finally:
        arm.shutdown()
    with pytest.raises(DeviceError, match="used after shutdown"):
        arm.read_vertical_force_n()
