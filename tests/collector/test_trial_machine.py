"""The trial state machine, against a kinematic plant: no PyBullet, no devices."""

from __future__ import annotations

import itertools
import math

import pytest

from forcepool.collector.machine_io import (
    CaptureImage,
    MoveArm,
    Observation,
    SampleArmForce,
    SetGap,
    StopArm,
    ZeroTactile,
)
from forcepool.collector.params import ProtocolParams, ceil_to_step
from forcepool.collector.trial_machine import Outcome, State, TrialMachine
from forcepool.protocols.errors import ConfigurationError


def machine_for(plant, params: ProtocolParams | None = None, width_known: bool = True) -> TrialMachine:
    return TrialMachine(
        params or ProtocolParams(),
        open_gap_mm=plant.open_gap_mm,
        min_gap_mm=plant.min_gap_mm,
        object_width_mm=plant.width_mm if width_known else None,
    )


def transitions(machine: TrialMachine) -> list[str]:
    return [e.fields["state_to"] for e in machine.events if e.kind == "transition"]


def test_successful_trial_visits_every_state_in_order(make_plant, run) -> None:
    plant = make_plant(hold_force_n=1.6)
    machine = machine_for(plant)
    run(machine, plant)
    assert transitions(machine) == [s.value for s in State]
    result = machine.result
    assert result.outcome is Outcome.MEASURED
    assert result.reason is None
    kinds = [type(c) for _, c in plant.commands]
    assert kinds.index(ZeroTactile) < kinds.index(CaptureImage) < kinds.index(MoveArm)
    moves = [c for _, c in plant.commands if isinstance(c, MoveArm)]
    assert moves[0] == MoveArm(50.0, 5.0)
    assert moves[-1].height_mm == 0.0
    assert plant.commands[-1][1] == SetGap(104.0)
    assert plant.gap_mm == pytest.approx(104.0, abs=1.0)
    assert plant.height_mm == pytest.approx(0.0, abs=0.5)


def test_zeroing_happens_with_fingers_open(make_plant, run) -> None:
    plant = make_plant()
    machine = machine_for(plant)
    zero_t = None
    for _ in range(10_000):
        commands = machine.step(plant.observe())
        if any(isinstance(c, ZeroTactile) for c in commands):
            zero_t = plant.t_s
            assert plant.gap_mm >= 104.0 - 1.0
            break
        plant.apply(commands)
        plant.advance()
    assert zero_t is not None


def _arm_force_samples(machine: TrialMachine, plant) -> list[tuple[str, float, float, float, bool]]:
    """Run the trial; each SampleArmForce as (phase, gap, height, grasp force, whether a MoveArm to 0 came before)."""
    samples = []
    lowering_sent = False
    while not machine.done:
        commands = machine.step(plant.observe())
        for command in commands:
            if isinstance(command, SampleArmForce):
                samples.append((command.phase, plant.gap_mm, plant.height_mm, plant.force_n(), lowering_sent))
            lowering_sent = lowering_sent or (isinstance(command, MoveArm) and command.height_mm < 50.0)
        plant.apply(commands)
        plant.advance()
    return samples


def test_the_arm_force_is_sampled_with_the_fingers_free_and_with_the_object_held_up_high(make_plant) -> None:
    plant = make_plant(hold_force_n=1.6)
    machine = machine_for(plant)
    tare, held = _arm_force_samples(machine, plant)
    assert machine.result.outcome is Outcome.MEASURED
    phase, gap_mm, height_mm, force_n, _ = tare
    assert phase == SampleArmForce.TARE
    assert gap_mm >= 104.0 - 1.0 and height_mm == 0.0 and force_n == 0.0  # open, free, at the grasp pose
    phase, gap_mm, height_mm, force_n, lowering_sent = held
    assert phase == SampleArmForce.HELD
    assert height_mm == pytest.approx(50.0, abs=0.5) and force_n >= 1.6 and not lowering_sent


