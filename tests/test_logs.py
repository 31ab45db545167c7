"""Recorded logs: the native format's round trip and checks, a log as a run (its sensors, or
its route driving the simulator), the comma2k19 importer, and the real comma2k19 minute end
to end."""

import json
import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from insbench.data.frames import quat_from_matrix, rotation
from insbench.data.importers import import_log
from insbench.data.native import LogError, LogInfo, RecordedLog, read_log, write_log
from insbench.data.recorded import recorded_inputs
from insbench.nav.earth import lla_to_ecef, lla_to_enu, mat_enu_ecef
from insbench.nav.strapdown import mechanize
from insbench.protocol.api import NotApplicable
from insbench.protocol.evaluate import evaluate
from insbench.protocol.scenario import Scenario, build_run
from insbench.sim.imu import ideal_imu
from insbench.sim.trajectory import make_trajectory
from insbench.validation import InputError

ROOT = Path(__file__).resolve().parent.parent
COMMA = ROOT.parent / "shared" / "data" / "comma2k19-example"


def simulated_log(duration_s=120.0, rate_hz=100.0, seed=1, family="land", stationary_s=5.0):
    """A RecordedLog of a simulated run: its ideal IMU, its truth as the reference at 20 Hz,
    fixes at 10 Hz (the truth, so interpolation is the only error)."""
    traj = make_trajectory(family, duration_s, rate_hz, seed, stationary_s=stationary_s)
    imu = ideal_imu(traj)
    step = int(rate_hz / 20)
    ref = traj.select(slice(0, None, step))
    deg = np.rad2deg(ref.lla)
    reference = {"t": ref.t, "lat_deg": deg[:, 0], "lon_deg": deg[:, 1], "height_m": ref.lla[:, 2]}
    reference |= {f"vel_{a}": ref.vel_enu[:, i] for i, a in enumerate("enu")}
    reference |= {f"q{a}": ref.quat_nb[:, i] for i, a in enumerate("wxyz")}
    fix = traj.select(slice(0, None, int(rate_hz / 10)))
    gnss = {
        "t": fix.t,
        "lat_deg": np.rad2deg(fix.lla[:, 0]),
        "lon_deg": np.rad2deg(fix.lla[:, 1]),
        "height_m": fix.lla[:, 2],
    }
    table = {"t": imu.t} | {f"gyro_{a}": imu.gyro[:, i] for i, a in enumerate("xyz")}
    table |= {f"accel_{a}": imu.accel[:, i] for i, a in enumerate("xyz")}
    origin = np.rad2deg(traj.origin_lla[:2]).tolist() + [float(traj.origin_lla[2])]
    info = LogInfo(
        source="simulated",
        licence="MIT",
        vehicle="ground",
        origin_lla_deg=origin,
        grade="industrial",
        reference_independent=True,
        gnss_in_reference=False,
        reference_sigma_m=0.01,
    )
    return RecordedLog(info, table, gnss, reference), traj


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory):
    log, traj = simulated_log()
    folder = tmp_path_factory.mktemp("logs") / "sim"
    write_log(log, folder)
    return folder, log, traj


@pytest.mark.parametrize("table_format", ["parquet", "csv"])
def test_native_round_trip(tmp_path, sim_log, table_format):
    _, log, _ = sim_log
    info = write_log(log, tmp_path / "log", table_format)
    back = read_log(tmp_path / "log")
    assert back.info == replace(info, files=back.info.files)
    for table in ("imu", "gnss", "reference"):
        for column, values in log.table(table).items():
            np.testing.assert_array_equal(back.table(table)[column], values)
    assert info.duration_s == pytest.approx(120.0, abs=1e-9)


def test_recorded_run_is_the_simulated_one(sim_log):
    """A log's IMU on its own grid, mechanized from its reference's first state, follows the
    reference (the truth) as the simulation does: to rounding at the IMU samples, to the 20 Hz
    reference's interpolation elsewhere; fixes interpolate to the truth."""
    folder, _, truth = sim_log
    traj, meas, epochs, fixes = recorded_inputs(folder, 100.0, 100)
    assert len(epochs) == 120
    np.testing.assert_allclose(meas.gyro, ideal_imu(truth).gyro[: len(meas)], atol=1e-9)
    nav = mechanize(meas, truth.initial_state(), truth.origin_lla)
    assert np.abs(nav.enu - truth.enu[: len(nav.t)]).max() < 0.01
    at_epochs = truth.enu[epochs]
    assert np.abs(traj.enu[epochs] - at_epochs).max() < 0.02  # 20 Hz reference, linear
    assert np.abs(fixes.enu - at_epochs).max() < 0.05 and fixes.available.all()


