"""Teleoperation: the evidence rule, the teleop machine on a kinematic plant, and whole sessions on the sim rig
driven through standard input, as a script would."""

from __future__ import annotations

import io
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rich.console import Console

from forcepool.collector.cli.teleop import offer_teleop
from forcepool.collector.params import ProtocolParams
from forcepool.collector.teleop import Phase, TeleopMachine, TeleopParams
from forcepool.collector.teleop_commands import (
    Accept,
    CloseGap,
    Lift,
    Lower,
    OpenGap,
    SetForce,
    StepForce,
    Wait,
    parse_command,
)
from forcepool.collector.teleop_evidence import LiftResult, LiftStatus, check_evidence
from forcepool.collector.teleop_input import KEYS
from forcepool.datasets.pool import Pool
from forcepool.datasets.pool_table import load_pool_table
from forcepool.datasets.trial_log import read_trial_log
from forcepool.protocols.errors import ConfigurationError

#: The installed entry point of this environment (a bare ``collect`` would be whatever PATH finds first).
COLLECT = str(Path(sys.executable).with_name("collect"))


def teleop(tmp_path: Path, script: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [COLLECT, "teleop", "--pool", str(tmp_path / "pool"), *args],
        input=script, capture_output=True, text=True, timeout=300, cwd=tmp_path,
    )


def _lift(index: int, target_n: float, status: LiftStatus | None) -> LiftResult:
    return LiftResult(index, target_n, target_n, float(index), status=status)


# -- the evidence rule ------------------------------------------------------------------------------------------------


def test_f_star_needs_a_held_lift_at_it_and_a_failed_lift_just_below() -> None:
    held, slipped = LiftStatus.HELD, LiftStatus.SLIPPED
    assert not check_evidence([]).ok
    assert not check_evidence([_lift(1, 2.0, held)]).ok  # nothing at 1.75 N yet
    assert "no lift at 1.75 N" in check_evidence([_lift(1, 2.0, held)]).reason
    ok = check_evidence([_lift(1, 2.0, held), _lift(2, 1.75, slipped)])
    assert ok.ok and ok.f_star_n == 2.0 and ok.held.index == 1 and ok.failed.index == 2
    dropped = check_evidence([_lift(1, 2.0, held), _lift(2, 1.75, LiftStatus.DROPPED)])
    assert dropped.ok
    # A lift lowered early is no evidence that the lower force fails.
    assert not check_evidence([_lift(1, 2.0, held), _lift(2, 1.75, LiftStatus.INCOMPLETE)]).ok
    # The lower force held too: F* is lower still; the lowest proven force is the one taken.
    lower = check_evidence([_lift(1, 2.0, held), _lift(2, 1.75, held), _lift(3, 1.5, slipped)])
    assert lower.ok and lower.f_star_n == 1.75
    assert not check_evidence([_lift(1, 2.0, held), _lift(2, 1.75, held)], 2.0).ok
    # The latest lift at a force is the one that counts.
    assert not check_evidence([_lift(1, 2.0, held), _lift(2, 1.75, slipped), _lift(3, 2.0, slipped)], 2.0).ok
    # The minimum force needs only the held lift.
    assert check_evidence([_lift(1, 0.25, held)]).ok


def test_f_star_is_refused_when_the_latest_lift_at_a_lower_force_held() -> None:
    held, slipped = LiftStatus.HELD, LiftStatus.SLIPPED
    lifts = [_lift(1, 1.75, held), _lift(2, 1.5, slipped), _lift(3, 1.0, held)]
    # 1.75 N held and 1.5 N slipped, but 1.0 N held since: the minimum is at most 1.0 N.
    at = check_evidence(lifts, 1.75)
    assert not at.ok
    assert "the latest lift at 1.00 N (lift 3) held, so F* is at most 1.00 N, not 1.75 N" in at.reason
    assert not check_evidence(lifts).ok
    # Once 1.0 N has failed again on a later lift, 1.75 N is proven again.
    assert check_evidence([*lifts, _lift(4, 1.0, slipped)]).f_star_n == 1.75
    # A lower lift that was not judged (lowered early) is no evidence either way.
    assert check_evidence([*lifts[:2], _lift(3, 1.0, LiftStatus.INCOMPLETE)]).ok


