"""Slip onset in the emulated fingers to the tightening command's bytes arriving at the emulated servo.

Runs the mustard protocol on the emulated rig (the real FORTE driver and slip detector, the real LEGATO driver, the
collector unchanged) and times every slip that led to a tightening, in two shares:

- the detector's share, in stream time: from the onset of a slip's vibration (the object starting to slide in the
  simulation; while a slide goes on, the emulated board repeats its vibration burst every burst_period_s, and
  each burst is an onset) to the first sample at which the driver's band-power detector flags it. On hardware
  this is the same number of samples of the 2 kHz stream.
- the host's share, in wall time: from the control loop reading that flag to the emulated servo accepting the
  goal-position write the tightening sent (one pass of the loop: observe, state machine, sync write over the
  pseudo-terminal). On hardware add up to one control period (2 ms) for the loop to come round to the flag,
  and the wire time of the write.

Aims (issue 3): under 100 ms end to end (the paper's slip latency); the host's share under 5 ms at p99.

Usage: python benchmarks/slip_latency.py [--trials N] [--object ID]
"""

from __future__ import annotations

import argparse
import bisect
import tempfile
import time
from pathlib import Path

import numpy as np

from forcepool.collector.campaign import run_campaign
from forcepool.collector.params import ProtocolParams
from forcepool.datasets.catalog import load_catalog
from forcepool.datasets.pool import Pool
from forcepool.drivers.interfaces import TactileReading
from forcepool.protocols import xm430
from forcepool.sim.emulated_rig import open_emulated_rig

GOAL_POSITION_ADDRESS = xm430.register("goal_position").address


def measure(object_id: str, trials: int) -> tuple[list[float], list[float], int, int]:
    """Detector shares (s of stream time) and host shares (s of wall time) of every slip that was tightened on."""
    slides: list[list[float]] = []  # [start, end] in simulated time of each stretch of true slip
    flagged: list[tuple[float, float]] = []  # (stream time, wall time) of each read whose slip flag is set
    writes_wall_s: list[float] = []
    with open_emulated_rig(seed=0) as rig, tempfile.TemporaryDirectory() as workdir:
        truth_read, driver_read = rig.truth.read, rig.tactile.read
        was_slipping = [False]

        def read_truth() -> TactileReading:
            reading = truth_read()
            if reading.slip and not was_slipping[0]:
                slides.append([reading.t_s, float("inf")])
            elif was_slipping[0] and not reading.slip:
                slides[-1][1] = reading.t_s
            was_slipping[0] = reading.slip
            return reading

        def read_driver() -> TactileReading:
            reading = driver_read()
            if reading.slip:
                flagged.append((reading.t_s, time.perf_counter()))
            return reading

        def on_write(servo_id: int, address: int, wall_s: float) -> None:
            if address == GOAL_POSITION_ADDRESS and servo_id == rig.gripper_settings.left_id:
                writes_wall_s.append(wall_s)

        rig.truth.read = read_truth  # type: ignore[method-assign]
        rig.tactile.read = read_driver  # type: ignore[method-assign]
        rig.servos.on_write = on_write
        obj = load_catalog().get(object_id)
        result = run_campaign(rig, obj, ProtocolParams(trials=trials), Pool(Path(workdir) / "pool"), seed=0)
        period_s = rig.board.burst_period_s
    tightenings = sum(t.tightenings for t in result.trials)

    onsets_s = [start + k * period_s for start, end in slides for k in range(int((end - start) // period_s) + 1)]
    flagged_t_s = [t for t, _ in flagged]
    detector_s: list[float] = []
    for onset_s in onsets_s:
        first = bisect.bisect_left(flagged_t_s, onset_s)
        if first < len(flagged) and flagged_t_s[first] - onset_s < period_s:
            detector_s.append(flagged_t_s[first] - onset_s)
    host_s: list[float] = []
    flagged_wall = [wall for _, wall in flagged]
    for write_s in writes_wall_s:
        before = bisect.bisect_right(flagged_wall, write_s) - 1
        if before >= 0 and write_s - flagged_wall[before] < 0.05:  # a write that answered a flag of this pass
            host_s.append(write_s - flagged_wall[before])
    return detector_s, host_s, tightenings, len(onsets_s)


def percentiles_ms(values_s: list[float]) -> str:
    if not values_s:
        return "none"
    p50, p99 = np.percentile(np.array(values_s) * 1e3, [50, 99])
    return f"p50 {p50:.2f} ms, p99 {p99:.2f} ms (n = {len(values_s)})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=1)
    parser.add_argument("--object", default="mustard")
    args = parser.parse_args()
    detector_s, host_s, tightenings, onsets = measure(args.object, args.trials)
    print(f"{args.object}, {args.trials} trial(s) on the emulated rig: {tightenings} tightenings, {onsets} slip "
          f"vibration onsets, {len(detector_s)} of them flagged")
    print(f"detector's share (slip onset -> flag, stream time): {percentiles_ms(detector_s)}")
    print(f"host's share (flag read -> goal write at the servo, wall time): {percentiles_ms(host_s)}")
    if detector_s and host_s:
        d50, d99 = np.percentile(detector_s, [50, 99])
        h50, h99 = np.percentile(host_s, [50, 99])
        print(f"end to end (sum of the shares): p50 {(d50 + h50) * 1e3:.1f} ms, p99 {(d99 + h99) * 1e3:.1f} ms "
              "(aim: under 100 ms; host's share under 5 ms at p99)")


if __name__ == "__main__":
    main()
