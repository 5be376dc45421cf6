"""Objects whose right label is known: each built so that its Coulomb need m g / mu lies strictly inside a 0.25 N
interval, away from both levels. For checking labels on the simulation (the label acceptance test and
benchmarks/label_agreement.py): the right F* is the smallest 0.25 N level at or above the need.

The ranges are those of a tabletop pool (masses 1 g to 1.5 kg, friction 0.04 to 3). No need is above 6 N: the
simulated friction holds up to 0.5 % above m g / mu on heavy boxes (forcepool.sim.settings), 0.03 N at 6 N, so a
need placed 0.03 N under a higher level could read one step high.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from forcepool.datasets.catalog import CatalogObject, Shape

GRAVITY_M_S2 = 9.81
STEP_N = 0.25
#: No need lies closer than this to a 0.25 N level (except below the first level, where the label is 0.25 N).
CLEARANCE_N = 0.03
MASS_RANGE_G = (1.0, 1500.0)
FRICTION_RANGE = (0.04, 3.0)
#: The highest need drawn, in N (see the module docstring).
MAX_NEED_N = 6.0
SHAPES: tuple[Shape, ...] = ("sphere", "cylinder", "box")


@dataclass(frozen=True)
class KnownNeedObject:
    """A test object and its Coulomb need m g / mu, in N."""

    obj: CatalogObject
    need_n: float

    @property
    def right_label_n(self) -> float:
        """The smallest 0.25 N level at or above the need (never below the 0.25 N start force)."""
        return max(STEP_N, math.ceil(round(self.need_n / STEP_N, 9)) * STEP_N)


def known_need_objects(per_shape: int = 21, seed: int = 8) -> list[KnownNeedObject]:
    """per_shape spheres, cylinders and boxes with random sizes, masses, frictions and needs, drawn from seed."""
    rng = random.Random(seed)
    out = []
    for shape in SHAPES:
        for i in range(per_shape):
            level = rng.randint(1, round(MAX_NEED_N / STEP_N))
            low_n = (level - 1) * STEP_N + (CLEARANCE_N if level > 1 else 0.005)
            need_n = rng.uniform(low_n, level * STEP_N - CLEARANCE_N)
            # The masses that give this need with a friction in range, drawn log-uniformly.
            lo_g = max(MASS_RANGE_G[0], need_n * FRICTION_RANGE[0] / GRAVITY_M_S2 * 1000.0)
            hi_g = min(MASS_RANGE_G[1], need_n * FRICTION_RANGE[1] / GRAVITY_M_S2 * 1000.0)
            mass_g = math.exp(rng.uniform(math.log(lo_g), math.log(hi_g)))
            friction = mass_g / 1000.0 * GRAVITY_M_S2 / need_n
            width_mm = rng.uniform(35.0, 80.0)
            size_mm: tuple[float, ...]
            if shape == "sphere":
                size_mm = (width_mm,)
            elif shape == "cylinder":
                size_mm = (width_mm, rng.uniform(60.0, 160.0))
            else:
                size_mm = (width_mm, rng.uniform(35.0, 80.0), rng.uniform(60.0, 160.0))
            obj = CatalogObject(
                id=f"{shape}-{i:02d}", name=f"test {shape} {i}", category="cuboid", mass_g=round(mass_g, 3),
                shape=shape, size_mm=tuple(round(v, 1) for v in size_mm), friction=round(friction, 5),
            )
            out.append(KnownNeedObject(obj, obj.mass_g / 1000.0 * GRAVITY_M_S2 / obj.friction))
    return out