def test_jittered_imu_is_resampled_without_bias(tmp_path):
    """Samples at irregular instants (each the mean since the previous one) give, on the
    regular grid, the same integral: the free INS stays on the truth."""
    log, truth = simulated_log(60.0)
    gen = np.random.default_rng(0)
    t = log.imu["t"]
    # Merge pairs of samples at random: an irregular stream of means over longer intervals.
    inner = gen.choice(np.arange(1, len(t) - 1), len(t) // 2, replace=False)
    keep = np.sort(np.concatenate([[0, len(t) - 1], inner]))
    merged = {"t": t[keep]}
    for c in log.imu_columns[1:]:
        integral = np.concatenate([[0.0], np.cumsum(log.imu[c][1:] * np.diff(t))])
        merged[c] = np.concatenate([[log.imu[c][0]], np.diff(integral[keep]) / np.diff(t[keep])])
    write_log(replace(log, imu=merged, info=replace(log.info, max_gap_s=0.5)), tmp_path / "jitter")
    assert any("jitter" in w for w in read_log(tmp_path / "jitter").info.warnings)
    traj, meas, *_ = recorded_inputs(tmp_path / "jitter", 100.0, 100)
    nav = mechanize(meas, traj.initial_state(), traj.origin_lla)
    # Merged samples smear the rates over two intervals: metres over a minute, not kilometres.
    assert np.abs(nav.enu - truth.enu[: len(nav.t)]).max() < 5.0


def _broken(log, table, **columns):
    return replace(log, **{table: log.table(table) | columns})


@pytest.mark.parametrize(
    "change, message",
    [
        (
            lambda log: replace(log, imu={k: v for k, v in log.imu.items() if k != "gyro_z"}),
            "imu: column 'gyro_z' missing",
        ),
        (lambda log: _broken(log, "imu", extra=log.imu["t"]), "column 'extra' unknown"),
        (
            lambda log: _broken(
                log,
                "imu",
                accel_x=np.where(np.arange(len(log.imu["t"])) == 7, np.nan, log.imu["accel_x"]),
            ),
            "imu row 7: accel_x is nan",
        ),
        (
            lambda log: _broken(
                log,
                "imu",
                t=np.where(np.arange(len(log.imu["t"])) == 9, log.imu["t"][8], log.imu["t"]),
            ),
            "imu row 9: time stamp t = 0.09 repeats",
        ),
        (
            lambda log: _broken(
                log, "imu", t=np.where(np.arange(len(log.imu["t"])) == 9, 0.05, log.imu["t"])
            ),
            "goes back from",
        ),
        (
            lambda log: _broken(log, "imu", t=log.imu["t"] + (log.imu["t"] > 30.0) * 0.5),
            "a gap of 0.51 s before this row",
        ),
        (
            lambda log: _broken(log, "imu", gyro_z=np.rad2deg(log.imu["gyro_z"]) + 40.0),
            "in deg/s? convert to rad/s",
        ),
        (
            lambda log: _broken(
                log, "imu", **{f"accel_{a}": log.imu[f"accel_{a}"] / 9.80665 for a in "xyz"}
            ),
            "in g? multiply by 9.80665",
        ),
        (
            lambda log: _broken(
                log,
                "reference",
                lat_deg=np.deg2rad(log.reference["lat_deg"]),
                lon_deg=np.deg2rad(log.reference["lon_deg"]),
            ),
            "lat_deg and lon_deg must be degrees",
        ),
        (
            lambda log: _broken(log, "reference", qw=log.reference["qw"] * 2.0),
            "must be a unit quaternion",
        ),
        (
            lambda log: _broken(log, "gnss", lon_deg=log.gnss["lon_deg"] + 400.0),
            "gnss row 0: lon_deg",
        ),
        (lambda log: _broken(log, "gnss", t=log.gnss["t"] + 1e4), "no fix inside the span"),
    ],
)
def test_bad_tables_refused_and_nothing_written(tmp_path, sim_log, change, message):
    _, log, _ = sim_log
    with pytest.raises(LogError, match=message.replace("?", r"\?").replace("(", r"\(")):
        write_log(change(log), tmp_path / "log")
    assert not (tmp_path / "log").exists()
    assert not list(tmp_path.iterdir())  # no temporary folder left


def test_changed_table_refused(tmp_path, sim_log):
    _, log, _ = sim_log
    write_log(log, tmp_path / "log", "csv")
    with open(tmp_path / "log" / "gnss.csv", "a") as fh:
        fh.write("1000,30,-9,100\n")
    with pytest.raises(LogError, match="gnss.csv: its content differs from the digest"):
        read_log(tmp_path / "log")
    with pytest.raises(LogError, match="exists; choose another folder"):
        write_log(log, tmp_path / "log")


def test_route_drives_the_simulator_exactly(sim_log):
    """family = 'log:PATH': the reference's route, smoothed, is the truth; the ideal IMU of it
    mechanizes back onto it (the simulator's round trip), and the grade's errors apply."""
    folder, _, truth = sim_log
    sc = Scenario(
        protocol="outage",
        family=f"log:{folder}",
        grade="tactical",
        convergence_s=30,
        outage_s=(10.0,),
        aided_gap_s=10.0,
        outage_jitter_s=5.0,
    )
    assert sc.family_label == "route-sim" and sc.vehicle == "ground"
    assert sc.duration_s == 120.0
    run = build_run(sc, 0)
    nav = mechanize(ideal_imu(run.traj), run.traj.initial_state(), run.traj.origin_lla)
    assert np.abs(nav.enu - run.traj.enu).max() < 0.01
    # The smoothed route stays on the recorded one (1 Hz low-pass of a road vehicle): within
    # 0.5 % of the distance travelled.
    assert np.abs(run.traj.enu - truth.enu[: len(run.traj.t)]).max() < 5.0
    assert run.meas.errors is not None and len(run.outages) >= 2


def test_a_logs_twin_simulates_its_own_described_imu(tmp_path):
    """sensor = 'log' on a log's route: the simulated IMU's errors are the log's own
    description (run.toml [imu_errors]), not the grade's, while the filters are told the
    grade; its family reads twin-NAME."""
    log, _ = simulated_log()
    gyro_n, accel_n = np.array([2e-3, 3e-3, 4e-3]), 5e-3  # rad/s/sqrt(Hz), m/s^2/sqrt(Hz)
    described = {
        "gyro_noise_density": tuple(gyro_n),
        "accel_noise_density": accel_n,
        "source": "a test's own numbers",
    }
    write_log(replace(log, info=replace(log.info, imu_errors=described)), tmp_path / "twin")
    sc = Scenario(family=f"log:{tmp_path / 'twin'}", grade="tactical", sensor="log")
    assert sc.family_label == "twin-twin" and sc.sensor_grade.name == "log:twin"
    run = build_run(sc, 0)
    ideal = ideal_imu(run.traj)
    rate = sc.imu_rate_hz
    # White noise only: its sigma is the density's RMS over the axes times sqrt(rate); with
    # 12,000 samples per axis a sample sigma is within 3 % (1/sqrt(2N) = 0.65 %, 4.6 sd).
    gyro_sigma = np.std(run.meas.gyro - ideal.gyro, axis=0)
    accel_sigma = np.std(run.meas.accel - ideal.accel, axis=0)
    np.testing.assert_allclose(gyro_sigma, np.sqrt(np.mean(gyro_n**2) * rate), rtol=0.03)
    np.testing.assert_allclose(accel_sigma, accel_n * np.sqrt(rate), rtol=0.03)
    assert run.meas.errors.grade == "log:twin"  # what the errors were drawn from
    assert run.episodes(training=False)[1].grade.name == "tactical"  # what the filters assume
    with pytest.raises(InputError, match="the IMU has the errors its log describes"):
        replace(sc, terms=("noise",))
    # Seed 0 of the twin has the outages of the log's own run under the same settings.
    outage = {"protocol": "outage", "convergence_s": 30.0, "outage_s": (10.0, 20.0)}
    outage |= {"aided_gap_s": 10.0, "outage_jitter_s": 5.0}
    real = build_run(Scenario(data=(str(tmp_path / "twin"),), **outage), 0)
    twin = build_run(replace(sc, **outage), 0)
    assert len(real.outages) >= 2 and np.array_equal(real.outages, twin.outages)
    plain = build_run(replace(sc, sensor="grade"), 0)
    assert plain.scenario.family_label == "route-twin"
    assert not np.allclose(np.std(plain.meas.gyro - ideal.gyro, axis=0), gyro_sigma, rtol=0.1)


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"family": "land", "sensor": "log"}, "sensor = 'log': simulates a log's own IMU"),
        ({"sensor": "log"}, "describes no IMU errors (run.toml [imu_errors]"),
        ({"sensor": "dataset"}, "sensor = 'dataset'"),
    ],
)
def test_a_twin_needs_a_route_with_a_description(sim_log, settings, message):
    folder, _, _ = sim_log
    with pytest.raises(InputError, match=re.escape(message)):
        Scenario(**({"family": f"log:{folder}", "grade": "tactical"} | settings))