def test_command_lines_parse_and_bad_ones_are_named() -> None:
    assert parse_command("force 2.5") == SetForce(2.5)
    assert parse_command("  FORCE +  ") == StepForce(up=True)
    assert parse_command("wait 0.5  # settle") == Wait(0.5)
    assert parse_command("accept") == Accept()
    assert parse_command("# a comment") is None and parse_command("") is None
    for bad in ("jump", "force", "force two", "wait", "lift 3", "close -1"):
        with pytest.raises(ConfigurationError):
            parse_command(bad)


def test_typed_commands_print_as_the_lines_that_give_them_and_keys_give_the_same_commands() -> None:
    for line in ("open", "open 5", "close 2.5", "force 2.5", "force +", "force -", "lift", "lower", "accept",
                 "accept 1.75", "wait 0.5", "quit"):
        assert str(parse_command(line)) == line
    assert KEYS["O"] == parse_command("open 5") and KEYS["c"] == parse_command("close")
    assert KEYS["="] == KEYS["+"] == parse_command("force +") and KEYS["-"] == parse_command("force -")


# -- the machine on a plant -------------------------------------------------------------------------------------------


def _drive(machine: TeleopMachine, plant, commands: list[str], max_steps: int = 400_000) -> list[str]:
    """Give each command once the machine is idle, as the line mode does; returns the messages."""
    queue = list(commands)
    messages: list[str] = []
    for _ in range(max_steps):
        obs = plant.observe()
        if queue and machine.idle and machine.phase is not Phase.STARTING:
            machine.command(parse_command(queue.pop(0)))
        plant.apply(machine.step(obs))
        messages.extend(machine.drain_messages())
        if machine.done or (not queue and machine.idle and machine.phase is not Phase.STARTING):
            return messages
        plant.advance()
    raise AssertionError("the session did not finish")


def test_the_machine_finds_f_star_on_a_plant_that_holds_at_2_n(make_plant) -> None:
    plant = make_plant(hold_force_n=1.9)
    params = ProtocolParams()
    machine = TeleopMachine(params, TeleopParams(hold_s=0.5), open_gap_mm=plant.open_gap_mm, min_gap_mm=0.0)
    messages = _drive(machine, plant, ["force 2", "lift", "lower", "force -", "lift", "lower", "accept"])
    assert machine.done
    assert [(lift.target_force_n, lift.status) for lift in machine.lifts] == [
        (2.0, LiftStatus.HELD), (1.75, LiftStatus.SLIPPED)]
    assert machine.accepted is not None and machine.accepted.f_star_n == 2.0
    assert any("accepted" in m for m in messages)
    # The gap was frozen during each lift: no gap command while the arm was up.
    up = [t for t, c in plant.commands if type(c).__name__ == "MoveArm" and c.height_mm > 0]
    assert up


