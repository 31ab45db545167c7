"""Execute a suite: expand into runs, run them in parallel (local processes or Dask), write
each result atomically, skip finished results on a rerun, aggregate, report.

The results folder it writes is laid out in insbench.store.layout.

The outputs (pandas, matplotlib, rerun) and the model store (torch) are imported where runs
are computed and written, so planning a suite (``--dry-run``) loads none of them.
"""

import os
import threading
import time
import traceback
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from ..learned.precision import precision_report
from ..protocol.evaluate import MethodResult, evaluate, keeps_model, training_model_seed
from ..protocol.registry import make_method
from ..protocol.scenario import build_run
from ..store import layout
from ..store.atomic import atomic_path, write_json
from ..store.layout import (
    load_result,
    read_result,
    recording_path,
    result_key,
    result_path,
    tracks_path,
)
from ..store.provenance import code_hash, git_commit, machine, package_versions, time_split
from ..validation import InputError, require_memory, run_memory_bytes
from .cost import format_duration, job_costs, machine_speed, schedule_wall_s

FINISHED = ("ok", "skipped")  # statuses a rerun keeps
_CONNECT_TIMEOUT_S = 10  # s to reach a Dask scheduler before the address is refused
_PARENT_POLL_S = 0.5  # s between a worker's checks that the suite process still lives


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
    """{method: why it needs computing} of a run's methods without a finished, current result:
    'new' (no result), 'failed', 'code changed' (stored by other code), 'training precision
    P, not Q' (trained in another precision: a machine that resolves "auto" otherwise), 'spec
    changed' (other key), 'fresh' (asked to recompute)."""
    out = {}
    for m in spec.methods:
        stored = load_result(out_dir, spec, m)
        precision = spec.params.get(m, {}).get("precision")
        if fresh:
            out[m] = "fresh"
        elif stored is None:
            out[m] = "new"
        elif stored.get("key") != result_key(spec, m):
            if stored.get("code_hash") != code_hash():
                out[m] = "code changed"
            elif (before := stored.get("params", {}).get("precision")) != precision:
                out[m] = f"training precision {precision}, not {before}"
            else:
                out[m] = "spec changed"
        elif stored["status"] not in FINISHED:
            out[m] = "failed"
    return out


