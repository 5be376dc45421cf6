"""Every knob of the simulated rig, with its default and its physical range, in one frozen settings model.

Units live in the names: ``_s`` seconds, ``_mm`` millimetres, ``_n`` newtons, ``_kg`` kilograms, ``_n_per_m``
newtons per metre, ``_mm_s`` millimetres per second, ``_px`` pixels, ``_deg`` degrees.
"""

from __future__ import annotations

from typing import Any, ClassVar

from pydantic import model_validator

from forcepool.protocols.validation import SettingsModel, in_range

#: The physical range of every setting: (low, high, whether low itself is allowed). They keep the simulation
#: meaningful (a time step of 1e-300 s would need 1e300 steps a second) and the numbers PyBullet takes in range.
SETTING_RANGES: dict[str, tuple[float, float, bool]] = {
    "time_step_s": (1e-4, 0.02, True),
    "solver_iterations": (1, 1000, True),
    "solver_residual_threshold": (0.0, 1e-2, True),
    "gravity_m_s2": (0.0, 50.0, True),
    "pad_stiffness_n_per_m": (0.0, 1e6, False),
    "pad_mass_kg": (0.0, 10.0, False),
    "pad_contact_stiffness": (0.0, 1e7, False),
    "pad_contact_damping": (0.0, 1e5, True),
    "pad_friction": (0.0, 10.0, True),
    "pad_spinning_friction_m": (0.0, 1.0, True),
    "pad_thickness_mm": (0.0, 200.0, False),
    "pad_depth_mm": (0.0, 200.0, False),
    "pad_height_mm": (0.0, 200.0, False),
    "open_gap_mm": (0.0, 500.0, False),
    "min_gap_mm": (-1000.0, 500.0, True),
    "gripper_speed_mm_s": (0.0, 2000.0, False),
    "arm_accel_mm_s2": (0.0, 1e5, False),
    "arm_max_speed_mm_s": (0.0, 2000.0, False),
    "arm_max_force_n": (0.0, 1e5, False),
    "carriage_mass_kg": (0.0, 100.0, False),
    "arm_position_gain_per_s": (0.0, 1000.0, True),
    "table_friction": (0.0, 10.0, True),
    "grasp_height_max_mm": (0.0, 500.0, True),
    "force_noise_n": (0.0, 10.0, True),
    "slip_speed_threshold_mm_s": (0.0, 1000.0, True),
    "slip_window_s": (0.0, 5.0, False),
    "camera_width_px": (1, 4096, True),
    "camera_height_px": (1, 4096, True),
    "camera_fov_deg": (0.0, 179.0, False),
    "camera_height_above_pads_mm": (0.0, 5000.0, False),
    "camera_near_mm": (0.0, 1e4, False),
    "camera_far_mm": (0.0, 1e5, False),
}


def _ranged(name: str, default: float) -> Any:
    """The field of setting ``name``: its default, and its range from SETTING_RANGES (the one place they live)."""
    return in_range(default, SETTING_RANGES[name])


