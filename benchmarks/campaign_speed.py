"""How fast the 3-trial mustard campaign runs on the built-in simulation, against bare PyBullet stepping.

Prints, measured in this run:
- the whole `collect run --object mustard --json` command (Python start-up included): wall time, simulated
  protocol time, and their ratio, the real-time factor (aim: at least 40 on a quiet machine);
- the same campaign in process (no start-up), in CPU time, against the CPU time its own `stepSimulation` calls
  took (the physics floor: stepping the same scene, in the same contacts, for the same number of steps): their
  ratio is the stack's overhead (aim: at most 1.5). The CPU that timing each stepSimulation call costs (two clock
  reads and a wrapper, about 3 us a step here, measured in the same run) is taken out of both. For reference, bare
  stepping of the scene at rest (object between the open pads, no contact) is printed too; it understates the
  floor, since stepping in contact costs more.

Usage: python benchmarks/campaign_speed.py [--repeats N]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

from forcepool.collector.campaign import physical_object, run_campaign
from forcepool.collector.params import ProtocolParams
from forcepool.datasets.catalog import load_catalog
from forcepool.datasets.pool import Pool
from forcepool.drivers.registry import open_rig
from forcepool.sim._pybullet import pb

OBJECT_ID = "mustard"


def command_run(workdir: Path) -> tuple[float, float]:
    """Wall time and simulated protocol time of one `collect run` command."""
    collect = str(Path(sys.executable).with_name("collect"))
    start_s = time.perf_counter()
    proc = subprocess.run(
        [collect, "run", "--object", OBJECT_ID, "--json", "--pool", str(workdir / "pool")],
        capture_output=True, text=True, check=True,
    )
    wall_s = time.perf_counter() - start_s
    out = json.loads(proc.stdout)
    return wall_s, sum(t["protocol_time_s"] for t in out["trials"])


class TimedCalls:
    """Wraps a function and adds up the CPU time spent inside it (CPU, not wall time: a shared machine's load swings
    the wall clock 2-4x)."""

    def __init__(self, function: Callable[..., object]) -> None:
        self.function = function
        self.inside_s = 0.0
        self.calls = 0

    def __call__(self, *args: object, **kwargs: object) -> object:
        self.calls += 1
        start_s = time.process_time()
        result = self.function(*args, **kwargs)
        self.inside_s += time.process_time() - start_s
        return result


def timing_cost_s(calls: int) -> tuple[float, float]:
    """What the timing wrapper itself costs per call, measured here on a function that does nothing: the CPU it adds
    outside the timed interval (charged to the stack) and inside it (charged to stepSimulation). Both are taken out
    of the campaign's figures, so that the ratio is the stack's, not the benchmark's."""
    def nothing(*args: object, **kwargs: object) -> None:
        return None

    timed = TimedCalls(nothing)
    start_s = time.process_time()
    for _ in range(calls):
        timed(0)
    wrapped_s = time.process_time() - start_s
    start_s = time.process_time()
    for _ in range(calls):
        nothing(0)
    bare_s = time.process_time() - start_s
    return (wrapped_s - timed.inside_s - bare_s) / calls, timed.inside_s / calls


def in_process_run(workdir: Path) -> tuple[float, float, int]:
    """CPU time of the campaign in this process, the part of it spent in stepSimulation, and the step count, with
    the timing wrapper's own cost taken out of both."""
    obj = load_catalog().get(OBJECT_ID)
    step_simulation = pb.stepSimulation
    timed_step = TimedCalls(step_simulation)
    pb.stepSimulation = timed_step
    try:
        with open_rig("sim", seed=0) as rig:
            start_s = time.process_time()
            run_campaign(rig, obj, ProtocolParams(), Pool(workdir / "pool-inproc"), seed=0)
            campaign_s = time.process_time() - start_s
            steps = round(rig.clock.now_s() / rig.clock.period_s)
    finally:
        pb.stepSimulation = step_simulation
    outside_s, inside_s = timing_cost_s(timed_step.calls)
    stepping_s = timed_step.inside_s - timed_step.calls * inside_s
    return campaign_s - timed_step.calls * (outside_s + inside_s), stepping_s, steps


def bare_stepping(steps: int) -> float:
    """CPU time of `steps` bare stepSimulation calls on the same scene (mustard between the open pads)."""
    obj = load_catalog().get(OBJECT_ID)
    with open_rig("sim", seed=0) as rig:
        rig.prepare_trial(physical_object(obj))
        client = rig.world.client_id
        start_s = time.process_time()
        for _ in range(steps):
            pb.stepSimulation(physicsClientId=client)
        return time.process_time() - start_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="runs of each measurement; the median is printed")
    args = parser.parse_args()
    commands, in_process, stepping, at_rest = [], [], [], []
    protocol_s = 0.0
    steps = 0
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):
            workdir = Path(tmp) / f"run{i}"
            workdir.mkdir()
            wall_s, protocol_s = command_run(workdir)
            commands.append(wall_s)
            wall_s, stepping_s, steps = in_process_run(workdir)
            in_process.append(wall_s)
            stepping.append(stepping_s)
            at_rest.append(bare_stepping(steps))
    command_s = statistics.median(commands)
    in_process_s = statistics.median(in_process)
    stepping_s = statistics.median(stepping)
    at_rest_s = statistics.median(at_rest)
    us = 1e6 / steps
    print(f"campaign: {OBJECT_ID}, 3 trials, {steps} physics steps, {protocol_s:.1f} s simulated protocol time"
          f" (median of {args.repeats} runs)")
    print(f"collect run, whole command:     {command_s:6.2f} s wall, real-time factor {protocol_s / command_s:5.1f}x"
          "  (aim >= 40x)")
    print(f"campaign in process:            {in_process_s:6.2f} s CPU,  real-time factor "
          f"{protocol_s / in_process_s:5.1f}x, {in_process_s * us:5.1f} us/step")
    print(f"  of which stepSimulation:      {stepping_s:6.2f} s, {stepping_s * us:5.1f} us/step")
    print(f"stack overhead (campaign / its stepSimulation): {in_process_s / stepping_s:4.2f}x  (aim <= 1.5x)")
    print(f"bare stepSimulation at rest:    {at_rest_s:6.2f} s, {at_rest_s * us:5.1f} us/step "
          f"(campaign / this: {in_process_s / at_rest_s:4.2f}x)")


if __name__ == "__main__":
    main()
