"""A recorded log beside its simulated twin (issue 36): the report sets the classical rows'
end-of-outage error and the IMUs' Allan deviation at rest side by side, and says in words
where they are more than a factor of two apart."""

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from test_logs import simulated_log

from insbench.data.native import write_log
from insbench.outputs.twin import TWIN_FACTOR
from insbench.validation import InputError

GYRO_N, ACCEL_N = 2e-3, 4e-3  # rad/s/sqrt(Hz), m/s^2/sqrt(Hz): the IMU's white noise
RATE_HZ = 100.0


def _noisy_log(folder, told, seed=1):
    """A simulated log (of route ``seed``) whose IMU carries white noise of GYRO_N and ACCEL_N,
    described in its run.toml as ``told`` times that, with 30 s of standstill first."""
    log, _ = simulated_log(stationary_s=30.0, seed=seed)
    gen = np.random.default_rng(7)
    imu = dict(log.imu)
    n = len(imu["t"])
    for axis in "xyz":
        imu[f"gyro_{axis}"] = imu[f"gyro_{axis}"] + GYRO_N * np.sqrt(RATE_HZ) * gen.standard_normal(
            n
        )
        imu[f"accel_{axis}"] = imu[f"accel_{axis}"] + ACCEL_N * np.sqrt(
            RATE_HZ
        ) * gen.standard_normal(n)
    described = {
        "gyro_noise_density": told * GYRO_N,
        "accel_noise_density": told * ACCEL_N,
        "source": f"the test's noise times {told:g}",
    }
    write_log(replace(log, imu=imu, info=replace(log.info, imu_errors=described)), folder)


SCENARIO = (
    'protocol = "outage"\ngrade = "tactical"\nconvergence_s = 40\noutage_s = [10]\n'
    'aided_gap_s = 10\noutage_jitter_s = 5\nmethods = ["raw-ins", "ekf"]\n'
)


@pytest.mark.slow
def test_a_logs_twin_is_set_beside_it_and_a_wrong_description_is_said(tmp_path):
    _noisy_log(tmp_path / "honest", 1.0)
    _noisy_log(tmp_path / "wrong", 10.0)
    text = '[suite]\nname = "twins"\nseeds = 2\n'
    for name in ("honest", "wrong"):
        text += f'[[scenario]]\ndata = ["{tmp_path / name}"]\n{SCENARIO}'
        text += f'[[scenario]]\nfamily = "log:{tmp_path / name}"\nsensor = "log"\n{SCENARIO}'
    (tmp_path / "twins.toml").write_text(text)
    args = ["suite", tmp_path / "twins.toml", "--out", tmp_path / "r", "--no-progress"]
    done = subprocess.run(
        [sys.executable, "-m", "insbench", *map(str, args), "--jobs", "2"],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    report_path = next((tmp_path / "r").rglob("report.md"))
    report = report_path.read_text()
    assert "](figures/twin_drift.png)" in report
    assert (report_path.parent / "figures" / "twin_drift.png").stat().st_size > 10_000
    section = report.split("## The simulator against the real logs", 1)[1]
    rows = [line for line in section.splitlines() if line.startswith("| honest |")]
    allan = [r.split(" | ") for r in rows if "gyro" in r or "accel" in r]
    assert allan, section
    # The honest description: the twin's noise is the real one's, within sampling (30 s of
    # rest): every tau within 25 % at the shortest averaging times.
    shortest = [float(r[-1].rstrip(" |")) for r in allan if r[2] == "0.01"]
    assert len(shortest) == 6 and all(abs(x - 1.0) < 0.25 for x in shortest), shortest
    wrong = section.split("More than a factor of", 1)[1]
    assert "of wrong at tau = 0.01 s: the twin's is" in wrong and "of honest at" not in wrong
    assert f"{TWIN_FACTOR:g} apart" in section
    # The error growth follows: the honest twin's within the factor, the wrong one's not.
    drift = section.split("### The IMUs at rest", 1)[0]
    assert "`ekf` on wrong, 10 s outages" in drift and "on honest" not in drift


def test_sim_training_runs_are_the_training_logs_twins(tmp_path):
    """train = "sim": a recorded log's learned rows train on simulated twins of the training
    logs (their routes, each IMU its log's own description), never on the logs' recorded
    sensors; a training log that describes no IMU is refused."""
    from insbench.protocol.scenario import Scenario, training_runs

    _noisy_log(tmp_path / "scored", 1.0)
    _noisy_log(tmp_path / "train", 1.0, seed=2)
    spans = dict(protocol="outage", grade="tactical", convergence_s=40.0, outage_s=(10.0,))
    sim = Scenario(
        **spans,
        data=(str(tmp_path / "scored"),),
        train_data=(str(tmp_path / "train"),),
        train="sim",
        n_train_runs=2,
    )
    real = replace(sim, train="cross")
    twins, recorded = training_runs(sim), training_runs(real)
    assert len(twins) == 2 and len(recorded) == 1
    # The route is the training log's reference (low-passed at 1 Hz: metres over the route's
    # 800 m), the IMU a fresh draw of its description: another noise on every sample, and
    # another for each run.
    route = recorded[0].reference_traj
    for twin in twins:
        n = min(len(twin.reference_traj.t), len(route.t))
        assert np.abs(twin.reference_traj.enu[:n] - route.enu[:n]).max() < 5.0
        assert not np.allclose(twin.imu.gyro[:n], recorded[0].imu.gyro[:n])
    assert not np.allclose(twins[0].imu.gyro, twins[1].imu.gyro)
    log, _ = simulated_log()
    write_log(log, tmp_path / "mute")
    with pytest.raises(InputError, match="describes no IMU errors"):
        replace(sim, train_data=(str(tmp_path / "mute"),))
    with pytest.raises(InputError, match="train = 'sim'"):
        Scenario(**spans, family="land", train="sim")
