"""The Franka Emika Panda as the lifting arm, through franky (the optional extra ``forcepool[franka]``).

The arm does one thing for the protocol: vertical moves in the base frame at a slow, exact speed (the paper lifts
50 mm at 5 mm/s). franky is imported only when the arm opens.

Heights are relative: the reference is the end effector's z in the base frame when the arm opens, and again
whenever :meth:`FrankaArm.zero_height` is called (a hardware rig calls it at the grasp pose before each trial).
``move_to_height`` starts an absolute Cartesian move to that z, keeping x, y and the orientation of the current pose,
and returns at once; the translation velocity limit is set to the commanded speed (capped at ``max_speed_mm_s``),
and the robot's relative dynamics factor keeps velocity at 1 (so the limit is the speed) while scaling acceleration
and jerk by ``relative_dynamics_factor``. franky lets the limits be set only while no motion runs, so a move that
arrives during another stops that one first.

Faults: an asynchronous motion's error (a ControlException or CommandException: a reflex, the user stop, a
communication violation) surfaces on the next call as a :class:`DeviceFaultError` whose ``bits`` are libfranka's
error flags (``cartesian_reflex``, ``joint_reflex``, ...; ``user_stopped`` for the user stop). After a fault the arm is
stopped. With ``auto_recover``, a fault whose flags are only cartesian_reflex and/or joint_reflex is cleared
automatically once the arm stands still, at most ``max_auto_recoveries`` times per session; the fault is still
raised once, so the trial it interrupted is known to have failed. Every other fault (the user stop, communication
errors, limits) stays latched: moves are refused until a person has looked and :meth:`FrankaArm.recover` is called.
"""

from __future__ import annotations

import importlib
import logging
import math
import re
from types import ModuleType
from typing import Any, ClassVar

import numpy as np
from pydantic import Field, model_validator

from forcepool.drivers import safe_exit
from forcepool.drivers.interfaces import Arm, DeviceInfo
from forcepool.protocols.errors import ConfigurationError, DeviceError, DeviceFaultError
from forcepool.protocols.validation import SettingsModel

_log = logging.getLogger(__name__)

INSTALL_HINT = "pip install 'forcepool[franka]'"
CONNECT_HINT = (
    "check host is the robot's FCI address (ping it), that FCI is activated in Desk, the brakes are unlocked and "
    "no other program is connected"
)
LOOSE_THRESHOLD_LIMIT = 100.0
"""Collision thresholds above this (Nm or N) are refused unless allow_loose_collision_thresholds is set."""
REFLEX_FLAGS = frozenset({"cartesian_reflex", "joint_reflex"})
"""The only faults auto_recover clears: the robot's collision reflexes."""
USER_STOPPED = "user_stopped"
STANDING_STILL_M_S = 0.001
"""Below this end-effector speed the arm counts as standing still (for auto recovery)."""

# libfranka's error flags as franky exposes them on franka::Errors (libfranka 0.9, 41 flags).
ERROR_FLAGS = (
    "joint_position_limits_violation",
    "cartesian_position_limits_violation",
    "self_collision_avoidance_violation",
    "joint_velocity_violation",
    "cartesian_velocity_violation",
    "force_control_safety_violation",
    "joint_reflex",
    "cartesian_reflex",
    "max_goal_pose_deviation_violation",
    "max_path_pose_deviation_violation",
    "cartesian_velocity_profile_safety_violation",
    "joint_position_motion_generator_start_pose_invalid",
    "joint_motion_generator_position_limits_violation",
    "joint_motion_generator_velocity_limits_violation",
    "joint_motion_generator_velocity_discontinuity",
    "joint_motion_generator_acceleration_discontinuity",
    "cartesian_position_motion_generator_start_pose_invalid",
    "cartesian_motion_generator_elbow_limit_violation",
    "cartesian_motion_generator_velocity_limits_violation",
    "cartesian_motion_generator_velocity_discontinuity",
    "cartesian_motion_generator_acceleration_discontinuity",
    "cartesian_motion_generator_elbow_sign_inconsistent",
    "cartesian_motion_generator_start_elbow_invalid",
    "cartesian_motion_generator_joint_position_limits_violation",
    "cartesian_motion_generator_joint_velocity_limits_violation",
    "cartesian_motion_generator_joint_velocity_discontinuity",
    "cartesian_motion_generator_joint_acceleration_discontinuity",
    "cartesian_position_motion_generator_invalid_frame",
    "force_controller_desired_force_tolerance_violation",
    "controller_torque_discontinuity",
    "start_elbow_sign_inconsistent",
    "communication_constraints_violation",
    "power_limit_violation",
    "joint_p2p_insufficient_torque_for_planning",
    "tau_j_range_violation",
    "instability_detected",
    "joint_move_in_wrong_direction",
    "cartesian_spline_motion_generator_violation",
    "joint_via_motion_generator_planning_joint_limit_violation",
    "base_acceleration_initialization_timeout",
    "base_acceleration_invalid_reading",
)

