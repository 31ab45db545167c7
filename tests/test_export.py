"""`python -m insbench export`: TUM and KITTI trajectory files that evo reads, and whose APE
(translation, no alignment, no scale) is the rmse_3d insbench stored for the same run."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
from evo import main_ape
from evo.core import metrics, sync
from evo.core.metrics import PoseRelation
from evo.tools import file_interface

from insbench.cli import main
from insbench.harness import runner
from insbench.harness.config import parse_suite
from insbench.outputs.export import export_results
from insbench.validation import InputError

REL_TOL = 1e-6
TUM_HEADER_LINES = 5
TINY = {
    "suite": {"name": "exp", "seeds": 1},
    "scenario": [
        {
            "family": "paper",
            "grade": "paper",
            "duration_s": 60.0,
            "split": ["temporal", "interleaved"],
            "methods": ["raw-ins", "oracle", "ekf"],
        },
        {
            "protocol": "outage",
            "family": "land",
            "grade": "tactical",
            "duration_s": 300.0,
            "convergence_s": 60.0,
            "outage_s": [10, 30],
            "aided_gap_s": 30.0,
            "outage_jitter_s": 10.0,
            "methods": ["raw-ins", "oracle", "last-fix", "ekf"],
        },
    ],
}


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "insbench", *args], capture_output=True, text=True)


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """A results folder of three runs (the paper protocol's two splits, the outage protocol),
    written by the runner, and its export to the default place."""
    suite = parse_suite(TINY)
    root = tmp_path_factory.mktemp("results")
    # The export reads tracks/ and runs/ only: the report's figures (most of the runner's
    # time on runs this short) are left out.
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("insbench.outputs.report.write_report", lambda out_dir: None)
        outcome = runner.run_suite(suite, root, jobs=1, record=False, progress=False)
    assert outcome.failed == []
    return outcome.out_dir, export_results(outcome.out_dir)


def _runs(out_dir):
    """(scenario id, seed, tracks, {method: stored rmse_3d}) of each run."""
    for path in sorted((out_dir / "tracks").glob("*/*.npz")):
        sid, seed = path.parent.name, int(path.stem)
        with np.load(path) as z:
            tracks = {k: z[k] for k in z.files}
        methods = [k[len("enu__") :] for k in tracks if k.startswith("enu__")]
        stored = {
            m: json.loads((out_dir / "runs" / sid / str(seed) / f"{m}.json").read_text())
            for m in methods
        }
        yield sid, seed, tracks, {m: r["metrics"]["rmse_3d"] for m, r in stored.items()}


def _data_lines(path):
    return [line for line in path.read_text().splitlines() if not line.startswith("#")]


@pytest.mark.slow
def test_the_export_covers_every_run_and_method(results):
    out_dir, exported = results
    assert exported.out_dir == out_dir / "export" and exported.dropped == []
    expected = {out_dir / "export" / "README.txt"}
    runs = list(_runs(out_dir))
    assert len(runs) == exported.n_runs == 3
    for sid, seed, _, rmse in runs:
        run = out_dir / "export" / sid / str(seed)
        expected |= {run / "tum" / f"{m}.tum" for m in ["reference", *rmse]}
        expected |= {run / "kitti" / f"{m}.txt" for m in ["reference", "times", *rmse]}
    on_disk = {p for p in (out_dir / "export").rglob("*") if p.is_file()}
    assert on_disk == expected == set(exported.files)
    assert "identity" in (out_dir / "export" / "README.txt").read_text()


def test_evo_ape_of_the_tum_files_is_rmse_3d(results):
    out_dir, _ = results
    n_checked = 0
    for sid, seed, tracks, rmse in _runs(out_dir):
        tum = out_dir / "export" / sid / str(seed) / "tum"
        ref = file_interface.read_tum_trajectory_file(str(tum / "reference.tum"))
        for method, stored in rmse.items():
            est = file_interface.read_tum_trajectory_file(str(tum / f"{method}.tum"))
            ref_sync, est_sync = sync.associate_trajectories(ref, est)
            assert ref_sync.num_poses == est_sync.num_poses == len(tracks["test_idx"])
            ape = metrics.APE(PoseRelation.translation_part)
            ape.process_data((ref_sync, est_sync))
            assert ape.get_statistic(metrics.StatisticsType.rmse) == pytest.approx(
                stored, rel=REL_TOL
            ), (sid, seed, method)
            n_checked += 1
    assert n_checked == 3 + 3 + 4


def test_evo_ape_of_the_kitti_files_is_rmse_3d(results):
    out_dir, _ = results
    for sid, seed, tracks, rmse in _runs(out_dir):
        kitti = out_dir / "export" / sid / str(seed) / "kitti"
        ref = file_interface.read_kitti_poses_file(str(kitti / "reference.txt"))
        assert ref.num_poses == len(tracks["test_idx"])
        for method, stored in rmse.items():
            est = file_interface.read_kitti_poses_file(str(kitti / f"{method}.txt"))
            result = main_ape.ape(
                ref, est, PoseRelation.translation_part, align=False, correct_scale=False
            )
            assert result.stats["rmse"] == pytest.approx(stored, rel=REL_TOL), (sid, method)


def test_tum_files_hold_the_scored_epochs_exactly(results):
    out_dir, _ = results
    for sid, seed, tracks, rmse in _runs(out_dir):
        scored = tracks["test_idx"]
        t_s = tracks["t"][scored]
        tum = out_dir / "export" / sid / str(seed) / "tum"
        for name in ["reference", *rmse]:
            text = (tum / f"{name}.tum").read_text().splitlines()
            header, lines = text[:TUM_HEADER_LINES], text[TUM_HEADER_LINES:]
            assert all(h.startswith("# ") for h in header)
            assert not any(line.startswith("#") for line in lines)
            assert f"# insbench export: {name} | scenario {sid} | seed {seed}" == header[0]
            assert "identity quaternion" in "\n".join(header)
            assert header[-1] == "# timestamp tx ty tz qx qy qz qw"
            assert len(lines) == len(scored)
            rows = [line.split(" ") for line in lines]
            assert {len(r) for r in rows} == {8}
            assert {" ".join(r[4:]) for r in rows} == {"0 0 0 1"}  # qx qy qz qw
            values = np.array(rows, dtype=float)
            assert np.all(np.diff(values[:, 0]) > 0)
            np.testing.assert_array_equal(values[:, 0], t_s)  # the round trip is exact
            want = tracks["truth_enu"][scored] if name == "reference" else tracks[f"enu__{name}"]
            np.testing.assert_array_equal(values[:, 1:4], want)


def test_kitti_files_are_line_aligned_without_header(results):
    out_dir, _ = results
    for sid, seed, tracks, rmse in _runs(out_dir):
        scored = tracks["test_idx"]
        kitti = out_dir / "export" / sid / str(seed) / "kitti"
        times = np.array((kitti / "times.txt").read_text().split(), dtype=float)
        np.testing.assert_array_equal(times, tracks["t"][scored])
        for name in ["reference", *rmse]:
            text = (kitti / f"{name}.txt").read_text()
            assert "#" not in text
            rows = np.array([line.split(" ") for line in text.splitlines()], dtype=float)
            assert rows.shape == (len(scored), 12)
            np.testing.assert_array_equal(
                rows[:, [0, 1, 2, 4, 5, 6, 8, 9, 10]], np.tile(np.eye(3).ravel(), (len(rows), 1))
            )
            want = tracks["truth_enu"][scored] if name == "reference" else tracks[f"enu__{name}"]
            np.testing.assert_array_equal(rows[:, [3, 7, 11]], want)


def test_an_estimate_with_gaps_gets_its_own_kitti_pair(results, tmp_path):
    out_dir, _ = results
    copy = tmp_path / "res"
    shutil.copytree(out_dir / "tracks", copy / "tracks")
    path = next((copy / "tracks").glob("paper-*-temporal-*/0.npz"))
    with np.load(path) as z:
        tracks = {k: z[k] for k in z.files}
    est = tracks["enu__ekf"].copy()
    est[[0, 5, 6]] = np.nan
    tracks["enu__ekf"] = est
    with open(path, "wb") as fh:
        np.savez(fh, **tracks)
    exported = export_results(copy, copy / "out")
    sid = path.parent.name
    assert exported.dropped == [(sid, 0, "ekf", 3)]
    run = copy / "out" / sid / "0"
    ok = np.all(np.isfinite(est), axis=1)
    truth = tracks["truth_enu"][tracks["test_idx"]]
    want = float(np.sqrt(np.mean(np.sum((est[ok] - truth[ok]) ** 2, axis=1))))
    n = len(tracks["test_idx"])
    assert len(_data_lines(run / "tum" / "ekf.tum")) == n - 3
    assert len(_data_lines(run / "tum" / "reference.tum")) == n
    assert len(_data_lines(run / "kitti" / "reference.txt")) == n  # still every scored epoch
    pair = [run / "kitti" / f"ekf{s}.txt" for s in ("", ".reference", ".times")]
    assert [len(_data_lines(p)) for p in pair] == [n - 3] * 3
    ref = file_interface.read_kitti_poses_file(str(pair[1]))
    got = main_ape.ape(
        ref,
        file_interface.read_kitti_poses_file(str(pair[0])),
        PoseRelation.translation_part,
        align=False,
        correct_scale=False,
    )
    assert got.stats["rmse"] == pytest.approx(want, rel=REL_TOL)
    assert not (run / "kitti" / "oracle.reference.txt").exists()


def test_the_cli_writes_where_and_what_it_is_told(results, tmp_path, capsys):
    out_dir, _ = results
    target = tmp_path / "tum-only"
    assert main(["export", str(out_dir), "--out", str(target), "--format", "tum"]) == 0
    n_files = 1 + sum(1 + len(rmse) for *_, rmse in _runs(out_dir))  # README, tum/*.tum
    assert f"exported 3 runs ({n_files} files) -> {target}" in capsys.readouterr().out
    files = [p for p in target.rglob("*") if p.is_file()]
    assert len(files) == n_files
    assert {p.suffix for p in files if p.name != "README.txt"} == {".tum"}
    assert not (out_dir / "export" / "tum-only").exists()


@pytest.mark.parametrize(
    "case, expect",
    [
        ("missing", ["RESULTS_DIR = ", "no such folder", "results/<suite>/<id>"]),
        ("not_results", ["RESULTS_DIR = ", "not a suite results folder", "tracks/"]),
        ("format", ["--format = 'tum,csv'", "allowed are 'tum', 'kitti'"]),
    ],
)
def test_bad_input_exits_2_and_writes_nothing(results, tmp_path, case, expect):
    out_dir, _ = results
    target = tmp_path / "out"
    results_dir = {"missing": tmp_path / "nowhere", "not_results": tmp_path, "format": out_dir}[
        case
    ]
    before = sorted(p for p in tmp_path.rglob("*"))
    args = ["export", str(results_dir), "--out", str(target)]
    done = _cli(*args, *(["--format", "tum,csv"] if case == "format" else []))
    assert done.returncode == 2
    (line,) = done.stderr.strip().splitlines()
    assert line.startswith("insbench: error: ") and all(e in line for e in expect), line
    if case != "format":
        assert str(results_dir) in line
    assert not target.exists() and sorted(tmp_path.rglob("*")) == before
    with pytest.raises(InputError):
        export_results(results_dir, formats="tum,csv" if case == "format" else "tum")
