"""Objects measured on a Ray cluster (``collect run --all --executor ray``), with the pool semantics of local jobs.

Each job is a Ray actor that lives for the whole run: it starts its log worker once and measures every object it
is given with :func:`forcepool.collector.catalog_campaign.measure_object`, committing the session to the pool, so
the pool's directory must be one every node sees at the same path (a shared file system). Ray is imported only here,
and this module only for ``--executor ray``; ``ray.init`` connects to ``--ray-address`` (else ``RAY_ADDRESS``; else it
starts a local instance).

- Each object goes to one actor, and its session is committed once, atomically, by that actor.
- An actor that dies (a node lost, a crash) loses at most the object it held: if that object's session reached the
  pool, it is reported from the pool; otherwise the object is measured again once on a new actor, and reported as an
  error if that fails too. A session half-written by a dead actor stays in the staging area, never listed.
- A stop (Ctrl-C, SIGTERM, SIGHUP) asks every actor to finish its object in order, as local jobs do; no new object
  starts.
"""

from __future__ import annotations

import logging
import os
from collections import deque
from typing import Any

from forcepool.collector.catalog_campaign import (
    CatalogRunResult,
    CatalogRunSetup,
    ObjectOutcome,
    ProgressCallback,
    error_outcome,
    measure_object,
    next_to_measure,
    session_outcome,
)
from forcepool.collector.interrupts import OperatorInterrupt, StopSignalScope, stop_reason
from forcepool.collector.log_worker import LogWorker
from forcepool.datasets.catalog import CatalogObject
from forcepool.datasets.pool import Pool
from forcepool.protocols.errors import ConfigurationError, PoolError

__all__ = ["measure_with_ray"]

_log = logging.getLogger(__name__)


class CampaignActor:
    """One job of a Ray run: a rig per object, one log worker for all. Its ``stop`` runs beside ``measure`` (the
    actor has two threads), so a stop reaches the object being measured."""

    def __init__(self, setup: CatalogRunSetup) -> None:
        self.setup = setup
        self.log_worker = LogWorker()
        # Not entered: in an actor's thread there are no signal handlers to install; stop() sets the flag the
        # trial loop polls.
        self.interrupt = OperatorInterrupt()

    def measure(self, obj: CatalogObject) -> ObjectOutcome | None:
        """Measure one object; None when a stop came before it started."""
        try:
            return measure_object(self.setup, obj, self.log_worker, self.interrupt)
        except KeyboardInterrupt:
            return None

    def stop(self, reason: str) -> None:
        """Ask the object being measured to end in order (and none to start)."""
        self.interrupt.reason = reason
        self.interrupt.requested = True

    def close(self) -> None:
        """Stop the log worker."""
        self.log_worker.shutdown()


class _StopRequest(StopSignalScope):
    """While a Ray run is on: SIGINT, SIGTERM and SIGHUP ask every actor to stop in order; a second stops at once."""

    def __init__(self, actors: list[Any]) -> None:
        super().__init__()
        self.actors = actors

    def handle(self, signum: int) -> None:
        if self.requested:
            raise KeyboardInterrupt
        reason = stop_reason(signum)
        _log.warning("%s: each job finishes its object in order; interrupt again to stop at once", reason)
        for actor in self.actors:
            actor.stop.remote(reason)


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ConfigurationError("--executor ray needs Ray: pip install 'forcepool[ray]'") from None
    return ray


def _connect(ray_module: Any, address: str | None, jobs: int) -> None:
    """Connect to the cluster at address (or RAY_ADDRESS), or start a local instance with ``jobs`` CPUs."""
    if ray_module.is_initialized():
        return
    try:
        if address is None:
            ray_module.init(num_cpus=None if _ray_address_set() else jobs, include_dashboard=False,
                            log_to_driver=True)
        else:
            ray_module.init(address=address, include_dashboard=False, log_to_driver=True)
    except (ConnectionError, ValueError, RuntimeError) as error:
        raise ConfigurationError(f"cannot connect to the Ray cluster at {address or 'RAY_ADDRESS'}: {error}") from None


def _ray_address_set() -> bool:
    return bool(os.environ.get("RAY_ADDRESS"))


