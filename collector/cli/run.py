"""``collect run``: measure the F* of one object, several, or a whole catalog on a rig, one session each."""

from __future__ import annotations

import dataclasses
import enum
import os
from pathlib import Path
from typing import Optional

import typer

from forcepool.collector.campaign import CampaignInterrupted, run_campaign
from forcepool.collector.catalog_campaign import (
    CatalogRunResult,
    CatalogRunSetup,
    ObjectOutcome,
    already_measured,
    campaign_json,
    check_parallel_rig,
    measure_here,
    skipped_outcome,
)
from forcepool.collector.catalog_display import CatalogProgress, catalog_summary_table
from forcepool.collector.cli.exit_codes import EXIT_DEVICE_FAULT, EXIT_INTERRUPTED, EXIT_NEEDS_TELEOP, EXIT_OK
from forcepool.collector.cli.options import (
    CatalogOption,
    LiveHostOption,
    LiveOption,
    LivePortOption,
    PoolOption,
    RigOption,
    announce_live_view,
    live_address,
    lookup_object,
    object_markup,
    print_json,
    protocol_params,
)
from forcepool.collector.cli.support import err_console, exits_cleanly, out_console
from forcepool.collector.cli.teleop import offer_teleop
from forcepool.collector.display import CampaignDisplay, summary_table
from forcepool.collector.log_worker import LogWorker
from forcepool.collector.new_object import NewObject, check_rig_can_measure, new_object
from forcepool.collector.params import ProtocolParams
from forcepool.datasets.catalog import CatalogObject, load_catalog, load_catalog_files
from forcepool.datasets.pool import Pool
from forcepool.datasets.records import SessionStatus
from forcepool.drivers.registry import DEFAULT_FORCE_LIMIT_N
from forcepool.drivers.rig_file import RigSpec, open_rig_spec, resolve_rig_spec
from forcepool.protocols.errors import ConfigurationError

_err = err_console
_out = out_console


class Executor(str, enum.Enum):
    """Where the jobs of a run of several objects run."""

    LOCAL = "local"
    RAY = "ray"


@dataclasses.dataclass(frozen=True)
class _JobOptions:
    executor: Executor
    ray_address: Optional[str]
    skip_measured: bool


def _objects_to_measure(catalog: Optional[list[Path]], object_ids: list[str], measure_all: bool) -> list[CatalogObject]:
    """The catalog objects a run measures: those --object names (each once, in order), or with --all every object
    of the --catalog files, or of the built-in catalog when none is given."""
    if measure_all:
        if object_ids:
            raise ConfigurationError("give --object or --all, not both")
        return list(load_catalog_files(catalog) if catalog else load_catalog())
    if not object_ids:
        raise ConfigurationError("name the objects to measure with --object ID (repeatable), or give --all")
    return [lookup_object(catalog, object_id) for object_id in dict.fromkeys(object_ids)]


_NameOption = typer.Option(
    None, "--name", help="Measure one --object that is in no catalog, known by this name: on a hardware rig "
    "(--rig FILE) the gripper finds its width and the arm weighs it. A simulated rig needs a catalog entry.",
)