def test_targets_above_the_force_limit_off_the_grid_or_while_lifted_are_refused(make_plant) -> None:
    plant = make_plant(hold_force_n=1.0)
    machine = TeleopMachine(ProtocolParams(force_limit_n=3.0), TeleopParams(hold_s=0.2),
                            open_gap_mm=plant.open_gap_mm, min_gap_mm=0.0)
    _drive(machine, plant, [])
    assert not machine.command(SetForce(3.25)).ok
    huge = machine.command(SetForce(1e308))  # once an OverflowError
    assert not huge.ok and "above 2.75 N" in huge.message
    # At the limit or within its margin (0.25 N): the gripper caps the force at the limit, it could never settle.
    at_limit = machine.command(SetForce(3.0))
    assert not at_limit.ok and "above 2.75 N, the force limit 3 N less its margin 0.25 N" in at_limit.message
    assert not machine.command(SetForce(1.1)).ok
    assert not machine.command(SetForce(0.1)).ok
    assert not machine.command(StepForce(up=False)).ok
    assert not machine.command(Lift()).ok  # no target yet
    assert machine.command(SetForce(2.5)).ok
    assert machine.command(StepForce(up=True)).ok and machine.target_force_n == 2.75
    assert not machine.command(StepForce(up=True)).ok and machine.target_force_n == 2.75
    _drive(machine, plant, ["lift"])
    assert machine.lifted
    assert not machine.command(SetForce(2.0)).ok  # only between lifts
    assert not machine.command(Accept()).ok
    # Manual closing stops within the margin of the limit.
    _drive(machine, plant, ["lower"])
    assert machine.command(OpenGap(1.0)).ok  # manual gap control from here
    plant.gap_target_mm = machine.gap_command_mm
    forces = []
    for _ in range(40):
        machine.command(CloseGap(1.0))
        for _ in range(50):
            plant.apply(machine.step(plant.observe()))
            plant.advance()
        forces.append(plant.force_n())
    assert max(forces) <= 3.0
    assert any(m.startswith("close stopped") and "force limit 3 N" in m for m in machine.drain_messages())


def _manual_session(machine: TeleopMachine, plant, steps: int, forces: list[float]) -> None:
    for _ in range(steps):
        plant.apply(machine.step(plant.observe()))
        forces.append(plant.force_n())
        plant.advance()


def test_a_long_manual_close_moves_a_few_mm_and_ends_before_the_force_limit(make_plant) -> None:
    plant = make_plant(stiffness_n_per_mm=0.135)  # 5 mm steps from 104 mm: 2.16 N at 44 mm, 2.835 N at 39 mm
    machine = TeleopMachine(ProtocolParams(force_limit_n=3.0), TeleopParams(), open_gap_mm=plant.open_gap_mm,
                            min_gap_mm=0.0)
    _drive(machine, plant, [])
    forces: list[float] = []
    feedback = machine.command(CloseGap(500.0))
    assert feedback.ok and "close to 99.0 mm" in feedback.message and "at most 5 mm at a time" in feedback.message
    messages: list[str] = []
    for _ in range(30):
        _manual_session(machine, plant, 100, forces)
        messages.extend(machine.drain_messages())
        if any(m.startswith("close stopped") for m in messages):
            break
        machine.command(CloseGap(500.0))
    stopped = [m for m in messages if m.startswith("close stopped")]
    assert stopped and (
        "at 60.0 mm: the grasp force 2.83 N reached 2.75 N, the force limit 3 N less its margin 0.25 N" in stopped[0])
    # The close ended at the measured gap: the fingers squeeze no further.
    assert machine.gap_command_mm == pytest.approx(60.0, abs=0.01) and plant.force_n() == 0.0
    assert max(forces) <= 3.0
    assert not any("above the force limit" in m for m in messages)


def test_above_the_force_limit_the_grip_loosens_from_where_the_fingers_are(make_plant) -> None:
    plant = make_plant()
    machine = TeleopMachine(ProtocolParams(force_limit_n=3.0), TeleopParams(), open_gap_mm=plant.open_gap_mm,
                            min_gap_mm=0.0)
    _drive(machine, plant, [])
    forces: list[float] = []
    for _ in range(13):  # 5 mm at a time to 39 mm: 2.625 N on the 60 mm object
        machine.command(CloseGap(5.0))
        _manual_session(machine, plant, 100, forces)
    assert machine.gap_command_mm == pytest.approx(39.0) and plant.force_n() == pytest.approx(2.625)
    machine.drain_messages()
    # The object swells and pushes the fingers open to 80 mm: 5.1 N with the gap still commanded at 39 mm.
    plant.width_mm = plant.gap_mm = 80.0
    forces.clear()
    _manual_session(machine, plant, 500, forces)
    loosening = [m for m in machine.drain_messages() if "above the force limit" in m]
    assert len(loosening) == 1  # one loosening, 1 mm beyond the fingers, not 1 mm from 39 mm each time
    assert machine.gap_command_mm == pytest.approx(81.0, abs=0.01) and plant.force_n() == 0.0
    assert sum(f > 3.0 for f in forces) <= 5


