"""Execute a suite: expand into runs, run them in parallel (local processes or Dask), write
each result atomically, skip finished results on a rerun, aggregate, report.

The results folder it writes is laid out in insbench.store.layout.

The outputs (pandas, matplotlib, rerun) and the model store (torch) are imported where runs
are computed and written, so planning a suite (``--dry-run``) loads none of them.
"""

import json
import os
import signal
import time
import traceback
from collections import Counter
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, replace
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from ..learned.precision import precision_report
from ..protocol.api import NotApplicable, keeps_model
from ..protocol.evaluate import MethodResult, cross_training, evaluate
from ..protocol.registry import make_method
from ..protocol.sandbox import exit_cause, exit_with, forbid_inspection, warm_for
from ..protocol.scenario import build_run
from ..store import layout
from ..store.atomic import atomic_path, write_json
from ..store.checksum import intact, record_checksum, seal, set_aside
from ..store.layout import (
    inspect_result,
    read_result,
    recording_path,
    result_key,
    result_path,
    tracks_path,
)
from ..store.lock import folder_lock
from ..store.provenance import (
    code_hash,
    git_commit,
    machine,
    method_code_hash,
    package_versions,
    time_split,
    utc_now,
)
from ..validation import InputError, require_memory, run_memory_bytes, storage_problem
from .cost import format_duration, job_cost, job_costs, machine_speed, schedule_wall_s

FINISHED = ("ok", "skipped")  # statuses a rerun keeps
DAMAGED = "damaged: "  # a reason whose file fails its check (insbench.store.layout)
TRACKS_DAMAGED = DAMAGED + "tracks fail their checksum"
_CONNECT_TIMEOUT_S = 10  # s to reach a Dask scheduler before the address is refused
DEATH_WAIT_S = 5.0  # s a broken pool's process is given to be reaped before its cause is read


@dataclass
class Outcome:
    """What a suite invocation did."""

    out_dir: Path
    jobs_run: int
    jobs_skipped: int
    failed: list  # (scenario_id, seed, method)
    wall_s: float
    record_errors: list  # (scenario_id, seed, traceback) of recordings that could not be written
    recomputed: dict  # {reason: number of stored results recomputed for it}
    models: dict  # {"trained": n, "reused": m}: cross-trained models of this invocation


def results_dir(suite, out_root="results"):
    """The results folder of a suite: out_root/<suite name>/<grid hash>."""
    return layout.results_dir(suite.name, suite.grid_hash(), out_root)


def pending(out_dir, spec, fresh=False):
    """{method: why it needs computing} of a run's methods without a finished, current,
    intact result: 'new' (no result), 'failed', 'code changed' (stored by other code),
    'training precision P, not Q' (trained in another precision: a machine that resolves
    "auto" otherwise), 'spec changed' (other key), 'fresh' (asked to recompute), 'no
    checksum' (written before results carried one), 'damaged: ...' (a result or the run's
    tracks that fail their check: set aside and recomputed), 'tracks missing' (the run's
    estimates are gone)."""
    out = {}
    tracks = tracks_path(out_dir, spec)
    tracks_problem = (
        None if intact(tracks) else TRACKS_DAMAGED if tracks.exists() else "tracks missing"
    )
    for m in spec.methods:
        stored, problem = inspect_result(out_dir, spec, m)
        precision = spec.params.get(m, {}).get("precision")
        if fresh:
            out[m] = "fresh"
        elif stored is None:
            out[m] = {"missing": "new"}.get(problem, problem)
        elif stored.get("key") != result_key(spec, m):
            if stored.get("code_hash") != code_hash():
                out[m] = "code changed"
            elif stored.get("method_code_hash") != method_code_hash(m):
                out[m] = "method code changed"
            elif (before := stored.get("params", {}).get("precision")) != precision:
                out[m] = f"training precision {precision}, not {before}"
            else:
                out[m] = "spec changed"
        elif stored["status"] not in FINISHED:
            out[m] = "failed"
        elif stored["status"] == "ok" and tracks_problem:
            out[m] = tracks_problem
    return out