def test_log_scenarios_checked_at_the_boundary(sim_log, tmp_path):
    folder, _, _ = sim_log
    with pytest.raises(ValueError, match=f"data: {tmp_path}: no run.toml"):
        Scenario(data=(str(tmp_path),))
    with pytest.raises(ValueError, match="is the log .* that is scored"):
        Scenario(protocol="outage", data=(str(folder),), train_data=(str(folder),))
    _, log, _ = sim_log
    write_log(log, tmp_path / "other")
    # A copy is the same log: compared by content, not by folder.
    with pytest.raises(ValueError, match="other is the log .*sim that is scored"):
        Scenario(protocol="outage", data=(str(folder),), train_data=(str(tmp_path / "other"),))
    with pytest.raises(ValueError, match="other is the log .*sim that is scored"):
        Scenario(protocol="outage", family=f"log:{folder}", train_data=(str(tmp_path / "other"),))
    with pytest.raises(ValueError, match="recorded sensors .data. or its route .family., not both"):
        Scenario(family=f"log:{folder}", data=(str(folder),))
    with pytest.raises(ValueError, match="terms select simulated errors"):
        Scenario(data=(str(folder),), terms=("bias",))
    with pytest.raises(ValueError, match="recorded at 100 Hz; resampling up would invent"):
        Scenario(data=(str(folder),), imu_rate_hz=200.0)
    other, _ = simulated_log(seed=2)
    write_log(other, tmp_path / "second")
    with pytest.raises(ValueError, match="cross-training logs of the outage protocol"):
        Scenario(data=(str(folder),), train_data=(str(tmp_path / "second"),))
    with pytest.raises(ValueError, match="the log .* covers 120 s"):
        Scenario(data=(str(folder),), duration_s=200.0)
    with pytest.raises(ValueError, match="unmodelled terms are simulated only"):
        Scenario(data=(str(folder),), unmodelled=("temperature",))
    sc = Scenario(protocol="outage", data=(str(folder),))
    assert sc.family == "recorded" and sc.grade == "industrial" and sc.duration_s is None
    assert sc.truth == "independent reference" and sc.truth_sigma_m == 0.01
    with pytest.raises(NotApplicable, match="convergence_s = 300: must be shorter"):
        build_run(sc, 0)


