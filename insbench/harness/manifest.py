"""The manifest of a results folder (manifest.json): the suite, versions, machine and where
the time went, with the records of the invocations before this one."""

import json
from pathlib import Path

from ..learned.precision import precision_report
from ..store.provenance import code_hash, git_commit, machine, package_versions, time_split, utc_now


def manifest(suite, plan, outcome, summaries, n_threads, scheduler, runs_wall_s):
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
