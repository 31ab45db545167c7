"""A real Dask cluster, started with the Dask CLI: a scheduler and one `dask worker` with two
worker processes of one thread each (what the runner's local pool runs: 2 workers x 1 thread),
as subprocesses on 127.0.0.1 only. A small suite through ``run_suite(scheduler=address)`` and
through ``python -m insbench suite --scheduler address`` gives the local process pool's results
bit for bit, and a rerun against the cluster resumes (computes nothing)."""

import json
import os
import signal
import subprocess
import sys
import time

import pandas as pd
import pytest

pytest.importorskip("distributed")

from dask.distributed import Client  # noqa: E402

from insbench.harness.config import load_suite  # noqa: E402
from insbench.harness.runner import run_suite  # noqa: E402
from insbench.protocol.metrics import METRICS  # noqa: E402
from insbench.store.provenance import code_hash  # noqa: E402

# tests/test_suite.py's SMALL suite (2 runs of 120 s, a ConvNet of 2 epochs), as a suite file so
# that the CLI reads the same suite.
SMALL_TOML = """\
[suite]
name = "small"
seeds = 2

[defaults]
duration_s = 120.0

[[scenario]]
family = "paper"
grade = "paper"
methods = ["raw-ins", "oracle", "ekf", "ridge", "convnet-shallow"]

[methods.convnet-shallow]
window = 16
max_epochs = 2

[methods.ridge]
window = 16
"""

START_TIMEOUT_S = 60  # s for the scheduler file to appear and both workers to register
STOP_TIMEOUT_S = 15  # s between SIGTERM and SIGKILL of a process group
N_WORKERS = 2
# Should the test process die before its teardown: the scheduler ends after this long without
# tasks, and the workers --death-timeout after losing it.
IDLE_TIMEOUT_S = 300


def _start(args, log, env):
    """A Dask CLI command in its own session (own process group), so teardown reaches the
    nanny's worker processes too. Same interpreter (the venv with the editable insbench), same
    environment and working directory as the test."""
    return subprocess.Popen(
        [sys.executable, "-m", "dask", *args],
        stdout=log,
        stderr=subprocess.STDOUT,
        env=env,
        cwd=os.getcwd(),
        start_new_session=True,
    )


def _stop(proc):
    """SIGTERM the process group (a graceful Dask shutdown), SIGKILL it if that does not end
    the leader in time, then SIGKILL whatever of the group is left."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
    except ProcessLookupError:
        pass
    try:
        proc.wait(STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(STOP_TIMEOUT_S)


def _logs(paths):
    return "\n".join(f"--- {p.name}\n{p.read_text()[-3000:]}" for p in paths if p.exists())


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """(scheduler address, Client) of a running CLI-started cluster; torn down at module end."""
    tmp = tmp_path_factory.mktemp("dask")
    # Workers that may start the method processes (docs/running.md), as a user starts them.
    env = {
        **os.environ,
        "RERUN_ANALYTICS": "0",
        "RERUN_DISABLE_ANALYTICS": "1",
        "MPLBACKEND": "Agg",
        "CI": "1",
        "DASK_DISTRIBUTED__WORKER__DAEMON": "False",
    }
    scheduler_file = tmp / "scheduler.json"
    log_paths = [tmp / "scheduler.log", tmp / "worker.log"]
    procs, logs, client = [], [open(p, "w") for p in log_paths], None
    try:
        procs.append(
            _start(
                [
                    "scheduler",
                    "--host",
                    "127.0.0.1",
                    "--port",
                    "0",
                    "--no-dashboard",
                    "--scheduler-file",
                    str(scheduler_file),
                    "--idle-timeout",
                    str(IDLE_TIMEOUT_S),
                ],
                logs[0],
                env,
            )
        )
        deadline = time.monotonic() + START_TIMEOUT_S
        while not scheduler_file.exists():
            if procs[0].poll() is not None or time.monotonic() > deadline:
                pytest.fail("dask scheduler did not start\n" + _logs(log_paths))
            time.sleep(0.2)
        time.sleep(0.2)  # the file is written in one go, but let the write finish
        address = json.loads(scheduler_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:"), address
        procs.append(
            _start(
                [
                    "worker",
                    address,
                    "--nworkers",
                    str(N_WORKERS),
                    "--nthreads",
                    "1",
                    "--no-dashboard",
                    "--host",
                    "127.0.0.1",
                    "--local-directory",
                    str(tmp / "space"),
                    "--death-timeout",
                    str(START_TIMEOUT_S),
                ],
                logs[1],
                env,
            )
        )
        client = Client(address, timeout=START_TIMEOUT_S)
        try:
            client.wait_for_workers(N_WORKERS, timeout=START_TIMEOUT_S)
        except TimeoutError:
            pytest.fail("dask workers did not register\n" + _logs(log_paths))
        yield address, client
    finally:
        if client is not None:
            client.close()
        for proc in reversed(procs):  # workers first, then the scheduler
            _stop(proc)
        for log in logs:
            log.close()


def _results(out_dir):
    """{(scenario id, seed, method): the stored result's numbers and key} of a results folder."""
    out = {}
    for path in sorted((out_dir / "runs").rglob("*.json")):
        rec = json.loads(path.read_text())
        out[rec["scenario_id"], rec["seed"], rec["method"]] = {
            k: rec[k]
            for k in ("key", "code_hash", "status", "metrics", "outage_metrics", "n_params")
        }
    return out


def _runs_table(out_dir):
    runs = pd.read_csv(out_dir / "runs.csv")
    return runs[["scenario_id", "seed", "method", *METRICS]].sort_values(
        ["scenario_id", "seed", "method"], ignore_index=True
    )


def _suite_cli(suite_file, out, address):
    """``python -m insbench suite`` against the cluster; asserts exit 0."""
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "insbench",
            "suite",
            str(suite_file),
            "--out",
            str(out),
            "--jobs",
            "2",
            "--scheduler",
            address,
            "--no-record",
            "--no-progress",
        ],
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0 and code_hash.__wrapped__() != code_hash():
        # The workers imported the code at start; a CLI process started after an edit plans
        # with the new code, and the workers rightly refuse its runs.
        pytest.fail("insbench's sources changed on disk during the test: rerun it")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout


