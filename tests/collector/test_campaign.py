"""Campaigns on the real simulation: F*, the pool, the logs, interrupts and device faults."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from forcepool.collector.campaign import run_campaign
from forcepool.collector.machine_io import Observation
from forcepool.collector.params import ProtocolParams
from forcepool.collector.trial_machine import State, TrialMachine
from forcepool.datasets.catalog import load_catalog
from forcepool.datasets.pool import Pool
from forcepool.datasets.pool_table import load_pool_table
from forcepool.datasets.records import SessionStatus
from forcepool.datasets.trial_log import read_trial_log
from forcepool.drivers.registry import open_rig
from forcepool.protocols.errors import DeviceFaultError, PoolError


@pytest.fixture
def mustard():
    return load_catalog().get("mustard")


def test_a_campaign_records_every_trial_and_its_log(tmp_path: Path, mustard) -> None:
    pool = Pool(tmp_path / "pool")
    with open_rig("sim", seed=3) as rig:
        result = run_campaign(rig, mustard, ProtocolParams(trials=2), pool, seed=3)
    assert result.status == SessionStatus.MEASURED
    [session] = pool.sessions("mustard")
    assert session.dir == result.session_dir
    assert session.record["protocol"]["version"] == "2"
    assert session.record["rig"]["name"] == "sim"
    assert session.record["seed"] == 3
    assert session.record["object"]["mass_g"] == mustard.mass_g
    for trial in session.trials:
        log = read_trial_log(trial.log_path)
        assert log.complete
        assert log.metadata["trial"]["index"] == trial.index
        assert log.metadata["object"]["id"] == "mustard"
        assert log.pregrasp_image is not None and log.pregrasp_image.shape == (480, 640, 3)
        states = [e["state_to"] for e in log.events if e["kind"] == "transition"]
        assert states == [s.value for s in State]
        slips = [e for e in log.events if e["kind"] == "slip"]
        assert len(slips) == trial.slip_events
        # The log's force at the end of the hold is the trial's force.
        hold = log.tactile[log.tactile["t_s"] <= next(e["t_s"] for e in log.events if e["kind"] == "outcome")]
        assert hold["grasp_force_n"].iloc[-50:].mean() == pytest.approx(trial.force_n, abs=0.1)
        assert trial.image_path is not None and trial.image_path.is_file()
    # The label is verified: the evidence lifts are in the record, each with a complete log read back.
    verification = session.record["verification"]
    assert session.record["verified"] is True and session.verified
    assert session.f_star_n == verification["f_star_n"] == result.f_star_n
    assert session.record["f_star_protocol_n"] == result.f_star_protocol_n
    roles = {lift["evidence"]: lift for lift in verification["lifts"] if lift["evidence"]}
    assert roles["held_at_f_star"]["target_force_n"] == result.f_star_n
    assert roles["failed_below_f_star"]["target_force_n"] == pytest.approx(result.f_star_n - 0.25)
    for lift in verification["lifts"]:
        log = read_trial_log(session.dir / lift["log"])
        assert log.complete and log.metadata["trial"]["kind"] == "verification"
        assert log.pregrasp_image is None
        outcomes = [e["fields"]["outcome"] for e in log.events if e["kind"] == "outcome"]
        assert outcomes == [lift["outcome"]]
    table = load_pool_table(tmp_path / "pool")
    assert list(table["id"]) == ["mustard"]
    assert table.iloc[0]["f_star_n"] == result.f_star_n
    assert bool(table.iloc[0]["f_star_verified"])


def test_same_seed_same_result_and_remeasuring_adds_a_session(tmp_path: Path, mustard) -> None:
    pool = Pool(tmp_path / "pool")
    forces = []
    for _ in range(2):
        with open_rig("sim", seed=11) as rig:
            forces.append(run_campaign(rig, mustard, ProtocolParams(trials=1), pool, seed=11).trial_forces_n)
    assert forces[0] == forces[1]
    assert len(pool.sessions("mustard")) == 2
    assert load_pool_table(tmp_path / "pool").iloc[0]["n_sessions"] == 2


def test_ctrl_c_during_a_lift_lowers_opens_and_records_the_session(tmp_path: Path, mustard) -> None:
    pool = Pool(tmp_path / "pool")
    seen: dict[str, float] = {}

    def interrupt_mid_lift(obs: Observation, machine: TrialMachine) -> None:
        if machine.state is State.LIFTING and obs.height_mm > 20 and "at_mm" not in seen:
            seen["at_mm"] = obs.height_mm
            raise KeyboardInterrupt

    with open_rig("sim", seed=0) as rig:
        with pytest.raises(KeyboardInterrupt):
            run_campaign(rig, mustard, ProtocolParams(), pool, seed=0, on_step=interrupt_mid_lift)
        assert rig.arm.read_height_mm() == pytest.approx(0.0, abs=0.5)
        assert rig.gripper.read_gap_mm() == pytest.approx(rig.gripper.open_gap_mm, abs=1.0)
    [session] = pool.sessions("mustard")
    assert session.status == "aborted"
    assert [t.status for t in session.trials] == ["aborted"]
    events = read_trial_log(session.trials[0].log_path).events
    assert [e["state_to"] for e in events if e["kind"] == "transition"][-3:] == ["lowering", "releasing", "done"]


def test_a_device_fault_ends_the_trial_safely_and_is_recorded(tmp_path: Path, mustard) -> None:
    pool = Pool(tmp_path / "pool")
    with open_rig("sim", seed=0) as rig:
        real_read = rig.tactile.read
        calls = {"n": 0}

        def failing_read():
            calls["n"] += 1
            if calls["n"] == 3000:  # mid-lift
                raise DeviceFaultError("tactile board reports overload", bits=["overload"])
            return real_read()

        rig.tactile.read = failing_read  # a fault injected at the device boundary
        result = run_campaign(rig, mustard, ProtocolParams(), pool, seed=0)
        assert rig.arm.read_height_mm() == pytest.approx(0.0, abs=0.5)
    # A device fault is its own status: the rig needs a look, not the object teleoperation.
    assert result.status == SessionStatus.DEVICE_FAULT
    assert [t.status for t in result.trials] == ["device_fault"]
    assert "overload" in result.failure_reason
    assert pool.sessions("mustard")[0].record["failure_reason"] == result.failure_reason
    # pool pending lists it with what to do about it: check the rig, not teleoperate.
    from forcepool.collector.pending import pending_objects

    [pending] = pending_objects(pool)
    assert pending.status == "device_fault" and "collect doctor" in pending.next_step


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP], ids=lambda s: s.name)
def test_a_stop_signal_to_collect_run_lowers_opens_exits_130_and_records_the_session(
    tmp_path: Path, sig: signal.Signals
) -> None:
    collect = str(Path(sys.executable).with_name("collect"))
    proc = subprocess.Popen(
        [collect, "run", "--object", "mustard", "--json"], cwd=tmp_path,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    staging = tmp_path / "pool" / ".staging"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (staging.is_dir() and any(staging.iterdir())):
        time.sleep(0.02)
    time.sleep(0.5)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    # --json still prints what was recorded.
    assert json.loads(stdout)["status"] == "aborted"
    assert "interrupted" in stderr and "Traceback" not in stderr
    [session] = Pool(tmp_path / "pool").sessions("mustard")
    assert session.status == "aborted"
    assert not any((tmp_path / "pool" / ".staging").iterdir())
    # The last trial was stopped in order: the log ends with the arm down and the gripper open.
    trial = session.trials[-1]
    assert trial.status == "aborted"
    if sig is not signal.SIGINT:
        assert sig.name in trial.reason
    log = read_trial_log(trial.log_path)
    assert log.complete
    states = [e["state_to"] for e in log.events if e["kind"] == "transition"]
    assert states[-2:] == ["releasing", "done"]


def test_a_second_ctrl_c_stops_the_arm_at_once(tmp_path: Path, mustard) -> None:
    pool = Pool(tmp_path / "pool")
    interrupts = {"n": 0, "at_mm": 0.0}

    def interrupt_twice(obs: Observation, machine: TrialMachine) -> None:
        if machine.state is State.LIFTING and obs.height_mm > 20 and interrupts["n"] == 0:
            interrupts["n"] = 1
            raise KeyboardInterrupt
        if machine.state is State.LOWERING and interrupts["n"] == 1:
            interrupts["n"] = 2
            interrupts["at_mm"] = obs.height_mm
            raise KeyboardInterrupt

    with open_rig("sim", seed=0) as rig:
        with pytest.raises(KeyboardInterrupt):
            run_campaign(rig, mustard, ProtocolParams(), pool, seed=0, on_step=interrupt_twice)
        assert interrupts["n"] == 2
        for _ in range(1000):
            rig.clock.tick()
        # Stopped where it was, not lowered further; the gripper is opening.
        assert rig.arm.read_height_mm() == pytest.approx(interrupts["at_mm"], abs=2.0)
        assert rig.gripper.read_gap_mm() > 90.0
    [session] = pool.sessions("mustard")
    assert session.status == "aborted"
    [trial] = session.trials
    assert trial.status == "aborted" and "second interrupt" in trial.reason
    assert read_trial_log(trial.log_path).complete


def test_start_force_is_not_overshot_on_the_simulation(tmp_path: Path, mustard) -> None:
    with open_rig("sim", seed=5) as rig:
        result = run_campaign(rig, mustard, ProtocolParams(trials=1), Pool(tmp_path / "pool"), seed=5)
    log = read_trial_log(result.session_dir / result.trials[0].log)
    start_t = next(e["t_s"] for e in log.events if e["kind"] == "start_force")
    first_tighten_t = next(e["t_s"] for e in log.events if e["kind"] == "tighten")
    grasp = log.tactile[(log.tactile["t_s"] >= start_t) & (log.tactile["t_s"] < first_tighten_t)]["grasp_force_n"]
    assert len(grasp) > 0
    assert grasp.max() <= 0.25 + 0.1


def test_a_short_object_slides_out_and_is_recorded_as_dropped(tmp_path: Path) -> None:
    from forcepool.datasets.catalog import CatalogObject

    puck = CatalogObject(
        id="puck", name="heavy puck", category="cylinder", mass_g=450.0, shape="box",
        size_mm=(60.0, 60.0, 4.0), friction=0.5,
    )
    with open_rig("sim", seed=0) as rig:
        result = run_campaign(rig, puck, ProtocolParams(), Pool(tmp_path / "pool"), seed=0)
    assert result.status == SessionStatus.NEEDS_TELEOP
    assert [t.status for t in result.trials] == ["dropped"]
    assert "lost" in result.failure_reason


def _kill_the_log_worker() -> None:
    """SIGKILL this process's trial log writer child (found by its command line)."""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes()
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        if ppid == os.getpid() and b"forcepool.collector.log_worker" in cmdline:
            os.kill(int(entry.name), signal.SIGKILL)
            return
    raise AssertionError("no log worker child found")


