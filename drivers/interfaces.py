"""The device interfaces that the collector drives, whatever backend sits behind them.

A backend (the PyBullet simulation, a Dynamixel gripper, FORTE fingers, ...) implements these; the collector only
ever sees these types, so the same protocol code runs on the simulation and on hardware.

Conventions: gaps and heights in millimetres, forces in newtons, speeds in mm/s, times in seconds. Every
``read_*`` returns the latest value the backend has; none of them blocks for long.
"""

from __future__ import annotations

import abc
import logging
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # numpy only types the camera's frames here; importing it costs every command a tenth of a second
    import numpy as np

_log = logging.getLogger(__name__)


# An object lies on its side when its upright height exceeds this many times the smallest side of its upright
# footprint (a cylinder's diameter, a box's min(x, y)): standing, it would tip over as the fingers approach. 5 lays
# down a straw (33) and a marker (6.7) but keeps tall boxes standing as they do on a real table (a sugar box, 4.6).
LYING_HEIGHT_OVER_FOOTPRINT = 5.0


@dataclass(frozen=True)
class PhysicalObject:
    """What a rig needs to know of the object it is about to grasp.

    shape is "box" (size_mm = [x, y, z]), "cylinder" ([diameter, height]) or "sphere" ([diameter]), given upright:
    z (the cylinder's axis) vertical. The grasp closes along x. friction is the Coulomb coefficient against the
    pads. rgba colours it in a simulation.

    The object rests on the table in a stable pose, as a real one would: upright, unless it is long and thin
    (see :attr:`lying`), in which case it lies on its side, turned 90 degrees about x.
    """

    object_id: str
    shape: str
    size_mm: tuple[float, ...]
    mass_g: float
    friction: float
    rgba: tuple[float, float, float, float] = (0.6, 0.6, 0.6, 1.0)

    @property
    def grasp_width_mm(self) -> float:
        """The object's width between the fingers (along the closing axis x), in either resting pose."""
        return float(self.size_mm[0])

    @property
    def upright_height_mm(self) -> float:
        """The object's height if it stood upright: a box's z, a cylinder's height, a sphere's diameter."""
        if self.shape == "box":
            return float(self.size_mm[2])
        if self.shape == "cylinder":
            return float(self.size_mm[1])
        return float(self.size_mm[0])

    @property
    def lying(self) -> bool:
        """Whether the object rests on its side because standing upright would be unstable.

        True when the upright height is more than LYING_HEIGHT_OVER_FOOTPRINT (5) times the smallest side of the
        upright footprint (a cylinder taller than 5 diameters, a box with z > 5 min(x, y)), and lying would not be
        as unstable (a box on its side stands on x by z with height y: y <= 5 min(x, z), so a thin flake stays
        as it is). A lying object is turned
        90 degrees about the closing axis x: a cylinder's axis and a box's z edge then run along y (horizontal,
        perpendicular to the closing axis) and a box's y edge is vertical; the width between the fingers stays x.
        Spheres, and anything not a box or a cylinder, stand.
        """
        if self.shape == "cylinder" and len(self.size_mm) == 2:
            diameter_mm, height_mm = self.size_mm
            return height_mm > LYING_HEIGHT_OVER_FOOTPRINT * diameter_mm
        if self.shape == "box" and len(self.size_mm) == 3:
            x_mm, y_mm, z_mm = self.size_mm
            ratio = LYING_HEIGHT_OVER_FOOTPRINT
            return z_mm > ratio * min(x_mm, y_mm) and y_mm <= ratio * min(x_mm, z_mm)
        return False

    @property
    def height_mm(self) -> float:
        """The object's height above the table in its resting pose (what the gripper sees on the table).

        The upright height, or for a lying object its vertical extent on its side: a cylinder's diameter, a box's y.
        """
        if self.lying:
            return float(self.size_mm[0] if self.shape == "cylinder" else self.size_mm[1])
        return self.upright_height_mm