def _set_aside_damaged(out_dir, jobs):
    """Move the damaged results and tracks of the planned jobs aside before they are
    recomputed (insbench.store.checksum)."""
    for spec, why in jobs:
        for m, reason in why.items():
            path = result_path(out_dir, spec, m)
            if reason.startswith(DAMAGED) and reason != TRACKS_DAMAGED and path.exists():
                set_aside(path, reason.removeprefix(DAMAGED))
        tracks = tracks_path(out_dir, spec)
        if TRACKS_DAMAGED in why.values() and tracks.exists():
            set_aside(tracks, TRACKS_DAMAGED.removeprefix(DAMAGED))


def _result_record(spec, result, facts=None):
    """A result's record, with what the run's simulation drew (``Run.facts``); on a recorded
    log, with the log's provenance."""
    record = {
        "key": result_key(spec, result.method),
        "code_hash": code_hash(),
        "method_code_hash": method_code_hash(result.method),
        "scenario_id": spec.scenario_id,
        "scenario": spec.scenario.to_dict(),
        "seed": spec.seed,
        "method": result.method,
        "params": spec.params.get(result.method, {}),
        "training_precision": spec.params.get(result.method, {}).get("precision"),
        "status": result.status,
        "reference": result.reference,
        "leaky": spec.scenario.leaky,
        "n_params": result.n_params,
        "metrics": result.metrics,
        "outage_metrics": result.outage_metrics,
        "timing": result.timing,
        "info": result.info,
        "error": result.error,
    }
    if facts:
        record["run"] = facts
    if spec.scenario.data:
        record["log"] = spec.scenario.logs[spec.seed].provenance()
    return {**record, "checksum": record_checksum(record)}


def _write_tracks(path, run, results):
    """Positions per epoch for the report: truth, free INS, fixes, each method's estimate."""
    arrays = {f"enu__{m}": r.enu for m, r in results.items() if r.status == "ok"}
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(
            fh,
            t=run.epoch_t,
            truth_enu=run.epoch_truth_enu,
            ins_enu=run.ins.enu,
            fixes_enu=run.fixes.enu,
            train_idx=run.train_idx,
            test_idx=run.test_idx,
            outages=run.outages,
            **arrays,
        )
    seal(path)


def _stored_results(out_dir, spec, names):
    """Finished results of the named methods on a run, with their estimates from the tracks,
    so a partly recomputed run is written and recorded whole."""
    path = tracks_path(out_dir, spec)
    if not intact(path):
        return {}
    out = {}
    with np.load(path) as tracks:
        for m in names:
            res = read_result(out_dir, spec, m)
            if res and res["status"] == "ok" and f"enu__{m}" in tracks.files:
                out[m] = MethodResult(
                    m,
                    "ok",
                    res["metrics"],
                    res.get("outage_metrics", []),
                    res["timing"],
                    res["n_params"],
                    res["reference"],
                    res["info"],
                    tracks[f"enu__{m}"],
                )
            elif res and res["status"] == "skipped":
                out[m] = MethodResult(m, "skipped", error=res["error"])
    return out


@dataclass(frozen=True, eq=False)
class Job:
    """One run to compute, as a worker receives it. ``code`` is the code hash of the process
    that planned it: a worker running other code refuses it (a cluster whose workers have
    another insbench installed would otherwise mix results of two codes). ``timeouts``:
    {method: wall seconds}; ``fresh``: a stored model older than the invocation is trained
    again."""

    spec: object
    out_dir: str
    methods: list
    n_threads: int = 1
    record: bool = True
    suite: str = ""
    code: str | None = None
    timeouts: dict | None = None
    fresh: bool = False
    since: float = 0.0  # epoch s the suite invocation started: results written after it are its
    warm: dict | None = None  # {protocol: methods} the suite runs (sandbox.warm_for)


