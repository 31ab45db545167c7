"""Rerun recordings: one per run, readable back with the expected entities and rows, verified by
the rerun CLI, atomic under failure, findable and openable."""

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rerun as rr

import insbench as ib
from insbench.harness.config import parse_suite
from insbench.harness.runner import run_suite
from insbench.outputs import recording
from insbench.protocol.evaluate import evaluate
from insbench.store.layout import recording_path, tracks_path

DURATION_S = 60.0
SEEDS = 2


class LastFix(ib.Method):
    """Holds the last training fix: a cheap stand-in for a learned method."""

    name = "last-fix"

    def fit(self, train):
        self.last_ = train.fixes.enu[-1]
        return self

    def predict(self, test):
        return ib.Estimate(enu=np.tile(self.last_, (len(test.t), 1)))


class Broken(ib.Method):
    name = "broken"

    def predict(self, test):
        raise RuntimeError("broken on purpose")


def _register(monkeypatch, **factories):
    for name, factory in factories.items():
        monkeypatch.setitem(ib.protocol.registry._registered, name, factory)


@pytest.fixture(scope="module")
def suite_out(tmp_path_factory):
    """A small suite (both splits x 2 seeds) of raw-ins, oracle, last-fix and a failing method."""
    with pytest.MonkeyPatch.context() as mp:
        _register(mp, **{"last-fix": LastFix, "broken": Broken})
        suite = parse_suite(
            {
                "suite": {"name": "rec", "seeds": SEEDS},
                "defaults": {"duration_s": DURATION_S},
                "scenario": [
                    {
                        "family": "paper",
                        "grade": "paper",
                        "split": ["temporal", "interleaved"],
                        "methods": ["raw-ins", "oracle", "last-fix", "broken"],
                    }
                ],
            }
        )
        outcome = run_suite(suite, tmp_path_factory.mktemp("results"), jobs=1, progress=False)
    return suite, outcome.out_dir


def _read(path):
    """{entity: {column: values}} of a recording's temporal rows, and the static ones apart."""
    timed, static = {}, {}
    for chunk in rr.chunk.RrdReader(path).store().stream():
        into = static if chunk.is_static else timed
        batch = chunk.to_record_batch()
        cols = into.setdefault(chunk.entity_path, {})
        for name in batch.schema.names:
            cols.setdefault(name, []).extend(batch.column(name).to_pylist())
    return timed, static


@pytest.mark.slow
def test_one_recording_per_run(suite_out):
    suite, out = suite_out
    expected = {recording_path(out, s) for s in suite.expand()}
    assert set((out / "recordings").glob("*/*.rrd")) == expected
    assert len(expected) == 2 * SEEDS


def test_recording_holds_reference_methods_errors_and_imu(suite_out):
    suite, out = suite_out
    for spec in suite.expand():
        path = recording_path(out, spec)
        reader = rr.chunk.RrdReader(path)
        (entry,) = reader.recordings()
        assert entry.application_id == "insbench"
        assert reader.blueprints(), "no default blueprint"
        timed, static = _read(path)
        with np.load(tracks_path(out, spec)) as z:
            t, truth, ins = z["t"], z["truth_enu"], z["ins_enu"]
            test_idx, train_idx = z["test_idx"], z["train_idx"]
            last_fix = z["enu__last-fix"]
        k, m = len(t), len(test_idx)
        pieces = math.ceil((k - 1) / recording.PIECE_EPOCHS)
        assert len(timed["/world/reference"]["LineStrips3D:strips"]) == pieces
        ref_points = np.array(timed["/world/reference/epochs"]["Points3D:positions"])
        np.testing.assert_allclose(ref_points[:, 0], truth, rtol=1e-6, atol=1e-2)  # float32
        assert len(timed["/world/methods/raw-ins"]["LineStrips3D:strips"]) == pieces
        assert len(timed["/world/methods/oracle"]["LineStrips3D:strips"]) > 0
        assert len(timed["/world/methods/last-fix"]["LineStrips3D:strips"]) > 0
        assert not [e for e in timed if "broken" in e], "a failed method has no entity"
        assert len(timed["/world/gnss"]["Points3D:positions"]) == len(train_idx)
        names = static["/errors/norm"]["SeriesLines:names"][0]
        assert names == ["raw-ins", "oracle", "last-fix"]
        for axis in ("east", "north", "up", "norm"):
            rows = timed[f"/errors/{axis}"]["Scalars:scalars"]
            assert len(rows) == m and all(len(r) == 3 for r in rows)
        errors = np.array(timed["/errors/norm"]["Scalars:scalars"])
        truth_scored = truth[test_idx]
        np.testing.assert_allclose(
            errors[:, 0], np.linalg.norm(ins[test_idx] - truth_scored, axis=1)
        )
        np.testing.assert_allclose(errors[:, 2], np.linalg.norm(last_fix - truth_scored, axis=1))
        east = np.array(timed["/errors/east"]["Scalars:scalars"])
        np.testing.assert_allclose(east[:, 2], last_fix[:, 0] - truth_scored[:, 0])
        times_ns = np.array(timed["/errors/norm"]["time"], dtype="timedelta64[ns]").astype(int)
        np.testing.assert_allclose(times_ns * 1e-9, t[test_idx])
        imu_rows = int(DURATION_S * recording.IMU_DISPLAY_RATE_HZ)
        for sensor in ("gyro", "accel"):
            rows = timed[f"/imu/{sensor}"]["Scalars:scalars"]
            assert len(rows) == imu_rows and all(len(r) == 6 for r in rows)
        assert timed["/events"]["TextLog:text"][0][0].startswith("scored span starts")
        run = static["/__properties/run"]
        assert run["seed"] == [[spec.seed]] and run["scenario_id"] == [[spec.scenario_id]]
        assert run["suite"] == [["rec"]]
        methods = static["/__properties/methods"]
        assert (
            dict(zip(methods["name"][0], methods["status"][0], strict=True))["broken"] == "failed"
        )


