"""`collect emulate gripper|fingers` as processes, opened by the vendor SDK, by the real drivers, and by a rig file
that `collect doctor` checks device by device."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np
import pytest
from dynamixel_sdk import COMM_SUCCESS, GroupSyncRead, PacketHandler, PortHandler

from forcepool.drivers.forte import open_forte_fingers
from forcepool.drivers.legato import open_legato_gripper
from forcepool.sim.forte_emulator import ForteBoardEmulator

#: The installed entry point of this environment (a bare ``collect`` would be whatever PATH finds first).
COLLECT = str(Path(sys.executable).with_name("collect"))


def start_emulator(*args: str, link: Path) -> subprocess.Popen[str]:
    process = subprocess.Popen(
        [COLLECT, "emulate", *args, "--link", str(link)], stderr=subprocess.PIPE, text=True
    )
    deadline = time.monotonic() + 30
    while not link.is_symlink():
        assert process.poll() is None, process.stderr.read() if process.stderr else ""
        assert time.monotonic() < deadline, "the emulator did not make its link"
        time.sleep(0.05)
    return process


def stop(process: subprocess.Popen[str], sig: int = signal.SIGINT) -> str:
    process.send_signal(sig)
    _, stderr = process.communicate(timeout=30)
    return stderr


@pytest.fixture
def gripper_link(tmp_path: Path) -> Iterator[Path]:
    link = tmp_path / "ttyDXL"
    process = start_emulator("gripper", link=link)
    yield link
    if process.poll() is None:
        stop(process)


@pytest.fixture
def fingers_link(tmp_path: Path) -> Iterator[Path]:
    link = tmp_path / "ttyFORTE"
    process = start_emulator("fingers", "--slipping", link=link)
    yield link
    if process.poll() is None:
        stop(process)


def test_the_vendor_sdk_pings_and_reads_an_emulated_servo(gripper_link: Path) -> None:
    port = PortHandler(str(gripper_link))
    assert port.openPort() and port.setBaudRate(1_000_000)
    packets = PacketHandler(2.0)
    try:
        for servo_id in (1, 2):
            model_number, result, error = packets.ping(port, servo_id)
            assert (model_number, result, error) == (1020, COMM_SUCCESS, 0)
            position, result, error = packets.read4ByteTxRx(port, servo_id, 132)
            assert result == COMM_SUCCESS and error == 0 and 0 <= position < 4096
        sync = GroupSyncRead(port, packets, 132, 4)
        assert sync.addParam(1) and sync.addParam(2)
        assert sync.txRxPacket() == COMM_SUCCESS
        assert sync.isAvailable(2, 132, 4)
    finally:
        port.closePort()


def test_the_emulator_stops_on_ctrl_c_and_removes_its_link(tmp_path: Path) -> None:
    link = tmp_path / "ttyDXL"
    process = start_emulator("gripper", "--ids", "3,4", link=link)
    stderr = stop(process)
    assert process.returncode == 0
    assert "IDs 3, 4" in stderr and "Traceback" not in stderr
    assert not link.exists() and not link.is_symlink()


def test_bad_ids_are_one_line_and_exit_2(tmp_path: Path) -> None:
    done = subprocess.run(
        [COLLECT, "emulate", "gripper", "--link", str(tmp_path / "x"), "--ids", "1,1"],
        capture_output=True, text=True, timeout=60,
    )
    assert done.returncode == 2
    assert done.stderr.startswith("error: --ids must be distinct")


def test_the_real_drivers_run_against_the_emulator_processes(gripper_link: Path, fingers_link: Path, tmp_path) -> None:
    gripper = open_legato_gripper(port=str(gripper_link), force_limit_n=10.0)
    try:
        gripper.command_gap(60.0)
        deadline = time.monotonic() + 10
        while abs(gripper.read_gap_mm() - 60.0) > 1.0:  # the emulated servos move at their profile velocity
            assert time.monotonic() < deadline
            time.sleep(0.01)
    finally:
        gripper.shutdown()
    calibration = ForteBoardEmulator(mode="coupled").calibration()  # the emulator's default gains, inverted
    fingers = open_forte_fingers(port=str(fingers_link), calibration=calibration)
    try:
        slip_seen = False
        deadline = time.monotonic() + 5
        while not slip_seen and time.monotonic() < deadline:  # the emulator sends a slip burst every 0.3 s
            reading = fingers.read()
            slip_seen = reading.slip
            time.sleep(0.002)
        assert slip_seen
        # The constant load was tared when the stream started: the forces read as zero (within the noise).
        assert max(abs(f) for f in reading.finger_forces_n) < 0.1
        assert fingers.stats()["rate_hz"] == pytest.approx(2000, rel=0.2)
    finally:
        fingers.shutdown()


def test_doctor_checks_a_rig_file_of_real_devices_one_by_one(gripper_link: Path, fingers_link: Path, tmp_path) -> None:
    """Gripper and fingers on the emulators, a replay camera from a video file, and a Franka arm whose library is
    not installed here: three healthy rows, and the arm's failure with the extra to install."""
    video = tmp_path / "wrist.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (640, 480))
    for _ in range(3):
        writer.write(np.full((480, 640, 3), 90, np.uint8))
    writer.release()
    ForteBoardEmulator(mode="coupled").calibration().save(tmp_path / "fingers.json")
    rig_file = tmp_path / "bench.toml"
    rig_file.write_text(
        f"""
        name = "bench"
        force_limit_n = 8.0
        [gripper]
        backend = "legato"
        port = "{gripper_link}"
        [tactile]
        backend = "forte"
        port = "{fingers_link}"
        calibration = "fingers.json"
        [camera]
        backend = "opencv"
        source = "{video}"
        loop = true
        [arm]
        backend = "franka"
        host = "172.16.0.2"
        """.replace("\n        ", "\n")
    )
    done = subprocess.run(
        [COLLECT, "doctor", "--rig", str(rig_file), "--json"],
        capture_output=True, text=True, timeout=120, env=dict(os.environ),
    )
    assert done.returncode == 4, done.stderr
    report = json.loads(done.stdout)
    by_kind = {d["kind"]: d for d in report["devices"]}
    assert [by_kind[k]["healthy"] for k in ("gripper", "tactile", "camera", "arm")] == [True, True, True, False]
    assert by_kind["tactile"]["rate_hz"] == pytest.approx(2000, rel=0.2)
    assert "forcepool[franka]" in (by_kind["arm"]["error"] or "") + (by_kind["arm"]["hint"] or "")