@dataclass(slots=True)
class TactileReading:
    """One sample of both tactile fingers.

    finger_forces_n: the contact normal force on each finger (left, right), after zeroing.
    slip: whether the sensor sees the object slipping now.
    t_s: the device's timestamp of the sample (the rig clock where the device has none).

    Read-only by contract, but not frozen: the control loop reads one every step, and a frozen dataclass costs
    microseconds more to build.
    """

    finger_forces_n: tuple[float, float]
    slip: bool
    t_s: float

    @property
    def grasp_force_n(self) -> float:
        """The grasp force: the sum of both fingers' normal forces."""
        return self.finger_forces_n[0] + self.finger_forces_n[1]


@dataclass(frozen=True)
class DeviceInfo:
    """What a device says about itself, for logs and the rig description."""

    kind: str
    backend: str
    model: str
    details: dict[str, str] = field(default_factory=dict)


class Device(abc.ABC):
    """Common base: every device can describe itself and be shut down (safe to call twice)."""

    @abc.abstractmethod
    def info(self) -> DeviceInfo:
        """Describe the device (model, backend, settings)."""

    def shutdown(self) -> None:  # noqa: B027 - a device with nothing to release keeps this default
        """Release the device and leave it safe (torque off, streams closed). Safe to call more than once."""

    def stats(self) -> dict[str, float | int | str]:
        """Counters and health figures for ``collect doctor`` and the logs (retries, dropped lines, stream rate).

        Keys carry their unit (``rate_hz``, ``retries``, ``last_error``); a device with nothing to report returns {}.
        """
        return {}


class Gripper(Device):
    """A parallel gripper commanded by the gap between its fingers."""

    @property
    @abc.abstractmethod
    def open_gap_mm(self) -> float:
        """The gap with the fingers fully open."""

    @property
    @abc.abstractmethod
    def min_gap_mm(self) -> float:
        """The smallest gap the gripper can be commanded to."""

    @abc.abstractmethod
    def command_gap(self, gap_mm: float) -> None:
        """Set the target gap. The backend moves toward it at its own speed and never past its force ceiling."""

    @abc.abstractmethod
    def read_gap_mm(self) -> float:
        """The measured gap now."""


class TactileSensor(Device):
    """A pair of tactile fingers reporting per-finger normal force and slip."""

    @abc.abstractmethod
    def zero(self) -> None:
        """Take the current reading as the no-load baseline (call with the fingers open and free)."""

    @abc.abstractmethod
    def read(self) -> TactileReading:
        """The latest sample. Raises a DeviceError when the stream has stalled rather than serve stale data."""


class ImageCapture(abc.ABC):
    """A capture under way, as :meth:`Camera.begin_capture` returns it: the image now or later (the simulation
    renders in a process of its own; a hardware camera's is a :class:`CapturedImage`, taken already)."""

    @abc.abstractmethod
    def done(self) -> bool:
        """Whether :meth:`result` would return (or raise) without waiting."""

    @abc.abstractmethod
    def result(self, timeout_s: float) -> np.ndarray:
        """The (height, width, 3) uint8 RGB image, waiting up to ``timeout_s`` seconds for it.

        Raises DeviceTimeoutError when it is not there in time, DeviceError when the capture failed.
        """


class CapturedImage(ImageCapture):
    """The capture of an image taken already, synchronously."""

    def __init__(self, image: np.ndarray) -> None:
        """Hold ``image``, a (height, width, 3) uint8 RGB array already captured."""
        self._image = image

    def done(self) -> bool:
        """Always: the image is here."""
        return True

    def result(self, timeout_s: float) -> np.ndarray:
        """The image, at once."""
        return self._image


