"""What one LEGATO control step costs through the driver, against the same transaction made with dynamixel_sdk.

A control step is one SYNC WRITE of both goal positions and one SYNC READ of present current, velocity and position
(126..135) of both servos. The script runs N steps through LegatoGripper (command_gap + read_gap_mm) and N steps of
the same two packets with the vendor SDK (GroupSyncWrite.txPacket + GroupSyncRead.txRxPacket + getData), both over
the pseudo-terminal of one servo emulator, and prints p50 and p99 per step in microseconds and the ratios.

The emulator runs in a child process, as a real bus would be outside the host's interpreter: in the same process
the SDK's busy-polling read loop would compete with the emulator thread for the GIL and the figures would measure
that instead. The pseudo-terminal has no wire time: on a real U2D2 at 1 Mbps add about 0.6 ms of transfer and the
servos' Return Delay Time, and the FTDI latency timer (set it to 1 ms).

Usage: python benchmarks/dynamixel_step_latency.py [--iterations N] [--warmup N]
"""

from __future__ import annotations

import argparse
import multiprocessing
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

from forcepool.drivers.legato import open_legato_gripper
from forcepool.protocols import xm430
from forcepool.sim.dynamixel_emulator import serve_gripper_emulator

IDS = (1, 2)


def _serve(link: str, stop: Any) -> None:
    serve_gripper_emulator(link, IDS, stop)


def _percentiles_us(samples_ns: list[int]) -> tuple[float, float]:
    ordered = sorted(samples_ns)
    p50 = statistics.median(ordered) / 1000.0
    p99 = ordered[min(len(ordered) - 1, int(round(0.99 * (len(ordered) - 1))))] / 1000.0
    return p50, p99


def _time(step: Callable[[int], None], iterations: int, warmup: int) -> list[int]:
    for i in range(warmup):
        step(i)
    samples = []
    for i in range(iterations):
        start = time.perf_counter_ns()
        step(i)
        samples.append(time.perf_counter_ns() - start)
    return samples


def bench_driver(port: str, iterations: int, warmup: int) -> list[int]:
    """Steps through LegatoGripper: one command_gap (sync write) and one read_gap_mm (sync read)."""
    gripper = open_legato_gripper(port=port, force_limit_n=10.0)
    try:
        gaps = (40.0, 41.0)

        def step(i: int) -> None:
            gripper.command_gap(gaps[i & 1])
            gripper.read_gap_mm()

        samples = _time(step, iterations, warmup)
        stats = gripper.stats()
        assert stats["retries"] == 0, stats
        return samples
    finally:
        gripper.shutdown()


def bench_sdk(port_name: str, iterations: int, warmup: int) -> list[int]:
    """The same two packets with dynamixel_sdk: GroupSyncWrite of goal position, GroupSyncRead of 126..135."""
    import dynamixel_sdk as sdk

    port = sdk.PortHandler(port_name)
    if not (port.openPort() and port.setBaudRate(1_000_000)):
        raise SystemExit(f"dynamixel_sdk could not open {port_name}")
    handler = sdk.PacketHandler(2.0)
    try:
        for servo_id in IDS:
            handler.write1ByteTxRx(port, servo_id, 64, 1)
        address, length = xm430.block_span("present_current", "present_position")
        writer = sdk.GroupSyncWrite(port, handler, 116, 4)
        reader = sdk.GroupSyncRead(port, handler, address, length)
        goals = [[list((2048 + 300 + k * 10).to_bytes(4, "little")) for k in (0, 1)] for _ in IDS]
        for index, servo_id in enumerate(IDS):
            writer.addParam(servo_id, goals[index][0])
            reader.addParam(servo_id)
        failures = 0

        def step(i: int) -> None:
            nonlocal failures
            for index, servo_id in enumerate(IDS):
                writer.changeParam(servo_id, goals[index][i & 1])
            writer.txPacket()
            if reader.txRxPacket() != sdk.COMM_SUCCESS:
                failures += 1
                return
            for servo_id in IDS:
                reader.getData(servo_id, 126, 2)
                reader.getData(servo_id, 128, 4)
                reader.getData(servo_id, 132, 4)

        samples = _time(step, iterations, warmup)
        if failures:
            print(f"dynamixel_sdk: {failures} sync reads failed")
        return samples
    finally:
        port.closePort()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--iterations", type=int, default=3000)
    parser.add_argument("--warmup", type=int, default=200)
    args = parser.parse_args()

    context = multiprocessing.get_context("spawn")
    with tempfile.TemporaryDirectory() as folder:
        link = str(Path(folder) / "ttyDXL")
        stop = context.Event()
        server = context.Process(target=_serve, args=(link, stop), daemon=True)
        server.start()
        try:
            deadline = time.monotonic() + 10.0
            while not Path(link).is_symlink():
                if time.monotonic() > deadline or not server.is_alive():
                    raise SystemExit("the emulator did not start")
                time.sleep(0.02)
            driver = _percentiles_us(bench_driver(link, args.iterations, args.warmup))
            vendor = _percentiles_us(bench_sdk(link, args.iterations, args.warmup))
        finally:
            stop.set()
            server.join(timeout=5.0)
    print(f"one control step (sync write + sync read of 2 servos), {args.iterations} iterations over a pty:")
    print(f"  LegatoGripper   p50 {driver[0]:8.1f} us   p99 {driver[1]:8.1f} us")
    print(f"  dynamixel_sdk   p50 {vendor[0]:8.1f} us   p99 {vendor[1]:8.1f} us")
    print(f"  ratio driver/sdk: p50 {driver[0] / vendor[0]:.2f}   p99 {driver[1] / vendor[1]:.2f}")


if __name__ == "__main__":
    main()