# The franky exception types a motion or a connection can raise (each a plain Exception subclass in franky).
_FRANKY_ERROR_NAMES = (
    "ControlException",
    "CommandException",
    "NetworkException",
    "ProtocolException",
    "InvalidOperationException",
    "IncompatibleVersionException",
    "RealtimeException",
    "ModelException",
    "Exception",
)


class FrankaArmSettings(SettingsModel):
    """How to open the Panda; the keys are those a rig file gives under the arm.

    host: the robot's FCI address (libfranka's examples use 172.16.0.2).
    max_speed_mm_s: the cap on any commanded speed; faster requests move at this speed.
    relative_dynamics_factor: scales acceleration and jerk (0 < f <= 1); the velocity is the commanded speed.
    lower_/upper_torque_threshold_nm, lower_/upper_force_threshold_n: libfranka's collision behaviour, the same on
        every joint and Cartesian axis. Above a lower threshold the robot reports contact; above an upper one it
        stops with a reflex. The defaults are libfranka's examples' (20 Nm, 10 N). The external force includes an
        object's weight unless its load is configured on the robot: a heavy object may need higher upper force
        thresholds.
    allow_loose_collision_thresholds: permit thresholds above 100 (too loose near a table and a person).
    auto_recover: clear a cartesian/joint reflex automatically once the arm stands still.
    max_auto_recoveries: how many automatic recoveries one session may make.
    vertical_force_resolution_n: the smallest weight (N) the robot's external force estimate tells from none, over
        the few seconds of a trial at the same pose; a lighter object is weighed as below resolution. 0.5 N (51 g)
        by default: measure your robot's (the spread of O_F_ext_hat_K's z standing still) and set it.
    """

    what: ClassVar[str] = "franka arm"

    host: str = Field(min_length=1)
    max_speed_mm_s: float = Field(20.0, gt=0)
    relative_dynamics_factor: float = Field(0.1, gt=0, le=1)
    lower_torque_threshold_nm: float = Field(20.0, gt=0)
    upper_torque_threshold_nm: float = Field(20.0, gt=0)
    lower_force_threshold_n: float = Field(10.0, gt=0)
    upper_force_threshold_n: float = Field(10.0, gt=0)
    allow_loose_collision_thresholds: bool = False
    auto_recover: bool = True
    max_auto_recoveries: int = Field(3, ge=0)
    vertical_force_resolution_n: float = Field(0.5, gt=0, le=100)

    @model_validator(mode="after")
    def _check_thresholds(self) -> FrankaArmSettings:
        for kind, unit in (("torque", "nm"), ("force", "n")):
            lower = getattr(self, f"lower_{kind}_threshold_{unit}")
            upper = getattr(self, f"upper_{kind}_threshold_{unit}")
            if lower > upper:
                raise ValueError(f"lower_{kind}_threshold_{unit} ({lower}) is above upper_{kind}_threshold_{unit} "
                                 f"({upper})")
        loose = [name for name in self._threshold_names() if getattr(self, name) > LOOSE_THRESHOLD_LIMIT]
        if loose and not self.allow_loose_collision_thresholds:
            raise ConfigurationError(
                f"collision thresholds above {LOOSE_THRESHOLD_LIMIT:g} are too loose to stop a collision with the "
                f"table or a person: {', '.join(f'{n} = {getattr(self, n)}' for n in loose)}",
                hint="lower them, or set allow_loose_collision_thresholds = true if you mean it",
            )
        return self

    @staticmethod
    def _threshold_names() -> tuple[str, ...]:
        return (
            "lower_torque_threshold_nm",
            "upper_torque_threshold_nm",
            "lower_force_threshold_n",
            "upper_force_threshold_n",
        )


