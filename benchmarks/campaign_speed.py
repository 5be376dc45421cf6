"""How fast the 3-trial mustard campaign runs on the built-in simulation, against bare PyBullet stepping.

Prints, measured in this run:
- the whole `collect run --object mustard --json` command (Python start-up included): wall time, simulated
  protocol time, and their ratio, the real-time factor (aim: at least 40 on a quiet machine);
- the same campaign in process (no start-up), in CPU time, against the CPU time its own `stepSimulation` calls
  took (the physics floor: stepping the same scene, in the same contacts, for the same number of steps): their
  ratio is the stack's overhead (aim: at most 1.5). The CPU that timing each stepSimulation call costs (two clock
  reads and a wrapper, about 3 us a step here, measured in the same run) is taken out of both. For reference, bare
  stepping of the scene at rest (object between the open pads, no contact) is printed too; it understates the
  floor, since stepping in contact costs more;
- the pre-grasp renders: the same in-process campaign once with the images made off the loop (the default: a
  render process, forcepool.sim.render_process) and once rendered in the loop, in the same run: the main
  process's CPU time both ways (and as a ratio to its own stepSimulation time, which a loaded machine's swings
  cancel out of), what the captures cost it, and the render process's own CPU time (its start-up included),
  which another core pays.

Usage: python benchmarks/campaign_speed.py [--repeats N]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from forcepool.collector.campaign import physical_object, run_campaign
from forcepool.collector.params import ProtocolParams
from forcepool.datasets.catalog import load_catalog
from forcepool.datasets.pool import Pool
from forcepool.drivers.registry import open_rig
from forcepool.sim import render_process
from forcepool.sim._pybullet import pb
from forcepool.sim.backends import SimCamera
from forcepool.sim.render_process import RenderRequest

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


@dataclass
class InProcessRun:
    """One in-process campaign's CPU times (s): the main process's, its stepSimulation calls', its in-loop
    getCameraImage calls', what taking the pre-grasp images cost it in all (SimCamera.begin_capture and collecting
    the handles: the renders in the loop; sending the pose and taking the image in off it), and the render
    process's (0 when the images were rendered in the loop)."""

    cpu_s: float
    stepping_s: float
    rendering_s: float
    capturing_s: float
    render_process_s: float
    steps: int


