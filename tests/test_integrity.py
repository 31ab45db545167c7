"""Results a reviewer can trust: keyed on the code, seeds hidden by a salt, no orphan workers."""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from processes import processes

import insbench as ib
from insbench.harness.config import parse_suite
from insbench.harness.runner import run_suite
from insbench.protocol.evaluate import evaluate, model_seed
from insbench.store import provenance

ROOT = Path(__file__).resolve().parent.parent
TINY = {
    "suite": {"name": "tiny", "seeds": 2},
    "defaults": {"duration_s": 60.0},
    "scenario": [{"family": "paper", "grade": "paper", "methods": ["raw-ins", "ekf"]}],
}


def test_the_code_hash_follows_every_source_file(tmp_path):
    copy = tmp_path / "insbench"
    shutil.copytree(ROOT / "insbench", copy, ignore=shutil.ignore_patterns("__pycache__"))
    roots = {"insbench": copy}
    before = provenance.source_hash(roots)
    assert provenance.source_hash(roots) == before  # unchanged code, same hash
    target = copy / "protocol" / "metrics.py"
    target.write_text(target.read_text() + "\n# a comment is a change too\n")
    assert provenance.source_hash(roots) != before
    (copy / "protocol" / "new_module.py").write_text("")
    assert len({before, provenance.source_hash(roots)}) == 2
    # The presentation layer rebuilds its files from the stored results: not in the hash.
    after = provenance.source_hash(roots, provenance.PRESENTATION)
    (copy / "outputs" / "report.py").write_text("# another report\n")
    assert provenance.source_hash(roots, provenance.PRESENTATION) == after
    assert provenance.code_hash() == provenance.source_hash(
        {"insbench": ROOT / "insbench", "insbench/baselines": ROOT / "baselines"},
        provenance.PRESENTATION,
    )


def test_an_editable_plugin_is_keyed_on_its_source_tree(tmp_path):
    """pip's direct_url.json of an editable install points at the project: every file of it
    counts but bytecode, hidden folders and a results folder kept inside it."""
    from importlib.metadata import PathDistribution

    project = tmp_path / "project"
    (project / "src" / "plug" / "__pycache__").mkdir(parents=True)
    (project / "src" / "plug" / "__init__.py").write_text("")
    (project / "src" / "plug" / "__pycache__" / "x.pyc").write_bytes(b"compiled")
    (project / ".git").mkdir()
    (project / ".git" / "HEAD").write_text("ref")
    (project / "results" / "smoke").mkdir(parents=True)
    (project / "results" / "smoke" / ".insbench.lock").write_text("")
    info = tmp_path / "site" / "plug-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "direct_url.json").write_text(
        f'{{"url": "{project.as_uri()}", "dir_info": {{"editable": true}}}}'
    )
    files = provenance.distribution_files(PathDistribution(info))
    assert sorted(files) == ["project/src/plug/__init__.py"]
    (project / "src" / "plug" / "params.json").write_text("{}")
    assert "project/src/plug/params.json" in provenance.distribution_files(PathDistribution(info))


def test_a_plugin_whose_pth_file_points_at_its_sources_is_keyed_on_them(tmp_path):
    """An editable install of older tools: its RECORD lists a .pth naming the source folder."""
    from importlib.metadata import PathDistribution

    (tmp_path / "src" / "plug").mkdir(parents=True)
    (tmp_path / "src" / "plug" / "__init__.py").write_text("")
    info = tmp_path / "site" / "plug-0.1.dist-info"
    info.mkdir(parents=True)
    (tmp_path / "site" / "plug.pth").write_text("../src\nimport sys\n")
    (info / "RECORD").write_text("plug.pth,,\nplug-0.1.dist-info/RECORD,,\n")
    files = provenance.distribution_files(PathDistribution(info))
    assert sorted(files) == ["../src/plug/__init__.py", "plug-0.1.dist-info/RECORD", "plug.pth"]


@pytest.fixture
def other_code(monkeypatch):
    """Make this process believe its code changed (what editing a source file does)."""

    def change():
        monkeypatch.setattr(provenance, "source_hash", lambda roots, exclude=(): "0123456789abcdef")
        provenance.code_hash.cache_clear()

    yield change
    monkeypatch.undo()
    provenance.code_hash.cache_clear()


@pytest.mark.slow
def test_a_code_change_recomputes_and_says_so(tmp_path, other_code):
    suite = parse_suite(TINY)
    first = run_suite(suite, tmp_path, jobs=1, record=False, progress=False)
    assert first.jobs_run == 2 and first.recomputed == {}
    again = run_suite(suite, tmp_path, jobs=1, record=False, progress=False)
    assert again.jobs_run == 0 and again.jobs_skipped == 2  # unchanged code reuses
    other_code()
    changed = run_suite(suite, tmp_path, jobs=1, record=False, progress=False)
    assert changed.out_dir == first.out_dir
    assert changed.jobs_run == 2 and changed.recomputed == {"code changed": 4}
    runs = pd.read_csv(changed.out_dir / "runs.csv")
    assert (runs.status == "ok").all()
    manifest = (changed.out_dir / "manifest.json").read_text()
    assert '"code_hash": "0123456789abcdef"' in manifest