_HOST = """
import sys, time
from forcepool.drivers.legato import open_legato_gripper
gripper = open_legato_gripper(port=sys.argv[1], force_limit_n=10.0)
gripper.command_gap(40.0)
print("holding", flush=True)
time.sleep(120)
"""


def _torque_enable(link: Path) -> list[int]:
    port = PortHandler(str(link))
    assert port.openPort() and port.setBaudRate(1_000_000)
    packets = PacketHandler(2.0)
    try:
        values = []
        for servo_id in (1, 2):
            value, result, error = packets.read1ByteTxRx(port, servo_id, 64)  # Torque Enable
            assert result == COMM_SUCCESS, packets.getTxRxResult(result)
            values.append(value)
        return values
    finally:
        port.closePort()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT], ids=lambda s: s.name)
def test_a_host_process_stopped_by_a_signal_leaves_the_servos_with_torque_off(
    gripper_link: Path, sig: signal.Signals
) -> None:
    host = subprocess.Popen([sys.executable, "-c", _HOST, str(gripper_link)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert host.stdout is not None and host.stdout.readline().strip() == "holding", host.stderr
    except AssertionError:
        host.kill()
        raise
    host.send_signal(sig)
    _, stderr = host.communicate(timeout=60)
    assert host.returncode != 0 and "Traceback" not in stderr or sig is signal.SIGINT, stderr
    # The vendor SDK reads the servos the dead host held: both are limp.
    assert _torque_enable(gripper_link) == [0, 0]