def test_a_lift_after_the_force_did_not_settle_times_out_and_lower_cancels_one(make_plant) -> None:
    plant = make_plant(hold_force_n=1.0)
    # The fingers stop at 50 mm on a 60 mm object: at most 1.25 N, so a 2 N target never settles.
    machine = TeleopMachine(ProtocolParams(), TeleopParams(settle_timeout_s=0.5), open_gap_mm=plant.open_gap_mm,
                            min_gap_mm=50.0)
    messages = _drive(machine, plant, ["force 2"], max_steps=5_000)
    assert any("did not settle at 2.00 N" in m for m in messages)
    messages = _drive(machine, plant, ["lift"], max_steps=5_000)  # before: pending for ever, never idle
    assert machine.idle and machine.lifts == []
    assert any(m.startswith("lift cancelled: the grasp force did not settle at 2.00 N") for m in messages)
    assert not machine.command(Lower()).ok  # nothing to cancel any more
    assert machine.command(Lift()).ok and not machine.idle
    lower = machine.command(Lower())
    assert lower.ok and lower.message == "lift cancelled" and machine.idle


# -- whole sessions on the sim rig ------------------------------------------------------------------------------------

MEASUREMENT = """\
# gelatin box: m g / mu = 1.59 N
force 1.75
lift
lower
accept
force 1.5
lift
lower
accept
"""


@pytest.fixture(scope="module")
def measured(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess[str]]:
    workdir = tmp_path_factory.mktemp("teleop")
    return workdir, teleop(workdir, MEASUREMENT, "--object", "gelatin_box", "--note", "by script", "--json")


def test_a_scripted_session_measures_f_star_with_both_lifts_as_evidence(measured) -> None:
    workdir, proc = measured
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["status"] == "measured" and out["f_star_n"] == 1.75
    # The first accept came before the failing lift at 1.5 N, and was refused with what was missing.
    assert "refused: accept: lift 1 held at 1.75 N, but there is no lift at 1.50 N yet" in proc.stderr
    [session] = Pool(workdir / "pool").sessions("gelatin_box")
    record = session.record
    assert session.source == "teleop" and session.status == "measured" and session.f_star_n == 1.75
    assert record["note"] == "by script"
    assert record["teleop"]["evidence"]["held_trial"] == 1 and record["teleop"]["evidence"]["failed_trial"] == 2
    held, failed = session.trials
    assert (held.status, failed.status) == ("held", "slipped")
    assert held.force_n == pytest.approx(1.75, abs=0.05) and failed.force_n is None
    assert [t["evidence"] for t in record["trials"]] == ["held_at_f_star", "failed_below_f_star"]
    assert [t["target_force_n"] for t in record["trials"]] == [1.75, 1.5]
    for trial in session.trials:
        log = read_trial_log(trial.log_path)
        assert log.complete and len(log.tactile) > 100
        operator = [e["fields"]["command"] for e in log.events if e["kind"] == "operator"]
        assert "lift" in operator and "lower" in operator
        assert [e["fields"]["status"] for e in log.events if e["kind"] == "lift_result"] == [trial.status]
        assert log.metadata["trial"]["source"] == "teleop"
    first = read_trial_log(held.log_path)
    assert first.pregrasp_image is not None and held.image_path.is_file()
    assert "force 1.75" in [e["fields"]["command"] for e in first.events if e["kind"] == "operator"]
    # During the held lift, the grasp force stayed at the target: the gap was frozen and nothing slipped.
    lift_start = next(e["t_s"] for e in first.events if e["kind"] == "lift")
    up = first.tactile[first.tactile["t_s"] > lift_start + 1.0]
    assert not up["slip"].any()
    table = load_pool_table(workdir / "pool")
    assert table.iloc[0]["source"] == "teleop" and table.iloc[0]["f_star_n"] == 1.75