def _executed(client):
    """Tasks each worker of the cluster has executed so far."""
    return client.run(lambda dask_worker: dask_worker.state.executed_count)


@pytest.mark.slow
def test_cli_started_cluster_matches_process_pool(cluster, tmp_path):
    address, client = cluster
    # The workers run this code, from this interpreter's install, in this working directory.
    assert set(client.run(code_hash).values()) == {code_hash()}
    assert set(client.run(os.getcwd).values()) == {os.getcwd()}
    suite_file = tmp_path / "small.toml"
    suite_file.write_text(SMALL_TOML)
    suite = load_suite(str(suite_file))
    n_runs = len(suite.expand())

    pool = run_suite(suite, tmp_path / "pool", jobs=2, record=False, progress=False)
    before = sum(_executed(client).values())
    dask = run_suite(
        suite, tmp_path / "dask", jobs=2, scheduler=address, record=False, progress=False
    )
    assert sum(_executed(client).values()) - before == n_runs  # ran on the cluster's workers
    stdout = _suite_cli(suite_file, tmp_path / "cli", address)
    assert f"{n_runs} runs computed, 0 reused, 0 method results failed" in stdout
    assert sum(_executed(client).values()) - before == 2 * n_runs
    cli_dir = tmp_path / "cli" / pool.out_dir.relative_to(tmp_path / "pool")

    assert pool.failed == dask.failed == [] and pool.jobs_run == dask.jobs_run == n_runs
    expected = _results(pool.out_dir)
    assert len(expected) == sum(len(spec.methods) for spec in suite.expand())
    assert all(r["status"] == "ok" for r in expected.values())
    # Bit-identical: the JSON floats round-trip exactly, and the same keys (code hash included).
    assert _results(dask.out_dir) == expected
    assert _results(cli_dir) == expected
    table = _runs_table(pool.out_dir)
    for other in (dask.out_dir, cli_dir):
        pd.testing.assert_frame_equal(_runs_table(other), table, check_exact=True)
        execution = json.loads((other / "manifest.json").read_text())["execution"]
        assert execution["scheduler"] == address and execution["threads_per_job"] == 1

    # A rerun against the cluster reuses every stored result and sends nothing to the workers.
    assert f"0 runs computed, {n_runs} reused" in _suite_cli(suite_file, tmp_path / "cli", address)
    assert sum(_executed(client).values()) - before == 2 * n_runs
    assert _results(cli_dir) == expected