@exits_cleanly
def run(
    object_ids: Optional[list[str]] = typer.Option(
        None, "--object", metavar="ID",
        help="The catalog id of an object to measure, e.g. mustard; repeat it for more objects.",
    ),
    measure_all: bool = typer.Option(False, "--all", help="Measure every object of the --catalog files, or of the "
                                     "built-in catalog when none is given."),
    name: Optional[str] = _NameOption,
    jobs: Optional[int] = typer.Option(
        None, "--jobs", min=1, help="How many objects to measure at once, each in a job process of its own "
        "(default: the number of cores; a rig of real devices measures one at a time).",
    ),
    executor: Executor = typer.Option(
        Executor.LOCAL, "--executor", help="Where the jobs of several objects run: local processes, or a Ray cluster "
        "(pip install 'forcepool[ray]'; the pool must be on a file system every node sees).",
    ),
    ray_address: Optional[str] = typer.Option(
        None, "--ray-address", envvar="RAY_ADDRESS", show_envvar=True,
        help="The Ray cluster to connect to (default: a local Ray instance).",
    ),
    skip_measured: bool = typer.Option(
        False, "--skip-measured", help="Leave out the objects that already have an F* measured with the same "
        "protocol, so that a stopped run resumes where it stopped.",
    ),
    trials: Optional[int] = typer.Option(None, "--trials", min=1, help="Trials per object (default 3)."),
    protocol: Optional[Path] = typer.Option(
        None, "--protocol", help="A TOML file of protocol parameters (start_force_n, lift_speed_mm_s, ...)."
    ),
    catalog: Optional[list[Path]] = CatalogOption,
    pool: Path = PoolOption,
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of the simulated sensor noise (same seed, same result)."),
    rig: str = RigOption,
    force_limit_n: Optional[float] = typer.Option(
        None, "--force-limit-n",
        help="The grasp force no command may exceed, in newtons (default: the rig file's, else the protocol "
        f"file's, else {DEFAULT_FORCE_LIMIT_N:g}); never above a rig file's own limit.",
    ),
    verify: Optional[bool] = typer.Option(
        None, "--verify/--no-verify",
        help="Verify the label with fixed-force lifts (the default, or the protocol file's verify), or keep the "
        "paper's rounded median alone.",
    ),
    json_output: bool = typer.Option(
        False, "--json", help="Print JSON on stdout and nothing else there: one object for one --object, an array "
        "of them for several objects or --all.",
    ),
    live: bool = LiveOption,
    live_host: str = LiveHostOption,
    live_port: int = LivePortOption,
) -> int:
    """Measure the minimum grasp force F* of one object, several, or a whole catalog, and add the sessions to the
    pool.

    For each object it runs the protocol's trials (default 3) and takes the median trial force rounded up to 0.25 N
    (the paper's label, kept as f_star_protocol_n). Then it verifies the label with fixed-force lifts: it lifts one
    0.25 N level lower while that holds, and confirms the label itself holds (stepping up if it does not), so that
    F* is the smallest level that held with the level below it slipping; each lift's log is kept as evidence. The
    session (trial and verification logs, pre-grasp images, forces) goes into the pool. An object whose trials do
    not all succeed, or whose label cannot be verified, is recorded as needing teleoperation, with the reason, and
    gets no F*; one where a device failed is recorded as a device fault (check the rig, then measure it again).

    With several objects (--object more than once, or --all), --jobs objects are measured at once on the
    simulation, each exactly as it would be alone (same seed, same F*); one progress display covers the run and a
    table sums it up. Ctrl-C stops every object in order and keeps what was measured; --skip-measured then resumes.
    The exit code is the worst of the objects'.
    """
    new = None if name is None else _new_object(name, list(object_ids or []), measure_all, catalog)
    objects = [] if new is not None else _objects_to_measure(catalog, list(object_ids or []), measure_all)
    params = _params(protocol, resolve_rig_spec(rig), force_limit_n, trials, verify)
    setup = CatalogRunSetup(rig=rig, params=params, pool_root=pool, seed=seed,
                            live=live_address(live, live_host, live_port))
    if setup.live is not None and (executor is Executor.RAY or (jobs or 1) > 1):
        raise ConfigurationError("--live shows one object at a time: measure with --jobs 1 on the local executor")
    if new is not None:
        return _run_one(setup, new, catalog, protocol, False, json_output)
    if measure_all or len(objects) > 1:
        return _run_many(setup, objects, jobs, _JobOptions(executor, ray_address, skip_measured), json_output)
    return _run_one(setup, objects[0], catalog, protocol, skip_measured, json_output)


def _params(protocol: Optional[Path], rig_spec: RigSpec, force_limit_n: Optional[float], trials: Optional[int],
            verify: Optional[bool]) -> ProtocolParams:
    """The run's protocol: the protocol file's (or the defaults) under the rig's force limit, with --trials and
    --verify over it."""
    params = protocol_params(protocol, rig_spec, force_limit_n)
    if trials is not None:
        params = params.with_overrides(trials=trials)
    if verify is not None:
        params = params.with_overrides(verify=verify)
    return params


def _new_object(name: str, object_ids: list[str], measure_all: bool, catalog: Optional[list[Path]]) -> NewObject:
    """``--object ID --name NAME``: the one object in no catalog to measure (a simulated rig refuses it)."""
    if measure_all or len(object_ids) != 1:
        raise ConfigurationError("--name names one new object: give exactly one --object ID with it, and no --all")
    return new_object(object_ids[0], name, load_catalog(list(catalog or [])))


def _run_one(setup: CatalogRunSetup, obj: CatalogObject | NewObject, catalog: Optional[list[Path]],
             protocol: Optional[Path], skip_measured: bool, json_output: bool) -> int:
    """One object, as `collect run --object` always measured it: its live panel, its trial table, the teleop offer."""
    rig_spec, params, seed = resolve_rig_spec(setup.rig), setup.params, setup.seed
    experience_pool = Pool(setup.pool_root)
    done_in = already_measured(experience_pool, obj.id, params) if skip_measured else None
    if done_in is not None:
        if json_output:
            print_json(skipped_outcome(obj.id, done_in).report)
        else:
            _err.print(f"{obj.id}: skipped, already measured with this protocol (session {done_in})", markup=False)
        return EXIT_OK
    with open_rig_spec(rig_spec, seed=seed, force_limit_n=params.force_limit_n) as the_rig, \
            LogWorker(setup.live) as log_worker:
        check_rig_can_measure(the_rig, obj)
        announce_live_view(_err, log_worker.live_url)
        if json_output:
            try:
                result = run_campaign(the_rig, obj, params, experience_pool, seed=seed, log_worker=log_worker)
            except CampaignInterrupted as interrupted:  # stdout still gets the JSON of what was recorded
                print_json(campaign_json(interrupted.result))
                raise
        else:
            _err.print(f"measuring {object_markup(obj)}, on rig {rig_spec.name!r}")
            with CampaignDisplay(_err, obj.id, params.trials, params.lift_height_mm) as display:
                result = run_campaign(
                    the_rig, obj, params, experience_pool, seed=seed,
                    on_step=display.step, on_trial_start=display.trial_started, on_trial_end=display.trial_ended,
                    on_verification_lift=display.lift_started, log_worker=log_worker,
                )
    if json_output:
        print_json(campaign_json(result))
    else:
        _out.print(summary_table(result))
        _out.print(f"session: {result.session_dir}")
    if result.status == SessionStatus.MEASURED:
        return EXIT_OK
    if result.status == SessionStatus.DEVICE_FAULT:
        if not json_output:
            _err.print(f"{obj.id}: a device failed: {result.failure_reason} (check the rig with collect doctor, then "
                       "measure it again)", markup=False)
        return EXIT_DEVICE_FAULT
    if not json_output:
        _err.print(f"{obj.id} needs teleoperation: {result.failure_reason}", markup=False)
    if not json_output and isinstance(obj, CatalogObject):  # in a terminal, offer to measure it by hand there and then
        return offer_teleop(
            _err, obj.id, setup.rig, setup.pool_root, seed=seed, force_limit_n=params.force_limit_n, catalog=catalog,
            protocol=protocol,
        )
    return EXIT_NEEDS_TELEOP


