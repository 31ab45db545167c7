"""The harness end to end: the smoke suite, resume, Dask, failures, bad suite files."""

import json
import os
import re
import subprocess
import sys
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import rerun as rr

import insbench as ib
from insbench.harness.config import load_suite, parse_suite
from insbench.harness.pools import local_cluster
from insbench.harness.runner import _check_visible, run_suite
from insbench.protocol.metrics import METRICS
from insbench.protocol.registry import method_class
from insbench.sim.grades import UNMODELLED_TERMS
from insbench.store.layout import result_path, scenario_id

BOARD_COLUMNS = (
    "protocol family grade split leaky method n_runs n_failed rmse_e rmse_n rmse_u rmse_avg3 "
    "rmse_3d_mean rmse_3d_median rmse_3d_std rmse_3d_ci95_lo rmse_3d_ci95_hi final_error_median "
    "max_error_median drift_pct_median improvement_vs_raw_pct win_rate_vs_ekf p_value_vs_ekf "
    "below_floor train_s_median predict_s_median params rank"
).split()


def _cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "insbench", *args], capture_output=True, text=True, cwd=cwd
    )


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    root = tmp_path_factory.mktemp("results")
    out = _cli("suite", "smoke", "--out", str(root), "--jobs", "2", "--no-progress")
    assert out.returncode == 0, out.stdout + out.stderr
    (run_dir,) = (root / "smoke").iterdir()
    return run_dir, out.stdout


@pytest.mark.slow
def test_smoke_leaderboard(smoke):
    run_dir, stdout = smoke
    suite = load_suite("smoke")
    board = pd.read_csv(run_dir / "leaderboard.csv")
    assert set(BOARD_COLUMNS) <= set(board.columns)
    runs = pd.read_csv(run_dir / "runs.csv")
    assert len(runs) == sum(len(spec.methods) for spec in suite.expand())
    assert (runs.status == "ok").all()
    methods_of = {scenario_id(sc): set(ms) for sc, ms in suite.scenarios}
    outage = board[board.protocol == "outage"]
    assert len(outage) and set(outage.method) == methods_of[outage.scenario_id.iloc[0]]
    for _, by_length in outage.groupby("outage_s"):
        honest = by_length[~by_length.reference]
        assert sorted(honest["rank"].astype(int)) == list(range(1, len(honest) + 1))
    for sid, group in board[board.protocol == "paper"].groupby("scenario_id"):
        assert set(group.method) == methods_of[sid]
        honest = group[~group.leaky & ~group.reference]
        if group.leaky.iloc[0]:
            assert group["rank"].isna().all()
            continue
        assert sorted(honest["rank"].astype(int)) == list(range(1, len(honest) + 1))
        assert group[group.reference]["rank"].isna().all()
        metric_cols = [
            c for c in BOARD_COLUMNS if c not in ("win_rate_vs_ekf", "p_value_vs_ekf", "rank")
        ]
        assert not honest[metric_cols].isna().any().any()
        assert (
            not honest[honest.method != "ekf"][["win_rate_vs_ekf", "p_value_vs_ekf"]]
            .isna()
            .any()
            .any()
        )
        # ranked by median rmse_3d
        ranked = honest.sort_values("rank")
        assert ranked.rmse_3d_median.is_monotonic_increasing
    assert "rmse_3d median" in stdout and "LEAKY" in stdout


@pytest.mark.slow
def test_smoke_manifest(smoke):
    run_dir, stdout = smoke
    manifest = json.loads((run_dir / "manifest.json").read_text())
    # Eighteen outage methods that keep a model (the learned ones and the tuned ekf-nhc and
    # ekf-nhc-const), one each for the scenario, reused by the other seed.
    assert manifest["execution"]["models"] == {"trained": 22, "reused": 22}
    assert "models: 22 trained, and 22 results used a stored one" in stdout
    size = sum(f.stat().st_size for f in (run_dir / "models").rglob("*") if f.is_file())
    assert f"holds {size / 1e6:.0f} MB, kept so that a rerun or more seeds train nothing" in stdout
    assert len(list((run_dir / "models").rglob("*.pt"))) == 22
    assert manifest["seeds"] == [0, 1]
    assert manifest["versions"]["numpy"] and manifest["machine"]["cpu_count"] >= 1
    t = manifest["timings"]
    assert t["simulation_s"] > 0 and t["methods"]["ekf"]["runs"] == 6
    assert manifest["execution"]["jobs_run"] == 6
    # The estimate the invocation started from and the rates it scaled the table by, beside
    # the measured time, so a calibration reads the machine as the runs found it.
    assert manifest["estimate"]["wall_s"] > 0 and manifest["estimate"]["work_s"] > 0
    assert {"filter", "float32"} <= set(manifest["machine_rates"])
    assert manifest["finished_utc"].endswith("+00:00")
    assert manifest["earlier_invocations"] == []