def _result_record(spec, result):
    return {
        "key": result_key(spec, result.method),
        "code_hash": code_hash(),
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


def _stored_results(out_dir, spec, names):
    """Finished results of the named methods on a run, with their estimates from the tracks,
    so a partly recomputed run is written and recorded whole."""
    path = tracks_path(out_dir, spec)
    if not path.exists():
        return {}
    out = {}
    with np.load(path) as tracks:
        for m in names:
            res = read_result(out_dir, spec, m)
            if res and res["status"] == "ok" and f"enu__{m}" in tracks.files:
                out[m] = MethodResult(
                    m, "ok", res["metrics"], res.get("outage_metrics", []), res["timing"],
                    res["n_params"], res["reference"], res["info"], tracks[f"enu__{m}"],
                )  # fmt: skip
            elif res and res["status"] == "skipped":
                out[m] = MethodResult(m, "skipped", error=res["error"])
    return out


def execute(spec, out_dir, methods, n_threads=1, record=True, suite="", code=None):
    """Compute the given methods of one run and write their results; returns a summary.

    Never raises: a failure outside a method (simulation, writing) marks every method of the
    run failed with the traceback, and the suite goes on. A failed recording is reported in
    the summary and leaves the results standing. ``code`` is the code hash of the process
    that planned the run: a worker running other code refuses it (a cluster whose workers
    have another insbench installed would otherwise mix results of two codes).
    """
    from ..store.models import ModelStore

    out_dir = Path(out_dir)
    summary = {"scenario_id": spec.scenario_id, "seed": spec.seed, "methods": {}}
    try:
        if code is not None and code != code_hash():
            raise RuntimeError(
                f"this worker runs insbench code {code_hash()}, the suite was planned with "
                f"{code}: install the same insbench on every worker"
            )
        t0 = time.perf_counter()
        run = build_run(spec.scenario, spec.seed, spec.salt)
        t1 = time.perf_counter()
        results = evaluate(run, methods, n_threads=n_threads, params=spec.params,
                           models=ModelStore(out_dir))  # fmt: skip
        t2 = time.perf_counter()
        for m, r in results.items():
            write_json(result_path(out_dir, spec, m), _result_record(spec, r))
        kept = _stored_results(out_dir, spec, [m for m in spec.methods if m not in results])
        whole = {m: r for m in spec.methods if (r := results.get(m) or kept.get(m))}
        _write_tracks(tracks_path(out_dir, spec), run, whole)
        t3 = time.perf_counter()
        if record:
            from ..outputs.recording import record_run

            try:
                record_run(recording_path(out_dir, spec), run, whole, spec, suite)
            except Exception:
                summary["record_error"] = traceback.format_exc()
        t4 = time.perf_counter()
        summary.update(sim_s=t1 - t0, write_s=t3 - t2, record_s=t4 - t3, busy_s=t4 - t0)
        summary["methods"] = {m: {"status": r.status, **r.timing} for m, r in results.items()}
    except Exception:
        tb = traceback.format_exc()
        for m in methods:
            write_json(
                result_path(out_dir, spec, m),
                _result_record(spec, MethodResult(m, "failed", error=tb)),
            )
            summary["methods"][m] = {"status": "failed"}
    return summary


def _execute_job(job):
    return execute(*job)


def _exit_with_parent(parent_pid):
    """Worker initializer: exit as soon as the process that started the pool is gone (killed,
    say), instead of working through its queue as an orphan."""

    def watch():
        while os.getppid() == parent_pid:
            time.sleep(_PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="insbench-parent-watch").start()


def _local_pool(jobs, n_workers):
    if n_workers == 1:
        for job in jobs:
            yield _execute_job(job)
        return
    with ProcessPoolExecutor(
        n_workers,
        mp_context=get_context("spawn"),
        initializer=_exit_with_parent,
        initargs=(os.getpid(),),
    ) as pool:
        for fut in as_completed([pool.submit(_execute_job, j) for j in jobs]):
            yield fut.result()


def _local_cluster(n_workers):
    """A Dask LocalCluster of n_workers one-thread worker processes on 127.0.0.1."""
    import dask
    from dask.distributed import LocalCluster

    # Dask's nanny sets MALLOC_TRIM_THRESHOLD_=65536 in its workers, which slows a run by
    # 1.5x (docs/running.md); unset for the workers this process starts.
    with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}):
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
            raise InputError(f"--scheduler = {scheduler!r}: no Dask scheduler answers there "
                             f"({exc})") from None  # fmt: skip
    try:
        futures = client.map(_execute_job, jobs, pure=False)
        for fut in dask_completed(futures):
            yield fut.result()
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

    def wall_s(self, n_workers=None):
        """Estimated wall seconds on n_workers (default: the planned ones)."""
        specs = [spec for spec, _ in self.jobs]
        return schedule_wall_s(specs, self.costs, n_workers or self.n_workers)


def plan_suite(suite, out_root="results", jobs=None, fresh=False):
    """The Plan of running suite into out_root with ``jobs`` workers (default: the cores).

    Jobs run seed-major: each scenario's first run trains its cross-trained models, and those
    runs go first and side by side, so two workers train two scenarios' models instead of one
    waiting for the other's (insbench.store.models). A scenario whose stored models are
    current trains nothing.
    """
    out_dir = results_dir(suite, out_root)
    n_workers = jobs or os.cpu_count() or 1
    specs = suite.expand()
    todo = [(s, m) for s in specs if (m := pending(out_dir, s, fresh))]
    todo.sort(key=lambda job: suite.seeds.index(job[0].seed))
    speed = machine_speed(suite.precisions.values())
    costs = job_costs([(s, list(m)) for s, m in todo], lambda s: models_missing(out_dir, s), speed)
    return Plan(out_dir, specs, todo, costs, n_workers, speed)