def test_a_trial_that_drops_the_object_samples_no_held_force(make_plant) -> None:
    plant = make_plant(hold_force_n=0.5, drop_at_height_mm=20.0)
    machine = machine_for(plant)
    samples = _arm_force_samples(machine, plant)
    assert machine.result.outcome is Outcome.DROPPED
    assert [s[0] for s in samples] == [SampleArmForce.TARE]


@pytest.mark.parametrize("hold_force_n", [0.2, 0.9, 2.0, 4.3, 7.9])
def test_trial_force_is_the_first_level_that_holds(hold_force_n: float, make_plant, run) -> None:
    plant = make_plant(width_mm=90.0, hold_force_n=hold_force_n)
    machine = machine_for(plant)
    run(machine, plant)
    result = machine.result
    assert result.outcome is Outcome.MEASURED
    # Forces come in 2 mm * 0.125 N/mm = 0.25 N steps above the start force.
    assert hold_force_n <= result.force_n < max(hold_force_n, result.start_force_n) + 0.25 + 1e-9
    assert result.tightenings == result.slip_events
    assert result.slip_events == max(0, math.ceil(round((hold_force_n - result.start_force_n) / 0.25, 9)))


def test_the_close_settles_at_the_start_force(make_plant, run) -> None:
    for width_known in (True, False):
        plant = make_plant(hold_force_n=0.1)
        machine = machine_for(plant, width_known=width_known)
        run(machine, plant)
        start = machine.result.start_force_n
        assert abs(start - 0.25) <= 0.02


def test_force_only_increases_from_contact_to_the_end_of_the_hold(make_plant, run) -> None:
    plant = make_plant(hold_force_n=3.0)
    machine = machine_for(plant)
    run(machine, plant)
    start_t = next(e.t_s for e in machine.events if e.kind == "start_force")
    end_t = next(e.t_s for e in machine.events if e.kind == "outcome")
    gaps = [c.gap_mm for t, c in plant.commands if isinstance(c, SetGap) and start_t <= t <= end_t]
    assert gaps, "expected tightenings during the lift"
    assert all(b <= a for a, b in itertools.pairwise(gaps))
    steps = [round(a - b, 9) for a, b in itertools.pairwise(gaps)]
    assert set(steps) == {2.0}


def test_one_slip_is_not_counted_twice_within_the_refractory_window(make_plant, run) -> None:
    params = ProtocolParams(slip_refractory_s=0.2)
    machine = TrialMachine(params, open_gap_mm=104.0, min_gap_mm=0.0, object_width_mm=60.0)
    plant = make_plant(hold_force_n=0.0)
    # Drive to the lift with a plant that never slips, then feed a slip flag by hand.
    while machine.state is not State.LIFTING:
        plant.apply(machine.step(plant.observe()))
        plant.advance()
    t0 = plant.t_s
    for i in range(50):  # 0.1 s of continuous slip: one event
        obs = plant.observe()
        machine.step(Observation(t0 + i * 0.002, obs.finger_forces_n, True, obs.gap_mm, obs.height_mm))
    assert machine.slip_events == 1
    for i in range(50, 150):  # slip still there past the window: it counts again
        obs = plant.observe()
        machine.step(Observation(t0 + i * 0.002, obs.finger_forces_n, True, obs.gap_mm, obs.height_mm))
    assert machine.slip_events == 2


def test_settling_waits_for_a_quiet_window_after_the_last_slip(make_plant, run) -> None:
    plant = make_plant(hold_force_n=1.0)
    params = ProtocolParams(settle_time_s=0.5)
    machine = machine_for(plant, params)
    run(machine, plant)
    settle_t = next(e.t_s for e in machine.events if e.kind == "transition" and e.fields["state_to"] == "settling")
    outcome_t = next(e.t_s for e in machine.events if e.kind == "outcome")
    last_slip_t = max(e.t_s for e in machine.events if e.kind == "slip")
    assert outcome_t - max(settle_t, last_slip_t) >= 0.5 - 1e-9