def _measure(setup: CatalogRunSetup, objects: list[CatalogObject], jobs: Optional[int], options: _JobOptions,
             progress: CatalogProgress) -> CatalogRunResult:
    """Run the objects on the chosen executor (Ray and the job processes are imported only when used)."""
    skip, on_outcome = options.skip_measured, progress.object_ended
    if options.executor is Executor.RAY:
        from forcepool.collector.campaign_ray import measure_with_ray

        return measure_with_ray(dataclasses.replace(setup, parallel=True), objects, jobs, skip_measured=skip,
                                address=options.ray_address, on_outcome=on_outcome)
    jobs = min(jobs if jobs is not None else 1 if setup.live else _default_jobs(setup.rig), len(objects))
    check_parallel_rig(setup.rig, jobs)
    if jobs > 1:
        from forcepool.collector.campaign_jobs import measure_in_jobs

        return measure_in_jobs(dataclasses.replace(setup, parallel=True), objects, jobs, skip_measured=skip,
                               on_outcome=on_outcome)
    return measure_here(setup, objects, skip_measured=skip, on_outcome=on_outcome,
                        on_live_url=lambda url: announce_live_view(_err, url))


def _run_many(setup: CatalogRunSetup, objects: list[CatalogObject], jobs: Optional[int], options: _JobOptions,
              json_output: bool) -> int:
    """Several objects: on the executor's jobs, one progress display, a summary table."""
    if options.executor is Executor.RAY:
        check_parallel_rig(setup.rig, 2)
    shown_jobs = jobs or (os.cpu_count() or 1)
    _err.print(f"measuring {len(objects)} objects on rig {setup.rig!r} ({options.executor.value} executor, "
               f"{'' if jobs or options.executor is Executor.LOCAL else 'up to '}{shown_jobs} jobs)",
               markup=False, highlight=False)
    with CatalogProgress(_err, len(objects), shown_jobs) as progress:
        result = _measure(setup, objects, jobs, options, progress)
    ended = {outcome.object_id for outcome in result.outcomes}
    not_started = [obj.id for obj in objects if obj.id not in ended]
    if json_output:
        print_json([outcome.report for outcome in result.outcomes])
    else:
        _out.print(catalog_summary_table(result.outcomes, not_started))
        _report_follow_ups(result.outcomes)
    if result.stopped:
        _err.print(f"stopped: {len(not_started)} object{'' if len(not_started) == 1 else 's'} not started; "
                   "run again with --skip-measured to go on")
        return EXIT_INTERRUPTED
    return _worst_exit_code(result.outcomes)


def _default_jobs(rig: str) -> int:
    """The number of cores for a registered (simulated) rig; one for a rig of real devices."""
    return (os.cpu_count() or 1) if resolve_rig_spec(rig).registered is not None else 1


def _worst_exit_code(outcomes: list[ObjectOutcome]) -> int:
    """The worst of the objects' exit codes: the codes rise with how bad an ending is (0 measured ... 5 pool)."""
    return max((outcome.exit_code for outcome in outcomes), default=EXIT_OK)


def _report_follow_ups(outcomes: list[ObjectOutcome]) -> None:
    teleop = [o.object_id for o in outcomes if o.status == SessionStatus.NEEDS_TELEOP]
    faults = [o.object_id for o in outcomes if o.status == SessionStatus.DEVICE_FAULT]
    if teleop:
        _err.print(f"{len(teleop)} need teleoperation ({', '.join(teleop)}): collect pool pending lists them, "
                   "collect teleop --object ID measures one by hand", markup=False)
    if faults:
        _err.print(f"a device failed on {', '.join(faults)}: check the rig with collect doctor, then measure them "
                   "again", markup=False)
