"""`collect grasp`: a fixed commanded force, judged against the pool's F* the paper's way, on the sim rig."""

from __future__ import annotations

import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest

from forcepool.collector import grasp_check
from forcepool.collector.fixed_force_lift import FixedForceLift, LiftOutcome
from forcepool.collector.grasp_check import Judgement, judge_grasp
from forcepool.collector.params import ProtocolParams
from forcepool.datasets import evaluation
from forcepool.datasets.catalog import load_catalog
from forcepool.datasets.grasp_checks import GraspCheckBuilder, grasp_checks
from forcepool.datasets.pool import Pool
from forcepool.datasets.records import GraspCheckRecord
from forcepool.datasets.trial_log import read_trial_log
from forcepool.protocols.errors import PoolError

#: The installed entry point of this environment (a bare ``collect`` would be whatever PATH finds first).
COLLECT = str(Path(sys.executable).with_name("collect"))

GELATIN_F_STAR_N = 1.75  # what teleoperation finds on the sim (m g / mu = 1.59 N)


GRASP = [COLLECT, "grasp"]


def grasp(pool: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*GRASP, "--pool", str(pool), "--json", *args], capture_output=True, text=True,
                          timeout=300)


def _measured(pool: Pool, object_id: str, f_star_n: float) -> None:
    """A measured session of object_id with this F*, as a campaign or a teleop session leaves it."""
    obj = load_catalog().get(object_id)
    with pool.begin_session(object_id) as session:
        session.commit({
            "object": obj.to_dict(), "protocol": ProtocolParams().as_record(), "rig": {"name": "sim"}, "seed": 0,
            "started_at": "2026-01-01T00:00:00+00:00", "ended_at": "2026-01-01T00:01:00+00:00", "source": "teleop",
            "status": "measured", "f_star_n": f_star_n, "failure_reason": None, "trials": [],
        })


# -- the judgement ----------------------------------------------------------------------------------------------------


def test_the_papers_judgement() -> None:
    held = LiftOutcome.HELD
    assert judge_grasp(held, 2.0, 1.75).judgement is Judgement.APPROPRIATE
    assert judge_grasp(held, 5.25, 1.75).judgement is Judgement.APPROPRIATE  # exactly 3 x F*
    assert judge_grasp(held, 5.5, 1.75).judgement is Judgement.OVERESTIMATE  # > 3 x F*
    assert judge_grasp(held, 10.0, 5.0).judgement is Judgement.OVERESTIMATE  # > F* + 4 N, < 3 x F*
    assert judge_grasp(held, 9.0, 5.0).judgement is Judgement.APPROPRIATE
    for outcome in (LiftOutcome.NOT_LIFTED, LiftOutcome.DROPPED, LiftOutcome.SLIPPED_OUT):
        assert judge_grasp(outcome, 1.0, 1.75).judgement is Judgement.INSUFFICIENT
    for outcome in (LiftOutcome.NO_CONTACT, LiftOutcome.DEVICE_FAULT, LiftOutcome.TIMEOUT):
        assert judge_grasp(outcome, 1.0, 1.75).judgement is None
    crushed = judge_grasp(held, 4.0, 0.25, sustained_peak_force_n=4.05, crush_force_n=3.0, simulated=True)
    assert crushed.judgement is Judgement.DAMAGED and crushed.paper_judgement is Judgement.OVERESTIMATE
    # A crush is judged only on a simulated rig (the catalog's crush force is the simulation's ground truth).
    assert judge_grasp(held, 4.0, 0.25, sustained_peak_force_n=4.05, crush_force_n=3.0).judgement is (
        Judgement.OVERESTIMATE)


def test_a_held_grasp_is_judged_by_the_offline_rule_and_never_insufficient() -> None:
    assert grasp_check.OVERESTIMATE_FACTOR is evaluation.OVERESTIMATE_FACTOR == 3.0
    assert grasp_check.OVERESTIMATE_MARGIN_N is evaluation.OVERESTIMATE_MARGIN_N == 4.0
    for f_star_n in (0.25, 1.0, 1.75, 2.0, 5.0, 8.0):
        for commanded_n in (0.1, f_star_n, 2 * f_star_n, 3 * f_star_n, f_star_n + 4.0, 3 * f_star_n + 1e-6,
                            f_star_n + 4.0 + 1e-6, 9.5):
            offline = evaluation.judge_force(commanded_n, f_star_n)
            held = judge_grasp(LiftOutcome.HELD, commanded_n, f_star_n).judgement
            expected = Judgement.OVERESTIMATE if offline == evaluation.OVERESTIMATE else Judgement.APPROPRIATE
            assert held is expected, (commanded_n, f_star_n)
            assert judge_grasp(LiftOutcome.DROPPED, commanded_n, f_star_n).judgement is Judgement.INSUFFICIENT
    below = judge_grasp(LiftOutcome.HELD, 1.0, 1.75)  # it held below F*: the grasp check trusts the rig
    assert below.judgement is Judgement.APPROPRIATE and "not above 5.25 N" in below.reason


