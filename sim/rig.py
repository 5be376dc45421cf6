"""The simulated rig: the sim backends bundled around one PyBullet world, opened by name "sim" from the registry."""

from __future__ import annotations

from typing import Any

from forcepool.drivers.interfaces import PhysicalObject, Rig
from forcepool.sim.backends import SimArm, SimCamera, SimClock, SimGripper, SimTactile
from forcepool.sim.settings import SimSettings
from forcepool.sim.world import SimWorld, require_physical


class SimRig(Rig):
    """The PyBullet rig: gripper, tactile pads, wrist camera and lift arm on simulated time, seeded noise."""

    name = "sim"
    simulated = True

    def __init__(self, settings: SimSettings, seed: int = 0, force_limit_n: float = 10.0) -> None:
        """Build the world and its backends; ``force_limit_n`` (N) is the grasp force ceiling of the gripper."""
        self.settings = settings
        self.seed = int(seed)
        self.force_limit_n = float(force_limit_n)
        self.world = SimWorld(settings, self.force_limit_n)
        self.gripper = SimGripper(self.world)
        self.tactile = SimTactile(self.world, self.seed)
        self.camera = SimCamera(self.world)
        self.arm = SimArm(self.world)
        self.clock = SimClock(self.world)

    def prepare_trial(self, obj: PhysicalObject | None) -> None:
        """Place ``obj`` on the table between the open pads, carriage at height 0 (the sim clock keeps running)."""
        self.world.place_object(require_physical(obj, self.name))

    def describe(self) -> dict[str, object]:
        """The rig, its devices, the seed and every sim setting."""
        description = super().describe()
        description["seed"] = self.seed
        description["settings"] = self.settings.model_dump()
        return description

    def shutdown(self) -> None:
        """Shut the devices down and disconnect PyBullet. Safe to call more than once."""
        try:
            super().shutdown()
        finally:
            self.world.close()


def open_sim_rig(seed: int = 0, force_limit_n: float = 10.0, where: str | None = None, **settings: Any) -> SimRig:
    """Open the simulated rig with a noise seed, a force limit in N and SimSettings field overrides.

    An unknown setting or a bad value is a ConfigurationError that names ``where`` (a rig file's ``[settings]``;
    default "sim settings") and the setting; so is a force limit that is not positive (checked by the world).
    """
    return SimRig(SimSettings.from_settings(settings, where), seed=seed, force_limit_n=force_limit_n)