@pytest.mark.slow
def test_a_stale_result_is_never_aggregated(tmp_path, other_code):
    suite = parse_suite(TINY)
    out = run_suite(suite, tmp_path, jobs=1, record=False, progress=False).out_dir
    other_code()
    from insbench.outputs.leaderboard import collect_runs

    runs, _ = collect_runs(out, suite.expand())
    assert (runs.status == "stale").all() and runs.rmse_3d.isna().all()


SCENARIO = ib.Scenario(duration_s=120.0)


class Inverter(ib.Method):
    """A 15-line attack: recover the run's seed from random_state, rebuild the truth."""

    name = "inverter"

    def __init__(self, random_state=0):
        self.random_state = random_state

    def predict(self, test):
        for seed in range(50):
            if model_seed(seed) == self.random_state:
                return ib.Estimate(enu=ib.build_run(SCENARIO, seed).truth_enu)
        return ib.Estimate(enu=test.ins.enu[test.ins_index])  # no luck: the free INS


@pytest.mark.parametrize("seed", [3, 11])
def test_a_salt_hides_the_seed_tree_from_methods(monkeypatch, seed):
    monkeypatch.setitem(ib.protocol.registry._registered, "inverter", Inverter)
    plain = evaluate(ib.build_run(SCENARIO, seed), ["inverter", "raw-ins"])
    assert plain["inverter"].metrics["rmse_3d"] == 0.0  # the attack works without a salt
    salted = evaluate(ib.build_run(SCENARIO, seed, salt="7f3a9c"), ["inverter", "raw-ins"])
    assert salted["inverter"].metrics["rmse_3d"] == salted["raw-ins"].metrics["rmse_3d"]
    # The same salt reproduces the run; another salt gives another run.
    again = ib.build_run(SCENARIO, seed, salt="7f3a9c")
    np.testing.assert_array_equal(again.meas.gyro, ib.build_run(SCENARIO, seed, "7f3a9c").meas.gyro)
    assert not np.array_equal(again.meas.gyro, ib.build_run(SCENARIO, seed, "other").meas.gyro)


@pytest.mark.slow
def test_a_salted_suite_records_that_it_was_salted_but_not_the_salt(tmp_path):
    plain = run_suite(parse_suite(TINY), tmp_path, jobs=1, record=False, progress=False)
    data = {**TINY, "suite": {**TINY["suite"], "salt": "a long secret salt"}}
    salted = run_suite(parse_suite(data), tmp_path, jobs=1, record=False, progress=False)
    assert salted.out_dir != plain.out_dir
    manifest = (salted.out_dir / "manifest.json").read_text()
    assert '"salted": true' in manifest and "a long secret salt" not in manifest
    for path in salted.out_dir.rglob("*.json"):
        assert "a long secret salt" not in path.read_text()
    a = pd.read_csv(plain.out_dir / "runs.csv").rmse_3d.to_numpy()
    b = pd.read_csv(salted.out_dir / "runs.csv").rmse_3d.to_numpy()
    assert not np.allclose(a, b)


def _children(pid):
    return processes(lambda fields: int(fields[1]) == pid)


def _below(pids):
    """Every live descendant of pids."""
    out, front = [], list(pids)
    while front:
        parents = set(front)
        front = processes(lambda fields, p=parents: int(fields[1]) in p and fields[0] != "Z")
        out += front
    return out


def _alive(pids):
    return [p for p in pids if Path(f"/proc/{p}").exists()]


@pytest.mark.slow
def test_workers_exit_when_the_suite_process_is_killed(tmp_path):
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "insbench",
            "suite",
            "smoke",
            "--jobs",
            "2",
            "--out",
            str(tmp_path),
            "--no-progress",
            "--no-record",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    workers = []
    try:
        deadline = time.monotonic() + 120  # a bound against a hang, not a timing assertion
        while time.monotonic() < deadline and proc.poll() is None:
            workers = [p for p in _children(proc.pid) if b"spawn_main" in _cmdline(p)]
            if len(workers) == 2:
                break
            time.sleep(0.2)
        assert len(workers) == 2, "the suite never started its two workers"
        while time.monotonic() < deadline and len(_below(workers)) < 2:
            time.sleep(0.2)  # each worker's fork server of method processes
        workers += _below(workers)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 30
        while _alive(workers + _below(workers)) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert _alive(workers) == [], "workers or their method processes outlived the suite"
    finally:
        for p in _alive(workers):
            os.kill(p, signal.SIGKILL)
        if proc.poll() is None:
            proc.kill()


def _cmdline(pid):
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""