class Camera(Device):
    """A wrist camera that takes the pre-grasp image."""

    @abc.abstractmethod
    def capture(self) -> np.ndarray:
        """One RGB image as a (height, width, 3) uint8 array."""

    def begin_capture(self) -> ImageCapture:
        """Start taking one image of the scene as it is now, and return at once with a handle to it.

        The control loop calls this, so that a camera that can take its image elsewhere does not stall the loop;
        by default (a hardware camera) the image is captured here, synchronously, as :meth:`capture` does.
        Raises what :meth:`capture` raises when the capture cannot start.
        """
        return CapturedImage(self.capture())


class Arm(Device):
    """The arm that makes the vertical lift. Heights are relative to the grasp pose (0 at the start of a trial)."""

    @abc.abstractmethod
    def move_to_height(self, height_mm: float, speed_mm_s: float) -> None:
        """Start moving vertically to height_mm at speed_mm_s; returns at once."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Stop moving now and hold the current height."""

    @abc.abstractmethod
    def read_height_mm(self) -> float:
        """The measured height now."""

    #: The smallest vertical force (N) this arm tells apart from none: a weight change below it (an object lighter
    #: than resolution / g) is "below resolution", not a mass. None for an arm that senses no force.
    vertical_force_resolution_n: float | None = None

    def read_vertical_force_n(self) -> float | None:
        """The vertical force the arm carries now, in N, upward positive (the weight of the gripper and of what it
        holds, plus a sensor's own constant offset), or None when this arm cannot sense it (the default).

        An optional capability: the collector weighs an object as the difference of two readings, one with the
        fingers open and free (the tare) and one with the object held still up high, so a constant offset (the
        gripper's own weight, a sensor bias) cancels. A backend whose reading is noisy filters it itself.
        """
        return None


class Clock(abc.ABC):
    """The rig's clock: the protocol runs on it, so simulated rigs run on simulated time."""

    @property
    @abc.abstractmethod
    def period_s(self) -> float:
        """The control period: how far one tick advances time."""

    @abc.abstractmethod
    def now_s(self) -> float:
        """Seconds since the rig was opened."""

    @abc.abstractmethod
    def tick(self) -> None:
        """Advance to the next control step: a simulation steps its physics, hardware waits for the period."""


class Rig(abc.ABC):
    """The devices of one setup, bundled, with the clock they run on.

    A rig is a context manager; leaving it shuts every device down, even after an error.
    """

    name: str
    gripper: Gripper
    tactile: TactileSensor
    camera: Camera
    arm: Arm
    clock: Clock
    force_limit_n: float
    #: Whether the object and its physics are simulated, so that what the simulation's forces do to it (a crush
    #: above the catalog's crush force) can be judged; a rig of real hardware says False.
    simulated: bool = False

    @abc.abstractmethod
    def prepare_trial(self, obj: PhysicalObject | None) -> None:
        """Bring the object into the open fingers, ready to grasp at height 0.

        A simulation places it; a hardware rig checks the gripper is open and the arm at the grasp pose. None is an
        object in no catalog, which only a hardware rig's operator can place (a simulation raises a
        ConfigurationError).
        """

    def describe(self) -> dict[str, object]:
        """The rig and its devices, for the session record and log metadata."""
        devices: dict[str, object] = {}
        for device in (self.gripper, self.tactile, self.camera, self.arm):
            info = device.info()
            devices[info.kind] = {"backend": info.backend, "model": info.model, **info.details}
        return {
            "name": self.name,
            "force_limit_n": self.force_limit_n,
            "control_period_s": self.clock.period_s,
            "devices": devices,
        }

    def shutdown(self) -> None:
        """Shut down every device (safe to call twice); the first error is re-raised after all were tried."""
        first_error: BaseException | None = None
        for device in (self.arm, self.gripper, self.tactile, self.camera):
            try:
                device.shutdown()
            except Exception as error:  # noqa: BLE001 - every device must get its shutdown call
                _log.error("shutdown of %s failed: %s", type(device).__name__, error)
                first_error = first_error or error
        if first_error is not None:
            raise first_error

    def __enter__(self) -> "Rig":
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.shutdown()
