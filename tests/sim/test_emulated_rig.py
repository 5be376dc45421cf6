"""The emulated rig end to end: the real LEGATO and FORTE drivers, over pseudo-terminals, against emulated devices
coupled to the PyBullet world; fault injection through the emulators reaches the collector as device faults."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from forcepool.collector.campaign import run_campaign
from forcepool.collector.machine_io import Observation
from forcepool.collector.params import ProtocolParams
from forcepool.collector.trial_machine import State, TrialMachine
from forcepool.datasets.catalog import load_catalog
from forcepool.datasets.pool import Pool
from forcepool.datasets.records import SessionStatus
from forcepool.datasets.trial_log import read_trial_log
from forcepool.sim.emulated_rig import LEFT_ID, RIGHT_ID, open_emulated_rig

#: The installed entry point of this environment (a bare ``collect`` would be whatever PATH finds first).
COLLECT = str(Path(sys.executable).with_name("collect"))

pytestmark = pytest.mark.physics


def collect_json(*args: str) -> dict:
    done = subprocess.run([COLLECT, *args, "--json"], capture_output=True, text=True, timeout=600)
    assert done.returncode in (0, 3, 4), done.stderr
    return json.loads(done.stdout)


#: The grasp force may read this far above the limit from sensor noise alone (about 5 sigma of the emulated FORTE
#: pipeline's grasp force); the force itself never passes the limit.
NOISE_BAND_N = 0.1


def test_mustard_on_the_emulated_rig_agrees_with_the_sim_rig(tmp_path: Path) -> None:
    emulated = collect_json("run", "--rig", "emulated", "--object", "mustard", "--pool", str(tmp_path / "e"))
    simulated = collect_json("run", "--rig", "sim", "--object", "mustard", "--pool", str(tmp_path / "s"))
    assert emulated["status"] == simulated["status"] == "measured"
    assert emulated["verified"] and simulated["verified"]
    assert emulated["f_star_n"] == simulated["f_star_n"]
    # The force limit (10 N) held on the measured force in every state of every trial and verification lift.
    logs = [t["log"] for t in emulated["trials"]] + [lift["log"] for lift in emulated["verification"]["lifts"]]
    for log in logs:
        assert read_trial_log(Path(log)).tactile["grasp_force_n"].max() <= 10.0 + NOISE_BAND_N, log
    session = json.loads((Path(emulated["session"]) / "session.json").read_text())
    devices = session["rig"]["devices"]
    assert devices["gripper"]["backend"] == "legato" and devices["tactile"]["backend"] == "forte"
    # The slips were seen by the real band-power detector on the emulated pressure channels.
    assert all(t["slip_events"] > 0 for t in emulated["trials"])


def test_doctor_reports_every_emulated_device_healthy() -> None:
    report = collect_json("doctor", "--rig", "emulated")
    assert report["healthy"] is True
    by_kind = {d["kind"]: d for d in report["devices"]}
    assert by_kind["gripper"]["backend"] == "legato" and "firmware" in by_kind["gripper"]["details"]
    assert by_kind["tactile"]["backend"] == "forte"
    assert by_kind["tactile"]["rate_hz"] == pytest.approx(2000, rel=0.05)  # lines per second of stream time


def inject_when_lifting(action):
    """An on_step callback that calls ``action()`` once, as soon as the machine has been lifting for 0.5 s."""
    done: list[float] = []
    lifting_since: list[float] = []

    def on_step(obs: Observation, machine: TrialMachine) -> None:
        if machine.state != State.LIFTING or done:
            return
        if not lifting_since:
            lifting_since.append(obs.t_s)
        elif obs.t_s - lifting_since[0] > 0.5:
            done.append(obs.t_s)
            action()

    return on_step, done


def test_a_servo_overload_mid_lift_is_a_device_fault_and_leaves_torque_off(tmp_path: Path) -> None:
    gelatin = load_catalog().get("gelatin_box")
    with open_emulated_rig(seed=1) as rig:
        on_step, injected = inject_when_lifting(lambda: rig.servos.hardware_fault(LEFT_ID, bits=["overload"]))
        result = run_campaign(rig, gelatin, ProtocolParams(trials=1), Pool(tmp_path / "pool"), seed=1, on_step=on_step)
        assert injected
        torque = [rig.servos.register(i, "torque_enable") for i in (LEFT_ID, RIGHT_ID)]
    assert result.status == SessionStatus.DEVICE_FAULT
    [trial] = result.trials
    assert trial.status == "device_fault"
    assert "overload" in (trial.reason or "")
    assert torque[0] == 0  # the overloaded servo dropped its torque and the driver did not re-enable it


def test_a_stalled_finger_stream_is_a_device_fault_within_the_trial(tmp_path: Path) -> None:
    gelatin = load_catalog().get("gelatin_box")
    with open_emulated_rig(seed=2) as rig:
        on_step, injected = inject_when_lifting(rig.board.stall)
        result = run_campaign(rig, gelatin, ProtocolParams(trials=1), Pool(tmp_path / "pool"), seed=2, on_step=on_step)
    [trial] = result.trials
    assert injected
    assert trial.status == "device_fault"
    assert "stall" in (trial.reason or "").lower() or "no line" in (trial.reason or "").lower()
    log = read_trial_log(result.session_dir / trial.log)
    assert log.complete


def test_the_force_limit_becomes_the_servos_current_ceiling(tmp_path: Path) -> None:
    """pudding_box needs about 3.1 N; with a 2.5 N limit the trial ends at the limit and the squeeze never passes it."""
    pudding = load_catalog().get("pudding_box")
    with open_emulated_rig(seed=3, force_limit_n=2.5) as rig:
        goal_current_ma = rig.gripper.goal_current_ma
        result = run_campaign(
            rig, pudding, ProtocolParams(trials=1, force_limit_n=2.5), Pool(tmp_path / "pool"), seed=3
        )
    assert goal_current_ma == pytest.approx(2.5 / 2 / 0.02, abs=3.0)  # half the limit per finger, 0.02 N per mA
    [trial] = result.trials
    assert trial.status == "force_limit"
    log = read_trial_log(result.session_dir / trial.log)
    assert log.tactile["grasp_force_n"].max() < 2.5 + 0.1