@pytest.mark.slow
def test_diagnostics_reach_the_result_files(smoke):
    run_dir, _ = smoke
    spec = load_suite("smoke").expand()[0]
    ekf = json.loads(result_path(run_dir, spec, "ekf").read_text())["info"]
    for key in ("gyro_bias", "gyro_bias_sigma", "accel_bias", "accel_bias_sigma"):
        assert len(ekf[key]) == 3 and all(np.isfinite(ekf[key]))
    sf = json.loads(result_path(run_dir, spec, "ekf-sf").read_text())["info"]
    assert len(sf["gyro_scale_factor"]) == 3 and len(sf["gyro_scale_factor_sigma"]) == 3
    net = json.loads(result_path(run_dir, spec, "convnet-shallow").read_text())["info"]
    assert len(net["val_loss"]) == len(net["train_loss"]) == net["epochs_run"] >= 1
    assert "info_dropped" not in net and "info_dropped" not in ekf


@pytest.mark.slow
def test_resume_recomputes_only_the_missing_result(smoke):
    run_dir, _ = smoke
    board_before = _without_timings(pd.read_csv(run_dir / "leaderboard.csv"))
    spec = load_suite("smoke").expand()[1]
    victim = result_path(run_dir, spec, "ekf")
    others = sorted(p for p in (run_dir / "runs").rglob("*.json") if p != victim)
    mtimes = {p: p.stat().st_mtime_ns for p in others}
    victim.unlink()
    out = _cli(
        "suite", "smoke", "--out", str(run_dir.parent.parent), "--jobs", "2", "--no-progress"
    )
    assert out.returncode == 0, out.stderr
    manifest = json.loads((run_dir / "manifest.json").read_text())
    assert manifest["execution"]["jobs_run"] == 1 and manifest["execution"]["jobs_skipped"] == 5
    assert list(manifest["timings"]["methods"]) == ["ekf"]
    # The first invocation's record survives the resume: the time of the reused runs.
    (first,) = manifest["earlier_invocations"]
    assert first["execution"]["jobs_run"] == 6 and first["timings"]["methods"]["ekf"]["runs"] == 6
    assert first["code_hash"] == manifest["code_hash"] and first["timings"]["busy_s"] > 0
    report = (run_dir / "report.md").read_text()
    assert "earlier invocations: 1; they computed 6 runs in" in report
    assert victim.exists()
    assert {p: p.stat().st_mtime_ns for p in others} == mtimes
    # The run's recording and tracks are rewritten whole, not with the recomputed method only.
    with np.load(run_dir / "tracks" / spec.scenario_id / f"{spec.seed}.npz") as tracks:
        assert {f"enu__{m}" for m in spec.methods} <= set(tracks.files)
    rrd = run_dir / "recordings" / spec.scenario_id / f"{spec.seed}.rrd"
    entities = {c.entity_path for c in rr.chunk.RrdReader(rrd).store().stream()}
    assert {f"/world/methods/{m}" for m in spec.methods} <= entities
    after = _without_timings(pd.read_csv(run_dir / "leaderboard.csv"))
    pd.testing.assert_frame_equal(after, board_before)


def _without_timings(board):
    return board.drop(columns=["train_s_median", "predict_s_median"])


SMALL = {
    "suite": {"name": "small", "seeds": 2},
    "defaults": {"duration_s": 120.0},
    "scenario": [
        {
            "family": "paper",
            "grade": "paper",
            "methods": ["raw-ins", "oracle", "ekf", "ridge", "convnet-shallow"],
        }
    ],
    "methods": {"convnet-shallow": {"window": 16, "max_epochs": 2}, "ridge": {"window": 16}},
}


@pytest.mark.slow
def test_dask_local_cluster_matches_process_pool(tmp_path):
    suite = parse_suite(SMALL)
    a = run_suite(suite, tmp_path / "pool", jobs=2, record=False, progress=False)
    b = run_suite(suite, tmp_path / "dask", jobs=2, scheduler="local", record=False, progress=False)
    ra = pd.read_csv(a.out_dir / "runs.csv")
    rb = pd.read_csv(b.out_dir / "runs.csv")
    assert (ra.status == "ok").all()
    pd.testing.assert_frame_equal(
        ra[["method", "seed", *METRICS]], rb[["method", "seed", *METRICS]]
    )