class _RayRun:
    """The driver's side of a Ray run: the actors, the object each holds, the objects still to send."""

    def __init__(self, ray_module: Any, setup: CatalogRunSetup, objects: list[CatalogObject], jobs: int,
                 skip_measured: bool, on_outcome: ProgressCallback | None) -> None:
        self.ray = ray_module
        self.setup = setup
        self.pool = Pool(setup.pool_root)
        self.pending = deque(objects)
        self.skip_measured = skip_measured
        self.on_outcome = on_outcome
        self.result = CatalogRunResult()
        self.actor_class = ray_module.remote(num_cpus=1, max_concurrency=2)(CampaignActor)
        self.actors = [self._new_actor() for _ in range(min(jobs, len(objects)))]
        #: In-flight measure calls: their object reference -> (actor, object, attempt, sessions before).
        self.running: dict[Any, tuple[Any, CatalogObject, int, set[str]]] = {}
        self.stop: _StopRequest | None = None

    def _new_actor(self) -> Any:
        return self.actor_class.remote(self.setup)

    def _sessions_of(self, object_id: str) -> set[str]:
        return {s.session_id for s in self.pool.sessions(object_id)} if self.pool.root.exists() else set()

    def _send(self, actor: Any, obj: CatalogObject, attempt: int = 1) -> None:
        self.running[actor.measure.remote(obj)] = (actor, obj, attempt, self._sessions_of(obj.id))

    def _next_object(self) -> CatalogObject | None:
        if self.stop is not None and self.stop.requested:
            return None
        return next_to_measure(self.pending, self.pool, self.setup.params, self.skip_measured,
                               lambda outcome: self.result.add(outcome, self.on_outcome))

    def run(self) -> CatalogRunResult:
        """Measure every object; the outcomes as they end."""
        with _StopRequest(self.actors) as self.stop:
            try:
                for actor in self.actors:
                    obj = self._next_object()
                    if obj is not None:
                        self._send(actor, obj)
                while self.running:
                    [ready], _ = self.ray.wait(list(self.running), num_returns=1)
                    self._collect(ready)
            finally:
                for actor in self.actors:
                    self._close(actor)
            self.result.stopped = self.result.stopped or self.stop.requested
        return self.result

    def _collect(self, ready: Any) -> None:
        actor, obj, attempt, before = self.running.pop(ready)
        try:
            outcome = self.ray.get(ready)
        except self.ray.exceptions.RayError as error:  # the actor died with the object
            self._lost(actor, obj, attempt, before, error)
            return
        if outcome is not None:
            self.result.add(outcome, self.on_outcome)
            if outcome.interrupted:
                return
        following = self._next_object()
        if following is not None:
            self._send(actor, following)

    def _lost(self, actor: Any, obj: CatalogObject, attempt: int, before: set[str], error: Exception) -> None:
        _log.error("%s: the Ray job measuring it failed: %s", obj.id, error)
        self.actors.remove(actor)
        stopping = self.stop is not None and self.stop.requested
        new_sessions = sorted(self._sessions_of(obj.id) - before)
        retry = None
        if new_sessions:  # committed before the actor died: measured once, not again
            self.result.add(session_outcome(self.pool, obj.id, new_sessions[-1]), self.on_outcome)
        elif attempt == 1 and not stopping:
            retry = obj
        else:
            self.result.add(error_outcome(obj.id, PoolError(f"the Ray job measuring it failed: {error}")),
                            self.on_outcome)
        following = retry or self._next_object()
        if following is not None:  # a new actor takes the dead one's place
            replacement = self._new_actor()
            self.actors.append(replacement)
            self._send(replacement, following, attempt=2 if retry else 1)

    def _close(self, actor: Any) -> None:
        try:
            self.ray.get(actor.close.remote(), timeout=60)
        except Exception as error:  # noqa: BLE001 - an actor already dead has nothing to close
            _log.info("a Ray job did not close cleanly: %s", error)
        self.ray.kill(actor)


def measure_with_ray(setup: CatalogRunSetup, objects: list[CatalogObject], jobs: int | None, *,
                     skip_measured: bool, address: str | None = None,
                     on_outcome: ProgressCallback | None = None) -> CatalogRunResult:
    """Measure ``objects`` with ``jobs`` Ray actors (default: one per CPU of the cluster) on the cluster at
    ``address`` (see the module's docstring)."""
    ray_module = _import_ray()
    _connect(ray_module, address, jobs or os.cpu_count() or 1)
    if jobs is None:
        jobs = max(1, int(ray_module.cluster_resources().get("CPU", 1)))
    return _RayRun(ray_module, setup, objects, jobs, skip_measured, on_outcome).run()