def test_raw_ins_accel_reads_plus_g_up_at_rest(suite_out):
    """The true specific force of the stationary warm-up is +g on body z (signs survive)."""
    suite, out = suite_out
    timed, _ = _read(recording_path(out, suite.expand()[0]))
    first = np.array(timed["/imu/accel"]["Scalars:scalars"][0])
    assert first[5] == pytest.approx(9.79, abs=0.02)
    assert np.abs(first[3:5]).max() < 1e-6


def test_rerun_cli_verifies_every_recording(suite_out):
    suite, out = suite_out
    paths = [str(recording_path(out, s)) for s in suite.expand()]
    cli = Path(sys.executable).parent / "rerun"
    # CI set: the rerun CLI's own analytics stay off (it ignores RERUN_ANALYTICS).
    done = subprocess.run(
        [str(cli), "rrd", "verify", *paths],
        capture_output=True,
        text=True,
        env={**os.environ, "CI": "1"},
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert f"{len(paths)} files verified without error" in done.stdout + done.stderr


def _spec_and_run(duration_s):
    suite = parse_suite(
        {
            "suite": {"name": "size", "seeds": 1},
            "defaults": {"duration_s": duration_s},
            "scenario": [{"family": "paper", "grade": "paper", "methods": ["raw-ins", "oracle"]}],
        }
    )
    spec = suite.expand()[0]
    return spec, ib.build_run(spec.scenario, spec.seed)


def test_a_3000_s_run_with_eight_methods_stays_under_5_mb(tmp_path, monkeypatch):
    stand_ins = {f"stand-in-{i}": LastFix for i in range(6)}
    _register(monkeypatch, **stand_ins)
    spec, run = _spec_and_run(3000.0)
    results = evaluate(run, ["raw-ins", "oracle", *stand_ins])
    path = recording.record_run(
        tmp_path / "results" / "s" / "h" / "x" / "0.rrd", run, results, spec
    )
    size = path.stat().st_size
    assert 1e6 < size < 5e6, f"{size / 1e6:.2f} MB"


def test_a_failing_recording_leaves_no_file_and_keeps_the_old_one(tmp_path, monkeypatch):
    spec, run = _spec_and_run(20.0)
    results = evaluate(run, ["raw-ins"])
    path = tmp_path / "recordings" / "sc" / "0.rrd"
    recording.record_run(path, run, results, spec)
    good = path.read_bytes()
    calls = {"n": 0}
    send = rr.RecordingStream.send_columns

    def failing(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 5:  # mid-recording: the reference path is sent, the rest is not
            raise RuntimeError("interrupted")
        return send(self, *args, **kwargs)

    monkeypatch.setattr(rr.RecordingStream, "send_columns", failing)
    with pytest.raises(RuntimeError, match="interrupted"):
        recording.record_run(path, run, results, spec)
    assert path.read_bytes() == good
    assert sorted(p.name for p in path.parent.iterdir()) == ["0.rrd"], "temporary file left"
    fresh = tmp_path / "recordings" / "sc" / "1.rrd"
    calls["n"] = 0
    with pytest.raises(RuntimeError, match="interrupted"):
        recording.record_run(fresh, run, results, spec)
    assert not fresh.exists()
    assert sorted(p.name for p in path.parent.iterdir()) == ["0.rrd"]


def test_find_recording_defaults_prefixes_and_lists_what_exists(suite_out):
    suite, out = suite_out
    specs = sorted(suite.expand(), key=lambda s: (s.scenario_id, s.seed))
    with pytest.raises(ib.InputError, match=r"--scenario = \(not given\): 2 scenarios are"):
        recording.find_recording(out)
    first = recording.find_recording(out, specs[0].scenario_id)
    assert first == recording_path(out, specs[0])
    last = specs[-1]
    assert recording.find_recording(out, last.scenario_id[:-3], last.seed) == recording_path(
        out, last
    )
    with pytest.raises(ib.InputError, match=r"--seed = 7: .*seeds 0, 1"):
        recording.find_recording(out, last.scenario_id, 7)
    with pytest.raises(ib.InputError, match="matches no scenario"):
        recording.find_recording(out, "nope")
    with pytest.raises(ib.InputError, match="matches several"):
        recording.find_recording(out, "paper-paper-paper-")
    with pytest.raises(ib.InputError, match="no recordings"):
        recording.find_recording(out / "runs")


def test_open_viewer_needs_a_display_and_the_executable(tmp_path, monkeypatch):
    started = []
    monkeypatch.setattr(recording.subprocess, "Popen", lambda cmd, **kw: started.append((cmd, kw)))
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert recording.open_viewer(tmp_path / "a.rrd") is False
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(recording.shutil, "which", lambda name: None)
    monkeypatch.setattr(recording.sys, "executable", str(tmp_path / "python"))
    assert recording.open_viewer(tmp_path / "a.rrd") is False
    assert not started
    monkeypatch.setattr(recording.shutil, "which", lambda name: "/opt/bin/rerun")
    assert recording.open_viewer(tmp_path / "a.rrd") is True
    ((cmd, kw),) = started
    assert cmd == ["/opt/bin/rerun", str(tmp_path / "a.rrd")]
    assert kw["env"]["CI"] == "1" and kw["start_new_session"]