def test_local_cluster_workers_run_without_dasks_malloc_trim():
    from dask.distributed import Client

    with local_cluster(1) as cluster, Client(cluster) as client:
        env = client.run(os.environ.get, "MALLOC_TRIM_THRESHOLD_")
    assert list(env.values()) == [None]


class Exploding(ib.Method):
    name = "exploding"

    def fit(self, train):
        raise RuntimeError("injected failure")


@pytest.mark.slow
def test_failing_run_is_recorded_and_the_suite_goes_on(tmp_path, monkeypatch):
    monkeypatch.setitem(ib.protocol.registry._registered, "exploding", Exploding)
    methods = ["raw-ins", "exploding", "oracle"]
    data = {**SMALL, "scenario": [{"family": "paper", "methods": methods}], "methods": {}}
    outcome = run_suite(parse_suite(data), tmp_path, jobs=1, record=False, progress=False)
    assert sorted(f[2] for f in outcome.failed) == ["exploding", "exploding"]
    spec = parse_suite(data).expand()[0]
    res = json.loads(result_path(outcome.out_dir, spec, "exploding").read_text())
    assert res["status"] == "failed" and "injected failure" in res["error"]
    runs = pd.read_csv(outcome.out_dir / "runs.csv")
    assert (runs[runs.method != "exploding"].status == "ok").all()
    board = pd.read_csv(outcome.out_dir / "leaderboard.csv")
    assert board.set_index("method").loc["exploding", "n_failed"] == 2


