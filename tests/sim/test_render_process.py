"""The simulated camera's render process: the same image as the in-loop render, and a clear error, not a hang, when
the process dies or stops answering. Real PyBullet on both sides, a real child process."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from typing import Callable

import numpy as np
import pytest

from forcepool.collector.campaign import physical_object
from forcepool.datasets.catalog import load_catalog
from forcepool.protocols.errors import DeviceError, DeviceTimeoutError
from forcepool.sim import render_process
from forcepool.sim.rig import SimRig


def _grasp_pose(rig: SimRig, object_id: str, gap_mm: float, height_mm: float) -> None:
    """Place the object and move the pads and the carriage for a while, so the scene is not the start pose."""
    rig.prepare_trial(physical_object(load_catalog().get(object_id)))
    rig.gripper.command_gap(gap_mm)
    rig.arm.move_to_height(height_mm, 20.0)
    for _ in range(600):
        rig.clock.tick()


@pytest.mark.parametrize(
    ("object_id", "gap_mm", "height_mm"),
    [("mustard", 40.0, 8.0), ("plastic_straw", 2.0, 0.0), ("tennis_ball", 90.0, 4.0), ("large_marker", 10.0, 12.0)],
)
def test_the_off_loop_image_is_the_in_loop_render_byte_for_byte(
    make_rig: Callable[..., SimRig], object_id: str, gap_mm: float, height_mm: float
) -> None:
    rig = make_rig(seed=0)
    _grasp_pose(rig, "mustard", 45.0, 3.0)  # the render process's world has had another object before this one
    rig.camera.begin_capture().result(60.0)
    _grasp_pose(rig, object_id, gap_mm, height_mm)
    off_loop = rig.camera.begin_capture().result(60.0)
    in_loop = rig.camera.capture()
    assert off_loop.dtype == np.uint8 and off_loop.shape == (480, 640, 3)
    assert off_loop.tobytes() == in_loop.tobytes()
    assert len(np.unique(in_loop.reshape(-1, 3), axis=0)) >= 2  # the object on the table: not a blank frame


def test_the_loop_goes_on_while_the_image_is_made(make_rig: Callable[..., SimRig]) -> None:
    rig = make_rig(seed=0)
    _grasp_pose(rig, "mustard", 60.0, 0.0)
    capture = rig.camera.begin_capture()
    pose_image = rig.camera.capture()
    rig.arm.move_to_height(40.0, 50.0)  # the scene moves on (the camera rises) before the image is collected
    for _ in range(600):
        rig.clock.tick()
    assert capture.result(60.0).tobytes() == pose_image.tobytes()  # the image of the capture's instant
    assert rig.camera.capture().tobytes() != pose_image.tobytes()


def test_a_dead_render_process_is_a_device_error_and_the_next_capture_starts_a_new_one(
    make_rig: Callable[..., SimRig],
) -> None:
    rig = make_rig(seed=0)
    _grasp_pose(rig, "mustard", 60.0, 0.0)
    rig.camera.begin_capture().result(60.0)
    pid = rig.camera.render_pid
    assert pid is not None
    capture = rig.camera.begin_capture()
    os.kill(pid, signal.SIGKILL)
    start_s = time.monotonic()
    with pytest.raises(DeviceError, match="render process died"):
        capture.result(60.0)
    assert time.monotonic() - start_s < 30.0  # an answer, not the timeout (wide margin: CI is a loaded machine)
    assert capture.done()
    with pytest.raises(DeviceError, match="render process died"):  # asked again, the same answer
        capture.result(0.0)
    image = rig.camera.begin_capture().result(60.0)
    assert rig.camera.render_pid not in (None, pid)
    assert image.tobytes() == rig.camera.capture().tobytes()


def test_a_render_process_that_does_not_answer_is_a_timeout_and_is_stopped(make_rig: Callable[..., SimRig]) -> None:
    rig = make_rig(seed=0)
    _grasp_pose(rig, "mustard", 60.0, 0.0)
    rig.camera.begin_capture().result(60.0)
    pid = rig.camera.render_pid
    assert pid is not None
    os.kill(pid, signal.SIGSTOP)  # alive, but answering nothing
    capture = rig.camera.begin_capture()
    with pytest.raises(DeviceTimeoutError, match="did not answer within 0.5 s"):
        capture.result(0.5)
    assert rig.camera.render_pid is None
    with pytest.raises(ProcessLookupError):  # killed and reaped
        os.kill(pid, 0)


def test_a_closed_rig_leaves_its_render_process_to_the_next_rig_and_exit_stops_it(
    make_rig: Callable[..., SimRig],
) -> None:
    render_process.close_idle()
    rig = make_rig(seed=0)
    _grasp_pose(rig, "mustard", 60.0, 0.0)
    rig.camera.begin_capture().result(60.0)
    pid = rig.camera.render_pid
    assert pid is not None
    rig.shutdown()
    with pytest.raises(DeviceError):
        rig.camera.begin_capture()
    rig.shutdown()  # twice is fine
    # A catalog run opens a rig per object: the next one with the same settings takes the process over.
    same = make_rig(seed=1)
    _grasp_pose(same, "tennis_ball", 60.0, 0.0)
    assert same.camera.begin_capture().result(60.0).tobytes() == same.camera.capture().tobytes()
    assert same.camera.render_pid == pid
    same.shutdown()
    # A rig of other settings gets a process of its own, and the idle one is stopped when that one is left idle.
    other = make_rig(seed=0, camera_fov_deg=50.0)
    _grasp_pose(other, "mustard", 60.0, 0.0)
    assert other.camera.begin_capture().result(60.0).tobytes() == other.camera.capture().tobytes()
    other_pid = other.camera.render_pid
    assert other_pid not in (None, pid)
    other.shutdown()
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
    render_process.close_idle()  # what exit does
    with pytest.raises(ProcessLookupError):
        os.kill(other_pid, 0)


def test_a_process_that_exits_leaves_no_render_process_behind() -> None:
    code = """
from forcepool.collector.campaign import physical_object
from forcepool.datasets.catalog import load_catalog
from forcepool.sim.rig import open_sim_rig
rig = open_sim_rig()
rig.prepare_trial(physical_object(load_catalog().get("mustard")))
rig.camera.begin_capture().result(60.0)
print(rig.camera.render_pid)
rig.shutdown()
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    pid = int(out.stdout.split()[-1])
    with pytest.raises(ProcessLookupError):  # stopped and reaped at exit
        os.kill(pid, 0)