def execute(job):
    """Compute the methods of one Job and write their results, each as it finishes; returns a
    summary.

    Never raises: a failure outside a method (simulation, writing) marks every method of the
    run without a result failed with the traceback, and the suite goes on; a write the disk
    refuses (full, read-only, no permission) ends the run with ``summary["stop"]`` naming the
    file, for the suite to stop on. A failed recording is reported in the summary and leaves
    the results standing.
    """
    from ..store.models import ModelStore

    forbid_inspection()  # this process holds the truth
    if job.warm is not None:
        warm_for(job.warm)
    spec, out_dir = job.spec, Path(job.out_dir)
    summary = {"scenario_id": spec.scenario_id, "seed": spec.seed, "methods": {}}
    facts = {}

    def keep(result):
        record = _result_record(spec, result, facts)
        write_json(result_path(out_dir, spec, result.method), record)
        summary["methods"][result.method] = {"status": result.status, **result.timing}

    try:
        if job.code is not None and job.code != code_hash():
            raise RuntimeError(
                f"this worker runs insbench code {code_hash()}, the suite was planned with "
                f"{job.code}: install the same insbench on every worker"
            )
        t0 = time.perf_counter()
        try:
            run = build_run(spec.scenario, spec.seed, spec.salt)
        except NotApplicable as exc:  # a recorded log the protocol cannot use: every row skipped
            for m in job.methods:
                keep(MethodResult(m, "skipped", error=str(exc)))
            return summary
        facts.update(run.facts())
        t1 = time.perf_counter()
        models = ModelStore(out_dir, trained_after=job.since if job.fresh else None)
        results = evaluate(
            run,
            job.methods,
            n_threads=job.n_threads,
            params=spec.params,
            models=models,
            timeouts=job.timeouts,
            done=keep,
        )
        t2 = time.perf_counter()
        kept = _stored_results(out_dir, spec, [m for m in spec.methods if m not in results])
        whole = {m: r for m in spec.methods if (r := results.get(m) or kept.get(m))}
        _write_tracks(tracks_path(out_dir, spec), run, whole)
        t3 = time.perf_counter()
        if job.record:
            from ..outputs.recording import record_run

            path = recording_path(out_dir, spec)
            try:
                record_run(path, run, whole, spec, job.suite)
                seal(path)
            except Exception as exc:
                if storage_problem(exc):
                    raise
                summary["record_error"] = traceback.format_exc()
        t4 = time.perf_counter()
        summary.update(sim_s=t1 - t0, write_s=t3 - t2, record_s=t4 - t3, busy_s=t4 - t0)
    except Exception as exc:
        if (problem := storage_problem(exc)) is not None:
            summary["stop"] = problem
            return summary
        _record_failed(job, summary, traceback.format_exc())
    return summary


def _record_failed(job, summary, error):
    """Mark the job's methods that have no result of this invocation failed with ``error``."""
    for m in job.methods:
        if m not in summary["methods"]:
            record = _result_record(job.spec, MethodResult(m, "failed", error=error))
            write_json(result_path(job.out_dir, job.spec, m), record)
            summary["methods"][m] = {"status": "failed"}


def _written(job):
    """{method: record} of the job's methods whose current result this invocation wrote (each
    is written as it finishes, so a run whose worker died keeps them)."""
    out = {}
    for m in job.methods:
        path = result_path(job.out_dir, job.spec, m)
        if (record := read_result(job.out_dir, job.spec, m)) and path.stat().st_mtime >= job.since:
            out[m] = record
    return out


def _lost(job, cause):
    """The summary of a job whose worker died: what it wrote stands, the rest failed."""
    summary = {"scenario_id": job.spec.scenario_id, "seed": job.spec.seed, "methods": {}}
    for m, record in _written(job).items():
        summary["methods"][m] = {"status": record["status"], **record["timing"]}
    try:
        _record_failed(
            job, summary, f"{cause} while running {job.spec.scenario_id} seed {job.spec.seed}"
        )
    except OSError as exc:
        summary["stop"] = storage_problem(exc) or str(exc)
    return summary