def _write_comma_segment(folder, traj, imu):
    """A comma2k19 segment of a simulated run: device axes FRD, reference in ECEF."""

    def save(path, value):
        path = folder / path
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as fh:
            np.save(fh, value)

    frd = np.array([1.0, -1.0, -1.0])
    for name, values in (("accelerometer", imu.accel), ("gyro", imu.gyro)):
        save(f"processed_log/IMU/{name}/t", imu.t + 100.0)
        save(f"processed_log/IMU/{name}/value", values * frd)
    fix = traj.select(slice(0, None, 10))
    gnss = np.zeros((len(fix.t), 6))
    gnss[:, 0], gnss[:, 1], gnss[:, 4] = (
        np.rad2deg(fix.lla[:, 0]),
        np.rad2deg(fix.lla[:, 1]),
        fix.lla[:, 2],
    )
    save("processed_log/GNSS/live_gnss_ublox/t", fix.t + 100.0)
    save("processed_log/GNSS/live_gnss_ublox/value", gnss)
    ref = traj.select(slice(0, None, 5))
    mat_ecef_enu = np.swapaxes(mat_enu_ecef(ref.lla), -1, -2)
    save("global_pose/frame_times", ref.t + 100.0)
    save("global_pose/frame_positions", lla_to_ecef(ref.lla))
    save("global_pose/frame_velocities", np.einsum("nij,nj->ni", mat_ecef_enu, ref.vel_enu))
    body = mat_ecef_enu @ rotation(ref.quat_nb).as_matrix() @ np.diag(frd)
    save("global_pose/frame_orientations", quat_from_matrix(body))