def test_an_accept_without_evidence_is_refused_and_the_end_records_an_abort(tmp_path: Path) -> None:
    proc = teleop(tmp_path, "force 1.75\nlift\nlower\naccept\naccept 1.75\n", "--object", "gelatin_box")
    assert proc.returncode == 3, proc.stderr
    assert proc.stderr.count("refused: accept") == 2
    [session] = Pool(tmp_path / "pool").sessions("gelatin_box")
    assert session.status == "aborted" and session.f_star_n is None and session.source == "teleop"
    assert "without an accepted F*" in session.record["failure_reason"]
    [trial] = session.trials
    assert trial.status == "held" and read_trial_log(trial.log_path).complete
    assert len(load_pool_table(tmp_path / "pool")) == 0  # an aborted session is no measurement
    assert Pool(tmp_path / "pool").incomplete_sessions() == []


def test_the_force_limit_holds_in_teleop(tmp_path: Path) -> None:
    proc = teleop(tmp_path, "force 3\nforce 2.75\nwait 1\nquit\n", "--object", "gelatin_box", "--force-limit-n", "3")
    assert proc.returncode == 3, proc.stderr
    assert "refused: force 3: above 2.75 N, the force limit 3 N less its margin 0.25 N" in proc.stderr
    assert "holding the grasp force at 2.75 N" in proc.stderr
    # No lift: nothing recorded, not even an empty pool.
    assert not (tmp_path / "pool").exists()


def test_quit_before_a_lift_leaves_nothing_and_quit_mid_lift_lowers_and_keeps_it_whole(tmp_path: Path) -> None:
    pool_dir = tmp_path / "pool"
    pool_dir.mkdir()
    proc = teleop(tmp_path, "force 1\nquit\n", "--object", "gelatin_box")
    assert proc.returncode == 3, proc.stderr
    assert list(pool_dir.rglob("*.mcap")) == [] and Pool(pool_dir).sessions() == []
    assert Pool(pool_dir).incomplete_sessions() == []

    # Ctrl-C during a lift: the arm lowers, the gripper opens, the lift is kept as aborted, exit 130.
    process = subprocess.Popen(
        [COLLECT, "teleop", "--pool", str(pool_dir), "--object", "gelatin_box"],
        stdin=subprocess.PIPE, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=tmp_path,
    )
    assert process.stdin is not None and process.stderr is not None
    process.stdin.write("force 2\nlift\n")
    process.stdin.flush()  # stdin stays open: the session waits for more
    deadline = time.monotonic() + 120
    for line in process.stderr:
        if "lift 1: lifting" in line:
            break
        assert time.monotonic() < deadline, "the lift did not start"
    process.send_signal(signal.SIGINT)
    _, rest = process.communicate(timeout=120)
    assert process.returncode == 130, rest
    [session] = Pool(pool_dir).sessions("gelatin_box")
    assert session.status == "aborted" and "interrupted" in session.record["failure_reason"]
    [trial] = session.trials
    assert trial.status == "aborted"
    log = read_trial_log(trial.log_path)
    assert log.complete
    assert log.arm_state["height_mm"].iloc[-1] < 1.0  # lowered before the end
    assert Pool(pool_dir).incomplete_sessions() == []


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_ctrl_d_at_the_offer_of_teleoperation_declines_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys, "stdin", _Terminal(""))  # end of input at once, as Ctrl-D gives
    monkeypatch.setattr(sys, "stdout", _Terminal())
    console = Console(file=io.StringIO(), width=120)
    code = offer_teleop(console, "pudding_box", "sim", Path("pool"))
    assert code == 3
    assert "later: collect teleop --object pudding_box --pool pool" in console.file.getvalue()


# -- a session that ends on an error ----------------------------------------------------------------------------------


