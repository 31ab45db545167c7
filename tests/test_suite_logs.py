"""A suite's recordings ([logs], insbench.harness.logs): imported once from the data folder
(--data), named by the scenarios, reused while the recording is the same, and one clear
message where the data is absent; `suite real` on ../shared/data where present."""

import json
import os
from pathlib import Path

import pytest
from test_import_broad import _trial, _write_mat

from insbench.cli import main
from insbench.data.native import read_info

SHARED = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"

SUITE = """
[suite]
name = "trials"

[[scenario]]
protocol = "outage"
data = ["t1", "t2"]
convergence_s = 10
outage_s = [5]
aided_gap_s = 5
outage_jitter_s = 2
methods = ["raw-ins", "ekf"]

[[scenario]]
protocol = "outage"
family = "log:t1"
sensor = "log"
convergence_s = 10
outage_s = [5]
aided_gap_s = 5
outage_jitter_s = 2
methods = ["raw-ins"]

[logs.t1]
format = "broad"
source = "trials/one.mat"

[logs.t2]
format = "broad"
source = "trials/two.mat"
options = {aiding_sigma_m = 0.05}
"""


@pytest.fixture
def recorded(tmp_path):
    """A data folder with two BROAD-like trials, and the suite naming them."""
    (tmp_path / "data" / "trials").mkdir(parents=True)
    _write_mat(tmp_path / "data" / "trials" / "one.mat", _trial(seconds=60.0, rest_s=15.0))
    _write_mat(tmp_path / "data" / "trials" / "two.mat", _trial(seconds=50.0, rest_s=15.0))
    (tmp_path / "trials.toml").write_text(SUITE)
    return tmp_path


def _suite(folder, *extra):
    argv = ["suite", folder / "trials.toml", "--out", folder / "r", "--no-progress", *extra]
    return main([str(a) for a in argv])


def test_logs_are_imported_once_and_named_by_the_scenarios(recorded, capsys):
    assert _suite(recorded, "--data", recorded / "data", "--jobs", "1") == 0
    logs = recorded / "r" / "logs"
    assert sorted(p.name for p in logs.iterdir() if not p.name.startswith(".")) == ["t1", "t2"]
    assert read_info(logs / "t2").gnss_synthetic
    board = next((recorded / "r" / "trials").rglob("leaderboard.csv")).read_text()
    assert "twin-t1" in board and "recorded" in board
    made = {p: p.stat().st_mtime_ns for p in logs.rglob("*")}
    # Again: nothing is imported, nothing computed.
    assert _suite(recorded, "--data", recorded / "data", "--jobs", "1") == 0
    assert {p: p.stat().st_mtime_ns for p in logs.rglob("*")} == made
    assert "0 runs computed, 3 reused" in capsys.readouterr().out
    # A changed recording is imported again (its note holds the recording's digest).
    _write_mat(recorded / "data" / "trials" / "one.mat", _trial(seconds=55.0, rest_s=15.0))
    assert _suite(recorded, "--data", recorded / "data", "--jobs", "1") == 0
    assert read_info(logs / "t1").duration_s < 55.0
    note = json.loads((logs / ".t2.json").read_text())
    assert note["format"] == "broad" and note["options"] == {"aiding_sigma_m": 0.05}


def test_a_dry_run_imports_into_a_scratch_folder(recorded, capsys):
    assert _suite(recorded, "--data", recorded / "data", "--dry-run") == 0
    assert "3 runs" in capsys.readouterr().out
    assert not (recorded / "r").exists()


def test_the_data_folder_from_the_environment(recorded, monkeypatch, capsys):
    monkeypatch.setenv("INSBENCH_DATA", str(recorded / "data"))
    assert _suite(recorded, "--dry-run") == 0


@pytest.mark.parametrize(
    "old, new, said",
    [
        (None, None, "--data = "),
        ('"trials/two.mat"', '"trials/gone.mat"', "logs.t2.source = 'trials/gone.mat': not found"),
        ('t2]\nformat = "broad"', 't2]\nformat = "brod"', "logs.t2.format = 'brod'"),
        ("aiding_sigma_m = 0.05", "sigma = 0.05", "logs.t2: option 'sigma'"),
        ('source = "trials/one.mat"', 'source = "trials/one.mat"\nseed = 1', "logs.t1.seed"),
    ],
)
def test_absent_or_bad_recordings_are_one_line(recorded, capsys, old, new, said):
    data = recorded / ("nowhere" if old is None else "data")
    if old is not None:
        (recorded / "trials.toml").write_text(SUITE.replace(old, new))
    assert _suite(recorded, "--data", data) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and said in err[0], err
    assert not (recorded / "r" / "trials").exists()


def test_suite_real_without_its_data_says_where_to_point(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("INSBENCH_DATA", raising=False)
    assert main(["suite", "real", "--out", str(tmp_path / "r"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--data DIR" in err[0] and "/work" not in err[0], err
    assert not (tmp_path / "r").exists()


@pytest.mark.skipif(
    not (SHARED / "broad").is_dir() or not (SHARED / "katwijk-rover").is_dir(),
    reason="../shared/data absent: the real recordings suite real reads are not here",
)
def test_suite_real_plans_on_the_shared_recordings(tmp_path, capsys):
    pytest.importorskip("h5py", reason="h5py absent: pip install h5py (insbench[logs])")
    argv = ["suite", "real", "--data", str(SHARED), "--out", str(tmp_path / "r"), "--dry-run"]
    assert main([*argv, "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "suite real: 103 runs" in out and "8 scenario(s) train" in out
    assert not (tmp_path / "r").exists() and not os.environ.get("INSBENCH_DATA")