def test_comma2k19_importer_round_trip(tmp_path):
    traj = make_trajectory("land", 60.0, 100.0, 2, stationary_s=5.0)
    _write_comma_segment(tmp_path / "drive" / "0", traj, ideal_imu(traj))
    info = import_log("comma2k19", tmp_path / "drive", tmp_path / "log")
    assert not info.reference_independent and not info.reference_lever_arm_known
    traj_log, meas, epochs, fixes = recorded_inputs(tmp_path / "log", 100.0, 100)
    np.testing.assert_allclose(meas.accel, ideal_imu(traj).accel[: len(meas)], atol=1e-9)
    enu = lla_to_enu(traj_log.lla, traj.origin_lla)
    assert np.abs(enu[::5] - traj.enu[: len(enu) : 5]).max() < 1e-6
    angle = rotation(traj_log.quat_nb[::5]).inv() * rotation(traj.quat_nb[: len(enu) : 5])
    assert angle.magnitude().max() < 1e-9
    with pytest.raises(LogError, match="segment 2 does not follow"):
        (tmp_path / "drive" / "2").mkdir()
        import_log("comma2k19", tmp_path / "drive", tmp_path / "log2")


needs_comma = pytest.mark.skipif(
    not COMMA.is_dir(), reason=f"{COMMA}: absent (a clone without ../shared/data)"
)


@needs_comma
def test_real_comma2k19_minute_end_to_end(tmp_path):
    """The real minute: imported, it runs the outage protocol through raw-ins and the EKF with
    a shortened convergence span and 10 s outages; errors of metres, not kilometres."""
    info = import_log("comma2k19", COMMA, tmp_path / "log")
    assert 59.0 < info.duration_s < 61.0 and info.gnss_in_reference
    sc = Scenario(
        protocol="outage",
        data=(str(tmp_path / "log"),),
        convergence_s=20.0,
        outage_s=(10.0,),
        aided_gap_s=10.0,
        outage_jitter_s=5.0,
    )
    run = build_run(sc, 0)
    f_n = np.median(np.linalg.norm(run.meas.accel, axis=1))
    assert 9.7 < f_n < 9.9  # a car on a highway: the specific force is about g
    results = evaluate(run, ["raw-ins", "ekf", "oracle"], isolate=False)
    assert results["oracle"].status == "skipped"
    for m in ("raw-ins", "ekf"):
        end = [o["end_h"] for o in results[m].outage_metrics]
        assert results[m].status == "ok" and len(end) == 2
        assert max(end) < 50.0, (m, end)


@pytest.mark.slow
@needs_comma
def test_import_cli(tmp_path):
    def cli(*args):
        return subprocess.run(
            [sys.executable, "-m", "insbench", *map(str, args)], capture_output=True, text=True
        )

    bad = cli("import", "comma2k19", COMMA, tmp_path / "a", "--option", "gyro=raw")
    assert bad.returncode == 2 and "gyro = 'raw': allowed values" in bad.stderr
    assert not (tmp_path / "a").exists()
    ok = cli("import", "comma2k19", COMMA, tmp_path / "a", "--table-format", "csv")
    assert ok.returncode == 0, ok.stderr
    assert "NOT independent" in ok.stdout and (tmp_path / "a" / "imu.csv").is_file()
    short = cli("run", "--data", tmp_path / "a", "--protocol", "outage", "--method", "ekf")
    assert short.returncode == 2 and "convergence_s = 300: must be shorter" in short.stderr
    paper = cli("run", "--data", tmp_path / "a", "--method", "const-vel")
    assert paper.returncode == 2 and "no reading in protocol 'paper'" in paper.stderr


def _cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "insbench", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
    )


