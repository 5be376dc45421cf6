"""Label verification: fixed-force lifts that prove a label is the smallest 0.25 N level that holds.

The paper's protocol (median trial force, ceiling-rounded) lands a step high whenever a tightening level sits a
little above the grid, a trial slips once under the lift's dynamic load, or the close overshoots; the paper checked
its labels by hand on 20 objects. forcepool checks every label with fixed-force lifts
(forcepool.collector.fixed_force_lift): starting from the protocol's rounded median, it lifts at the candidate less
one step; while that holds, the lower level becomes the candidate and it tries one step lower again. It also
confirms that the candidate itself holds, and steps up while it does not. The verified label held, and the level
below it did not hold (or lies below the start force, which is never tried): the same evidence teleoperation asks
for (forcepool.collector.teleop.check_evidence).

:class:`LabelSearch` is that search as pure logic; :func:`verify_label` runs it with a function that makes one lift.
"""

from __future__ import annotations

from typing import Callable

from forcepool.collector.fixed_force_lift import DID_NOT_HOLD, LiftOutcome
from forcepool.collector.params import ProtocolParams
from forcepool.datasets.records import FAILED_BELOW_F_STAR, HELD_AT_F_STAR, Verification, VerificationLift

_EPS_N = 1e-6



class LabelSearch:
    """Which level to lift at next, from the lifts so far (see the module docstring). Forces in N.

    candidate_n: the protocol's label to start from; step_n: the grid (0.25 N); min_force_n: the lowest level ever
    tried (the start force); max_force_n: the highest (the force limit less its margin).
    """

    def __init__(self, candidate_n: float, step_n: float, min_force_n: float, max_force_n: float) -> None:
        self.step_n = step_n
        self.min_force_n = min_force_n
        self.max_force_n = max_force_n
        self.candidate_n = min(max(round(candidate_n, 6), min_force_n), max_force_n)
        self.results: dict[float, bool] = {}
        self.failed_reason: str | None = None

    def record(self, target_n: float, held: bool) -> None:
        """A lift at target_n held (True) or did not hold (False)."""
        self.results[round(target_n, 6)] = held

    def next_target_n(self) -> float | None:
        """The level to lift at next, or None when the search has ended (see verified_n and failed_reason)."""
        while True:
            below_n = round(self.candidate_n - self.step_n, 6)
            if below_n >= self.min_force_n - _EPS_N:
                held_below = self.results.get(below_n)
                if held_below is None:
                    return below_n
                if held_below:
                    self.candidate_n = below_n
                    continue
            held = self.results.get(self.candidate_n)
            if held is None:
                return self.candidate_n
            if held:
                return None
            up_n = round(self.candidate_n + self.step_n, 6)
            if up_n > self.max_force_n + _EPS_N:
                self.failed_reason = (
                    f"no level up to {self.candidate_n:g} N held (the force limit less its margin is "
                    f"{self.max_force_n:g} N)"
                )
                return None
            self.candidate_n = up_n

    @property
    def verified_n(self) -> float | None:
        """The verified label once the search has ended with one."""
        if self.failed_reason is None and self.results.get(self.candidate_n):
            return self.candidate_n
        return None

    @property
    def below_n(self) -> float | None:
        """The level below the verified label that did not hold; None when the label is the lowest level."""
        below_n = round(self.candidate_n - self.step_n, 6)
        return below_n if below_n >= self.min_force_n - _EPS_N else None


def verification(f_star_protocol_n: float, reason: str, lifts: list[VerificationLift], *, verified: bool = False,
                 f_star_n: float | None = None, held_lift: int | None = None, failed_lift: int | None = None,
                 ended: str | None = None) -> Verification:
    """The end of a label's verification, as the session records it (every field set, so every key is stored).

    verified: whether a label was proven; f_star_n: that label (None otherwise); held_lift and failed_lift: the
    indices of the evidence lifts (failed_lift None when the label is the lowest level); ended: how the last lift
    ended when it was not judged (aborted, device_fault, no_contact, ...), else None.
    """
    return Verification.of(
        "the label's verification", verified=verified, f_star_n=f_star_n, f_star_protocol_n=f_star_protocol_n,
        reason=reason, held_lift=held_lift, failed_lift=failed_lift, ended=ended, lifts=lifts,
    )


LiftFunction = Callable[[int, float], VerificationLift]


def verify_label(f_star_protocol_n: float, params: ProtocolParams, lift: LiftFunction) -> Verification:
    """Verify the protocol's label with fixed-force lifts; lift(index, target_force_n) makes one (numbered from 1).

    Stops at the first lift that shows nothing about its force (no contact, a device fault, an interrupt, ...):
    the label is then not verified and ``ended`` says why.
    """
    search = LabelSearch(f_star_protocol_n, params.round_step_n, params.start_force_n, params.max_target_force_n)
    lifts: list[VerificationLift] = []
    while (target_n := search.next_target_n()) is not None:
        done = lift(len(lifts) + 1, target_n)
        lifts.append(done)
        if done.held is None:
            return verification(f_star_protocol_n, f"verification lift {done.index} at {target_n:g} N ended "
                                f"{done.outcome}: {done.reason}", lifts, ended=done.outcome)
        search.record(target_n, done.held)
    verified_n = search.verified_n
    if verified_n is None:
        return verification(f_star_protocol_n, search.failed_reason or "not verified", lifts)
    held = _latest_at(lifts, verified_n)
    below_n = search.below_n
    failed = _latest_at(lifts, below_n) if below_n is not None else None
    if held is not None:
        held = _with_evidence(lifts, held, HELD_AT_F_STAR)
    if failed is not None:
        failed = _with_evidence(lifts, failed, FAILED_BELOW_F_STAR)
    if failed is None:
        reason = f"lift {held.index if held else '?'} held at {verified_n:g} N, the lowest level (the start force)"
    else:
        reason = (f"lift {held.index if held else '?'} held at {verified_n:g} N and lift {failed.index} at "
                  f"{below_n:g} N {failed.outcome}")
    return verification(f_star_protocol_n, reason, lifts, verified=True, f_star_n=verified_n,
                        held_lift=held.index if held else None, failed_lift=failed.index if failed else None)


def _with_evidence(lifts: list[VerificationLift], lift: VerificationLift, role: str) -> VerificationLift:
    """Give one of the lifts its evidence role (the records are frozen: the list gets the updated copy)."""
    updated = lift.model_copy(update={"evidence": role})
    lifts[lifts.index(lift)] = updated
    return updated


def _latest_at(lifts: list[VerificationLift], force_n: float) -> VerificationLift | None:
    at = [lift for lift in lifts if lift.held is not None and abs(lift.target_force_n - force_n) < _EPS_N]
    return at[-1] if at else None


def lift_held(outcome: LiftOutcome) -> bool | None:
    """Whether a fixed-force lift's outcome shows the force held (True), did not (False), or shows nothing (None)."""
    if outcome is LiftOutcome.HELD:
        return True
    if outcome in DID_NOT_HOLD:
        return False
    return None
