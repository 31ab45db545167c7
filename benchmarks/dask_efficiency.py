"""Efficiency of the Dask path against the local process pool on the same workers.

The same suite runs (a) in the local process pool (``run_suite(jobs=J)``) and (b) on a real
Dask cluster started with the Dask CLI as subprocesses on 127.0.0.1 (``dask scheduler`` and
``dask worker --nworkers J --nthreads 1``; started before the clock starts, one fresh cluster
per measurement), each into its own new results folder, so no result and no cross-trained
model under ``models/`` is shared between the two. Efficiency = wall(local) / wall(dask): 1 is
no overhead, below 1 is what the Dask path costs. Walls are ``run_suite``'s own (planning, the
runs, tables, report), the same work on both paths. ``--pairs N`` alternates the order
(local, dask, dask, local, ...) so a load drift does not favour one path. Prints a table and
one JSON line; numbers go to docs/running.md, never into tests.

``--no-malloc-trim`` starts the workers without the ``MALLOC_TRIM_THRESHOLD_=65536`` that Dask's
nanny sets in its workers by default (``distributed.nanny.pre-spawn-environ``); glibc then keeps
its dynamic malloc thresholds, as in the local pool's processes.

    python benchmarks/dask_efficiency.py [--suite smoke] [--seeds 16] [--jobs 2] [--pairs 1]
        [--methods a,b] [--no-record] [--no-malloc-trim] [--keep DIR]
"""

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

from insbench.harness.config import load_suite
from insbench.harness.runner import run_suite
from insbench.protocol.metrics import METRICS

START_TIMEOUT_S = 120  # s for the scheduler file to appear and the workers to register
STOP_TIMEOUT_S = 15  # s between SIGTERM and SIGKILL of a process group
# Should this process die without its teardown (SIGKILL): the scheduler ends after this long
# without tasks, and the workers --death-timeout after losing it.
IDLE_TIMEOUT_S = 600
# Dask config through the environment: a None value unsets the nanny's variable.
NO_MALLOC_TRIM = {"DASK_DISTRIBUTED__NANNY__PRE_SPAWN_ENVIRON": '{"MALLOC_TRIM_THRESHOLD_": None}'}


class CliCluster:
    """``dask scheduler`` + ``dask worker --nworkers n --nthreads 1`` on 127.0.0.1, each in its
    own process group, with this interpreter, environment and working directory."""

    def __init__(self, n_workers, folder, env=None):
        self.n_workers, self.folder, self.procs, self.logs = n_workers, Path(folder), [], []
        self.env = {**os.environ, **(env or {})}

    def _start(self, name, args):
        log = open(self.folder / f"{name}.log", "w")
        self.logs.append(log)
        self.procs.append(
            subprocess.Popen(
                [sys.executable, "-m", "dask", *args],
                stdout=log,
                stderr=subprocess.STDOUT,
                cwd=os.getcwd(),
                env=self.env,
                start_new_session=True,
            )
        )

    def __enter__(self):
        from dask.distributed import Client

        self.folder.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        try:
            sched_file = self.folder / "scheduler.json"
            self._start(
                "scheduler",
                [
                    "scheduler",
                    "--host",
                    "127.0.0.1",
                    "--port",
                    "0",
                    "--no-dashboard",
                    "--scheduler-file",
                    str(sched_file),
                    "--idle-timeout",
                    str(IDLE_TIMEOUT_S),
                ],
            )
            deadline = time.monotonic() + START_TIMEOUT_S
            while not sched_file.exists():
                if self.procs[0].poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"dask scheduler did not start: see {self.folder}")
                time.sleep(0.2)
            time.sleep(0.2)
            self.address = json.loads(sched_file.read_text())["address"]
            self._start(
                "worker",
                [
                    "worker",
                    self.address,
                    "--nworkers",
                    str(self.n_workers),
                    "--nthreads",
                    "1",
                    "--no-dashboard",
                    "--host",
                    "127.0.0.1",
                    "--local-directory",
                    str(self.folder / "space"),
                    "--death-timeout",
                    str(START_TIMEOUT_S),
                ],
            )
            with Client(self.address, timeout=START_TIMEOUT_S) as client:
                client.wait_for_workers(self.n_workers, timeout=START_TIMEOUT_S)
                trim = client.run(os.environ.get, "MALLOC_TRIM_THRESHOLD_")
                self.malloc_trim = sorted({str(v) for v in trim.values()})
        except BaseException:
            self.__exit__()
            raise
        self.start_s = time.perf_counter() - t0
        return self

    def __exit__(self, *exc):
        for proc in reversed(self.procs):  # workers first
            for sig in (signal.SIGTERM, signal.SIGKILL):
                try:
                    os.killpg(proc.pid, sig)
                except ProcessLookupError:
                    pass
                try:
                    proc.wait(STOP_TIMEOUT_S)
                except subprocess.TimeoutExpired:
                    pass
        for log in self.logs:
            log.close()
        self.procs, self.logs = [], []