def test_a_length_no_outage_fits_says_so(sim_log, tmp_path):
    """In a 120 s log with convergence_s = 30, an 80 s and a 10 s outage do not both fit
    (whichever comes first leaves no room for the other): the empty length's rows say why,
    once, and show no numbers."""
    folder, _, _ = sim_log
    suite_file = tmp_path / "short.toml"
    suite_file.write_text(
        '[suite]\nname = "short"\n[[scenario]]\nprotocol = "outage"\n'
        f'data = ["{folder}"]\nconvergence_s = 30\noutage_s = [10, 80]\naided_gap_s = 10\n'
        'outage_jitter_s = 5\nmethods = ["raw-ins", "ekf"]\n'
    )
    done = _cli("suite", suite_file, "--out", tmp_path / "res", "--jobs", "1", "--no-progress")
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("no outages [1]") == 2
    assert done.stdout.count("fitted in any run") == 1 and "2 rows: no " in done.stdout
    assert "nan" not in done.stdout and "[one seed: no CI]" in done.stdout
    # The report's rows and the site's empty cells say it too.
    (folder,) = (tmp_path / "res" / "short").glob("*/")
    assert _cli("report", folder, "--html").returncode == 0
    report = (folder / "report.md").read_text()
    assert report.count("fitted in any run (120 s at most)") == 2
    site = (folder / "site" / "index.html").read_text()
    # Each of the 2 rows' empty cell and its tag say it on hover.
    assert site.count("fitted in any run (120 s at most): the outages are placed") == 4
    assert site.count(">no outages</span>") == 2


@needs_comma
def test_short_log_example_of_the_docs_runs_as_written(tmp_path):
    """docs/data.md's suite for the comma2k19 minute, copied as it is written, scores every
    method at both its lengths."""
    text = (ROOT / "docs" / "data.md").read_text()
    example = text.split("### Short logs", 1)[1].split("```toml\n", 1)[1].split("```", 1)[0]
    assert import_log("comma2k19", COMMA, tmp_path / "logs" / "c1").duration_s > 59.0
    (tmp_path / "comma-minute.toml").write_text(example)
    done = _cli("suite", "comma-minute.toml", "--jobs", "1", "--no-progress", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    board = pd.read_csv(next((tmp_path / "results").rglob("leaderboard.csv")))
    assert sorted(set(board.outage_s)) == [5.0, 10.0]
    assert board.end_h_median.notna().all() and (board.n_outages >= 1).all(), board


@pytest.mark.slow
def test_suite_on_logs(sim_log, tmp_path):
    """A suite names logs relative to its own file; a learned method without training logs is
    refused at once; a log too short for the protocol is skipped with the reason, and the
    leaderboard says what the truth is."""
    import pandas as pd

    from insbench.harness.config import ConfigError, parse_suite

    folder, _, _ = sim_log
    (tmp_path / "logs").symlink_to(folder.parent)
    suite_file = tmp_path / "logs.toml"
    base = {
        "suite": {"name": "logs"},
        "scenario": [
            {"protocol": "outage", "data": ["logs/sim"], "methods": ["ridge-ekf-unconstrained"]}
        ],
    }
    with pytest.raises(ConfigError, match="learns, and the scenario is on recorded logs"):
        parse_suite(base, str(suite_file))
    suite_file.write_text(
        '[suite]\nname = "logs"\n'
        '[[scenario]]\nprotocol = "outage"\ndata = ["logs/sim"]\nmethods = ["raw-ins", "ekf"]\n'
        '[[scenario]]\nprotocol = "outage"\ndata = ["logs/sim"]\nconvergence_s = 30\n'
        'outage_s = [10]\naided_gap_s = 10\noutage_jitter_s = 5\nmethods = ["raw-ins", "ekf"]\n'
    )
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "insbench",
            "suite",
            str(suite_file),
            "--out",
            str(tmp_path / "res"),
            "--jobs",
            "1",
            "--no-progress",
        ],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    # The default spans do not fit the 120 s log: said once for the group's 2 x 5 rows, with
    # the way out.
    assert done.stdout.count("convergence_s = 300") == 1
    assert "nothing scored (10 rows): log" in done.stdout and "'Short logs'" in done.stdout
    report = next((tmp_path / "res").rglob("report.md")).read_text()
    assert report.count("convergence_s = 300") == 1 and "Nothing scored (10 rows): log" in report
    assert "recorded log sim (simulated), independent reference / industrial / cross" in done.stdout
    record = json.loads(next((tmp_path / "res").rglob("ekf.json")).read_text())
    assert record["log"]["reference_independent"] and len(record["log"]["sha256"]) == 64
    runs = pd.read_csv(next((tmp_path / "res").rglob("runs.csv")))
    assert set(runs.truth) == {"independent reference"}
    assert sorted(runs.status) == ["ok", "ok", "skipped", "skipped"]
    # The simulated log's ideal IMU aided by exact fixes: the EKF ends its outages within
    # metres of the 20 Hz reference.
    assert runs[runs.method == "ekf"].rmse_3d.dropna().iloc[0] < 5.0


