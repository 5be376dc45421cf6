"""The pre-grasp image made off the control loop (the sim's render process) in a campaign: logged with its capture
time, kept as the session's image, and a dead render process a device fault of its trial, not a hang or a lost
session. Real PyBullet, a real render process, real files read back."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np
import pytest

from forcepool.collector import trial as trial_module
from forcepool.collector.campaign import run_campaign
from forcepool.collector.params import ProtocolParams
from forcepool.datasets.catalog import load_catalog
from forcepool.datasets.pool import Pool
from forcepool.datasets.records import SessionStatus
from forcepool.datasets.trial_log import read_trial_log
from forcepool.sim.backends import SimCamera
from forcepool.sim.rig import SimRig, open_sim_rig


@pytest.fixture
def rig() -> Iterator[SimRig]:
    with open_sim_rig(seed=0) as opened:
        assert isinstance(opened, SimRig)
        yield opened


def test_a_campaign_whose_render_process_dies_ends_its_trial_as_a_device_fault_and_keeps_the_session(
    tmp_path: Path, rig: SimRig
) -> None:
    begin = rig.camera.begin_capture

    def begin_then_kill():  # the real render process, killed as it works on the capture
        capture = begin()
        assert rig.camera.render_pid is not None
        os.kill(rig.camera.render_pid, signal.SIGKILL)
        return capture

    rig.camera.begin_capture = begin_then_kill  # type: ignore[method-assign]
    pool = Pool(tmp_path / "pool")
    start_s = time.monotonic()
    result = run_campaign(rig, load_catalog().get("mustard"), ProtocolParams(trials=1), pool, seed=0)
    assert time.monotonic() - start_s < 60.0
    assert result.status == SessionStatus.DEVICE_FAULT
    [trial] = result.trials
    assert trial.status == "device_fault" and trial.image is None
    assert "CaptureImage failed: DeviceError: the render process died" in (trial.reason or "")
    assert rig.arm.read_height_mm() == pytest.approx(0.0, abs=0.5)  # ended in order: lowered, opened
    [session] = pool.sessions("mustard")
    assert session.record["failure_reason"] == result.failure_reason
    log = read_trial_log(session.trials[0].log_path)
    assert log.complete and log.pregrasp_image is None


def test_a_render_process_that_stops_answering_is_a_timeout_fault_of_its_trial(
    tmp_path: Path, rig: SimRig, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(trial_module, "CAPTURE_TIMEOUT_S", 0.05)  # a trial's 10,000 steps take longer than this
    begin = rig.camera.begin_capture

    def begin_then_stop():  # the real render process, stopped (alive, answering nothing) as it works on the capture
        capture = begin()
        assert rig.camera.render_pid is not None
        os.kill(rig.camera.render_pid, signal.SIGSTOP)
        return capture

    rig.camera.begin_capture = begin_then_stop  # type: ignore[method-assign]
    result = run_campaign(rig, load_catalog().get("mustard"), ProtocolParams(trials=1), Pool(tmp_path / "pool"),
                          seed=0)
    [trial] = result.trials
    assert trial.status == "device_fault" and trial.image is None
    assert "CaptureImage failed: DeviceTimeoutError: the render process did not answer" in (trial.reason or "")
    assert rig.camera.render_pid is None  # killed; the next capture starts a new one
    assert begin().result(60.0).tobytes() == rig.camera.capture().tobytes()


def test_a_campaign_logs_the_off_loop_image_at_its_capture_time_and_keeps_it_as_the_session_image(
    tmp_path: Path, rig: SimRig
) -> None:
    images: list[np.ndarray] = []
    begin = rig.camera.begin_capture

    def begin_and_render_here():  # the in-loop render of the same instant, for comparison
        images.append(rig.camera.capture())
        return begin()

    rig.camera.begin_capture = begin_and_render_here  # type: ignore[method-assign]
    pool = Pool(tmp_path / "pool")
    result = run_campaign(rig, load_catalog().get("mustard"), ProtocolParams(trials=1, verify=False), pool, seed=0)
    assert result.status == SessionStatus.MEASURED
    [trial] = pool.sessions("mustard")[0].trials
    log = read_trial_log(trial.log_path)
    capturing_t_s = next(e["t_s"] for e in log.events if e.get("state_to") == "capturing")
    # Stamped with the step of the capture, though it was written later (readers order messages by log time).
    assert log.pregrasp_t_s == pytest.approx(capturing_t_s, abs=1e-6)
    assert log.pregrasp_image is not None and log.pregrasp_image.tobytes() == images[0].tobytes()
    assert trial.image_path is not None
    on_disk = cv2.cvtColor(cv2.imread(str(trial.image_path), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    assert on_disk.tobytes() == images[0].tobytes()


def test_where_the_image_is_rendered_changes_no_force(tmp_path: Path) -> None:
    forces = {}
    for off_loop in (True, False):
        with open_sim_rig(seed=5) as rig:
            assert isinstance(rig.camera, SimCamera)
            rig.camera.off_loop = off_loop
            result = run_campaign(rig, load_catalog().get("mustard"), ProtocolParams(trials=1, verify=False),
                                  Pool(tmp_path / f"pool-{off_loop}"), seed=5)
            forces[off_loop] = (result.trial_forces_n, result.trials[0].peak_force_n, rig.clock.now_s())
            assert (rig.camera.render_pid is not None) == off_loop
    assert forces[True] == forces[False]  # bit for bit: a render does not advance simulated time
