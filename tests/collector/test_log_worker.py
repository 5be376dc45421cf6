"""Trial logs written by the worker process: complete files, Ctrl-C immunity, and no unreadable log on a crash."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from forcepool.collector.log_worker import BATCH_CALLS, LogWorker
from forcepool.datasets.trial_log import read_trial_log
from forcepool.protocols.errors import PoolError

METADATA = {"protocol": {"version": "1"}, "object": {"id": "cube"}, "rig": {"name": "test"}, "trial": {"index": 1}}


def write_some(log, samples: int) -> None:
    for i in range(samples):
        t_s = i * 0.002
        log.tactile(t_s, t_s, (0.1 + i * 1e-4, 0.2), i % 7 == 0)
        if i % 5 == 0:
            log.gripper_state(t_s, 50.0, 49.0)
            log.arm_state(t_s, i * 0.01)
    log.event(0.5, "transition", "closing -> lifting", state_from="closing", state_to="lifting")
    log.arm_command(0.5, 50.0, 5.0)


def test_worker_writes_a_complete_log_that_reads_back(tmp_path: Path) -> None:
    image = np.random.default_rng(1).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    with LogWorker() as worker:
        for trial in (1, 2):
            path = tmp_path / f"trial-{trial}.mcap"
            image_file = tmp_path / f"trial-{trial}.png"
            with worker.open(path, 1_000_000_000, METADATA, image_path=image_file) as log:
                log.pregrasp_image(0.0, image)
                write_some(log, 3 * BATCH_CALLS + 11)
            back = read_trial_log(path)
            assert back.complete
            assert len(back.tactile) == 3 * BATCH_CALLS + 11
            assert back.tactile["grasp_force_n"].iloc[10] == pytest.approx(0.3 + 10e-4)
            assert np.array_equal(back.pregrasp_image, image)
            assert np.array_equal(cv2.cvtColor(cv2.imread(str(image_file)), cv2.COLOR_BGR2RGB), image)
            assert [e["kind"] for e in back.events] == ["transition"]
            assert back.metadata["object"] == {"id": "cube"}


def test_ctrl_c_at_the_terminal_does_not_reach_the_worker(tmp_path: Path) -> None:
    path = tmp_path / "trial.mcap"
    # A control process that gets Ctrl-C the way a terminal sends it: SIGINT to its whole process group.
    script = textwrap.dedent(f"""
        import os, signal, time
        from forcepool.collector.log_worker import LogWorker
        interrupted = []
        signal.signal(signal.SIGINT, lambda *_: interrupted.append(True))
        with LogWorker() as worker:
            with worker.open({str(path)!r}, 0, {METADATA!r}) as log:
                for i in range(100):
                    log.tactile(i * 0.002, i * 0.002, (0.1, 0.2), False)
                os.killpg(os.getpgrp(), signal.SIGINT)
                time.sleep(0.5)
                for i in range(100, 200):
                    log.tactile(i * 0.002, i * 0.002, (0.1, 0.2), False)
        assert interrupted
    """)
    proc = subprocess.run([sys.executable, "-c", script], timeout=120, capture_output=True, text=True,
                          start_new_session=True)
    assert proc.returncode == 0, proc.stderr
    assert len(read_trial_log(path).tactile) == 200


def test_a_dead_worker_is_a_pool_error_not_a_hang(tmp_path: Path) -> None:
    with LogWorker() as worker:
        log = worker.open(tmp_path / "trial.mcap", 0, METADATA)
        write_some(log, 10)
        os.kill(worker.pid, signal.SIGKILL)
        time.sleep(0.2)
        with pytest.raises(PoolError, match="writer process"):
            write_some(log, 3 * BATCH_CALLS)
            log.close()


def test_log_is_finished_when_the_control_process_is_killed(tmp_path: Path) -> None:
    path = tmp_path / "trial.mcap"
    script = textwrap.dedent(f"""
        import os, signal
        from forcepool.collector.log_worker import LogWorker
        worker = LogWorker()
        log = worker.open({str(path)!r}, 0, {METADATA!r})
        for i in range(2000):
            log.tactile(i * 0.002, i * 0.002, (0.1, 0.2), False)
        log._flush()
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", script], timeout=120)
    assert proc.returncode == -signal.SIGKILL
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            back = read_trial_log(path)
            if back.complete:
                break
        except PoolError:
            pass
        time.sleep(0.1)
    back = read_trial_log(path)
    assert back.complete
    assert len(back.tactile) == 2000