class SimSettings(SettingsModel):
    """The physics, actuator, sensor and camera settings of the simulated rig.

    pad_stiffness_n_per_m is the spring K of each compliant finger. With the soft pad contact in series
    (contact_stiffness), the default makes a 2 mm tightening of the commanded inter-finger gap (1 mm per pad) raise
    the grasp force, the sum of both fingers' normal forces, by about 0.25 N; this was measured, not derived, because
    Bullet's soft contact spreads its stiffness over the contact points.
    """

    what: ClassVar[str] = "sim settings"

    # Physics.
    time_step_s: float = _ranged("time_step_s", 1.0 / 500.0)
    solver_iterations: int = _ranged("solver_iterations", 50)
    # Bullet stops iterating once the constraint residual is below this. 1e-6 saves about 10 us a step over
    # Bullet's default of 1e-7 and keeps every physics test; 1e-5 already lets light objects creep at 1.1 x m g / mu.
    solver_residual_threshold: float = _ranged("solver_residual_threshold", 1e-8)
    gravity_m_s2: float = _ranged("gravity_m_s2", 9.81)

    # Compliant finger pads.
    pad_stiffness_n_per_m: float = _ranged("pad_stiffness_n_per_m", 128.0)
    pad_mass_kg: float = _ranged("pad_mass_kg", 0.05)
    pad_contact_stiffness: float = _ranged("pad_contact_stiffness", 2000.0)
    pad_contact_damping: float = _ranged("pad_contact_damping", 5.0)
    pad_friction: float = _ranged("pad_friction", 1.0)
    # Torsional friction of the pad's contact patch (Bullet's spinningFriction, a length; Bullet scales it by the
    # object's friction, so 0.02 m gives the torque of a ~30 mm patch). Without it a cylinder held on one line of
    # contact pivots about the closing axis as its rim leaves the table, and a squat one (67 x 63 mm, mu 0.18) held
    # only 7 % above m g / mu; with it every shape holds within 0.4 % of m g / mu.
    pad_spinning_friction_m: float = _ranged("pad_spinning_friction_m", 0.02)
    pad_thickness_mm: float = _ranged("pad_thickness_mm", 10.0)
    pad_depth_mm: float = _ranged("pad_depth_mm", 30.0)
    pad_height_mm: float = _ranged("pad_height_mm", 30.0)

    # Gripper.
    open_gap_mm: float = _ranged("open_gap_mm", 104.0)
    # The pads' spring targets may cross (a negative gap): that is how the compliant fingers squeeze harder than
    # their contact position allows. At about 0.125 N of grasp force per mm, 10 N needs 80 mm past contact.
    min_gap_mm: float = _ranged("min_gap_mm", -100.0)
    # About what an XM430 at LEGATO's profile velocity gives at the fingertips.
    gripper_speed_mm_s: float = _ranged("gripper_speed_mm_s", 100.0)

    # Arm (the lift carriage).
    arm_accel_mm_s2: float = _ranged("arm_accel_mm_s2", 100.0)
    arm_max_speed_mm_s: float = _ranged("arm_max_speed_mm_s", 100.0)
    arm_max_force_n: float = _ranged("arm_max_force_n", 2000.0)
    carriage_mass_kg: float = _ranged("carriage_mass_kg", 0.5)
    arm_position_gain_per_s: float = _ranged("arm_position_gain_per_s", 20.0)

    # Scene.
    table_friction: float = _ranged("table_friction", 0.5)
    grasp_height_max_mm: float = _ranged("grasp_height_max_mm", 60.0)

    # Tactile sensing.
    force_noise_n: float = _ranged("force_noise_n", 0.01)
    slip_speed_threshold_mm_s: float = _ranged("slip_speed_threshold_mm_s", 1.0)
    slip_window_s: float = _ranged("slip_window_s", 0.02)

    # Wrist camera.
    camera_width_px: int = _ranged("camera_width_px", 640)
    camera_height_px: int = _ranged("camera_height_px", 480)
    camera_fov_deg: float = _ranged("camera_fov_deg", 60.0)
    camera_height_above_pads_mm: float = _ranged("camera_height_above_pads_mm", 250.0)
    camera_near_mm: float = _ranged("camera_near_mm", 10.0)
    camera_far_mm: float = _ranged("camera_far_mm", 2000.0)

    @model_validator(mode="after")
    def _check_pairs(self) -> SimSettings:
        if self.min_gap_mm >= self.open_gap_mm:
            raise ValueError(f"min_gap_mm = {self.min_gap_mm}: must be below open_gap_mm ({self.open_gap_mm})")
        if self.camera_near_mm >= self.camera_far_mm:
            raise ValueError(f"camera_near_mm = {self.camera_near_mm}: must be below camera_far_mm "
                             f"({self.camera_far_mm})")
        return self

    @property
    def slip_window_steps(self) -> int:
        """How many physics steps the slip detector averages over (at least 1)."""
        return max(1, round(self.slip_window_s / self.time_step_s))