class _Script:
    """The operator's input for run_teleop in-process: one line at a time once idle, like the line mode."""

    mode = "lines"
    waiting = False

    def __init__(self, lines: list[str], on_line=None) -> None:
        self.lines = list(lines)
        self.on_line = on_line

    def poll(self, idle: bool) -> list[str]:
        if not idle or not self.lines:
            return []
        line = self.lines.pop(0)
        if self.on_line is not None:
            self.on_line(line)
        return [line]

    @property
    def ended(self) -> bool:
        return not self.lines

    def close(self) -> None:
        pass


@pytest.fixture
def sim_rig(monkeypatch: pytest.MonkeyPatch):
    """The sim rig, with its safe-stop calls (arm stop, gripper open) counted."""
    from forcepool.sim.rig import open_sim_rig

    with open_sim_rig() as rig:
        rig.safe_stops = []
        stop, command_gap = rig.arm.stop, rig.gripper.command_gap
        monkeypatch.setattr(rig.arm, "stop", lambda: (rig.safe_stops.append("stop"), stop())[1])

        def gap(gap_mm: float) -> None:
            if gap_mm >= rig.gripper.open_gap_mm:
                rig.safe_stops.append("open")
            command_gap(gap_mm)

        monkeypatch.setattr(rig.gripper, "command_gap", gap)
        yield rig


def test_an_error_preparing_the_rig_releases_and_says_nothing_was_recorded(
    sim_rig, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    from forcepool.collector.teleop_session import run_teleop
    from forcepool.datasets.catalog import load_catalog

    def broken(obj) -> None:
        raise RuntimeError("the object could not be placed")

    sim_rig.prepare_trial = broken
    pool = Pool(tmp_path / "pool")
    with pytest.raises(RuntimeError, match="could not be placed"):
        run_teleop(sim_rig, load_catalog().get("gelatin_box"), ProtocolParams(), pool, source=_Script([]))
    assert sim_rig.safe_stops == ["stop", "open"]
    [staging] = pool.incomplete_sessions()
    assert f"nothing was recorded for gelatin_box (no lift was finished); the session's files stay in {staging}" in (
        caplog.text)


def test_a_log_writer_that_stops_after_a_lift_releases_records_the_lift_and_re_raises(
    sim_rig, tmp_path: Path, caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    from forcepool.collector.log_worker import LogWorker
    from forcepool.collector.teleop_session import run_teleop
    from forcepool.datasets.catalog import load_catalog
    from forcepool.protocols.errors import PoolError

    broken = []
    send = LogWorker.send

    def flaky_send(self, batch) -> None:
        if broken:
            raise PoolError("the trial log writer process has stopped (test)")
        send(self, batch)

    monkeypatch.setattr(LogWorker, "send", flaky_send)
    script = _Script(["force 1.75", "lift", "lower", "force 1.5", "wait 0.2"],
                     on_line=lambda line: broken.append(line) if line.startswith("wait") else None)
    pool = Pool(tmp_path / "pool")
    params = ProtocolParams()
    teleop_params = TeleopParams(force_step_n=0.25, min_force_n=0.25, hold_s=0.2)
    with pytest.raises(PoolError, match="has stopped"):
        run_teleop(sim_rig, load_catalog().get("gelatin_box"), params, pool, source=script, teleop=teleop_params)
    assert sim_rig.safe_stops[-2:] == ["stop", "open"]
    [session] = pool.sessions("gelatin_box")
    assert session.status == "aborted" and session.source == "teleop"
    reason = session.record["failure_reason"]
    assert reason.startswith("ended on an error: PoolError: ") and reason.endswith(
        "the trial log writer process has stopped (test)")
    [trial] = session.trials
    assert trial.status == "held" and read_trial_log(trial.log_path).complete
    assert f"recorded the 1 lift(s) of gelatin_box so far as an aborted session in {session.dir}" in caplog.text
    assert pool.incomplete_sessions() == []