def test_a_dead_log_writer_mid_lift_lowers_opens_and_commits_the_trials_before_it(tmp_path: Path, mustard) -> None:
    pool = Pool(tmp_path / "pool")
    killed = {"at_mm": None}

    def kill_mid_lift(obs: Observation, machine: TrialMachine) -> None:
        if killed["at_mm"] is None and machine.state is State.LIFTING and obs.height_mm > 20.0 and \
                trial_index["n"] == 2:
            killed["at_mm"] = obs.height_mm
            _kill_the_log_worker()

    trial_index = {"n": 0}
    with open_rig("sim", seed=0) as rig:
        with pytest.raises(PoolError, match="log"):
            run_campaign(rig, mustard, ProtocolParams(), pool, seed=0, on_step=kill_mid_lift,
                         on_trial_start=lambda index: trial_index.update(n=index))
        # Stopped in order before the error: the arm down, the gripper open.
        assert rig.arm.read_height_mm() == pytest.approx(0.0, abs=0.5)
        assert rig.gripper.read_gap_mm() >= rig.gripper.open_gap_mm - 1.0
    assert killed["at_mm"] is not None
    [session] = pool.sessions("mustard")
    assert session.status == "aborted" and "log" in session.record["failure_reason"]
    assert [t.index for t in session.trials] == [1] and session.trials[0].status == "measured"
    assert read_trial_log(session.trials[0].log_path).complete
    assert not (session.dir / "logs" / "trial-2.mcap").exists()
    assert not any((tmp_path / "pool" / ".staging").iterdir())


