"""Objects measured in parallel: long-lived job processes, each measuring one object at a time on a rig of its own.

Each job is a child process of forcepool.drivers.child_process, as the log worker is: it imports the simulation
and starts its log worker once, then measures every object it is sent
(:func:`forcepool.collector.catalog_campaign.measure_object`), so a catalog pays the start-up once per job, not once
per object. Every job commits its sessions to the same pool; the pool's lock and atomic commits
make that safe, and each object is sent to one job only, so it gets one session.

Signals: being in sessions of their own, the jobs do not see a terminal's Ctrl-C. The parent catches SIGINT, SIGTERM
and SIGHUP and sends the same signal to every job, which stops its object in order (as ``collect run`` does: a
second signal stops at once), records what was measured, and reports it; the parent sends no new object after a
stop. A job that dies is reported as an error for the object it held (that session stays in the pool's staging area,
never listed); the other jobs go on.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from collections import deque
from collections.abc import Callable
from multiprocessing.connection import Connection, wait
from typing import Any

from forcepool.collector.catalog_campaign import (
    CatalogRunResult,
    CatalogRunSetup,
    ObjectOutcome,
    ProgressCallback,
    TrialEndCallback,
    error_outcome,
    measure_object,
    next_to_measure,
)
from forcepool.collector.interrupts import OperatorInterrupt, StopSignalScope
from forcepool.collector.log_format import configure_cli_logging
from forcepool.collector.log_worker import LogWorker
from forcepool.datasets.catalog import CatalogObject
from forcepool.datasets.pool import Pool
from forcepool.drivers.child_process import start_child
from forcepool.protocols.errors import PoolError

__all__ = ["JobProcess", "measure_in_jobs"]

_log = logging.getLogger(__name__)

# Messages from a job: a trial ended (object id, index, status, force), an object ended (its ObjectOutcome), an
# object was not started because a stop came first (its id).
_TRIAL, _DONE, _NOT_STARTED = "trial", "done", "not_started"


class _JobFailed(PoolError):
    """A job process stopped without reporting its object's outcome."""


def _serve(conn: Connection) -> None:
    """A job's loop: receive the run's setup, then measure each object sent until None (or the parent is gone)."""
    setup: CatalogRunSetup = conn.recv()

    def trial_ended(object_id: str, index: int, status: str, force_n: float | None) -> None:
        conn.send((_TRIAL, (object_id, index, status, force_n)))

    with LogWorker() as log_worker, OperatorInterrupt() as interrupt:
        while True:
            try:
                obj: CatalogObject | None = conn.recv()
            except (EOFError, OSError, KeyboardInterrupt):  # the parent is gone, or a second stop while idle
                return
            if obj is None:
                return
            try:
                outcome = measure_object(setup, obj, log_worker, interrupt, trial_ended)
            except KeyboardInterrupt:  # stopped before the campaign began: nothing of it was recorded
                conn.send((_NOT_STARTED, obj.id))
                return
            conn.send((_DONE, outcome))


class JobProcess:
    """One job process and its connection; :meth:`measure` sends it an object, :meth:`receive` reads its reports."""

    def __init__(self, setup: CatalogRunSetup) -> None:
        self._process, self.conn = start_child(__name__, [], "a job process")
        #: The object being measured, or None when idle.
        self.object_id: str | None = None
        self.conn.send(setup)

    def measure(self, obj: CatalogObject) -> None:
        """Send the job an object to measure."""
        self.object_id = obj.id
        self.conn.send(obj)

    def receive(self) -> tuple[str, Any]:
        """The job's next report; a job gone without one raises _JobFailed."""
        try:
            message: tuple[str, Any] = self.conn.recv()
        except (EOFError, OSError):
            code = self._process.wait()
            raise _JobFailed(f"the job process measuring it stopped (exit code {code})") from None
        return message

    def signal(self, signum: int) -> None:
        """Pass a stop signal on to the job."""
        if self._process.poll() is None:
            os.kill(self._process.pid, signum)

    def close(self) -> None:
        """Ask the job to exit and wait for it (an idle job exits at once)."""
        try:
            self.conn.send(None)
        except OSError:
            pass  # already gone
        self.conn.close()
        try:
            self._process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            _log.error("a job process did not exit; killing it")
            self._process.kill()
            self._process.wait()


class _ForwardedStop(StopSignalScope):
    """While a run of jobs is on: SIGINT, SIGTERM and SIGHUP are passed on to every job, and no new object starts."""

    def __init__(self, jobs: list[JobProcess]) -> None:
        super().__init__()
        self.jobs = jobs

    def handle(self, signum: int) -> None:
        if not self.requested:
            _log.warning("stopping: each job finishes its object in order; interrupt again to stop at once")
        for job in self.jobs:
            job.signal(signum)


def measure_in_jobs(setup: CatalogRunSetup, objects: list[CatalogObject], jobs: int, *, skip_measured: bool,
                    on_outcome: ProgressCallback | None = None,
                    on_trial_end: TrialEndCallback | None = None) -> CatalogRunResult:
    """Measure ``objects`` with ``jobs`` job processes (each object's outcome as it ends).

    A stop signal is passed on to every job: each finishes its object in order, and no new object starts.
    """
    pool = Pool(setup.pool_root)
    pending = deque(objects)
    run = CatalogRunResult()

    def report(outcome: ObjectOutcome) -> None:
        run.add(outcome, on_outcome)

    def next_object() -> CatalogObject | None:
        return None if stop.requested else next_to_measure(pending, pool, setup.params, skip_measured, report)

    workers: list[JobProcess] = []
    with _ForwardedStop(workers) as stop:
        try:
            for _ in range(min(jobs, len(objects))):
                workers.append(JobProcess(setup))
            for worker in workers:
                obj = next_object()
                if obj is not None:
                    worker.measure(obj)
            _serve_reports(workers, next_object, report, on_trial_end)
        finally:
            for worker in workers:
                worker.close()
    run.stopped = run.stopped or stop.requested
    return run


def _serve_reports(workers: list[JobProcess], next_object: Callable[[], CatalogObject | None],
                   report: Callable[[ObjectOutcome], None], on_trial_end: TrialEndCallback | None) -> None:
    """Read the jobs' reports until none is measuring; give each job that finishes an object the next one."""
    while True:
        busy = {worker.conn: worker for worker in workers if worker.object_id is not None}
        if not busy:
            return
        for conn in wait(list(busy)):
            worker = busy[conn]  # type: ignore[index]
            try:
                kind, payload = worker.receive()
            except _JobFailed as error:
                report(error_outcome(str(worker.object_id), error))
                workers.remove(worker)
                worker.close()
                continue
            if kind == _TRIAL:
                if on_trial_end is not None:
                    on_trial_end(*payload)
                continue
            worker.object_id = None
            if kind == _NOT_STARTED:
                continue
            report(payload)
            if payload.interrupted:
                continue
            obj = next_object()
            if obj is not None:
                worker.measure(obj)


def main() -> None:
    """The job process's entry point: ``python -m forcepool.collector.campaign_jobs FD``."""
    configure_cli_logging()
    _serve(Connection(int(sys.argv[1])))


if __name__ == "__main__":
    main()