def test_fixes_are_causal_and_never_invented(tmp_path):
    """An epoch's fix is the receiver's latest at or before it, carried to the epoch: the fix
    at an outage's start holds nothing from inside the outage; a 1 Hz receiver gives one fix
    per second at 10 Hz epochs, not ten; fixes stamped a few ms late lose no epoch."""
    log, truth = simulated_log(60.0)
    write_log(log, tmp_path / "ten")
    _, _, epochs, fixes = recorded_inputs(tmp_path / "ten", 100.0, 10)  # 10 Hz epochs
    assert fixes.available.all()
    moved = replace(
        log,
        gnss=log.gnss
        | {c: np.where(log.gnss["t"] > 30.0, log.gnss[c] + 1.0, log.gnss[c]) for c in ("lat_deg",)},
    )
    write_log(moved, tmp_path / "jump")
    _, _, epochs, jumped = recorded_inputs(tmp_path / "jump", 100.0, 100)
    at_30 = np.flatnonzero(np.isclose(jumped.t, 30.0))[0]
    assert np.abs(jumped.enu[at_30] - truth.enu[epochs[at_30]]).max() < 0.05  # not the jump
    gen = np.random.default_rng(1)
    one_hz = {k: v[::10] for k, v in log.gnss.items()}
    one_hz["t"] = one_hz["t"] + gen.uniform(0.001, 0.004, len(one_hz["t"]))
    write_log(replace(log, gnss=one_hz), tmp_path / "one")
    _, _, _, sparse = recorded_inputs(tmp_path / "one", 100.0, 10)
    assert sparse.available.sum() == pytest.approx(len(sparse.t) / 10, abs=2)
    _, _, _, each = recorded_inputs(tmp_path / "one", 100.0, 100)
    assert each.available[1:].all()


def test_reference_lever_arm_moves_the_truth_to_the_imu(tmp_path, sim_log):
    _, log, truth = sim_log
    arm = (1.5, 0.0, 0.8)  # the reference point 1.5 m ahead of the IMU and 0.8 m above it
    ref = truth.select(slice(0, None, 5))
    moved = ref.enu + rotation(ref.quat_nb).apply(arm)
    from insbench.nav.earth import enu_to_lla

    lla = enu_to_lla(moved, truth.origin_lla)
    shifted = log.reference | {
        "lat_deg": np.rad2deg(lla[:, 0]),
        "lon_deg": np.rad2deg(lla[:, 1]),
        "height_m": lla[:, 2],
    }
    info = replace(log.info, reference_lever_arm_m=arm)
    write_log(replace(log, reference=shifted, info=info), tmp_path / "arm")
    traj, *_ = recorded_inputs(tmp_path / "arm", 100.0, 100)
    assert np.abs(traj.enu[::5] - truth.enu[: len(traj.t) : 5]).max() < 1e-6


def test_route_of_a_body_with_its_x_axis_up(tmp_path, sim_log):
    """The route smooths quaternions, not Euler angles: a body pitched 90 deg (EuRoC's IMU
    points x up) keeps its attitude, and the round trip holds (route checks it)."""
    from insbench.data.recorded import route

    _, log, truth = sim_log
    up = rotation(np.array([np.cos(np.pi / 4), 0.0, -np.sin(np.pi / 4), 0.0]))  # x -> up
    quat = np.stack([log.reference[c] for c in ("qw", "qx", "qy", "qz")], axis=1)
    turned = quat_from_matrix((rotation(quat) * up).as_matrix())
    reference = log.reference | {f"q{a}": turned[:, i] for i, a in enumerate("wxyz")}
    imu = {"t": log.imu["t"]}
    for kind in ("gyro", "accel"):
        values = np.stack([log.imu[f"{kind}_{a}"] for a in "xyz"], axis=1)
        imu |= {f"{kind}_{a}": v for a, v in zip("xyz", up.inv().apply(values).T, strict=True)}
    write_log(replace(log, reference=reference, imu=imu), tmp_path / "up")
    traj = route(tmp_path / "up", 100.0)
    n = min(len(traj.t[::50]), len(turned[::10]))  # every 0.5 s of both
    angle = rotation(traj.quat_nb[::50][:n]).inv() * rotation(turned[::10][:n])
    assert np.degrees(angle.magnitude()).max() < 3.0


