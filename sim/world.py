"""The PyBullet world of the simulated rig: a table, a floating compliant gripper on a lift carriage, one object.

How the physics is built, and why:

- each finger pad sits on a prismatic joint along x with its motor disabled (velocity control, force 0); a spring
  ``F = K (q_cmd - q) - c q'`` with ``c = 2 sqrt(K m_pad)`` is applied every step, clamped to ``force_limit_n / 2``
  per pad so that no command drives the grasp force past the rig's force limit (like a servo's current ceiling);
- soft contact (contactStiffness, contactDamping) on the pads only; frictionAnchor on the pads and on the object
  (on the pads alone, a 5 g tall box crept down at about 1 mm/s at 1.1 x m g / mu); the pads have friction 1.0 and
  the object its own coefficient (Bullet multiplies the two);
- deterministicOverlappingPairs and a fixed solver iteration count, so a run is bit-identical for a seed;
- the object rests in a stable pose (:attr:`PhysicalObject.lying`): upright, or, when long and thin, on its side
  turned 90 degrees about x with its long axis along y; a lying cylinder gets a little rolling friction, without
  which Bullet sets it rolling on its own.

Frames and units: the table top is the plane z = 0, the grasp closes along x, pad joint positions are the pad
centres' x in metres (Bullet's unit); every public method speaks millimetres, newtons, seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from forcepool.drivers.interfaces import PhysicalObject
from forcepool.drivers.registry import check_force_limit
from forcepool.protocols.errors import ConfigurationError, DeviceError
from forcepool.sim._pybullet import pb
from forcepool.sim.settings import SimSettings

_MM = 1e-3
_SHAPES = ("box", "cylinder", "sphere")
_TABLE_HALF_EXTENTS_M = (0.4, 0.4, 0.02)
_TABLE_RGBA = (0.72, 0.62, 0.48, 1.0)
_PAD_RGBA = (0.15, 0.15, 0.18, 1.0)
# Object orientations (x, y, z, w): upright, and lying on its side, a 90 degree turn about the closing axis x
# (the body's z goes to -y, its y to +z).
_UPRIGHT_ORIENTATION = (0.0, 0.0, 0.0, 1.0)
_LYING_ORIENTATION = (math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))
# The rolling friction (Bullet's, a length in metres; Bullet scales it by the other body's lateral friction) of a
# cylinder lying on its side. Its line contact with the table makes Bullet's solver set it rolling by itself, the
# roll feeding on itself: a 6 mm straw left alone rocked between the open pads at up to 85 rad/s within a second, and
# 18-70 mm cylinders did the same. 0.1 mm of rolling resistance keeps them still; it resists rotation only, and the
# slip threshold of a lying cylinder (1 g to 500 g) stays within 5% of m g / mu, as an upright one's.
_LYING_CYLINDER_ROLLING_FRICTION_M = 1e-4

CARRIAGE_JOINT = 0
LEFT_PAD_JOINT = 1
RIGHT_PAD_JOINT = 2
_ALL_JOINTS = (CARRIAGE_JOINT, LEFT_PAD_JOINT, RIGHT_PAD_JOINT)
_PAD_JOINTS = (LEFT_PAD_JOINT, RIGHT_PAD_JOINT)
_ANY_LINK = -2  # getContactPoints' "no link filter"
_ARM_DEADBAND_M = 2e-6
_SHUT_DOWN = "the simulated rig has been shut down"


Vec3 = tuple[float, float, float]
Quaternion = tuple[float, float, float, float]


@dataclass(frozen=True)
class ScenePose:
    """Where every body of a :class:`SimWorld` is at one instant: enough for a copy of the world, built from the
    same settings, to render the same image (:meth:`SimWorld.scene_pose`, :meth:`SimWorld.show_pose`).

    object: the object on the table (None for none); grasp_height_mm: the pads' centre height at carriage 0;
    gripper_base: the gripper base's position (m) and orientation quaternion (x, y, z, w); joint_positions_m: the
    carriage's and the left and right pads' joint positions (m); object_base: the object's position and
    orientation, None without an object.
    """

    object: PhysicalObject | None
    grasp_height_mm: float
    gripper_base: tuple[Vec3, Quaternion]
    joint_positions_m: tuple[float, float, float]
    object_base: tuple[Vec3, Quaternion] | None


def require_physical(obj: PhysicalObject | None, rig_name: str) -> PhysicalObject:
    """The object a simulated rig builds; None (an object in no catalog) is a ConfigurationError."""
    if obj is None:
        raise ConfigurationError(f"the {rig_name!r} rig is simulated: it builds an object from its catalog entry, and "
                                 "this one is in no catalog")
    return obj


class SimWorld:
    """The PyBullet scene and its actuators; one :meth:`step` advances it by ``settings.time_step_s``.

    The world owns the actuator state (the pad spring targets ramping toward the commanded gap, the carriage's
    motion profile) so that the device backends are thin views onto it. Readings are cached per step: the joint
    states and the object's velocity are read once after each step (and :attr:`time_s`, :attr:`measured_gap_mm`
    and :attr:`measured_height_mm` are plain floats set from them), the contact forces at most once per step.

    :meth:`step` and the readings run at every control step, so they are written for speed: one PyBullet query per
    quantity (a single contact query for both pads), positional arguments where PyBullet takes them, and the
    per-step values kept as plain float attributes rather than recomputed behind properties.
    """

    # The per-step state read from PyBullet (which types nothing): joint positions (m), velocities (m/s), readings.
    _q_carriage: float
    _q_left: float
    _qd_left: float
    _q_right: float
    _qd_right: float
    measured_gap_mm: float
    measured_height_mm: float

    def __init__(self, settings: SimSettings, force_limit_n: float) -> None:
        """Connect a DIRECT PyBullet client and build the table and the gripper (no object yet)."""
        self.settings = settings
        self.force_limit_n = check_force_limit(force_limit_n, "sim world")
        self._client: int | None = pb.connect(pb.DIRECT)
        c = self._client
        pb.resetSimulation(physicsClientId=c)
        pb.setPhysicsEngineParameter(
            fixedTimeStep=settings.time_step_s,
            numSolverIterations=settings.solver_iterations,
            solverResidualThreshold=settings.solver_residual_threshold,
            numSubSteps=0,
            deterministicOverlappingPairs=1,
            physicsClientId=c,
        )
        pb.setGravity(0.0, 0.0, -settings.gravity_m_s2, physicsClientId=c)

        self._dt = settings.time_step_s
        self._k = settings.pad_stiffness_n_per_m
        self._c = 2.0 * math.sqrt(settings.pad_stiffness_n_per_m * settings.pad_mass_kg)
        self._pad_force_cap_n = self.force_limit_n / 2.0
        # The spring force each pad's drive applied in the last step (left, right), N, signed along x (the left pad
        # closes toward +x, the right one toward -x).
        self.pad_drive_forces_n = (0.0, 0.0)
        self._half_thickness_m = settings.pad_thickness_mm * _MM / 2.0
        self._slip_n = settings.slip_window_steps
        self._max_gap_move_mm = settings.gripper_speed_mm_s * settings.time_step_s
        self._arm_max_force_n = settings.arm_max_force_n
        self._arm_accel_m_s2 = settings.arm_accel_mm_s2 * _MM
        self._arm_gain_per_s = settings.arm_position_gain_per_s
        self._pad_thickness_mm = settings.pad_thickness_mm
        self._shape_cache: dict[tuple[str, tuple[float, ...]], int] = {}

        self.table_id = self._build_table()
        self.gripper_id = self._build_gripper()
        self.object_id: int | None = None
        self.object: PhysicalObject | None = None
        self.grasp_height_mm = 0.0
        self.step_count = 0
        self.time_s = 0.0  # simulated seconds since the world was built: steps times the time step
        self._reset_actuators()

    # ----------------------------------------------------------------------------------------------- building
    def _build_table(self) -> int:
        c = self._client
        he = _TABLE_HALF_EXTENTS_M
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=he, physicsClientId=c)
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=he, rgbaColor=_TABLE_RGBA, physicsClientId=c)
        table = pb.createMultiBody(
            baseMass=0.0, baseCollisionShapeIndex=col, baseVisualShapeIndex=vis,
            basePosition=(0.0, 0.0, -he[2]), physicsClientId=c,
        )
        pb.changeDynamics(table, -1, lateralFriction=self.settings.table_friction, restitution=0.0,
                          physicsClientId=c)
        return int(table)

    def _build_gripper(self) -> int:
        s, c = self.settings, self._client
        pad_he = (s.pad_thickness_mm * _MM / 2, s.pad_depth_mm * _MM / 2, s.pad_height_mm * _MM / 2)
        pad_col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=pad_he, physicsClientId=c)
        pad_vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=pad_he, rgbaColor=_PAD_RGBA, physicsClientId=c)
        # The carriage has a collision shape only so that Bullet gives it a sensible inertia; it collides with
        # nothing (its filter mask is cleared below) and is invisible, so it neither hits tall objects nor hides
        # the object from the wrist camera.
        carriage_col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=(0.03, 0.03, 0.01), physicsClientId=c)
        open_q = self._pad_q_for_gap(s.open_gap_mm)
        gripper = pb.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=-1,
            baseVisualShapeIndex=-1,
            basePosition=(0.0, 0.0, 0.1),
            linkMasses=[s.carriage_mass_kg, s.pad_mass_kg, s.pad_mass_kg],
            linkCollisionShapeIndices=[carriage_col, pad_col, pad_col],
            linkVisualShapeIndices=[-1, pad_vis, pad_vis],
            linkPositions=[(0.0, 0.0, 0.0)] * 3,
            linkOrientations=[(0.0, 0.0, 0.0, 1.0)] * 3,
            linkInertialFramePositions=[(0.0, 0.0, 0.0)] * 3,
            linkInertialFrameOrientations=[(0.0, 0.0, 0.0, 1.0)] * 3,
            linkParentIndices=[0, 1, 1],
            linkJointTypes=[pb.JOINT_PRISMATIC] * 3,
            linkJointAxis=[(0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (1.0, 0.0, 0.0)],
            useMaximalCoordinates=False,
            physicsClientId=c,
        )
        pb.setCollisionFilterGroupMask(gripper, CARRIAGE_JOINT, 0, 0, physicsClientId=c)
        # A link without a visual shape is drawn from its collision shape (a white 60 mm box that hid an object lying
        # lower than the carriage's top, such as a straw on its side); a fully transparent colour hides it.
        pb.changeVisualShape(gripper, CARRIAGE_JOINT, rgbaColor=(1.0, 1.0, 1.0, 0.0), physicsClientId=c)
        for link in _ALL_JOINTS:
            pb.changeDynamics(gripper, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0,
                              physicsClientId=c)
        for pad in _PAD_JOINTS:
            pb.changeDynamics(
                gripper, pad,
                lateralFriction=s.pad_friction,
                spinningFriction=s.pad_spinning_friction_m,
                contactStiffness=s.pad_contact_stiffness,
                contactDamping=s.pad_contact_damping,
                frictionAnchor=1,
                restitution=0.0,
                physicsClientId=c,
            )
            # The pads may reach below the table top for short objects; they touch only the object.
            pb.setCollisionFilterPair(self.table_id, gripper, -1, pad, 0, physicsClientId=c)
        pb.resetJointState(gripper, LEFT_PAD_JOINT, open_q[0], physicsClientId=c)
        pb.resetJointState(gripper, RIGHT_PAD_JOINT, open_q[1], physicsClientId=c)
        return int(gripper)

    def _object_shapes(self, obj: PhysicalObject) -> tuple[int, int, float, tuple[float, float, float, float]]:
        """Collision shape, visual shape, the height of its centre above the table (m) and the body's orientation.

        The shapes are built upright (Bullet's box and cylinder have their z along the body's z); a lying object
        (:attr:`PhysicalObject.lying`) gets the orientation of a 90 degree turn about x, which lays its z along y and
        its y vertical, so its centre sits at half its resting height (:attr:`PhysicalObject.height_mm`).
        """
        c = self._client
        size_m = tuple(v * _MM for v in obj.size_mm)
        key = (obj.shape, size_m)
        if obj.shape == "box":
            he = (size_m[0] / 2, size_m[1] / 2, size_m[2] / 2)
            col_args: dict[str, Any] = {"halfExtents": he}
            vis_args: dict[str, Any] = {"halfExtents": he}
            geom = pb.GEOM_BOX
        elif obj.shape == "cylinder":
            col_args = {"radius": size_m[0] / 2, "height": size_m[1]}
            vis_args = {"radius": size_m[0] / 2, "length": size_m[1]}
            geom = pb.GEOM_CYLINDER
        else:
            col_args = {"radius": size_m[0] / 2}
            vis_args = {"radius": size_m[0] / 2}
            geom = pb.GEOM_SPHERE
        centre_z = obj.height_mm * _MM / 2.0
        orientation = _LYING_ORIENTATION if obj.lying else _UPRIGHT_ORIENTATION
        if key not in self._shape_cache:
            self._shape_cache[key] = pb.createCollisionShape(geom, physicsClientId=c, **col_args)
        vis = pb.createVisualShape(geom, rgbaColor=obj.rgba, physicsClientId=c, **vis_args)
        return self._shape_cache[key], vis, centre_z, orientation

    @staticmethod
    def _check_object(obj: PhysicalObject, open_gap_mm: float) -> None:
        expected = {"box": 3, "cylinder": 2, "sphere": 1}
        if obj.shape not in _SHAPES:
            raise ConfigurationError(f"object {obj.object_id!r}: shape {obj.shape!r} is not one of {_SHAPES}")
        if len(obj.size_mm) != expected[obj.shape] or not all(v > 0 for v in obj.size_mm):
            raise ConfigurationError(
                f"object {obj.object_id!r}: a {obj.shape} needs {expected[obj.shape]} positive size_mm values, "
                f"got {obj.size_mm}"
            )
        if not obj.mass_g > 0:
            raise ConfigurationError(f"object {obj.object_id!r}: mass_g must be positive, got {obj.mass_g}")
        if not obj.friction > 0:
            raise ConfigurationError(f"object {obj.object_id!r}: friction must be positive, got {obj.friction}")
        if obj.grasp_width_mm >= open_gap_mm - 2.0:
            raise ConfigurationError(
                f"object {obj.object_id!r} is {obj.grasp_width_mm} mm wide; the open gripper spans only "
                f"{open_gap_mm} mm"
            )

    # ----------------------------------------------------------------------------------------------- trials
    def place_object(self, obj: PhysicalObject) -> None:
        """Reset the scene for a new trial with ``obj`` resting on the table centred between the open pads.

        The object rests in its stable pose: upright, or on its side when it is long and thin
        (:attr:`PhysicalObject.lying`: turned 90 degrees about x, its long axis along y). The pads are opened, the
        carriage is at height 0, and the pads' vertical centre is at the grasp height: half the object's resting
        height (:attr:`PhysicalObject.height_mm`), but no higher than ``settings.grasp_height_max_mm``. The sim
        clock keeps running.
        """
        s, c = self.settings, self._client
        self._check_object(obj, s.open_gap_mm)
        if self.object_id is not None:
            pb.removeBody(self.object_id, physicsClientId=c)
            self.object_id = None
        self.grasp_height_mm = min(obj.height_mm / 2.0, s.grasp_height_max_mm)
        pb.resetBasePositionAndOrientation(
            self.gripper_id, (0.0, 0.0, self.grasp_height_mm * _MM), (0.0, 0.0, 0.0, 1.0), physicsClientId=c
        )
        col, vis, centre_z, orientation = self._object_shapes(obj)
        body = pb.createMultiBody(
            baseMass=obj.mass_g * 1e-3, baseCollisionShapeIndex=col, baseVisualShapeIndex=vis,
            basePosition=(0.0, 0.0, centre_z), baseOrientation=orientation, physicsClientId=c,
        )
        rolling_friction_m = _LYING_CYLINDER_ROLLING_FRICTION_M if obj.lying and obj.shape == "cylinder" else 0.0
        pb.changeDynamics(
            body, -1, lateralFriction=obj.friction, restitution=0.0, linearDamping=0.0, angularDamping=0.0,
            rollingFriction=rolling_friction_m, spinningFriction=0.0, frictionAnchor=1, physicsClientId=c,
        )
        self.object_id = body
        self.object = obj
        self._reset_actuators()

    def _reset_actuators(self) -> None:
        """Open the pads, put the carriage at 0 and (re)set every motor: restoring a state does not restore them."""
        s, c, g = self.settings, self._client, self.gripper_id
        open_q = self._pad_q_for_gap(s.open_gap_mm)
        pb.resetJointState(g, CARRIAGE_JOINT, 0.0, 0.0, physicsClientId=c)
        pb.resetJointState(g, LEFT_PAD_JOINT, open_q[0], 0.0, physicsClientId=c)
        pb.resetJointState(g, RIGHT_PAD_JOINT, open_q[1], 0.0, physicsClientId=c)
        pb.setJointMotorControlArray(g, _PAD_JOINTS, pb.VELOCITY_CONTROL, targetVelocities=[0.0, 0.0],
                                     forces=[0.0, 0.0], physicsClientId=c)
        pb.setJointMotorControl2(g, CARRIAGE_JOINT, pb.VELOCITY_CONTROL, targetVelocity=0.0,
                                 force=s.arm_max_force_n, physicsClientId=c)
        self._gap_goal_mm = s.open_gap_mm
        self._gap_target_mm = s.open_gap_mm
        self._q_right_cmd_m = self._pad_q_cmd_m(s.open_gap_mm)
        self._arm_goal_m: float | None = None
        self._arm_speed_m_s = 0.0
        self._arm_ref_m = 0.0
        self._arm_ref_vel_m_s = 0.0
        self._arm_cmd_vel_m_s: float | None = 0.0
        self._rel_speeds = [0.0] * self._slip_n
        self._rel_index = 0
        self._contacts_step = -1
        self._pad_forces = (0.0, 0.0)
        self._refresh()

    # ----------------------------------------------------------------------------------------------- actuators
    def _pad_q_for_gap(self, gap_mm: float) -> tuple[float, float]:
        half = gap_mm * _MM / 2.0 + self.settings.pad_thickness_mm * _MM / 2.0
        return -half, half

    def _pad_q_cmd_m(self, target_gap_mm: float) -> float:
        """The right pad's spring anchor for a target gap (the left one's is its negative)."""
        return target_gap_mm * 0.5e-3 + self._half_thickness_m

    def set_pad_force_cap_n(self, cap_n: float) -> None:
        """Cap each pad's spring force at ``cap_n`` N (like a servo's goal current), never above force_limit_n / 2.

        0 makes the pads limp, like servos with their torque off.
        """
        self._pad_force_cap_n = min(max(float(cap_n), 0.0), self.force_limit_n / 2.0)

    def command_gap_mm(self, gap_mm: float) -> None:
        """Set the gap the pad spring targets ramp toward at ``gripper_speed_mm_s`` (clamped to the gripper range)."""
        s = self.settings
        self._gap_goal_mm = min(max(float(gap_mm), s.min_gap_mm), s.open_gap_mm)

    @property
    def gap_goal_mm(self) -> float:
        """The last commanded gap (after clamping to the gripper's range)."""
        return self._gap_goal_mm

    @property
    def gap_target_mm(self) -> float:
        """Where the pad springs are anchored now: the commanded gap, reached at the gripper speed."""
        return self._gap_target_mm

    def move_carriage(self, height_mm: float, speed_mm_s: float) -> None:
        """Start moving the carriage to ``height_mm`` (relative to the grasp pose) at up to ``speed_mm_s``."""
        if not speed_mm_s > 0:
            raise ConfigurationError(f"speed_mm_s must be positive, got {speed_mm_s}")
        self._arm_goal_m = float(height_mm) * _MM
        self._arm_speed_m_s = min(float(speed_mm_s), self.settings.arm_max_speed_mm_s) * _MM

    def stop_carriage(self) -> None:
        """Stop the carriage now and hold the height it has reached."""
        self._arm_goal_m = None
        self._arm_ref_m = self._q_carriage
        self._arm_ref_vel_m_s = 0.0
        self._arm_cmd_vel_m_s = None  # force the hold command out on the next step

    def _advance_arm_reference(self) -> float:
        """Advance the carriage's motion profile by one step; the velocity command for the carriage motor."""
        dt = self._dt
        goal = self._arm_goal_m
        if goal is not None:
            accel = self._arm_accel_m_s2
            dist = goal - self._arm_ref_m
            wanted = math.copysign(min(self._arm_speed_m_s, math.sqrt(2.0 * accel * abs(dist))), dist)
            dv = accel * dt
            vel = self._arm_ref_vel_m_s
            vel = min(max(wanted, vel - dv), vel + dv)
            step = vel * dt
            if abs(step) >= abs(dist) or (abs(dist) < 1e-7 and abs(vel) <= dv):
                self._arm_ref_m = goal
                self._arm_ref_vel_m_s = 0.0
                self._arm_goal_m = None
            else:
                self._arm_ref_m += step
                self._arm_ref_vel_m_s = vel
        error_m = self._arm_ref_m - self._q_carriage
        if abs(error_m) <= _ARM_DEADBAND_M:
            # The velocity motor tracks well; skipping sub-micrometre corrections keeps the command constant at
            # cruise speed and at rest, so it need not be re-sent every step.
            return self._arm_ref_vel_m_s
        return self._arm_ref_vel_m_s + self._arm_gain_per_s * error_m

    # ----------------------------------------------------------------------------------------------- stepping
    def step(self) -> None:
        """Ramp the pad targets, apply the pad springs and the carriage command, and step the physics once.

        Raises DeviceError once the world is closed: every control step comes through here, so this is where a
        shut-down rig is caught (the per-step readings do not check again).
        """
        c = self._client
        if c is None:
            raise DeviceError(_SHUT_DOWN)
        g = self.gripper_id
        # Pad spring targets move toward the commanded gap at the gripper's speed.
        goal = self._gap_goal_mm
        target = self._gap_target_mm
        if target != goal:
            max_move = self._max_gap_move_mm
            diff = goal - target
            if diff > max_move:
                target += max_move
            elif diff < -max_move:
                target -= max_move
            else:
                target = goal
            self._gap_target_mm = target
            self._q_right_cmd_m = self._pad_q_cmd_m(target)
        q_right_cmd = self._q_right_cmd_m
        k, damp, cap = self._k, self._c, self._pad_force_cap_n
        f_left = k * (-q_right_cmd - self._q_left) - damp * self._qd_left
        f_right = k * (q_right_cmd - self._q_right) - damp * self._qd_right
        f_left = cap if f_left > cap else (-cap if f_left < -cap else f_left)
        f_right = cap if f_right > cap else (-cap if f_right < -cap else f_right)
        # Bullet clears joint torques after every step, so the springs must be applied every step.
        forces_n = self.pad_drive_forces_n = (f_left, f_right)
        pb.setJointMotorControlArray(g, _PAD_JOINTS, pb.TORQUE_CONTROL, forces=forces_n, physicsClientId=c)
        if self._arm_goal_m is not None or self._arm_ref_vel_m_s != 0.0 or self._arm_cmd_vel_m_s != 0.0 \
                or abs(self._arm_ref_m - self._q_carriage) > _ARM_DEADBAND_M:
            vel_cmd = self._advance_arm_reference()
            if vel_cmd != self._arm_cmd_vel_m_s:
                pb.setJointMotorControl2(g, CARRIAGE_JOINT, pb.VELOCITY_CONTROL, targetVelocity=vel_cmd,
                                         force=self._arm_max_force_n, physicsClientId=c)
                self._arm_cmd_vel_m_s = vel_cmd
        pb.stepSimulation(c)
        self.step_count += 1
        self.time_s = self.step_count * self._dt
        self._refresh()

    def _refresh(self) -> None:
        """Read the joint states and the object's velocity once; note the relative vertical speed for slip."""
        c = self._client
        carriage, left, right = pb.getJointStates(self.gripper_id, _ALL_JOINTS, c)
        self._q_carriage, carriage_vel = carriage[0], carriage[1]
        self._q_left, self._qd_left = left[0], left[1]
        self._q_right, self._qd_right = right[0], right[1]
        self.measured_gap_mm = (self._q_right - self._q_left) * 1e3 - self._pad_thickness_mm
        self.measured_height_mm = self._q_carriage * 1e3
        if self.object_id is not None:
            vz = pb.getBaseVelocity(self.object_id, c)[0][2]
            rel = (vz - carriage_vel) * 1e3
        else:
            rel = 0.0
        i = self._rel_index
        self._rel_speeds[i] = rel
        self._rel_index = i + 1 if i + 1 < self._slip_n else 0

    # ----------------------------------------------------------------------------------------------- readings
    def gap_mm(self) -> float:
        """The measured distance between the pad faces now (also :attr:`measured_gap_mm`)."""
        return self.measured_gap_mm

    def carriage_height_mm(self) -> float:
        """The measured carriage height now, relative to the grasp pose (also :attr:`measured_height_mm`)."""
        return self.measured_height_mm

    def pad_forces_n(self) -> tuple[float, float]:
        """The contact normal force between each pad (left, right) and the object, noise-free, cached per step.

        Raises DeviceError when the world is closed and this step's forces were not read yet.
        """
        step = self.step_count
        if self._contacts_step != step:
            if self._client is None:
                raise DeviceError(_SHUT_DOWN)
            if self.object_id is None:
                self._pad_forces = (0.0, 0.0)
            else:
                # One query for both pads, split by the pad's link; index 3 is the gripper's link, 9 the normal
                # force. The points come in the same order as with a per-link query and are added in that order,
                # so the sums are bit-identical to summing each pad's own query.
                left = right = 0.0
                for point in pb.getContactPoints(self.gripper_id, self.object_id, _ANY_LINK, _ANY_LINK,
                                                 self._client):
                    if point[3] == LEFT_PAD_JOINT:
                        left += point[9]
                    else:
                        right += point[9]
                self._pad_forces = (left, right)
            self._contacts_step = step
        return self._pad_forces

    def carriage_force_n(self) -> float:
        """The force the carriage's lifting motor applied in the last step (N, upward positive): the weight of the
        carriage, the pads and whatever they hold, plus whatever force accelerates them. Queried when asked (twice a
        trial), not every step. Raises DeviceError when the world is closed."""
        if self._client is None:
            raise DeviceError(_SHUT_DOWN)
        return float(pb.getJointState(self.gripper_id, CARRIAGE_JOINT, physicsClientId=self._client)[3])

    def relative_speed_mm_s(self) -> float:
        """How fast the object slides along the pads: its vertical displacement relative to them over the slip
        window, divided by the window (mm/s, unsigned).

        The signed velocities are averaged before the magnitude is taken, so an object that rocks in the grasp
        (a cylinder's base leaving the table jolts it) is not a slip; one that slides is, at its sliding speed.
        """
        return abs(sum(self._rel_speeds)) / self._slip_n

    def object_position_mm(self) -> tuple[float, float, float]:
        """The object's centre now (x, y, z above the table top); zeros when there is no object."""
        if self.object_id is None:
            return (0.0, 0.0, 0.0)
        pos = pb.getBasePositionAndOrientation(self.object_id, physicsClientId=self._client)[0]
        return (pos[0] * 1e3, pos[1] * 1e3, pos[2] * 1e3)

    def scene_pose(self) -> ScenePose:
        """What the scene looks like now, for a copy of the world to draw the same picture (see :meth:`show_pose`)."""
        c = self._client
        if c is None:
            raise DeviceError(_SHUT_DOWN)
        gripper_pos, gripper_orn = pb.getBasePositionAndOrientation(self.gripper_id, physicsClientId=c)
        object_pose = None
        if self.object_id is not None:
            object_pose = pb.getBasePositionAndOrientation(self.object_id, physicsClientId=c)
        return ScenePose(self.object, self.grasp_height_mm, (tuple(gripper_pos), tuple(gripper_orn)),
                         (self._q_carriage, self._q_left, self._q_right),
                         None if object_pose is None else (tuple(object_pose[0]), tuple(object_pose[1])))

    def show_pose(self, pose: ScenePose) -> None:
        """Put the bodies where ``pose`` says (placing its object first if this world has another one), at rest.

        For a world that only draws (the render process of forcepool.sim.render_process): velocities are zeroed
        and the actuators are left as they are, so this world must not be stepped afterwards.
        """
        c = self._client
        if c is None:
            raise DeviceError(_SHUT_DOWN)
        if pose.object is not None and (pose.object != self.object or self.object_id is None):
            self.place_object(pose.object)
        self.grasp_height_mm = pose.grasp_height_mm
        pb.resetBasePositionAndOrientation(self.gripper_id, *pose.gripper_base, physicsClientId=c)
        for joint, q_m in zip(_ALL_JOINTS, pose.joint_positions_m, strict=True):
            pb.resetJointState(self.gripper_id, joint, q_m, 0.0, physicsClientId=c)
        if pose.object_base is not None and self.object_id is not None:
            pb.resetBasePositionAndOrientation(self.object_id, *pose.object_base, physicsClientId=c)
        self._refresh()

    def render(self) -> np.ndarray:
        """A top-down RGB image from the wrist camera above the pads, (height, width, 3) uint8."""
        s, c = self.settings, self._client
        pad_z_m = (self.grasp_height_mm + self.carriage_height_mm()) * _MM
        eye = (0.0, 0.0, pad_z_m + s.camera_height_above_pads_mm * _MM)
        view = pb.computeViewMatrix(eye, (0.0, 0.0, pad_z_m - 1.0), (0.0, 1.0, 0.0), physicsClientId=c)
        proj = pb.computeProjectionMatrixFOV(
            s.camera_fov_deg, s.camera_width_px / s.camera_height_px, s.camera_near_mm * _MM,
            s.camera_far_mm * _MM, physicsClientId=c,
        )
        _, _, rgba, _, _ = pb.getCameraImage(
            s.camera_width_px, s.camera_height_px, view, proj, renderer=pb.ER_TINY_RENDERER,
            flags=pb.ER_NO_SEGMENTATION_MASK, physicsClientId=c,
        )
        image = np.asarray(rgba, dtype=np.uint8).reshape(s.camera_height_px, s.camera_width_px, 4)
        return np.ascontiguousarray(image[:, :, :3])

    # ----------------------------------------------------------------------------------------------- teardown
    @property
    def client_id(self) -> int:
        """The PyBullet physics client id, for tools that talk to the world directly (benchmarks, debugging)."""
        if self._client is None:
            raise ConfigurationError("the simulated world is closed")
        return self._client

    @property
    def connected(self) -> bool:
        """Whether the PyBullet client is still connected."""
        return self._client is not None

    def close(self) -> None:
        """Disconnect PyBullet. Safe to call more than once."""
        if self._client is not None:
            try:
                pb.disconnect(physicsClientId=self._client)
            finally:
                self._client = None