def _measure(path, suite, root, jobs, record, worker_env):
    """Wall time, load and outcome of one suite run on one path into a new results root."""
    load = os.getloadavg()[0]
    if path == "local":
        t0 = time.perf_counter()
        outcome = run_suite(
            suite, root / "results", jobs=jobs, fresh=True, record=record, progress=False
        )
        wall, start_s = time.perf_counter() - t0, 0.0
    else:
        with CliCluster(jobs, root / "cluster", worker_env) as cluster:
            t0 = time.perf_counter()
            outcome = run_suite(
                suite,
                root / "results",
                jobs=jobs,
                scheduler=cluster.address,
                fresh=True,
                record=record,
                progress=False,
            )
            wall, start_s = time.perf_counter() - t0, cluster.start_s
            print(f"    workers' MALLOC_TRIM_THRESHOLD_: {cluster.malloc_trim}", flush=True)
    if outcome.failed:
        raise RuntimeError(
            f"{path}: {len(outcome.failed)} method results failed, e.g. "
            f"{outcome.failed[0]} (see {outcome.out_dir})"
        )
    return {
        "path": path,
        "wall_s": wall,
        "cluster_start_s": start_s,
        "load1_before": load,
        "load1_after": os.getloadavg()[0],
        "runs": outcome.jobs_run,
        "models": outcome.models,
        "out_dir": outcome.out_dir,
    }


def _same_results(a, b):
    cols = ["scenario_id", "seed", "method", *METRICS]
    ra, rb = (
        pd.read_csv(d / "runs.csv")[cols].sort_values(cols[:3], ignore_index=True) for d in (a, b)
    )
    return ra.equals(rb)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--suite", default="smoke", help="suite name or .toml path (default smoke)")
    ap.add_argument("--seeds", type=int, default=16, help="seeds (default 16: 48 runs of smoke)")
    ap.add_argument("--methods", help="comma-separated methods replacing the suite's")
    ap.add_argument("--jobs", type=int, default=2, help="workers on both paths (default 2)")
    ap.add_argument("--pairs", type=int, default=1, help="(local, dask) pairs, order alternated")
    ap.add_argument("--no-record", action="store_true", help="skip the Rerun recordings")
    ap.add_argument(
        "--no-malloc-trim",
        action="store_true",
        help="unset the MALLOC_TRIM_THRESHOLD_ Dask's nanny sets in its workers",
    )
    ap.add_argument("--keep", help="write the results folders under DIR instead of a temp dir")
    args = ap.parse_args()
    # SIGTERM as an exception, so the cluster's process groups and the temp dir are cleaned up.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(128 + signal.SIGTERM))
    os.environ.setdefault("RERUN_ANALYTICS", "0")
    os.environ.setdefault("RERUN_DISABLE_ANALYTICS", "1")
    os.environ.setdefault("MPLBACKEND", "Agg")
    os.environ.setdefault("CI", "1")
    methods = args.methods.split(",") if args.methods else None
    suite = load_suite(args.suite, seeds=args.seeds, methods=methods)
    n_runs = len(suite.expand())
    print(
        f"suite {suite.name}: {n_runs} runs, {args.jobs} workers x 1 thread"
        f"{', no malloc trim' if args.no_malloc_trim else ''}, "
        f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}",
        flush=True,
    )
    worker_env = NO_MALLOC_TRIM if args.no_malloc_trim else {}
    rows = []
    with tempfile.TemporaryDirectory(prefix="dask-efficiency-") as tmp:
        base = Path(args.keep) if args.keep else Path(tmp)
        for i in range(args.pairs):
            order = ("local", "dask") if i % 2 == 0 else ("dask", "local")
            pair = {}
            for path in order:
                pair[path] = _measure(
                    path, suite, base / f"pair{i}-{path}", args.jobs, not args.no_record, worker_env
                )
                r = pair[path]
                print(
                    f"  pair {i} {path:5s} {r['wall_s']:7.1f} s  load "
                    f"{r['load1_before']:.2f} -> {r['load1_after']:.2f}",
                    flush=True,
                )
            same = _same_results(pair["local"]["out_dir"], pair["dask"]["out_dir"])
            rows.append(
                {
                    "pair": i,
                    "local_s": pair["local"]["wall_s"],
                    "dask_s": pair["dask"]["wall_s"],
                    "efficiency": pair["local"]["wall_s"] / pair["dask"]["wall_s"],
                    "cluster_start_s": pair["dask"]["cluster_start_s"],
                    "identical_results": same,
                    "load1": [pair[p][k] for p in order for k in ("load1_before", "load1_after")],
                    "models": {p: pair[p]["models"] for p in order},
                }
            )
    table = pd.DataFrame(rows)
    print()
    print(
        table[
            ["pair", "local_s", "dask_s", "efficiency", "cluster_start_s", "identical_results"]
        ].to_string(index=False, float_format="%.3f")
    )
    summary = {
        "suite": suite.name,
        "seeds": len(suite.seeds),
        "runs": n_runs,
        "jobs": args.jobs,
        "cpu_count": os.cpu_count(),
        "malloc_trim": not args.no_malloc_trim,
        "efficiency_median": float(table.efficiency.median()),
        "pairs": rows,
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
