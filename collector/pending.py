"""Which objects still need teleoperation: the pool's sessions read back, nothing written.

An object is pending when one of its sessions needs teleoperation (status "needs_teleop": the automatic protocol
failed) or ended on a device fault (status "device_fault": the rig needs a look before the object is measured
again), and no later session measured it. Sessions that ended "aborted" (Ctrl-C, or a teleop session quit without an
F*) are no success, so they leave it pending; they are counted as attempts.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from forcepool.collector.trial_machine import Outcome
from forcepool.datasets.pool import Pool
from forcepool.datasets.records import SessionStatus
from forcepool.protocols.errors import PoolError

#: What to do next, by the status of the session that failed.
NEXT_STEPS = {SessionStatus.NEEDS_TELEOP: "measure it by hand (collect teleop)",
              SessionStatus.DEVICE_FAULT: "check the rig (collect doctor), then collect run again"}


@dataclass(frozen=True)
class PendingObject:
    """An object that needs teleoperation.

    reason is the failure reason of its latest "needs_teleop" session (which trial failed, how, and why);
    failed_status the outcome of the trial that failed (force_limit, dropped, ...); previous_f_star_n the F* of an
    older measured session, when there is one; attempts_since the sessions after the failure that did not measure
    it (aborted campaigns or teleop sessions).
    """

    object_id: str
    name: str | None
    category: str | None
    mass_g: float | None
    session_id: str
    started_at: str
    reason: str | None
    failed_status: str | None
    previous_f_star_n: float | None
    attempts_since: int
    status: SessionStatus = SessionStatus.NEEDS_TELEOP

    @property
    def next_step(self) -> str:
        """What to do about it, in words."""
        return NEXT_STEPS[self.status]

    def as_dict(self) -> dict[str, Any]:
        """Plain data, for --json."""
        return {**asdict(self), "next_step": self.next_step}


def pending_objects(pool: Pool) -> list[PendingObject]:
    """The objects of the pool that still need teleoperation, sorted by id.

    A pool root that does not exist is a PoolError (most likely a wrong --pool).
    """
    if not pool.root.exists():
        raise PoolError(f"{pool.root}: no pool here (the directory does not exist)")
    pending = []
    for object_id in pool.object_ids():
        sessions = pool.sessions(object_id)
        failures = [i for i, s in enumerate(sessions) if s.status in NEXT_STEPS]
        if not failures:
            continue
        last_failure = failures[-1]
        later = sessions[last_failure + 1:]
        if any(s.status == SessionStatus.MEASURED for s in later):
            continue
        failed = sessions[last_failure]
        failed_trials = [t for t in failed.trials if t.status != Outcome.MEASURED]
        earlier = [s for s in sessions[:last_failure] if s.status == SessionStatus.MEASURED]
        obj = failed.object
        pending.append(PendingObject(
            object_id=object_id,
            name=obj.get("name"),
            category=obj.get("category"),
            mass_g=obj.get("mass_g"),
            session_id=failed.session_id,
            started_at=failed.started_at,
            reason=failed.record.get("failure_reason"),
            failed_status=failed_trials[-1].status if failed_trials else None,
            previous_f_star_n=earlier[-1].f_star_n if earlier else None,
            attempts_since=len(later),
            status=failed.status,
        ))
    return pending