@pytest.mark.parametrize(
    "text, message",
    [
        (
            '[suite]\nname="x"\ncolour="red"\n[[scenario]]\nmethods=["raw-ins"]\n',
            "suite.colour = 'red': unknown key; allowed keys are 'description', "
            "'method_timeout_s', 'name', 'salt', 'seeds'",
        ),
        (
            '[suite]\nname="x"\n[[scenario]]\nmethods=["raw-ins", "magic"]\n',
            "scenario[0].methods = 'magic': not registered; registered methods are",
        ),
        (
            '[suite]\nname="x"\n[[scenario]]\nduration_s="long"\nmethods=["raw-ins"]\n',
            "scenario[0].duration_s = 'long': must be a number",
        ),
        (
            '[suite]\nname="x"\nseeds=0\n[[scenario]]\nmethods=["raw-ins"]\n',
            "suite.seeds = 0: must be a whole number in [1, 100000]",
        ),
        (
            '[suite]\nname="x"\n[[scenario]]\nsplit="random"\nmethods=["raw-ins"]\n',
            "scenario[0]: split = 'random': allowed values are 'temporal', 'interleaved'",
        ),
        (
            '[suite]\nname="x"\n[[scenario]]\nmethods=["ridge"]\n[methods.ridge]\nwindows=3\n',
            "methods.ridge.windows = 3: unknown parameter",
        ),
        ('[suite]\nname="x"\n[[scenario]]\nmethods=["raw-ins"\n', "not valid TOML"),
        (
            '[suite]\nname="x"\n[[scenario]]\nmethods=["ridge"]\n[methods.ridge]\nalpha=-1\n',
            "methods.ridge: ",
        ),
        (
            '[suite]\nname="x"\n[[scenario]]\nmethods=["convnet-deep"]\n[methods.convnet-deep]\n'
            "window=8\n",
            "window = 8",
        ),
        (
            '[suite]\nname="x"\n[[scenario]]\nmethods=["raw-ins", "raw-ins"]\n',
            "scenario[0].methods = ['raw-ins', 'raw-ins']: lists a method twice",
        ),
        (
            '[suite]\nname="x"\n[[scenario]]\ngrade="paper"\nterms=["bias", "misalignment"]\n'
            'methods=["raw-ins"]\n',
            "terms = 'misalignment': grade 'paper' defines no",
        ),
        (
            '[suite]\nname="x"\n[[scenario]]\nseeds=0\nmethods=["raw-ins"]\n',
            "scenario[0].seeds = 0: must be a whole number in [1, 100000]: the first N",
        ),
    ],
)
def test_bad_suite_file_exits_2_and_writes_nothing(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = _cli("suite", str(path), "--out", str(tmp_path / "results"))
    assert out.returncode == 2, out.stdout + out.stderr
    assert message in out.stderr
    assert not (tmp_path / "results").exists()


def test_results_a_worker_wrote_elsewhere_stop_the_suite(tmp_path):
    # A Dask worker without the shared results folder: its summary names a run this process
    # cannot find, and the suite stops with the reason instead of tabling every method failed.
    summary = {"scenario_id": "paper-x", "seed": 3, "methods": {"ekf": {"status": "ok"}}}
    with pytest.raises(ib.InputError, match="must be on a file system every worker"):
        _check_visible(tmp_path, summary)
    (tmp_path / "runs" / "paper-x" / "3").mkdir(parents=True)
    _check_visible(tmp_path, summary)


def test_bad_scheduler_exits_2(tmp_path):
    out = _cli("suite", "smoke", "--scheduler", "bogus", "--out", str(tmp_path / "r"))
    assert out.returncode == 2 and "--scheduler = 'bogus'" in out.stderr
    assert not (tmp_path / "r").exists()


def test_unknown_suite_name_lists_available(tmp_path):
    out = _cli("suite", "nosuch", cwd=tmp_path)
    # More than 8 suites: the message names the command that lists them, and it lists each.
    assert out.returncode == 2 and out.stderr.count("\n") == 1
    assert "allowed are a path to a .toml file, or one of the 9 that `python -m insbench list" in (
        out.stderr
    )
    listed = _cli("list", "--suites", cwd=tmp_path).stdout
    assert "answer, bars, full, outage, paper, pilot, real, realism, smoke" in listed


def test_list_shows_methods_with_parameter_counts():
    out = _cli("list", "--methods")
    assert out.returncode == 0
    # A method's line: its name and count; its description follows, indented further.
    rows = re.findall(r"^  (\S+) +([\d,]+)(?: |$)", out.stdout, re.M)
    counts = dict(rows)
    assert len(counts) == len(rows) > 20
    assert counts["raw-ins"] == "0"
    assert int(counts["convnet-deep"].replace(",", "")) > int(
        counts["convnet-shallow"].replace(",", "")
    )


def test_a_scenario_runs_the_first_n_of_the_suites_seeds():
    data = {
        "suite": {"name": "x", "seeds": 4},
        "scenario": [
            {"family": "land", "methods": ["raw-ins"], "seeds": 2},
            {"family": "air", "methods": ["raw-ins"]},
            {"family": "paper", "methods": ["raw-ins"], "seeds": 9},
        ],
    }
    suite = parse_suite(data)
    seeds = {}
    for spec in suite.expand():
        seeds.setdefault(spec.scenario.family, []).append(spec.seed)
    assert seeds == {"land": [0, 1], "air": [0, 1, 2, 3], "paper": [0, 1, 2, 3]}
    assert [sc["seeds"] for sc in suite.to_dict()["scenarios"]] == [2, 4, 4]
    # The grid's id ignores the seeds: a scenario with more seeds reuses the finished ones.
    data["scenario"][0]["seeds"] = 3
    assert parse_suite(data).grid_hash() == suite.grid_hash()


def test_packaged_suites_are_valid():
    for name in ("smoke", "paper", "outage", "full"):
        suite = load_suite(name)
        assert suite.expand()
    full = load_suite("full")
    assert {sc.grade for sc, _ in full.scenarios} == {"paper", "industrial", "tactical"}
    assert {sc.family for sc, _ in full.scenarios} == {"land", "air", "paper"}
    paper = [m for sc, m in full.scenarios if sc.protocol == "paper"]
    outage = [(sc, m) for sc, m in full.scenarios if sc.protocol == "outage"]
    assert np.all([len(m) == 9 for m in paper]) and len(paper) == 10

    # suite full holds suite outage's grid, with every method but the ablations and the
    # diagnostic (which only suite outage and suite bars run).
    def cells(scenarios):
        return {(sc.family, sc.grade, sc.unmodelled, sc.outage_s) for sc, _ in scenarios}

    whole = load_suite("outage").scenarios
    assert cells(outage) == cells(whole)
    extra = {m for _, ms in whole for m in ms} - {m for _, ms in outage for m in ms}
    assert {method_class(m).role for m in extra} == {"ablation", "diagnostic"}
    assert len(outage) == 12 and {sc.unmodelled for sc, _ in outage} >= {(), UNMODELLED_TERMS}
    # The repository's suites/ is the package insbench.suites (setuptools package-dir).
    packaged = Path(str(resources.files("insbench.suites"))).resolve()
    assert packaged == (Path(__file__).resolve().parent.parent / "suites")
