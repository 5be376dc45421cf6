"""What one control step of the simulated rig costs, against the bare pybullet.stepSimulation inside it.

A control step is what collector.trial does every period: clock.tick(), tactile.read(), gripper.read_gap_mm(),
arm.read_height_mm(), clock.now_s() twice, and now and then a gripper or arm command. The script runs a grasp (close
on a box, squeeze, lift with small tightenings, hold) and times only the steps in contact, twice per repeat:

- once as is: the per-step cost of tick + reads;
- once with the world's stepSimulation timed on its own (the module's ``pb`` is swapped for a thin proxy), which is
  the bare physics cost of exactly the same steps, since a run is deterministic.

The difference is the Python overhead of the sim stack. Prints the medians over the repeats.

Usage: python benchmarks/sim_step_cost.py [--repeats N]
"""

from __future__ import annotations

import argparse
import statistics
import time
from types import ModuleType
from typing import Any

import forcepool.sim.world as world_module
from forcepool.drivers.interfaces import PhysicalObject
from forcepool.sim.rig import SimRig, open_sim_rig

BOX = PhysicalObject("box", "box", (50.0, 60.0, 100.0), 200.0, 0.8)
CLOSE_STEPS = 600  # untimed: the pads close on the box and settle
CONTACT_STEPS = 3000  # timed: squeeze, lift, hold


class _TimedPybullet:
    """Forwards every attribute to pybullet, but adds up the time spent in stepSimulation."""

    def __init__(self, pb: ModuleType) -> None:
        self._pb = pb
        self.step_s = 0.0

    def __getattr__(self, name: str) -> Any:
        return getattr(self._pb, name)

    def stepSimulation(self, *args: Any, **kwargs: Any) -> Any:  # noqa: N802 - pybullet's name
        start_s = time.perf_counter()
        result = self._pb.stepSimulation(*args, **kwargs)
        self.step_s += time.perf_counter() - start_s
        return result


def contact_window(rig: SimRig, on_start: Any = None) -> float:
    """Close on the box, then run CONTACT_STEPS control steps; the wall time of those steps."""
    rig.prepare_trial(BOX)
    rig.tactile.zero()
    gap_mm = BOX.grasp_width_mm - 8.0
    rig.gripper.command_gap(gap_mm)
    clock, tactile, gripper, arm = rig.clock, rig.tactile, rig.gripper, rig.arm
    for _ in range(CLOSE_STEPS):
        clock.tick()
    if on_start is not None:
        on_start()
    start_s = time.perf_counter()
    for step in range(CONTACT_STEPS):
        clock.tick()
        reading = tactile.read()
        gripper.read_gap_mm()
        arm.read_height_mm()
        clock.now_s()
        clock.now_s()
        if step == 500:
            arm.move_to_height(20.0, 20.0)
        elif step % 100 == 50 and reading.slip:
            gap_mm -= 0.5
            gripper.command_gap(gap_mm)
    elapsed_s = time.perf_counter() - start_s
    assert rig.tactile.read().grasp_force_n > 0.1, "the box should still be held"
    return elapsed_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="runs of each measurement; the median is printed")
    args = parser.parse_args()
    full, bare = [], []
    real_pb = world_module.pb
    for _ in range(args.repeats):
        with open_sim_rig(seed=0) as rig:
            full.append(contact_window(rig) / CONTACT_STEPS)
        timed = _TimedPybullet(real_pb)
        world_module.pb = timed  # type: ignore[assignment]
        try:
            with open_sim_rig(seed=0) as rig:
                contact_window(rig, on_start=lambda timed=timed: setattr(timed, "step_s", 0.0))
        finally:
            world_module.pb = real_pb
        bare.append(timed.step_s / CONTACT_STEPS)
    full_us, bare_us = statistics.median(full) * 1e6, statistics.median(bare) * 1e6
    print(f"{CONTACT_STEPS} control steps in contact, median of {args.repeats} repeats")
    print(f"bare stepSimulation:  {bare_us:6.1f} us/step")
    print(f"tick + reads:         {full_us:6.1f} us/step")
    print(f"sim overhead:         {full_us - bare_us:6.1f} us/step  (tick + reads / bare: {full_us / bare_us:4.2f}x)")


if __name__ == "__main__":
    main()
