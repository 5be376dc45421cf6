"""The lifts of a teleop session and the rule that accepts F* from them.

F* is accepted only with evidence (see :func:`check_evidence`): a lift at F* that held without slip, and a lift at
F* - 0.25 N that did not hold (it slipped or dropped), unless F* is the 0.25 N minimum.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Sequence

#: Two forces closer than this (N) are the same grid force.
EPS_N = 1e-6


class LiftStatus(str, enum.Enum):
    """How a teleop lift ended. HELD, SLIPPED and DROPPED are evidence; the others are not."""

    HELD = "held"
    SLIPPED = "slipped"
    DROPPED = "dropped"
    INCOMPLETE = "incomplete"  # lowered before the hold at the top was over
    ABORTED = "aborted"  # the session ended (quit, fault, interrupt) during the lift


@dataclass
class LiftResult:
    """One teleop lift: the target force it was made at, what it showed, and when.

    force_n is the mean grasp force over the hold at the top (HELD lifts only); start_force_n the mean grasp force
    over the settled window before the lift; slip_at_mm the height of the first slip.
    """

    index: int
    target_force_n: float
    start_force_n: float
    t_start_s: float
    status: LiftStatus | None = None
    force_n: float | None = None
    slip_events: int = 0
    slip_at_mm: float | None = None
    peak_force_n: float = 0.0
    reason: str | None = None
    t_lowered_s: float | None = None

    @property
    def judged(self) -> bool:
        """Whether the lift has shown whether it holds (HELD, SLIPPED or DROPPED)."""
        return self.status in (LiftStatus.HELD, LiftStatus.SLIPPED, LiftStatus.DROPPED)

    @property
    def failed(self) -> bool:
        """Whether the lift did not hold: it slipped or dropped."""
        return self.status in (LiftStatus.SLIPPED, LiftStatus.DROPPED)


@dataclass(frozen=True)
class Evidence:
    """The outcome of :func:`check_evidence`: ok with the lifts that prove F*, or the reason it is not proven."""

    ok: bool
    f_star_n: float | None
    held: LiftResult | None
    failed: LiftResult | None
    reason: str


def _same_force(a_n: float, b_n: float) -> bool:
    return abs(a_n - b_n) < EPS_N


def _latest_at(lifts: Sequence[LiftResult], force_n: float) -> LiftResult | None:
    judged = [lift for lift in lifts if lift.judged and _same_force(lift.target_force_n, force_n)]
    return judged[-1] if judged else None


def check_evidence(
    lifts: Sequence[LiftResult], f_star_n: float | None = None, *, step_n: float = 0.25, min_force_n: float = 0.25
) -> Evidence:
    """Whether the lifts prove F* by the paper's manual procedure.

    F* is proven when the latest judged lift at F* held, and the latest judged lift at F* - step_n slipped or
    dropped; at the minimum force (min_force_n) the held lift alone proves it. It is not proven while the latest
    judged lift at any target below F* held: the minimum is then at most that target. With f_star_n None, the lowest
    target force that is proven is taken. Lifts that were lowered early or aborted are no evidence either way.
    """
    if f_star_n is not None:
        return _check_one(lifts, f_star_n, step_n, min_force_n)
    held_targets = sorted({lift.target_force_n for lift in lifts if lift.status is LiftStatus.HELD})
    held_targets = [f for f in held_targets if (latest := _latest_at(lifts, f)) and latest.status is LiftStatus.HELD]
    if not held_targets:
        if any(lift.judged for lift in lifts):
            return Evidence(False, None, None, None, "no lift has held yet: raise the force and lift again")
        return Evidence(False, None, None, None, "no lift yet: set a force, lift, and lower")
    checks = [_check_one(lifts, f, step_n, min_force_n) for f in held_targets]
    for check in checks:
        if check.ok:
            return check
    return checks[0]


def _check_one(lifts: Sequence[LiftResult], f_star_n: float, step_n: float, min_force_n: float) -> Evidence:
    held = _latest_at(lifts, f_star_n)
    if held is None:
        return Evidence(False, f_star_n, None, None, f"no lift at {f_star_n:.2f} N yet")
    status = held.status
    if status is not LiftStatus.HELD:
        assert status is not None  # _latest_at gives judged lifts only
        return Evidence(
            False, f_star_n, None, held,
            f"the latest lift at {f_star_n:.2f} N (lift {held.index}) did not hold: {status.value}",
        )
    if f_star_n <= min_force_n + EPS_N:
        return Evidence(
            True, f_star_n, held, None,
            f"lift {held.index} held at the minimum force {f_star_n:.2f} N",
        )
    below_n = round(f_star_n - step_n, 6)
    failed = _latest_at(lifts, below_n)
    if failed is None:
        return Evidence(
            False, f_star_n, held, None,
            f"lift {held.index} held at {f_star_n:.2f} N, but there is no lift at {below_n:.2f} N yet: "
            f"set force {below_n:g}, lift, and show that it does not hold",
        )
    if not failed.failed:
        return Evidence(
            False, f_star_n, held, failed,
            f"the latest lift at {below_n:.2f} N (lift {failed.index}) held too, so F* is lower than "
            f"{f_star_n:.2f} N",
        )
    lower_held = [
        latest for target_n in sorted({lift.target_force_n for lift in lifts if lift.target_force_n < below_n - EPS_N})
        if (latest := _latest_at(lifts, target_n)) is not None and latest.status is LiftStatus.HELD
    ]
    if lower_held:
        lowest = lower_held[0]
        return Evidence(
            False, f_star_n, held, failed,
            f"the latest lift at {lowest.target_force_n:.2f} N (lift {lowest.index}) held, so F* is at most "
            f"{lowest.target_force_n:.2f} N, not {f_star_n:.2f} N",
        )
    return Evidence(
        True, f_star_n, held, failed,
        f"lift {held.index} held at {f_star_n:.2f} N and lift {failed.index} at {below_n:.2f} N "
        f"{failed.status.value if failed.status else ''}",
    )
