"""The simulation backends of the device interfaces: thin views onto one :class:`~forcepool.sim.world.SimWorld`.

Each backend turns the interface's millimetres, newtons and seconds into calls on the world; the world owns the
actuator state and caches its per-step readings, so reading every device every step costs little.

A shut-down rig is a DeviceError: commands, zeroing and captures check, and every control step goes through
``SimClock.tick``, which raises. The per-step readings do not check: the gap, the height, the time and a tactile
sample already taken are values cached by the last step, and a tactile sample not taken yet needs PyBullet, which
raises the DeviceError.
"""

from __future__ import annotations

import math

import numpy as np

from forcepool.drivers.interfaces import (
    Arm,
    Camera,
    Clock,
    DeviceInfo,
    Gripper,
    ImageCapture,
    TactileReading,
    TactileSensor,
)
from forcepool.protocols.errors import ConfigurationError, DeviceError
from forcepool.sim import render_process
from forcepool.sim.render_process import RenderProcess
from forcepool.sim.world import _SHUT_DOWN, SimWorld

_BACKEND = "sim"
_NOISE_BLOCK_STEPS = 4096


def _check_open(world: SimWorld) -> None:
    if not world.connected:
        raise DeviceError(_SHUT_DOWN)


class SimGripper(Gripper):
    """The compliant parallel gripper: a commanded gap moves the pad spring targets at the gripper speed.

    The pads' springs are clamped to half the rig's force limit each, so no command can push the grasp force past
    the limit. ``read_gap_mm`` is the measured distance between the pad faces, which stops at the object's width
    while the spring targets go on squeezing; tighten relative to the last command, not to the measured gap.
    """

    def __init__(self, world: SimWorld) -> None:
        """Wrap ``world``'s pad actuators."""
        self._world = world

    def info(self) -> DeviceInfo:
        """Describe the simulated gripper and its spring settings."""
        s = self._world.settings
        return DeviceInfo(
            kind="gripper",
            backend=_BACKEND,
            model="pybullet compliant parallel gripper",
            details={
                "pad_stiffness_n_per_m": str(s.pad_stiffness_n_per_m),
                "gripper_speed_mm_s": str(s.gripper_speed_mm_s),
                "open_gap_mm": str(s.open_gap_mm),
                "min_gap_mm": str(s.min_gap_mm),
                "force_ceiling_n": str(self._world.force_limit_n),
            },
        )

    @property
    def open_gap_mm(self) -> float:
        """The gap with the pads fully open, in mm."""
        return self._world.settings.open_gap_mm

    @property
    def min_gap_mm(self) -> float:
        """The smallest gap that can be commanded, in mm."""
        return self._world.settings.min_gap_mm

    def command_gap(self, gap_mm: float) -> None:
        """Set the target gap in mm (clamped to [min_gap_mm, open_gap_mm]); the pads move at the gripper speed."""
        if not math.isfinite(gap_mm):
            raise ConfigurationError(f"gap_mm must be a finite number, got {gap_mm}")
        _check_open(self._world)
        self._world.command_gap_mm(gap_mm)

    @property
    def commanded_gap_mm(self) -> float:
        """The last commanded gap in mm, after clamping (a sim extra, not part of the Gripper interface)."""
        return self._world.gap_goal_mm

    def read_gap_mm(self) -> float:
        """The measured distance between the pad faces now, in mm."""
        return self._world.measured_gap_mm