def test_no_contact_when_closing_to_the_minimum_gap(make_plant, run) -> None:
    plant = make_plant(width_mm=None)
    machine = TrialMachine(ProtocolParams(), open_gap_mm=104.0, min_gap_mm=0.0, object_width_mm=None)
    run(machine, plant)
    result = machine.result
    assert result.outcome is Outcome.NO_CONTACT
    assert "minimum gap" in result.reason
    assert result.force_n is None
    assert not any(isinstance(c, MoveArm) and c.height_mm > 0 for _, c in plant.commands)
    assert transitions(machine)[-2:] == ["releasing", "done"]


def test_dropped_object_is_lowered_and_released(make_plant, run) -> None:
    plant = make_plant(hold_force_n=0.5, drop_at_height_mm=20.0)
    machine = machine_for(plant)
    run(machine, plant)
    result = machine.result
    assert result.outcome is Outcome.DROPPED
    assert "lost" in result.reason
    assert result.force_n is None
    stop_index = next(i for i, (_, c) in enumerate(plant.commands) if isinstance(c, StopArm))
    assert any(isinstance(c, MoveArm) and c.height_mm == 0.0 for _, c in plant.commands[stop_index:])
    assert transitions(machine)[-3:] == ["lowering", "releasing", "done"]
    assert plant.height_mm == pytest.approx(0.0, abs=0.5)


def test_force_limit_is_never_commanded_past(make_plant, run) -> None:
    params = ProtocolParams(force_limit_n=3.0)
    plant = make_plant(hold_force_n=5.0)
    machine = machine_for(plant, params)
    run(machine, plant)
    result = machine.result
    assert result.outcome is Outcome.FORCE_LIMIT
    assert result.force_n is None
    assert result.peak_force_n <= 3.0
    squeezes = [(60.0 - c.gap_mm) * 0.125 for _, c in plant.commands if isinstance(c, SetGap)]
    assert max(squeezes) <= 3.0


def test_slip_with_gripper_fully_closed_is_a_force_limit(make_plant, run) -> None:
    plant = make_plant(width_mm=2.0, hold_force_n=5.0, stiffness_n_per_mm=0.2)
    machine = machine_for(plant, ProtocolParams(force_limit_n=10.0))
    run(machine, plant)
    assert machine.result.outcome is Outcome.FORCE_LIMIT
    assert "fully closed" in machine.result.reason


def test_device_fault_stops_the_arm_and_leaves_safely(make_plant, run) -> None:
    plant = make_plant(hold_force_n=3.0)
    machine = machine_for(plant)
    while machine.state is not State.LIFTING or plant.height_mm < 10:
        plant.apply(machine.step(plant.observe()))
        plant.advance()
    obs = plant.observe()
    faulty = Observation(obs.t_s, obs.finger_forces_n, False, obs.gap_mm, obs.height_mm, "gripper: overload")
    commands = machine.step(faulty)
    assert StopArm() in commands
    # Lowering starts (fast to just above where the object will touch the table, or already slowly from there).
    assert any(isinstance(c, MoveArm) and c.height_mm < obs.height_mm for c in commands)
    plant.apply(commands)
    plant.advance()
    run(machine, plant)
    assert machine.result.outcome is Outcome.DEVICE_FAULT
    assert machine.result.reason == "gripper: overload"


def test_a_state_that_lasts_too_long_is_a_timeout(make_plant, run) -> None:
    plant = make_plant(gripper_stuck=True, gap_mm=30.0)
    machine = machine_for(plant, ProtocolParams(timeouts_s={"opening": 1.0}))
    run(machine, plant)
    result = machine.result
    assert result.outcome is Outcome.TIMEOUT
    assert "opening" in result.reason
    # Stuck while leaving too: it still ends, bounded by the releasing timeout.
    assert machine.done


def test_abort_during_the_lift_stops_lowers_and_opens(make_plant, run) -> None:
    plant = make_plant(hold_force_n=1.0)
    machine = machine_for(plant)
    run(machine, plant, abort_at_s=6.0)
    result = machine.result
    assert result.outcome is Outcome.ABORTED
    assert result.force_n is None
    assert transitions(machine)[-3:] == ["lowering", "releasing", "done"]
    assert plant.height_mm == pytest.approx(0.0, abs=0.5)
    assert plant.gap_mm == pytest.approx(104.0, abs=1.0)