def _check_record(check_id: str) -> GraspCheckRecord:
    """A grasp check record with every field set (the values do not matter to the builder)."""
    return GraspCheckRecord(
        format_version=1, check_id=check_id, object={"id": "egg"}, protocol={"version": "2"}, rig={"name": "sim"},
        seed=0, started_at="2026-01-01T00:00:00Z", ended_at="2026-01-01T00:00:01Z", commanded_force_n=2.0,
        hold_s=1.0, f_star_n=1.5, f_star_session=None, outcome="held", reason=None, judgement="appropriate",
        paper_judgement="appropriate", damaged=False, judgement_reason="held", reached_force_n=2.0,
        hold_force_n=2.0, peak_force_n=2.1, sustained_peak_force_n=2.0, lift_slip_events=0, hold_slip_events=0,
        held_s=1.0, protocol_time_s=3.0, crush_force_n=None, simulated=True, thresholds={}, log="grasp.mcap",
        image=None,
    )


def test_a_check_is_committed_whole_and_never_overwrites_one(tmp_path: Path) -> None:
    builder = GraspCheckBuilder(tmp_path, "egg")
    builder.log_path.write_bytes(b"log")
    builder.final_dir.mkdir(parents=True)
    (builder.final_dir / "check.json").write_text("{}", encoding="utf-8")
    with pytest.raises(PoolError, match="grasp check already exists; it is never overwritten"):
        builder.commit(_check_record(builder.check_id))
    assert (builder.final_dir / "check.json").read_text() == "{}" and builder.staging_dir.is_dir()
    (builder.final_dir / "check.json").unlink()
    builder.final_dir.rmdir()
    assert builder.commit(_check_record(builder.check_id)) == builder.final_dir
    assert sorted(p.name for p in builder.final_dir.iterdir()) == ["check.json", "grasp.mcap"]
    assert not builder.staging_dir.exists()
    assert [r.check_id for r in grasp_checks(Pool(tmp_path))] == [builder.check_id]


def test_the_grasp_machine_never_tightens_and_a_weak_grasp_is_not_lifted(make_plant, run) -> None:
    plant = make_plant(hold_force_n=2.0)
    machine = FixedForceLift(ProtocolParams(), 1.0, 1.0, open_gap_mm=104.0, min_gap_mm=0.0, object_width_mm=60.0)
    run(machine, plant)
    assert machine.result.outcome is LiftOutcome.NOT_LIFTED
    assert machine.result.lift_slip_events > 1
    gaps = [c.gap_mm for t, c in plant.commands if type(c).__name__ == "SetGap"]
    closing = gaps[: gaps.index(min(gaps)) + 1]
    assert min(gaps) == pytest.approx(60.0 - 1.0 / 0.125, abs=0.2)  # closed to 1 N and no further
    assert closing == sorted(closing, reverse=True)
    strong = make_plant(hold_force_n=2.0)
    held = FixedForceLift(ProtocolParams(), 3.0, 1.0, open_gap_mm=104.0, min_gap_mm=0.0, object_width_mm=60.0)
    run(held, strong)
    assert held.result.outcome is LiftOutcome.HELD and held.result.hold_force_n == pytest.approx(3.0, abs=0.05)


def test_a_force_above_the_limit_is_refused() -> None:
    with pytest.raises(ValueError, match="above the force limit"):
        FixedForceLift(ProtocolParams(force_limit_n=5.0), 6.0, 1.0, open_gap_mm=104.0, min_gap_mm=0.0)


def test_a_force_that_is_not_positive_or_not_below_the_limit_by_its_margin_is_refused_before_the_rig_opens(
    tmp_path: Path,
) -> None:
    pool_dir = tmp_path / "pool"
    _measured(Pool(pool_dir), "gelatin_box", GELATIN_F_STAR_N)
    cases = {
        "-1": "--force-n must be a positive number of newtons, got -1",
        "nan": "--force-n must be a positive number of newtons, got nan",
        # The default force limit is 10 N: the gripper caps the force there, so 10 N could never be reached.
        "10": "--force-n 10 N is above 9.75 N, the force limit 10 N less its margin 0.25 N: refused",
    }

    def refused(force: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [*GRASP, "--pool", str(pool_dir), "--object", "gelatin_box", "--force-n", force, "--hold-s", "1"],
            capture_output=True, text=True, timeout=300,
        )

    with ThreadPoolExecutor(max_workers=3) as executor:
        procs = dict(zip(cases, executor.map(refused, cases), strict=True))
    for force, message in cases.items():
        proc = procs[force]
        assert proc.returncode == 2, (force, proc.stderr)
        assert message in " ".join(proc.stderr.split()), proc.stderr
        assert "grasp check of" not in proc.stderr  # the rig was never opened
    assert grasp_checks(Pool(pool_dir)) == []