class SimTactile(TactileSensor):
    """Tactile fingers: per-finger contact normal force (minus the zero baseline, plus noise) and a slip flag.

    The noise is Gaussian with standard deviation ``force_noise_n`` per finger, drawn from a generator seeded with
    the rig's seed and indexed by the physics step, so a reading depends only on the seed and the step, not on how
    often it is read. The slip flag is set when the object's vertical speed relative to the pads, averaged over
    ``slip_window_s``, exceeds ``slip_speed_threshold_mm_s`` while the object touches a pad or touched one within
    the window (so an object that falls out of the grasp, losing the stick, is flagged as it goes).
    """

    def __init__(self, world: SimWorld, seed: int) -> None:
        """Wrap ``world``'s contacts; ``seed`` seeds the force noise."""
        self._world = world
        self._rng = np.random.default_rng(seed)
        self._noise_sigma_n = world.settings.force_noise_n
        # The noise of one block of steps, drawn at once, as a list of Python floats per finger: indexing a list is
        # much cheaper per step than indexing a numpy array and converting its items. _noise_start is the block's
        # first step.
        self._noise_block = -1
        self._noise_start = -_NOISE_BLOCK_STEPS
        self._noise_left: list[float] = []
        self._noise_right: list[float] = []
        self._baseline_left = 0.0
        self._baseline_right = 0.0
        self._last_contact_step = -(10**9)
        self._window_steps = world.settings.slip_window_steps
        self._threshold_mm_s = world.settings.slip_speed_threshold_mm_s
        self._cache_step = -1
        self._cache: TactileReading | None = None

    def info(self) -> DeviceInfo:
        """Describe the simulated tactile sensor and its noise and slip settings."""
        s = self._world.settings
        return DeviceInfo(
            kind="tactile",
            backend=_BACKEND,
            model="pybullet contact-force tactile pads",
            details={
                "force_noise_n": str(s.force_noise_n),
                "slip_speed_threshold_mm_s": str(s.slip_speed_threshold_mm_s),
                "slip_window_s": str(s.slip_window_s),
            },
        )

    def _noise_at(self, step: int) -> tuple[float, float]:
        """The noise of ``step``, drawing the blocks up to its block from the generator, in order."""
        block, index = divmod(step, _NOISE_BLOCK_STEPS)
        while self._noise_block < block:
            draw = self._rng.normal(0.0, 1.0, size=(_NOISE_BLOCK_STEPS, 2)) * self._noise_sigma_n
            self._noise_left = draw[:, 0].tolist()
            self._noise_right = draw[:, 1].tolist()
            self._noise_block += 1
            self._noise_start = self._noise_block * _NOISE_BLOCK_STEPS
        if block < self._noise_block:  # the clock never goes back; keep the contract simple if it did
            return (0.0, 0.0)
        return (self._noise_left[index], self._noise_right[index])

    def zero(self) -> None:
        """Take the current noise-free contact forces as the no-load baseline."""
        _check_open(self._world)
        self._baseline_left, self._baseline_right = self._world.pad_forces_n()
        self._cache_step = -1

    def read(self) -> TactileReading:
        """The sample of the current physics step (forces in N, slip flag, sim time in s)."""
        world = self._world
        step = world.step_count
        if step == self._cache_step:
            return self._cache  # type: ignore[return-value]  # set whenever _cache_step is
        raw_left, raw_right = world.pad_forces_n()  # DeviceError if the rig is shut down
        if raw_left > 0.0 or raw_right > 0.0:
            self._last_contact_step = step
        index = step - self._noise_start
        if 0 <= index < _NOISE_BLOCK_STEPS:  # within the block drawn last, as nearly every step is
            noise_left, noise_right = self._noise_left[index], self._noise_right[index]
        else:
            noise_left, noise_right = self._noise_at(step)
        slip = (
            step - self._last_contact_step <= self._window_steps
            and world.relative_speed_mm_s() > self._threshold_mm_s
        )
        reading = TactileReading(
            (raw_left - self._baseline_left + noise_left, raw_right - self._baseline_right + noise_right),
            slip,
            world.time_s,
        )
        self._cache_step = step
        self._cache = reading
        return reading