def test_a_second_ctrl_c_while_a_trial_log_closes_keeps_that_trial(
    tmp_path: Path, mustard, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    from forcepool.collector.log_worker import LogWorker

    real_wait = LogWorker.wait_closed
    calls = {"n": 0}

    def interrupted_wait(self: LogWorker, path: Path) -> None:
        calls["n"] += 1
        if calls["n"] == 1:  # the Ctrl-C lands while the first trial's log is being finished
            raise KeyboardInterrupt
        real_wait(self, path)

    monkeypatch.setattr(LogWorker, "wait_closed", interrupted_wait)
    pool = Pool(tmp_path / "pool")
    with open_rig("sim", seed=0) as rig, pytest.raises(KeyboardInterrupt):
        run_campaign(rig, mustard, ProtocolParams(), pool, seed=0)
    [session] = pool.sessions("mustard")
    assert session.status == "aborted"
    [trial] = session.trials
    assert trial.status == "measured" and read_trial_log(trial.log_path).complete
    assert "stay in" not in caplog.text


def test_a_full_disk_mid_trial_stops_it_in_order_within_2_s_and_names_the_cause(
    tmp_path: Path, mustard, monkeypatch: pytest.MonkeyPatch
) -> None:
    from forcepool.datasets.pool import SessionBuilder

    real_log_path = SessionBuilder.log_path

    def log_path_on_a_full_disk(self: SessionBuilder, trial_index: int) -> Path:
        path = real_log_path(self, trial_index)
        if trial_index == 2:  # every write to /dev/full fails with ENOSPC, as on a full disk
            path.symlink_to("/dev/full")
        return path

    monkeypatch.setattr(SessionBuilder, "log_path", log_path_on_a_full_disk)
    pool = Pool(tmp_path / "pool")
    times: dict[str, float] = {}

    def watch(obs: Observation, machine: TrialMachine) -> None:
        if trial_index["n"] == 2:
            times.setdefault("start", obs.t_s)
            if machine.state in (State.LOWERING, State.RELEASING):
                times.setdefault("stopping", obs.t_s)

    trial_index = {"n": 0}
    with open_rig("sim", seed=0) as rig:
        with pytest.raises(PoolError, match="No space left on device") as caught:
            run_campaign(rig, mustard, ProtocolParams(), pool, seed=0, on_step=watch,
                         on_trial_start=lambda index: trial_index.update(n=index))
        assert rig.arm.read_height_mm() == pytest.approx(0.0, abs=0.5)
        assert rig.gripper.read_gap_mm() >= rig.gripper.open_gap_mm - 1.0
    assert "trial-2.mcap" in str(caught.value)
    assert times["stopping"] - times["start"] < 2.0, times
    [session] = pool.sessions("mustard")
    assert session.status == "aborted" and [t.index for t in session.trials] == [1]