# -- on the sim rig ---------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def checks(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, subprocess.CompletedProcess[str]]]:
    pool_dir = tmp_path_factory.mktemp("grasp") / "pool"
    _measured(Pool(pool_dir), "gelatin_box", GELATIN_F_STAR_N)
    runs: dict[str, list[str]] = {
        "low": ["--object", "gelatin_box", "--force-n", "0.75", "--hold-s", "1"],
        "near": ["--object", "gelatin_box", "--force-n", "2", "--hold-s", "2"],
        "huge": ["--object", "gelatin_box", "--force-n", "6", "--hold-s", "1"],
        # The paper cup crushes at 3 N; its F* (0.25 N) given on the command line.
        "crush": ["--object", "paper_cup", "--force-n", "4", "--hold-s", "1", "--f-star-n", "0.25"],
    }
    with ThreadPoolExecutor(max_workers=2) as executor:
        futures = {name: executor.submit(grasp, pool_dir, *args) for name, args in runs.items()}
        return pool_dir, {name: future.result() for name, future in futures.items()}


def _out(proc: subprocess.CompletedProcess[str]) -> dict[str, Any]:
    assert proc.stdout, proc.stderr
    return json.loads(proc.stdout)


def test_a_low_force_is_insufficient(checks) -> None:
    _, runs = checks
    out = _out(runs["low"])
    assert runs["low"].returncode == 10
    assert out["judgement"] == "insufficient" and out["outcome"] == "not_lifted"
    assert out["f_star_n"] == GELATIN_F_STAR_N and out["f_star_session"] is not None


def test_near_f_star_is_appropriate(checks) -> None:
    _, runs = checks
    out = _out(runs["near"])
    assert runs["near"].returncode == 0, runs["near"].stderr
    assert out["judgement"] == "appropriate" and out["outcome"] == "held"
    assert out["held_s"] == pytest.approx(2.0, abs=0.01)
    assert out["hold_force_n"] == pytest.approx(2.0, abs=0.1)
    assert out["lift_slip_events"] == 0 and out["hold_slip_events"] == 0


def test_a_huge_force_is_an_overestimate(checks) -> None:
    _, runs = checks
    out = _out(runs["huge"])
    assert runs["huge"].returncode == 11
    assert out["judgement"] == "overestimate" and out["outcome"] == "held"


def test_a_fragile_object_squeezed_past_its_crush_force_is_damaged(checks) -> None:
    _, runs = checks
    out = _out(runs["crush"])
    assert runs["crush"].returncode == 12
    assert out["judgement"] == "damaged" and out["damaged"] and out["paper_judgement"] == "overestimate"
    assert out["sustained_peak_force_n"] > out["crush_force_n"] == 3.0


def test_every_check_is_recorded_whole_with_its_log(checks) -> None:
    pool_dir, runs = checks
    records = grasp_checks(Pool(pool_dir))
    assert sorted(r.judgement for r in records) == ["appropriate", "damaged", "insufficient", "overestimate"]
    for record in records:
        check_dir = record.dir
        assert check_dir is not None and check_dir.parent.name == record.object["id"]
        log = read_trial_log(check_dir / record.log)
        assert log.complete and log.metadata["trial"]["kind"] == "grasp_check"
        assert log.pregrasp_image is not None and record.image is not None and (check_dir / record.image).is_file()
        assert [e["fields"]["judgement"] for e in log.events if e["kind"] == "judgement"] == [record.judgement]
        assert not [e for e in log.events if e["kind"] == "tighten"]
    assert list((pool_dir / "grasp_checks" / ".staging").iterdir()) == []
    # The checks sit beside the sessions and change nothing there.
    assert Pool(pool_dir).object_ids() == ["gelatin_box"]


def test_no_f_star_or_a_force_over_the_limit_is_refused_before_the_rig_moves(tmp_path: Path) -> None:
    pool_dir = tmp_path / "pool"
    no_f_star = grasp(pool_dir, "--object", "mug", "--force-n", "2")
    assert no_f_star.returncode == 2 and "no F* of 'mug'" in no_f_star.stderr
    over = grasp(pool_dir, "--object", "mug", "--force-n", "12", "--f-star-n", "2.5")
    assert over.returncode == 2 and "above 9.75 N, the force limit 10 N" in over.stderr
    assert not (pool_dir / "grasp_checks").exists()