def _process_cpu_s(pid: int) -> float:
    """The user plus system CPU time (s) a running process has used, from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _as_method(timed: TimedCalls) -> Callable[..., object]:
    """``timed`` as a plain function, which a class binds as a method (an instance of TimedCalls it would not)."""

    def method(*args: object, **kwargs: object) -> object:
        return timed(*args, **kwargs)

    return method


def in_process_run(workdir: Path, off_loop: bool = True) -> InProcessRun:
    """CPU times of the campaign in this process and the step count, with the timing wrapper's own cost taken out
    of the campaign and its stepping; ``off_loop`` False renders the pre-grasp images in the loop."""
    obj = load_catalog().get(OBJECT_ID)
    render_process.close_idle()  # a render process of its own, started at its first capture, as `collect run`'s
    step_simulation, get_camera_image = pb.stepSimulation, pb.getCameraImage
    timed_step, timed_render = TimedCalls(step_simulation), TimedCalls(get_camera_image)
    capture_calls = {(cls, name): getattr(cls, name) for cls, name in
                     [(SimCamera, "begin_capture"), (RenderRequest, "done"), (RenderRequest, "result")]}
    timed_captures = [TimedCalls(function) for function in capture_calls.values()]
    pb.stepSimulation, pb.getCameraImage = timed_step, timed_render
    for (cls, name), timed in zip(capture_calls, timed_captures, strict=True):
        setattr(cls, name, _as_method(timed))
    try:
        with open_rig("sim", seed=0) as rig:
            assert isinstance(rig.camera, SimCamera)
            rig.camera.off_loop = off_loop
            start_s = time.process_time()
            run_campaign(rig, obj, ProtocolParams(), Pool(workdir / f"pool-inproc-{off_loop}"), seed=0)
            campaign_s = time.process_time() - start_s
            pid = rig.camera.render_pid
            render_process_s = 0.0 if pid is None else _process_cpu_s(pid)
            steps = round(rig.clock.now_s() / rig.clock.period_s)
    finally:
        pb.stepSimulation, pb.getCameraImage = step_simulation, get_camera_image
        for (cls, name), function in capture_calls.items():
            setattr(cls, name, function)
    outside_s, inside_s = timing_cost_s(timed_step.calls)
    stepping_s = timed_step.inside_s - timed_step.calls * inside_s
    return InProcessRun(campaign_s - timed_step.calls * (outside_s + inside_s), stepping_s, timed_render.inside_s,
                        sum(timed.inside_s for timed in timed_captures), render_process_s, steps)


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
    commands, at_rest = [], []
    off_loop_runs, in_loop_runs = [], []
    protocol_s = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):
            workdir = Path(tmp) / f"run{i}"
            workdir.mkdir()
            wall_s, protocol_s = command_run(workdir)
            commands.append(wall_s)
            off_loop_runs.append(in_process_run(workdir, off_loop=True))
            in_loop_runs.append(in_process_run(workdir, off_loop=False))
            at_rest.append(bare_stepping(off_loop_runs[-1].steps))
    steps = off_loop_runs[-1].steps
    command_s = statistics.median(commands)
    in_process_s = statistics.median(r.cpu_s for r in off_loop_runs)
    stepping_s = statistics.median(r.stepping_s for r in off_loop_runs)
    at_rest_s = statistics.median(at_rest)
    in_loop_s = statistics.median(r.cpu_s for r in in_loop_runs)
    in_loop_rendering_s = statistics.median(r.rendering_s for r in in_loop_runs)
    render_process_s = statistics.median(r.render_process_s for r in off_loop_runs)
    in_loop_capturing_s = statistics.median(r.capturing_s for r in in_loop_runs)
    off_loop_capturing_s = statistics.median(r.capturing_s for r in off_loop_runs)
    in_loop_overhead = statistics.median(r.cpu_s / r.stepping_s for r in in_loop_runs)
    off_loop_overhead = statistics.median(r.cpu_s / r.stepping_s for r in off_loop_runs)
    us = 1e6 / steps
    print(f"campaign: {OBJECT_ID}, 3 trials, {steps} physics steps, {protocol_s:.1f} s simulated protocol time"
          f" (median of {args.repeats} runs)")
    print(f"collect run, whole command:     {command_s:6.2f} s wall, real-time factor {protocol_s / command_s:5.1f}x"
          "  (aim >= 40x)")
    print(f"campaign in process:            {in_process_s:6.2f} s CPU,  real-time factor "
          f"{protocol_s / in_process_s:5.1f}x, {in_process_s * us:5.1f} us/step")
    print(f"  of which stepSimulation:      {stepping_s:6.2f} s, {stepping_s * us:5.1f} us/step")
    # The load of a shared machine swings CPU per step by a quarter from run to run; the ratio to the same run's
    # own stepSimulation time cancels most of that, so the overheads are the median of the runs' ratios.
    print(f"stack overhead (campaign / its stepSimulation): {off_loop_overhead:4.2f}x  (aim <= 1.5x; the pre-grasp"
          f" images rendered off the loop, the default); the captures {off_loop_capturing_s:5.3f} s"
          f" ({off_loop_capturing_s / in_process_s:4.1%}), the render process {render_process_s:5.3f} s CPU,"
          " start-up included")
    print(f"  with the renders in the loop: {in_loop_overhead:4.2f}x ({in_loop_s:6.2f} s CPU); the captures"
          f" {in_loop_capturing_s:5.3f} s ({in_loop_capturing_s / in_loop_s:4.1%}), of which getCameraImage"
          f" {in_loop_rendering_s:5.3f} s")
    print(f"bare stepSimulation at rest:    {at_rest_s:6.2f} s, {at_rest_s * us:5.1f} us/step "
          f"(campaign / this: {in_process_s / at_rest_s:4.2f}x)")

if __name__ == "__main__":
    main()