class SimArm(Arm):
    """The lift carriage: vertical moves at a speed with a bounded acceleration, heights relative to the grasp pose."""

    def __init__(self, world: SimWorld) -> None:
        """Wrap ``world``'s carriage."""
        self._world = world

    def info(self) -> DeviceInfo:
        """Describe the simulated arm."""
        s = self._world.settings
        return DeviceInfo(
            kind="arm",
            backend=_BACKEND,
            model="pybullet vertical lift carriage",
            details={"arm_accel_mm_s2": str(s.arm_accel_mm_s2), "arm_max_speed_mm_s": str(s.arm_max_speed_mm_s)},
        )

    def move_to_height(self, height_mm: float, speed_mm_s: float) -> None:
        """Start moving to ``height_mm`` at ``speed_mm_s`` (capped at arm_max_speed_mm_s); returns at once."""
        if not math.isfinite(height_mm):
            raise ConfigurationError(f"height_mm must be a finite number, got {height_mm}")
        _check_open(self._world)
        self._world.move_carriage(height_mm, speed_mm_s)

    def stop(self) -> None:
        """Stop now and hold the current height."""
        _check_open(self._world)
        self._world.stop_carriage()

    def read_height_mm(self) -> float:
        """The measured carriage height now, in mm above the grasp pose."""
        return self._world.measured_height_mm

    #: 0.01 N, a weight of 1 g: the catalog gives masses to the gram, and the simulated carriage force weighs a
    #: held object within 0.01 g for the objects under 100 g of the built-in catalog (benchmarks/mass_accuracy.py).
    vertical_force_resolution_n = 0.01

    def read_vertical_force_n(self) -> float:
        """The force the carriage's lifting motor applies now, in N upward (the carriage, the pads and what they
        hold, and whatever force accelerates them: read it with the carriage still)."""
        return self._world.carriage_force_n()


class SimCamera(Camera):
    """The wrist camera: a top-down RGB render from above the pads (ER_TINY_RENDERER).

    :meth:`capture` renders in this process, with the world's own client. :meth:`begin_capture`, which the control
    loop uses, sends the scene's pose to a render process (forcepool.sim.render_process: started at the first such
    capture, handed back by :meth:`shutdown` to serve this process's next rig) and returns at once: the loop goes
    on while the image is made elsewhere, and it is the same image, byte for byte. With ``off_loop`` False it
    renders in this process.
    """

    def __init__(self, world: SimWorld, off_loop: bool = True) -> None:
        """Wrap ``world``'s renderer; ``off_loop`` says whether :meth:`begin_capture` renders in another process."""
        self._world = world
        self.off_loop = off_loop
        self._renderer: RenderProcess | None = None

    def info(self) -> DeviceInfo:
        """Describe the simulated camera."""
        s = self._world.settings
        return DeviceInfo(
            kind="camera",
            backend=_BACKEND,
            model="pybullet ER_TINY_RENDERER wrist camera",
            details={
                "width_px": str(s.camera_width_px),
                "height_px": str(s.camera_height_px),
                "fov_deg": str(s.camera_fov_deg),
                "height_above_pads_mm": str(s.camera_height_above_pads_mm),
            },
        )

    def capture(self) -> np.ndarray:
        """One (height, width, 3) uint8 RGB image, rendered here and now."""
        _check_open(self._world)
        return self._world.render()

    def begin_capture(self) -> ImageCapture:
        """Start rendering the scene as it is now in the render process (see the class); returns at once."""
        if not self.off_loop:
            return super().begin_capture()
        pose = self._world.scene_pose()  # DeviceError once the rig is shut down
        if self._renderer is None:
            self._renderer = render_process.acquire(self._world.settings, self._world.force_limit_n)
        return self._renderer.request(pose)

    @property
    def render_pid(self) -> int | None:
        """The render process's id while one runs (for benchmarks and tests), else None."""
        return None if self._renderer is None else self._renderer.pid

    def shutdown(self) -> None:
        """Hand the render process back (kept idle for this process's next rig of the same settings, stopped at
        exit; stopped now if a render is under way). Safe to call more than once."""
        renderer, self._renderer = self._renderer, None
        if renderer is not None:
            render_process.release(renderer)


class SimClock(Clock):
    """Simulated time: one tick applies the pad springs and steps the physics once; now_s = steps x time step."""

    def __init__(self, world: SimWorld) -> None:
        """Wrap ``world``'s stepping."""
        self._world = world

    @property
    def period_s(self) -> float:
        """The physics time step, in s."""
        return self._world.settings.time_step_s

    def now_s(self) -> float:
        """Simulated seconds since the rig was opened."""
        return self._world.time_s

    def tick(self) -> None:
        """Advance the simulation by one step (a DeviceError once the rig is shut down)."""
        self._world.step()
