"""The worker: one job (a run's methods) computed, each method's result written as it
finishes, then the run's tracks and its recording; and what a job whose worker died leaves.
"""

import time
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..protocol import confine
from ..protocol.api import NotApplicable
from ..protocol.evaluate import MethodResult, evaluate
from ..protocol.sandbox import forbid_inspection, warm_for
from ..protocol.scenario import build_run
from ..store.atomic import atomic_path, write_json
from ..store.checksum import intact, seal, signed
from ..store.layout import read_result, recording_path, result_key, result_path, tracks_path
from ..store.provenance import code_hash, method_code_hash
from ..store.records import OutageMetrics, ResultRecord
from ..validation import storage_problem
from .config import pinned_value


def result_record(spec, result, facts=None):
    """A result's ResultRecord, with what the run's simulation drew (``Run.facts``); on a
    recorded log, with the log's provenance; with what the method declared of itself where it
    ran (its role, family and regressor) if it started."""
    params = spec.params.get(result.method, {})
    return ResultRecord(
        key=result_key(spec, result.method),
        code_hash=code_hash(),
        method_code_hash=method_code_hash(result.method),
        scenario_id=spec.scenario_id,
        scenario=spec.scenario.to_dict(),
        seed=spec.seed,
        method=result.method,
        params=params,
        training_precision=pinned_value(result.method, params),
        status=result.status,
        reference=result.reference,
        leaky=spec.scenario.leaky,
        n_params=result.n_params,
        metrics=result.metrics,
        outage_metrics=tuple(OutageMetrics(**o) for o in result.outage_metrics),
        timing=result.timing,
        info=result.info,
        error=result.error,
        run=facts or None,
        log=spec.scenario.logs[spec.seed].provenance() if spec.scenario.data else None,
        **result.declared,
    )


def write_record(out_dir, spec, result, facts=None):
    """Write a result's record (result_record) to its file, with its MAC."""
    record = result_record(spec, result, facts).to_json()
    write_json(result_path(out_dir, spec, result.method), signed(out_dir, record))


def _write_tracks(out_dir, path, run, results):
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
    seal(out_dir, path)


def _stored_results(out_dir, spec, names):
    """Finished results of the named methods on a run, with their estimates from the tracks,
    so a partly recomputed run is written and recorded whole."""
    path = tracks_path(out_dir, spec)
    if not intact(out_dir, path):
        return {}
    out = {}
    with np.load(path) as tracks:
        for m in names:
            res = read_result(out_dir, spec, m)
            if res and res.status == "ok" and f"enu__{m}" in tracks.files:
                out[m] = MethodResult(
                    m,
                    "ok",
                    res.metrics,
                    [asdict(o) for o in res.outage_metrics],
                    res.timing,
                    res.n_params,
                    res.reference,
                    res.info,
                    tracks[f"enu__{m}"],
                )
            elif res and res.status == "skipped":
                out[m] = MethodResult(m, "skipped", error=res.error)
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
    sandbox: str = "process"  # where methods run (insbench.protocol.confine: bwrap or process)
    hidden: tuple = ()  # paths no sandbox may show (the results folder, the salt file)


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
    confine.use(job.sandbox, job.hidden)
    if job.warm is not None:
        warm_for(job.warm)
    spec, out_dir = job.spec, Path(job.out_dir)
    summary = {"scenario_id": spec.scenario_id, "seed": spec.seed, "methods": {}}
    facts = {}

    def keep(result):
        write_record(out_dir, spec, result, facts)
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
        _write_tracks(out_dir, tracks_path(out_dir, spec), run, whole)
        t3 = time.perf_counter()
        if job.record:
            from ..outputs.recording import record_run

            path = recording_path(out_dir, spec)
            try:
                record_run(path, run, whole, spec, job.suite)
                seal(out_dir, path)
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
            write_record(job.out_dir, job.spec, MethodResult(m, "failed", error=error))
            summary["methods"][m] = {"status": "failed"}


def written(job):
    """{method: record} of the job's methods whose current result this invocation wrote (each
    is written as it finishes, so a run whose worker died keeps them)."""
    out = {}
    for m in job.methods:
        path = result_path(job.out_dir, job.spec, m)
        if (record := read_result(job.out_dir, job.spec, m)) and path.stat().st_mtime >= job.since:
            out[m] = record
    return out


def lost(job, cause):
    """The summary of a job whose worker died: what it wrote stands, the rest failed."""
    summary = {"scenario_id": job.spec.scenario_id, "seed": job.spec.seed, "methods": {}}
    for m, record in written(job).items():
        summary["methods"][m] = {"status": record.status, **record.timing}
    try:
        _record_failed(
            job, summary, f"{cause} while running {job.spec.scenario_id} seed {job.spec.seed}"
        )
    except OSError as exc:
        summary["stop"] = storage_problem(exc) or str(exc)
    return summary