def models_missing(out_dir, spec):
    """Whether a run's kept models (insbench.protocol.evaluate.keeps_model) are missing from
    the results folder's store."""
    from ..store.models import ModelStore

    store, seed = ModelStore(out_dir), training_model_seed(spec.salt)
    for name in spec.methods:
        method = make_method(name, random_state=seed, **spec.params.get(name, {}))
        if keeps_model(method, spec.scenario):
            if not store.path(method, spec.scenario, spec.salt).exists():
                return True
    return False


def run_suite(
    suite, out_root="results", jobs=None, scheduler=None, fresh=False, record=True, progress=True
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
        Recompute finished results too.
    record : bool
        Write a Rerun recording per run.
    progress : bool
        Show a progress bar, its remaining time from the cost model.

    Returns
    -------
    Outcome
    """
    from ..outputs.leaderboard import write_tables
    from ..outputs.report import write_report

    t_start = time.perf_counter()
    plan = plan_suite(suite, out_root, jobs, fresh)
    out_dir, n_workers, specs = plan.out_dir, plan.n_workers, plan.specs
    biggest = max(sc.n_samples for sc, _ in suite.scenarios)
    require_memory(f"jobs = {n_workers} (runs at once, the longest {biggest:.3g} IMU samples)",
                   n_workers * run_memory_bytes(biggest))  # fmt: skip
    n_threads = threads_per_job(n_workers)
    code = code_hash()
    # Absolute: a Dask worker resolves a relative folder against its own working directory.
    job_list = [(s, str(out_dir.resolve()), list(m), n_threads, record, suite.name, code)
                for s, m in plan.jobs]  # fmt: skip
    cost_of = {
        (s.scenario_id, s.seed): c.total_s for (s, _), c in zip(plan.jobs, plan.costs, strict=True)
    }
    recomputed = Counter(r for _, m in plan.jobs for r in m.values() if r != "new")
    summaries, failed, record_errors = [], [], []
    pool = (
        _dask_pool(job_list, n_workers, scheduler)
        if scheduler
        else _local_pool(job_list, n_workers)
    )
    bar = _progress(plan, progress)
    for summary in pool:
        _check_visible(out_dir, summary)
        summaries.append(summary)
        failed += [
            (summary["scenario_id"], summary["seed"], m)
            for m, r in summary["methods"].items()
            if r["status"] not in FINISHED
        ]
        if "record_error" in summary:
            record_errors.append([summary["scenario_id"], summary["seed"], summary["record_error"]])
        bar.update(cost_of[summary["scenario_id"], summary["seed"]])
        bar.set_postfix_str(f"{len(summaries)}/{len(job_list)} runs, {len(failed)} failed",
                            refresh=False)  # fmt: skip
    bar.close()
    t_runs = time.perf_counter()
    write_tables(out_dir, specs)
    models = Counter(r["model"] for s in summaries for r in s["methods"].values() if "model" in r)
    outcome = Outcome(out_dir, len(job_list), len(specs) - len(job_list), failed,
                      time.perf_counter() - t_start, record_errors, dict(recomputed),
                      {k: models[k] for k in ("trained", "reused")})  # fmt: skip
    write_json(
        out_dir / "manifest.json",
        _manifest(suite, outcome, summaries, n_workers, n_threads, scheduler, t_runs - t_start),
    )
    write_report(out_dir)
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

    total = sum(c.total_s for c in plan.costs)
    estimate = format_duration(plan.wall_s()) if plan.jobs else "0 s"
    return tqdm(
        total=total,
        desc=f"runs (estimate {estimate})",
        # tqdm prefixes the postfix with ", ": it reads as tqdm's own [elapsed<remaining, ...].
        bar_format="{desc}: {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}{postfix}]",
        disable=not enabled or not plan.jobs,
        dynamic_ncols=True,
        postfix=f"0/{len(plan.jobs)} runs",
    )


def _manifest(suite, outcome, summaries, n_workers, n_threads, scheduler, runs_wall_s):
    """Config, versions, machine and where the time went (sums over this invocation's runs)."""
    return {
        "suite": suite.to_dict(),
        "seeds": list(suite.seeds),
        "code_hash": code_hash(),
        "versions": package_versions(),
        "git_commit": git_commit(),
        "machine": machine(),
        "training_precision": {**precision_report(), "methods": suite.precisions},
        "execution": {
            "workers": n_workers,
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