def test_every_state_has_a_timeout(make_plant, run) -> None:
    params = ProtocolParams()
    for state in State:
        if state is not State.DONE:
            assert math.isfinite(params.timeout_s(state.value))


@pytest.mark.parametrize(
    ("force_n", "expected_n"),
    [(0.01, 0.25), (0.25, 0.25), (0.2500000001, 0.25), (0.26, 0.5), (0.75, 0.75), (6.51, 6.75), (7.0, 7.0)],
)
def test_ceil_to_step(force_n: float, expected_n: float, make_plant, run) -> None:
    assert ceil_to_step(force_n, 0.25) == expected_n


def test_bad_parameters_are_configuration_errors(make_plant, run) -> None:
    with pytest.raises(ConfigurationError, match="start_force_n"):
        ProtocolParams(start_force_n=-1)
    with pytest.raises(ConfigurationError, match="below force_limit_n"):
        ProtocolParams(start_force_n=12.0)
    with pytest.raises(ConfigurationError, match="unknown parameter 'lift_mm'"):
        ProtocolParams().with_overrides(lift_mm=3)
    with pytest.raises(ConfigurationError, match="trials"):
        ProtocolParams(trials=0)
    with pytest.raises(ConfigurationError, match=r"settle_time_s = -0\.1: must be greater than or equal to 0"):
        ProtocolParams(settle_time_s=-0.1)
    with pytest.raises(ConfigurationError, match="timeouts_s.closing"):
        ProtocolParams(timeouts_s={"closing": 0})


def test_force_above_the_limit_fails_only_when_it_lasts(make_plant, run) -> None:
    params = ProtocolParams(force_limit_n=5.0, force_confirm_s=0.006)
    plant = make_plant(hold_force_n=0.0)
    machine = machine_for(plant, params)
    while machine.state is not State.LIFTING:
        plant.apply(machine.step(plant.observe()))
        plant.advance()
    t0 = plant.t_s
    obs = plant.observe()

    def at(i: int, force_n: float) -> Observation:
        return Observation(t0 + i * 0.002, (force_n / 2, force_n / 2), False, obs.gap_mm, obs.height_mm)

    machine.step(at(1, 7.0))  # one ringing sample past the limit
    machine.step(at(2, 1.0))
    assert machine.state is State.LIFTING
    for i in range(3, 8):  # past the limit for 8 ms
        machine.step(at(i, 7.0))
    assert machine.state in (State.LOWERING, State.RELEASING)
    assert "exceeds the limit" in next(e.text for e in machine.events if e.kind == "outcome")


def test_a_lift_that_ends_while_slipping_goes_on_until_the_grip_holds(make_plant, run) -> None:
    # 10 mm at 5 mm/s is 2 s, too short for the ~15 tightenings 4 N needs: the lift must go on.
    params = ProtocolParams(lift_height_mm=10.0, min_clear_lift_mm=5.0)
    plant = make_plant(width_mm=90.0, hold_force_n=4.0)
    machine = machine_for(plant, params)
    run(machine, plant)
    result = machine.result
    assert result.outcome is Outcome.MEASURED
    assert result.force_n >= 4.0
    assert any(e.kind == "extend_lift" for e in machine.events)
    settle_t = next(e.t_s for e in machine.events if e.kind == "transition" and e.fields["state_to"] == "settling")
    last_slip_t = max(e.t_s for e in machine.events if e.kind == "slip")
    assert settle_t - last_slip_t >= 5.0 / 5.0 - 0.01  # 5 mm of slip-free lift at 5 mm/s


def test_an_object_that_never_leaves_the_table_is_not_lifted(make_plant, run) -> None:
    params = ProtocolParams(lift_height_mm=5.0, max_extra_lift_mm=5.0)
    plant = make_plant(width_mm=90.0, hold_force_n=9.0)
    machine = machine_for(plant, params)
    run(machine, plant)
    assert machine.result.outcome is Outcome.NOT_LIFTED
    assert machine.result.force_n is None
    assert plant.height_mm == pytest.approx(0.0, abs=0.5)
