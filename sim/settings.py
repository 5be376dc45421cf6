"""Every knob of the simulated rig, with its default, in one frozen dataclass.

Units live in the names: ``_s`` seconds, ``_mm`` millimetres, ``_n`` newtons, ``_kg`` kilograms, ``_n_per_m``
newtons per metre, ``_mm_s`` millimetres per second, ``_px`` pixels, ``_deg`` degrees.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from forcepool.protocols.errors import ConfigurationError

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


@dataclass(frozen=True)
class SimSettings:
    """The physics, actuator, sensor and camera settings of the simulated rig.

    pad_stiffness_n_per_m is the spring K of each compliant finger. With the soft pad contact in series
    (contact_stiffness), the default makes a 2 mm tightening of the commanded inter-finger gap (1 mm per pad) raise
    the grasp force, the sum of both fingers' normal forces, by about 0.25 N; this was measured, not derived, because
    Bullet's soft contact spreads its stiffness over the contact points.
    """

    # Physics.
    time_step_s: float = 1.0 / 500.0
    solver_iterations: int = 50
    # Bullet stops iterating once the constraint residual is below this. 1e-6 saves about 10 us a step over
    # Bullet's default of 1e-7 and keeps every physics test; 1e-5 already lets light objects creep at 1.1 x m g / mu.
    solver_residual_threshold: float = 1e-8
    gravity_m_s2: float = 9.81

    # Compliant finger pads.
    pad_stiffness_n_per_m: float = 128.0
    pad_mass_kg: float = 0.05
    pad_contact_stiffness: float = 2000.0
    pad_contact_damping: float = 5.0
    pad_friction: float = 1.0
    # Torsional friction of the pad's contact patch (Bullet's spinningFriction, a length; Bullet scales it by the
    # object's friction, so 0.02 m gives the torque of a ~30 mm patch). Without it a cylinder held on one line of
    # contact pivots about the closing axis as its rim leaves the table, and a squat one (67 x 63 mm, mu 0.18) held
    # only 7 % above m g / mu; with it every shape holds within 0.4 % of m g / mu.
    pad_spinning_friction_m: float = 0.02
    pad_thickness_mm: float = 10.0
    pad_depth_mm: float = 30.0
    pad_height_mm: float = 30.0

    # Gripper.
    open_gap_mm: float = 104.0
    # The pads' spring targets may cross (a negative gap): that is how the compliant fingers squeeze harder than
    # their contact position allows. At about 0.125 N of grasp force per mm, 10 N needs 80 mm past contact.
    min_gap_mm: float = -100.0
    # About what an XM430 at LEGATO's profile velocity gives at the fingertips.
    gripper_speed_mm_s: float = 100.0

    # Arm (the lift carriage).
    arm_accel_mm_s2: float = 100.0
    arm_max_speed_mm_s: float = 100.0
    arm_max_force_n: float = 2000.0
    carriage_mass_kg: float = 0.5
    arm_position_gain_per_s: float = 20.0

    # Scene.
    table_friction: float = 0.5
    grasp_height_max_mm: float = 60.0

    # Tactile sensing.
    force_noise_n: float = 0.01
    slip_speed_threshold_mm_s: float = 1.0
    slip_window_s: float = 0.02

    # Wrist camera.
    camera_width_px: int = 640
    camera_height_px: int = 480
    camera_fov_deg: float = 60.0
    camera_height_above_pads_mm: float = 250.0
    camera_near_mm: float = 10.0
    camera_far_mm: float = 2000.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            wanted = int if f.type in (int, "int") else float
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or (
                    wanted is int and not isinstance(value, int)):
                raise ConfigurationError(
                    f"invalid sim settings: {f.name} must be a finite {'whole number' if wanted is int else 'number'}"
                    f", got {value!r}"
                )
        problems = []
        for name, (low, high, low_included) in SETTING_RANGES.items():
            value = getattr(self, name)
            if not ((value >= low if low_included else value > low) and value <= high):
                problems.append(f"{name} must be in {'[' if low_included else '('}{low:g}, {high:g}], got {value!r}")
        if self.min_gap_mm >= self.open_gap_mm:
            problems.append(f"min_gap_mm ({self.min_gap_mm}) must be below open_gap_mm ({self.open_gap_mm})")
        if self.camera_near_mm >= self.camera_far_mm:
            problems.append(f"camera_near_mm ({self.camera_near_mm}) must be below camera_far_mm "
                            f"({self.camera_far_mm})")
        if problems:
            raise ConfigurationError("invalid sim settings: " + "; ".join(problems))

    @classmethod
    def from_overrides(cls, **overrides: Any) -> "SimSettings":
        """The defaults with the given fields replaced; an unknown field is a ConfigurationError naming it."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ConfigurationError(
                f"unknown sim setting(s): {', '.join(unknown)}; known settings: {', '.join(sorted(known))}"
            )
        return cls(**overrides)

    @property
    def slip_window_steps(self) -> int:
        """How many physics steps the slip detector averages over (at least 1)."""
        return max(1, round(self.slip_window_s / self.time_step_s))