def import_franky() -> ModuleType:
    """Import franky, or raise a ConfigurationError saying which extra to install."""
    try:
        return importlib.import_module("franky")
    except ImportError as error:
        raise ConfigurationError(
            f"the franka arm needs franky, which is not installed ({error}); install it with: {INSTALL_HINT}",
            hint=INSTALL_HINT,
        ) from error


def flags_from_message(text: str) -> list[str]:
    """The error flags libfranka lists in an exception's message (``... by reflex! ["cartesian_reflex"]``)."""
    flags: list[str] = []
    for group in re.findall(r"\[([^\]]*)\]", text):
        for item in group.split(","):
            name = item.strip().strip("\"'").strip()
            if re.fullmatch(r"[a-z][a-z0-9_]*", name) and name not in flags:
                flags.append(name)
    return flags


def _fault_hint(bits: list[str], recovered: bool, left: int) -> str:
    if recovered:
        return f"the reflex was cleared automatically ({left} automatic recoveries left this session); check the scene"
    if USER_STOPPED in bits:
        return "the user stop was pressed: a person must check the scene and release it, then call recover()"
    if "communication_constraints_violation" in bits:
        return (
            "the 1 kHz control loop missed packets: run a PREEMPT_RT kernel, connect the robot directly (no switch), "
            "disable CPU frequency scaling; then call recover()"
        )
    if bits and set(bits) <= REFLEX_FLAGS:
        return "a collision reflex stopped the arm: check the scene (and the collision thresholds), then call recover()"
    return "check the arm and the scene, then call recover() (or clear the error in Desk)"