def _imu(log, **columns):
    return replace(log, imu=log.imu | columns)


@pytest.mark.parametrize(
    "change, message",
    [
        (
            lambda log: _imu(
                log,
                **{f"accel_{a}": -log.imu[f"accel_{a}"] for a in "yz"},
                **{f"gyro_{a}": -log.imu[f"gyro_{a}"] for a in "yz"},
            ),
            "forward-right-down axes. negate y and z",
        ),
        (
            lambda log: _imu(log, **{f"gyro_{a}": np.rad2deg(log.imu[f"gyro_{a}"]) for a in "xyz"}),
            "in deg/s. convert to rad/s",
        ),
        (
            lambda log: replace(
                log,
                reference=log.reference
                | {"vel_e": log.reference["vel_n"], "vel_n": log.reference["vel_e"]},
            ),
            "velocities point elsewhere than its positions move",
        ),
    ],
)
def test_axes_and_units_checked_against_the_reference(tmp_path, sim_log, change, message):
    _, log, _ = sim_log
    with pytest.raises(LogError, match=message):
        write_log(change(log), tmp_path / "log")


@pytest.mark.parametrize(
    "line, message",
    [
        ("warnings = 5", "warnings = 5: must be a list"),
        ('reference_independent = "no"', "reference_independent = 'no': must be true or false"),
        ('files = "x"', "files = 'x': must be a table"),
    ],
)
def test_a_malformed_run_toml_is_one_message(tmp_path, sim_log, line, message):
    folder, _, _ = sim_log
    import shutil

    shutil.copytree(folder, tmp_path / "log")
    text = (tmp_path / "log" / "run.toml").read_text()
    key = line.split(" = ")[0]
    lines = [ln for ln in text.splitlines() if not ln.startswith(f"{key} = ")]
    if key == "files":
        lines = lines[: lines.index("[files.imu]")]
    (tmp_path / "log" / "run.toml").write_text("\n".join([line, *lines]) + "\n")
    with pytest.raises(LogError, match=message):
        read_log(tmp_path / "log")


def test_run_toml_is_in_the_key(tmp_path, sim_log):
    """Every statement of run.toml keys the results: a changed flag re-keys them; a changed
    duration is refused against the tables."""
    folder, _, _ = sim_log
    import shutil

    shutil.copytree(folder, tmp_path / "log")
    before = Scenario(data=(str(tmp_path / "log"),)).to_dict()["data_sha256"]
    path = tmp_path / "log" / "run.toml"
    path.write_text(
        path.read_text().replace("reference_independent = true", "reference_independent = false")
    )
    after = Scenario(data=(str(tmp_path / "log"),))
    assert after.to_dict()["data_sha256"] != before
    assert after.truth == "non-independent reference"
    path.write_text(path.read_text().replace("duration_s = 120.0", "duration_s = 1000.0"))
    with pytest.raises(LogError, match="duration_s = 1000.0, the tables cover 120.0 s"):
        read_log(tmp_path / "log")


def test_slerp_matches_scipy():
    from scipy.spatial.transform import Rotation, Slerp

    from insbench.data.frames import slerp

    gen = np.random.default_rng(3)
    t_src = np.cumsum(gen.uniform(0.01, 0.1, 50))
    turns = Rotation.random(50, random_state=4)
    quat = np.roll(turns.as_quat(), 1, axis=1)
    t = gen.uniform(t_src[0], t_src[-1], 500)
    ours = rotation(slerp(t_src, quat, t))
    theirs = Slerp(t_src, turns)(t)
    assert (ours.inv() * theirs).magnitude().max() < 1e-12