def _worker_init(parent_pid):
    """Worker initializer: leave Ctrl-C to the suite process (which stops the workers), and
    exit as soon as it is gone (killed, say) instead of working through a queue as an
    orphan."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    exit_with(parent_pid)


def _local_pool(jobs, n_workers):
    """Yield the summary of each job, computed in n_workers worker processes (none for one
    worker). A worker that dies takes no other run down: the pool is replaced, the runs that
    were in flight are run again one at a time, and one that kills its worker a second time
    is recorded as failed with the cause."""
    if n_workers == 1:
        for job in jobs:
            yield execute(job)
        return
    queue, suspects, tries = list(jobs), [], Counter()
    while queue or suspects:
        pool = ProcessPoolExecutor(
            n_workers,
            mp_context=get_context("spawn"),
            initializer=_worker_init,
            initargs=(os.getpid(),),
        )
        running, lost = {}, []
        try:
            while (queue or suspects or running) and not lost:
                # A job run again after a death runs alone, so a second death is its own.
                source, limit = (suspects, 1) if suspects else (queue, n_workers)
                while source and len(running) < limit and not any(map(tries.get, running.values())):
                    job = source.pop(0)
                    running[pool.submit(execute, job)] = job
                finished, _ = wait(running, return_when=FIRST_COMPLETED)
                for fut in finished:
                    job = running.pop(fut)
                    try:
                        summary = fut.result()
                    except BrokenProcessPool:
                        lost.append(job)
                    else:
                        yield summary
            if lost:
                cause = _death_cause(pool)
                for job in [*lost, *running.values()]:  # every future broke with the pool
                    tries[job] += 1
                    if tries[job] >= 2:
                        yield _lost(job, cause)
                    else:  # once more, for the methods that wrote nothing
                        done = _written(job)
                        retry = replace(job, methods=[m for m in job.methods if m not in done])
                        tries[retry] = tries.pop(job)
                        suspects.append(retry)
        finally:
            _stop(pool)


def _death_cause(pool):
    """'worker process killed by SIGKILL' from the exit codes of a broken pool's processes.

    The pool reports itself broken before the dead worker is reaped and before it
    terminates the survivors (SIGTERM), so each process is waited for and the death that
    broke the pool is the exit that is not the pool's own SIGTERM.
    """
    codes, deadline = [], time.monotonic() + DEATH_WAIT_S
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        proc.join(max(deadline - time.monotonic(), 0.0))
        # The pool's own thread may be reaping it at the same moment: its exit code then
        # appears a moment after the join returns.
        while proc.exitcode is None and time.monotonic() < deadline:
            time.sleep(0.01)
        if proc.exitcode not in (None, 0):
            codes.append(proc.exitcode)
    codes.sort(key=lambda code: code == -signal.SIGTERM)
    return f"worker process {exit_cause(codes[0])}" if codes else "worker process died"


def _stop(pool):
    """Shut a pool down now: queued jobs cancelled, its processes killed (their method
    processes follow them: insbench.protocol.sandbox.exit_with)."""
    processes = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        if proc.is_alive():
            proc.kill()
    for proc in processes:
        proc.join(5)


def _local_cluster(n_workers):
    """A Dask LocalCluster of n_workers one-thread worker processes on 127.0.0.1."""
    import dask
    from dask.distributed import LocalCluster

    # Dask's nanny sets MALLOC_TRIM_THRESHOLD_=65536 in its workers, which slows a run by
    # 1.5x (docs/running.md); unset for the workers this process starts. Its workers are
    # daemons by default, which may not start the method processes; a run whose worker is
    # lost is run once more, then recorded as failed.
    settings = {
        "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
        "distributed.worker.daemon": False,
        "distributed.scheduler.allowed-failures": 1,
    }
    with dask.config.set(settings):
        return LocalCluster(
            n_workers=n_workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        )


def _dask_pool(jobs, n_workers, scheduler):
    from dask.distributed import Client
    from dask.distributed import as_completed as dask_completed

    if scheduler == "local":
        cluster = _local_cluster(n_workers)
        client = Client(cluster)
    else:
        try:
            cluster, client = None, Client(scheduler, timeout=_CONNECT_TIMEOUT_S)
        except OSError as exc:
            raise InputError(
                f"--scheduler = {scheduler!r}: no Dask scheduler answers there ({exc})"
            ) from None
    try:
        futures = client.map(execute, jobs, pure=False)
        job_of = dict(zip(futures, jobs, strict=True))
        for fut in dask_completed(futures):
            try:
                yield fut.result()
            except Exception as exc:  # KilledWorker: its worker was lost twice
                yield _lost(job_of[fut], f"Dask worker lost ({type(exc).__name__})")
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def threads_per_job(n_workers):
    """Threads a learned method may use so the workers together fill the cores."""
    return max(1, (os.cpu_count() or 1) // n_workers)


@dataclass(frozen=True)
class Plan:
    """What a suite invocation will compute, and the cost model's estimate of it
    (insbench.harness.cost). Building it reads the results folder and writes nothing."""

    out_dir: Path
    specs: list  # every run of the suite
    jobs: list  # (spec, {method: why it needs computing}) of the runs with work, in order
    costs: list  # JobCost per job
    n_workers: int
    speed: object  # insbench.harness.cost.Speed: this machine against the cost table's

    @property
    def n_models(self):
        """Cross-trained models the jobs will train (those not stored)."""
        return sum(1 for c in self.costs if c.train_s)

    @property
    def unknown_costs(self):
        """Methods the cost table does not hold (costed as their protocol's median)."""
        return sorted({m for c in self.costs for m in c.unknown})

    @property
    def work_s(self):
        """Estimated seconds of one worker for every job."""
        return sum(c.total_s for c in self.costs)

    def wall_s(self, n_workers=None):
        """Estimated wall seconds on n_workers (default: the planned ones)."""
        specs = [spec for spec, _ in self.jobs]
        return schedule_wall_s(specs, self.costs, n_workers or self.n_workers)


def plan_suite(suite, out_root="results", jobs=None, fresh=False, record=True):
    """The Plan of running suite into out_root with ``jobs`` workers (default: the cores).

    Jobs run seed-major: each scenario's first run trains its cross-trained models, and those
    runs go first and side by side, so two workers train two scenarios' models instead of one
    waiting for the other's (insbench.store.models). A scenario whose stored models are
    current trains nothing. A finished run whose recording is missing or damaged is a job
    without methods: it rebuilds the recording from the stored results (``record``).
    """
    out_dir = results_dir(suite, out_root)
    n_workers = jobs or os.cpu_count() or 1
    specs = suite.expand()
    todo = [
        (s, m)
        for s in specs
        if (m := pending(out_dir, s, fresh))
        or (record and not intact(recording_path(out_dir, s)) and _recordable(out_dir, s))
    ]
    # Seed-major; a recorded scenario's seeds are its logs' indices, maybe not suite seeds.
    order = {seed: k for k, seed in enumerate(suite.seeds)}
    todo.sort(key=lambda job: order.get(job[0].seed, job[0].seed))
    speed = machine_speed(suite.precisions.values())
    after = time.time() if fresh else None
    costs = job_costs(
        [(s, list(m)) for s, m in todo], lambda s: models_missing(out_dir, s, after), speed
    )
    return Plan(out_dir, specs, todo, costs, n_workers, speed)


def _recordable(out_dir, spec):
    """Whether the run was computed: a run every method skipped (a recorded log too short
    for the protocol) was never built and has no recording to rebuild."""
    return any(
        (r := read_result(out_dir, spec, m)) is None or r["status"] != "skipped"
        for m in spec.methods
    )


def models_missing(out_dir, spec, trained_after=None):
    """Whether any of a run's kept models (insbench.protocol.api.keeps_model) is missing
    from the results folder's store, damaged, or older than ``trained_after``."""
    from ..store.models import ModelStore

    store = ModelStore(out_dir, trained_after)
    for name in spec.methods:
        seed, training_fp = cross_training(spec.salt, name)
        method = make_method(name, random_state=seed, **spec.params.get(name, {}))
        if keeps_model(method, spec.scenario) and not store.has(method, spec.scenario, training_fp):
            return True
    return False


MIN_METHOD_TIMEOUT_S = 600.0  # the least time a method gets, whatever the estimate
TIMEOUT_FACTOR = 10.0  # x the cost model's estimate of a method on a run


def method_timeouts(plan, fixed=None):
    """{method: wall s} per job of a plan: ``fixed`` (the suite's method_timeout_s) or
    TIMEOUT_FACTOR x the cost model's estimate of the method there, training included, and
    at least MIN_METHOD_TIMEOUT_S."""
    out = []
    for spec, methods in plan.jobs:
        limits = {}
        for m in methods:
            precision = spec.params.get(m, {}).get("precision")
            cost = job_cost(spec.scenario, [m], True, {m: precision}, plan.speed).total_s
            limits[m] = fixed or max(MIN_METHOD_TIMEOUT_S, TIMEOUT_FACTOR * cost)
        out.append(limits)
    return out


class Interrupted(Exception):  # noqa: N818 -- a user's stop, not an error
    """The suite was stopped by Ctrl-C: what finished is kept."""

    def __init__(self, n_done, n_jobs):
        super().__init__(
            f"interrupted: {n_done} of {n_jobs} runs finished and kept; rerun the "
            "same command to resume"
        )


class Stopped(Exception):  # noqa: N818 -- the storage's verdict, reported as one line
    """The suite stopped on a write the storage refused (full disk, read-only, permission)."""


def run_suite(
    suite,
    out_root="results",
    jobs=None,
    scheduler=None,
    fresh=False,
    record=True,
    progress=True,
    method_timeout_s=None,
    wait_lock=False,
):
    """Run every pending (scenario, seed, method) of a suite, then aggregate and report.

    Parameters
    ----------
    suite : insbench.harness.config.Suite
    out_root : path
        Results root; the suite writes under out_root/<suite>/<grid hash>/.
    jobs : int, optional
        Parallel workers (default: the number of cores).
    scheduler : str, optional
        None for local processes, 'local' for a Dask LocalCluster on 127.0.0.1, or the
        address of a running Dask scheduler ('tcp://host:8786').
    fresh : bool
        Recompute finished results, and train stored models again.
    record : bool
        Write a Rerun recording per run.
    progress : bool
        Show a progress bar, its remaining time from the cost model.
    method_timeout_s : float, optional
        Wall seconds any method may take on a run (default: the suite's, else
        ``method_timeouts``'s estimate-based limit).
    wait_lock : bool
        Wait for another suite that holds the results folder instead of refusing.

    Returns
    -------
    Outcome

    Raises
    ------
    InputError
        The results folder is held by another suite (and not ``wait_lock``).
    Interrupted
        Ctrl-C: queued runs cancelled, workers stopped, finished runs kept.
    Stopped
        A write the storage refused; finished runs kept.
    """
    from ..outputs.leaderboard import write_tables
    from ..outputs.report import write_report

    t_start, t_epoch = time.perf_counter(), time.time()
    out_dir = results_dir(suite, out_root)
    with folder_lock(out_dir, wait_lock):
        plan = plan_suite(suite, out_root, jobs, fresh, record)
        n_workers, specs = plan.n_workers, plan.specs
        biggest = max(sc.n_samples for sc, _ in suite.scenarios)
        require_memory(
            f"jobs = {n_workers} (runs at once, the longest {biggest:.3g} IMU samples)",
            n_workers * run_memory_bytes(biggest),
        )
        _set_aside_damaged(out_dir, plan.jobs)
        n_threads = threads_per_job(n_workers)
        timeouts = method_timeouts(plan, method_timeout_s or suite.method_timeout_s)
        # Absolute: a Dask worker resolves a relative folder against its own working directory.
        warm = {}
        for sc, methods in suite.scenarios:
            warm.setdefault(sc.protocol, set()).update(methods)
        job_list = [
            Job(
                s,
                str(out_dir.resolve()),
                list(m),
                n_threads,
                record,
                suite.name,
                code_hash(),
                limits,
                fresh,
                t_epoch,
                warm,
            )
            for (s, m), limits in zip(plan.jobs, timeouts, strict=True)
        ]
        cost_of = {
            (s.scenario_id, s.seed): c.total_s
            for (s, _), c in zip(plan.jobs, plan.costs, strict=True)
        }
        recomputed = Counter(r for _, m in plan.jobs for r in m.values() if r != "new")
        summaries, failed, record_errors = [], [], []
        pool = (
            _dask_pool(job_list, n_workers, scheduler)
            if scheduler
            else _local_pool(job_list, n_workers)
        )
        bar = _progress(plan, progress)
        try:
            for summary in pool:
                if "stop" in summary:
                    raise Stopped(
                        f"cannot write {summary['stop']}: the suite stopped; "
                        f"{len(summaries)} of {len(job_list)} runs finished and "
                        "kept"
                    )
                _check_visible(out_dir, summary)
                summaries.append(summary)
                failed += [
                    (summary["scenario_id"], summary["seed"], m)
                    for m, r in summary["methods"].items()
                    if r["status"] not in FINISHED
                ]
                if "record_error" in summary:
                    record_errors.append(
                        [summary["scenario_id"], summary["seed"], summary["record_error"]]
                    )
                bar.update(cost_of[summary["scenario_id"], summary["seed"]])
                bar.set_postfix_str(
                    f"{len(summaries)}/{len(job_list)} runs, {len(failed)} failed", refresh=False
                )
        except KeyboardInterrupt:
            raise Interrupted(len(summaries), len(job_list)) from None
        finally:
            pool.close()  # stops the workers now, not at garbage collection
            bar.close()
        t_runs = time.perf_counter()
        try:
            write_tables(out_dir, specs, suite.comparisons)
            models = Counter(
                r["model"] for s in summaries for r in s["methods"].values() if "model" in r
            )
            outcome = Outcome(
                out_dir,
                len(job_list),
                len(specs) - len(job_list),
                failed,
                time.perf_counter() - t_start,
                record_errors,
                dict(recomputed),
                {k: models[k] for k in ("trained", "reused")},
            )
            write_json(
                out_dir / "manifest.json",
                _manifest(suite, plan, outcome, summaries, n_threads, scheduler, t_runs - t_start),
            )
            write_report(out_dir)
        except OSError as exc:
            if (problem := storage_problem(exc)) is None:
                raise
            raise Stopped(
                f"cannot write {problem}: every run finished and is kept; the tables "
                "and report were not written"
            ) from None
    return outcome


def _check_visible(out_dir, summary):
    """Refuse to go on when a worker's results are not where this process reads them: a Dask
    worker on another machine writes into its own file system unless the results folder is
    shared, and the tables would then list every method as failed."""
    folder = Path(out_dir) / "runs" / summary["scenario_id"] / str(summary["seed"])
    if summary["methods"] and not folder.is_dir():
        raise InputError(
            f"--out = {str(out_dir)!r}: a worker wrote run {summary['scenario_id']} seed "
            f"{summary['seed']} where this process cannot read it; on a Dask cluster the "
            "results folder must be on a file system every worker and this process share, at "
            "the same absolute path (docs/running.md)"
        )


def _progress(plan, enabled):
    """A bar that advances by each finished run's estimated cost, so tqdm's remaining time is
    the cost model's, rescaled by the pace measured so far; it starts from the estimate."""
    from tqdm import tqdm

    return tqdm(
        total=plan.work_s,
        desc=f"runs (estimate {format_duration(plan.wall_s())})",
        # tqdm prefixes the postfix with ", ": it reads as tqdm's own [elapsed<remaining, ...].
        bar_format="{desc}: {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}{postfix}]",
        disable=not enabled or not plan.jobs,
        dynamic_ncols=True,
        postfix=f"0/{len(plan.jobs)} runs",
    )


def _manifest(suite, plan, outcome, summaries, n_threads, scheduler, runs_wall_s):
    """Config, versions, machine and where the time went (sums over this invocation's runs),
    beside the estimate the invocation started from and the rates it was scaled by; the
    earlier invocations' records (``INVOCATION_KEYS`` of their manifests) under
    ``earlier_invocations``, so a resume or a rerun keeps the time of the runs it reused."""
    return {
        "suite": suite.to_dict(),
        "seeds": list(suite.seeds),
        "code_hash": code_hash(),
        "versions": package_versions(),
        "git_commit": git_commit(),
        "finished_utc": utc_now(),
        "machine": machine(),
        "machine_rates": plan.speed.here,
        "estimate": {"wall_s": plan.wall_s(), "work_s": plan.work_s},
        "earlier_invocations": earlier_invocations(plan.out_dir / "manifest.json"),
        "training_precision": {**precision_report(), "methods": suite.precisions},
        "execution": {
            "workers": plan.n_workers,
            "threads_per_job": n_threads,
            "scheduler": scheduler or "processes",
            "jobs_run": outcome.jobs_run,
            "jobs_skipped": outcome.jobs_skipped,
            "recomputed": outcome.recomputed,
            "models": outcome.models,
            "failed": [list(f) for f in outcome.failed],
            "recording_errors": outcome.record_errors,
        },
        "timings": {
            "wall_s": outcome.wall_s,
            "runs_wall_s": runs_wall_s,
            **time_split(summaries),
        },
    }


INVOCATION_KEYS = (
    "finished_utc",
    "git_commit",
    "code_hash",
    "machine",
    "machine_rates",
    "estimate",
    "execution",
    "timings",
)


def earlier_invocations(path):
    """The invocation records of the manifest at path (its own and its earlier ones, oldest
    first); none where there is no readable manifest."""
    try:
        old = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return []
    return [*old.get("earlier_invocations", []), {k: old[k] for k in INVOCATION_KEYS if k in old}]
