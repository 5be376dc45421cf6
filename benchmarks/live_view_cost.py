"""What `--live` costs the control loop: the mustard campaign in this process with the live view served (and one
WebSocket viewer subscribed to every topic) against the same campaign without it, measured in the same run.

The live view lives in the trial-log worker process, so the figure that matters is the control process's own CPU
per control step; the worker's CPU is printed too. Prints the median of --repeats runs of each.

Usage: python benchmarks/live_view_cost.py [--repeats N]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import websockets

from forcepool.collector.campaign import run_campaign
from forcepool.collector.live_view import LiveAddress
from forcepool.collector.log_worker import LogWorker
from forcepool.collector.params import ProtocolParams
from forcepool.datasets.catalog import load_catalog
from forcepool.datasets.pool import Pool
from forcepool.drivers.registry import open_rig


def _viewer(url: str) -> None:
    """A Foxglove client subscribed to every advertised topic, reading until the connection closes (run as a
    process of its own, as Foxglove is: it must not share the control loop's interpreter)."""
    async def watch() -> None:
        async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None) as connection:
            subscribed = 0
            async for frame in connection:
                if isinstance(frame, str) and json.loads(frame)["op"] == "advertise":
                    channels = json.loads(frame)["channels"]
                    await connection.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": subscribed + i, "channelId": c["id"]} for i, c in enumerate(channels)]}))
                    subscribed += len(channels)

    try:
        asyncio.run(watch())
    except websockets.ConnectionClosed:
        pass


def one_campaign(workdir: Path, live: bool) -> tuple[float, float, int]:
    """Control-process CPU s, log-worker CPU s and control steps of one mustard campaign."""
    obj = load_catalog().get("mustard")
    children_before = resource.getrusage(resource.RUSAGE_CHILDREN)
    with open_rig("sim", seed=0) as rig:
        with LogWorker(LiveAddress("127.0.0.1", 0) if live else None) as worker:
            viewer = None
            if worker.live_url is not None:
                viewer = subprocess.Popen([sys.executable, __file__, "--viewer", worker.live_url])
                time.sleep(2.0)  # connected and subscribed before the first trial
            start_cpu_s = time.process_time()
            run_campaign(rig, obj, ProtocolParams(), Pool(workdir / f"pool-{live}"), seed=0, log_worker=worker)
            loop_cpu_s = time.process_time() - start_cpu_s
        if viewer is not None:
            viewer.wait(timeout=60)
        steps = round(rig.clock.now_s() / rig.clock.period_s)
    children_after = resource.getrusage(resource.RUSAGE_CHILDREN)
    worker_cpu_s = (children_after.ru_utime + children_after.ru_stime
                    - children_before.ru_utime - children_before.ru_stime)  # the viewer's CPU counts here too
    return loop_cpu_s, worker_cpu_s, steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--viewer", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.viewer:
        _viewer(args.viewer)
        return
    with tempfile.TemporaryDirectory() as folder:
        runs = {live: [one_campaign(Path(folder) / str(i), live) for i in range(args.repeats)]
                for live in (False, True)}
    for live, label in ((False, "without --live"), (True, "with --live  ")):
        loop_us = statistics.median(cpu / steps * 1e6 for cpu, _, steps in runs[live])
        worker_s = statistics.median(worker for _, worker, _ in runs[live])
        print(f"{label}: control loop {loop_us:6.1f} us of CPU a step, worker and viewer {worker_s:5.2f} s of CPU")
    ratio = (statistics.median(c / s for c, _, s in runs[True]) / statistics.median(c / s for c, _, s in runs[False]))
    print(f"control loop with --live / without: {ratio:.3f}x")


if __name__ == "__main__":
    main()