class FrankaArm(Arm):
    """The Arm on a Franka Panda through franky. Open it with :func:`open_franka_arm`."""

    def __init__(self, settings: FrankaArmSettings) -> None:
        self.settings = settings
        self.vertical_force_resolution_n = settings.vertical_force_resolution_n
        self._franky = import_franky()
        self._errors = tuple(
            error
            for error in (getattr(self._franky, name, None) for name in _FRANKY_ERROR_NAMES)
            if isinstance(error, type) and issubclass(error, BaseException)
        ) + (RuntimeError,)
        self._fault: DeviceFaultError | None = None
        self._closed = False
        self._moves = 0
        self._speed_caps = 0
        self._faults = 0
        self._auto_recoveries = 0
        self._last_error = ""
        self._target_height_mm: float | None = None
        self._speed_mm_s = 0.0
        self._robot = self._connect()
        try:
            self._configure()
            self._reference_z_m = self._z_m()
        except BaseException:
            self._closed = True
            self._robot = None
            raise
        # Stopped however the process ends but SIGKILL, SIGTERM and SIGHUP included (see safe_exit).
        safe_exit.register(self)

    # --- opening ---

    def _connect(self) -> Any:
        franky = self._franky
        host = self.settings.host
        try:
            return franky.Robot(host)
        except self._errors as error:
            name = type(error).__name__
            self._last_error = f"{name}: {error}"
            if name == "RealtimeException":
                hint = "libfranka needs a PREEMPT_RT kernel and realtime rights for your user (see the FCI docs)"
            elif name == "IncompatibleVersionException":
                hint = "the installed franky's libfranka does not match the robot's system (Panda: libfranka <= 0.9.2)"
            else:
                hint = CONNECT_HINT
            raise DeviceError(f"franka arm: cannot connect to {host}: {name}: {error}", hint=hint) from error

    def _configure(self) -> None:
        franky, robot, settings = self._franky, self._robot, self.settings
        factor = settings.relative_dynamics_factor
        # A robot left in error (a reflex from the last session) rejects configuration: clear it first, if allowed.
        if robot.has_errors:
            state = self._state()
            bits = self._flags(state, "", current=True)
            if not (self._may_auto_recover(bits, state) and self._auto_recover(bits)):
                self._last_error = f"in error at open: {', '.join(bits) or 'unknown'}"
                raise DeviceFaultError(
                    f"franka arm {settings.host}: the robot is in error: {', '.join(bits) or 'unknown'}",
                    bits=bits,
                    hint="clear the error (Desk, or the pilot's buttons after checking the scene), then open again",
                )
        try:
            robot.relative_dynamics_factor = franky.RelativeDynamicsFactor(
                velocity=1.0, acceleration=factor, jerk=factor
            )
            robot.set_collision_behavior(
                [float(settings.lower_torque_threshold_nm)] * 7,
                [float(settings.upper_torque_threshold_nm)] * 7,
                [float(settings.lower_force_threshold_n)] * 6,
                [float(settings.upper_force_threshold_n)] * 6,
            )
        except self._errors as error:
            raise DeviceError(f"franka arm {settings.host}: cannot configure the robot: {error}") from error
        _log.info(
            "franka arm %s open: max %.1f mm/s, dynamics factor %.2f, collision thresholds %g/%g Nm, %g/%g N",
            settings.host,
            settings.max_speed_mm_s,
            factor,
            settings.lower_torque_threshold_nm,
            settings.upper_torque_threshold_nm,
            settings.lower_force_threshold_n,
            settings.upper_force_threshold_n,
        )

    # --- state ---

    def _state(self) -> Any:
        try:
            return self._robot.state
        except self._errors as error:
            _log.warning("franka arm: cannot read the robot state: %s", error)
            return None

    def _ee_pose(self) -> Any:
        pose = self._robot.current_pose
        return getattr(pose, "end_effector_pose", pose)  # franky >= 0.10 returns a RobotPose, older an Affine

    def _z_m(self) -> float:
        return float(np.asarray(self._ee_pose().translation, dtype=float).reshape(-1)[2])

    def _flags(self, state: Any, message: str, *, current: bool = False) -> list[str]:
        """The error flags of a fault: those the message lists, then those the robot state reports."""
        bits = flags_from_message(message)
        if state is not None:
            sources = ("current_errors",) if current else ("last_motion_errors", "current_errors")
            for source in sources:
                errors = getattr(state, source, None)
                for name in ERROR_FLAGS:
                    if errors is not None and bool(getattr(errors, name, False)) and name not in bits:
                        bits.append(name)
            mode = getattr(state, "robot_mode", None)
            if mode is not None and mode == getattr(self._franky.RobotMode, "UserStopped", object()):
                bits.append(USER_STOPPED)
        if "User Stop pressed" in message and USER_STOPPED not in bits:
            bits.append(USER_STOPPED)
        return bits

    def _standing_still(self) -> bool:
        robot = self._robot
        if robot.is_in_control:
            return False
        try:
            linear = np.asarray(robot.current_cartesian_velocity.end_effector_twist.linear, dtype=float)
        except AttributeError:
            return True  # a franky without the velocity read: not in control is all we know
        except self._errors:
            return False
        return float(np.linalg.norm(linear)) < STANDING_STILL_M_S

    def _may_auto_recover(self, bits: list[str], state: Any) -> bool:
        if not self.settings.auto_recover or self._auto_recoveries >= self.settings.max_auto_recoveries:
            return False
        if not bits or not set(bits) <= REFLEX_FLAGS:
            return False
        return self._standing_still()

    def _auto_recover(self, bits: list[str]) -> bool:
        self._auto_recoveries += 1
        _log.warning(
            "franka arm %s: %s; recovering automatically (%d of %d)",
            self.settings.host,
            ", ".join(bits),
            self._auto_recoveries,
            self.settings.max_auto_recoveries,
        )
        try:
            self._robot.recover_from_errors()
        except self._errors as error:
            _log.error("franka arm %s: automatic recovery failed: %s", self.settings.host, error)
            return False
        return not self._robot.has_errors

    # --- faults ---

    def _halt(self) -> None:
        """Make sure no motion runs (after a fault, and at shutdown); errors on the way are logged, not raised."""
        robot = self._robot
        try:
            if robot.is_in_control:
                robot.stop()
                robot.join_motion()
        except self._errors as error:
            _log.warning("franka arm %s: while stopping: %s", self.settings.host, error)

    def _on_motion_error(self, error: BaseException) -> DeviceFaultError:
        """Turn a franky error from a motion into a DeviceFaultError: the arm is stopped, a reflex maybe cleared."""
        message = str(error)
        self._halt()
        state = self._state()
        bits = self._flags(state, message)
        self._faults += 1
        self._target_height_mm = None
        self._last_error = f"{type(error).__name__}: {message}"
        recovered = self._may_auto_recover(bits, state) and self._auto_recover(bits)
        left = self.settings.max_auto_recoveries - self._auto_recoveries
        fault = DeviceFaultError(
            f"franka arm {self.settings.host}: motion stopped by {', '.join(bits) or type(error).__name__}: {message}",
            bits=bits,
            hint=_fault_hint(bits, recovered, left),
        )
        self._fault = None if recovered else fault
        _log.error("%s", fault)
        return fault

    def _poll(self) -> None:
        """Raise the error of the asynchronous motion, if it ended in one, as a DeviceFaultError (once)."""
        if self._closed:
            raise DeviceError(f"franka arm {self.settings.host}: used after shutdown", hint="open the arm again")
        robot = self._robot
        try:
            if hasattr(robot, "poll_motion"):
                robot.poll_motion()
            elif not robot.is_in_control:
                robot.join_motion()
        except self._errors as error:
            raise self._on_motion_error(error) from error

    def _refuse_while_faulted(self) -> None:
        if self._fault is not None:
            raise DeviceFaultError(
                f"franka arm {self.settings.host}: stopped after a fault ({', '.join(self._fault.bits) or 'unknown'}); "
                "moves are refused until recover()",
                bits=self._fault.bits,
                hint=self._fault.hint,
            )

    # --- the Arm interface ---

    def zero_height(self) -> None:
        """Take the end effector's current z as height 0 (call it at the grasp pose, before a trial)."""
        self._poll()
        self._reference_z_m = self._z_m()
        _log.debug("franka arm %s: height reference z = %.4f m", self.settings.host, self._reference_z_m)

    def move_to_height(self, height_mm: float, speed_mm_s: float) -> None:
        """Start a vertical (base-frame z) move to height_mm at min(speed_mm_s, max_speed_mm_s); returns at once."""
        if not math.isfinite(height_mm):
            raise ConfigurationError(f"franka arm: height_mm must be finite, got {height_mm}")
        if not (math.isfinite(speed_mm_s) and speed_mm_s > 0):
            raise ConfigurationError(f"franka arm: speed_mm_s must be positive, got {speed_mm_s}")
        self._poll()
        self._refuse_while_faulted()
        speed = min(float(speed_mm_s), float(self.settings.max_speed_mm_s))
        if speed < speed_mm_s:
            self._speed_caps += 1
            _log.info("franka arm: %.1f mm/s capped at max_speed_mm_s = %.1f", speed_mm_s, speed)
        franky, robot = self._franky, self._robot
        target_z_m = self._reference_z_m + height_mm / 1000.0
        try:
            if robot.is_in_control:  # the limits can be set only while no motion runs
                robot.stop()
                robot.join_motion()
            robot.translation_velocity_limit.set(speed / 1000.0)
            pose = self._ee_pose()
            x_m, y_m, _ = (float(v) for v in np.asarray(pose.translation, dtype=float).reshape(-1)[:3])
            target = franky.Affine([x_m, y_m, target_z_m], np.asarray(pose.quaternion, dtype=float).reshape(-1))
            robot.move(franky.CartesianMotion(target, franky.ReferenceType.Absolute), asynchronous=True)
        except self._errors as error:
            raise self._on_motion_error(error) from error
        self._moves += 1
        self._target_height_mm = float(height_mm)
        self._speed_mm_s = speed

    def stop(self) -> None:
        """Stop moving now and hold the current height (after a fault the arm is already stopped)."""
        self._poll()
        if self._fault is not None:
            return
        robot = self._robot
        try:
            if robot.is_in_control:
                robot.stop()
                robot.join_motion()
        except self._errors as error:
            raise self._on_motion_error(error) from error
        self._target_height_mm = None

    def read_height_mm(self) -> float:
        """The measured height now, relative to the reference (see zero_height)."""
        self._poll()
        return (self._z_m() - self._reference_z_m) * 1000.0

    def read_vertical_force_n(self) -> float | None:
        """The vertical force the robot senses at its end effector, in N upward: minus the z of libfranka's
        estimated external wrench (``O_F_ext_hat_K``: the wrench acting on the stiffness frame, in the base frame,
        so a held object's weight pulls it down, negative z). The estimate has an offset of its own, which the
        collector's tare cancels. None when the robot state cannot be read (the trial is then not weighed)."""
        if self._closed:
            raise DeviceError(f"franka arm {self.settings.host}: used after shutdown", hint="open the arm again")
        state = self._state()
        wrench = getattr(state, "O_F_ext_hat_K", None)
        if wrench is None:
            return None
        return -float(np.asarray(wrench, dtype=float).reshape(-1)[2])

    def recover(self) -> None:
        """Clear the robot's errors after a person has checked the scene (a latched fault, the user stop released)."""
        if self._closed:
            raise DeviceError(f"franka arm {self.settings.host}: used after shutdown", hint="open the arm again")
        robot = self._robot
        try:
            recovered = robot.recover_from_errors()
        except self._errors as error:
            raise DeviceFaultError(
                f"franka arm {self.settings.host}: recovery failed: {error}",
                bits=self._fault.bits if self._fault else [],
                hint="release the user stop, check the scene, or clear the error in Desk",
            ) from error
        if recovered is False or robot.has_errors:
            state = self._state()
            bits = self._flags(state, "", current=True)
            raise DeviceFaultError(
                f"franka arm {self.settings.host}: still in error after recovery: {', '.join(bits) or 'unknown'}",
                bits=bits,
                hint="release the user stop, check the scene, or clear the error in Desk",
            )
        self._fault = None
        _log.info("franka arm %s: recovered", self.settings.host)

    # --- description ---

    def info(self) -> DeviceInfo:
        """The robot's address, speed cap and collision behaviour."""
        settings = self.settings
        return DeviceInfo(
            kind="arm",
            backend="franka",
            model="Franka Emika Panda",
            details={
                "host": settings.host,
                "franky_version": str(getattr(self._franky, "__version__", "unknown")),
                "max_speed_mm_s": f"{settings.max_speed_mm_s:g}",
                "relative_dynamics_factor": f"{settings.relative_dynamics_factor:g}",
                "torque_thresholds_nm": (
                    f"{settings.lower_torque_threshold_nm:g}/{settings.upper_torque_threshold_nm:g}"
                ),
                "force_thresholds_n": f"{settings.lower_force_threshold_n:g}/{settings.upper_force_threshold_n:g}",
                "auto_recover": str(settings.auto_recover).lower(),
            },
        )

    def stats(self) -> dict[str, float | int | str]:
        """Moves, speed caps, faults, automatic recoveries (made and left), the commanded speed, the last error."""
        return {
            "moves": self._moves,
            "speed_caps": self._speed_caps,
            "faults": self._faults,
            "auto_recoveries": self._auto_recoveries,
            "auto_recoveries_left": self.settings.max_auto_recoveries - self._auto_recoveries,
            "speed_mm_s": self._speed_mm_s,
            "faulted": int(self._fault is not None),
            "last_error": self._last_error,
        }

    def shutdown(self) -> None:
        """Stop the arm and disconnect (safe to call twice)."""
        if self._closed:
            return
        self._closed = True
        safe_exit.unregister(self)
        if self._robot is not None:
            self._halt()
        self._robot = None


def open_franka_arm(*, where: str | None = None, **settings: Any) -> FrankaArm:
    """Open the Franka arm from a rig file's settings (see :class:`FrankaArmSettings` for the keys); ``where``
    names their source in an error (a rig file's table)."""
    return FrankaArm(FrankaArmSettings.from_settings(settings, where))
