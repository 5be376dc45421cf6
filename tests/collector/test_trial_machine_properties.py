"""Properties of the trial state machine over many random plants (hypothesis): it always ends, always lets go,
never loosens a grasp, and gives a force only when it measured one."""

from __future__ import annotations

import itertools

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from forcepool.collector.machine_io import SetGap
from forcepool.collector.params import ProtocolParams
from forcepool.collector.trial_machine import Outcome, State, TrialMachine

plants = st.fixed_dictionaries(
    {
        "width_mm": st.one_of(st.none(), st.floats(5.0, 95.0)),
        "hold_force_n": st.floats(0.0, 12.0),
        "stiffness_n_per_mm": st.floats(0.05, 0.5),
        "drop_at_height_mm": st.one_of(st.none(), st.floats(1.0, 60.0)),
        "gripper_stuck": st.booleans(),
    }
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    plant_args=plants,
    force_limit_n=st.floats(1.0, 12.0),
    width_known=st.booleans(),
    abort_at_s=st.one_of(st.none(), st.floats(0.0, 20.0)),
)
def test_every_trial_ends_lets_go_and_never_loosens(
    make_plant, run, plant_args: dict, force_limit_n: float, width_known: bool, abort_at_s: float | None
) -> None:
    plant = make_plant(min_gap_mm=-100.0, **plant_args)
    params = ProtocolParams(force_limit_n=force_limit_n)
    machine = TrialMachine(
        params,
        open_gap_mm=plant.open_gap_mm,
        min_gap_mm=plant.min_gap_mm,
        object_width_mm=plant.width_mm if width_known else None,
    )
    run(machine, plant, abort_at_s=abort_at_s)
    result = machine.result
    assert machine.state is State.DONE

    # Force only when measured, and then at least what holds the object.
    assert (result.force_n is not None) == (result.outcome is Outcome.MEASURED)
    if result.outcome is Outcome.MEASURED:
        assert result.force_n >= min(plant.hold_force_n, result.start_force_n) - 1e-9
        assert result.force_n <= force_limit_n

    # From the start force to the outcome, gap commands only close.
    events = machine.events
    starts = [e.t_s for e in events if e.kind == "start_force"]
    outcome_t = next(e.t_s for e in events if e.kind == "outcome")
    if starts:
        gaps = [c.gap_mm for t, c in plant.commands if isinstance(c, SetGap) and starts[0] <= t < outcome_t]
        assert all(b <= a for a, b in itertools.pairwise(gaps))

    # It puts the object down and lets go: the arm ends at the grasp height, the last gap command opens fully.
    assert plant.height_mm <= params.height_tolerance_mm + 1e-9
    set_gaps = [c for _, c in plant.commands if isinstance(c, SetGap)]
    assert set_gaps[-1].gap_mm == plant.open_gap_mm


def test_a_failure_at_the_start_of_the_lift_stops_the_arm_where_it_is(make_plant, run) -> None:
    # Found by the property above: the force limit is reached before the arm has risen past the height tolerance.
    plant = make_plant(width_mm=5.0, hold_force_n=1.0, stiffness_n_per_mm=0.5, min_gap_mm=-100.0)
    machine = TrialMachine(ProtocolParams(force_limit_n=1.0), open_gap_mm=104.0, min_gap_mm=-100.0)
    run(machine, plant)
    assert machine.result.outcome is Outcome.FORCE_LIMIT
    assert plant.height_mm <= ProtocolParams().height_tolerance_mm
