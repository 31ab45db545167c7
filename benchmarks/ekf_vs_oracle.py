"""How close the EKF comes to the inertial floor on the paper protocol, per grade x family,
and where its excess comes from, read off its own covariance at hand-over.

For each grade and family, over SEEDS seeds of the temporal paper protocol (3000 s, half
aided), prints the medians of

- rmse_3d(ekf) / rmse_3d(oracle) and ekf-sf / oracle (the oracle starts the coast from the
  true state with every IMU error known then removed: the inertial floor);
- the mean position NEES of both filters over the scored span (3 if consistent);
- the final 3-D error of ekf and of the oracle, which share the same noise realisation: the
  ekf's excess is what it brings into the coast, its error at hand-over;
- from the ekf's own covariance: the 3-D position sigma at the end of the coast that its
  hand-over covariance P0 causes, sqrt(trace(Phi P0 Phi^T)_pos), and the share of that
  variance from each block g, Phi[:, g] P0[g, g] Phi[:, g]^T: "tilt+ba" (roll, pitch and the
  accelerometer biases, correlated through gravity), "yaw", "bg" (gyro biases); and the sigma
  its noise model Q adds over the coast. The dominant block is what the filter could not
  observe while aided.

    python benchmarks/ekf_vs_oracle.py [--seeds 8] [--duration-s 3000] [--jobs 2]
"""

import argparse
import itertools
from multiprocessing import get_context

import numpy as np

import insbench as ib
from insbench.filters.dynamics import error_transition
from insbench.filters.ekf import ErrorStateEkf
from insbench.filters.states import ACC_BIAS, ATT, GYRO_BIAS, POS
from insbench.protocol.evaluate import evaluate

GRADES = ("paper", "industrial", "tactical")
FAMILIES = ("land", "air", "paper")
BLOCKS = {
    "tilt+ba": np.r_[ATT.start, ATT.start + 1, np.arange(ACC_BIAS.start, ACC_BIAS.stop)],
    "yaw": np.array([ATT.start + 2]),
    "bg": np.arange(GYRO_BIAS.start, GYRO_BIAS.stop),
}


def coast_budget(train, test):
    """Predicted end-of-coast position variance of ekf and the part of it from each block."""
    ekf = ErrorStateEkf()
    t0 = train.t[-1]
    out = ekf.run(test, np.array([t0]))
    imu = test.imu.span(t0)
    accel = imu.accel - out.accel_bias[0]
    gyro = imu.gyro - out.gyro_bias[0]
    start = ib.NavState(t0, out.lla[0], out.vel_enu[0], out.quat_nb[0])
    nav = ib.mechanize(ib.ImuData(imu.t, gyro, accel, imu.rate_hz), start)
    _, psd = ekf.noise_model(test.grade, imu.rate_hz, ekf.n_states(test.grade))
    stride = int(round(imu.rate_hz / ekf.cov_rate_hz))
    phi, q = error_transition(
        nav.lla,
        nav.vel_enu,
        nav.quat_nb,
        gyro,
        accel,
        1.0 / imu.rate_hz,
        stride,
        np.eye(3),
        np.eye(3),
        psd,
        15,
    )
    p0 = out.cov[0]
    from_p0 = np.trace((phi @ p0 @ phi.T)[POS, POS])
    shares = {}
    for name, idx in BLOCKS.items():
        part = phi[POS][:, idx] @ p0[np.ix_(idx, idx)] @ phi[POS][:, idx].T
        shares[name] = np.trace(part) / from_p0
    return np.sqrt(from_p0), np.sqrt(np.trace(q[POS, POS])), shares


def one(job):
    grade, family, seed, duration_s = job
    run = ib.build_run(ib.Scenario(family=family, grade=grade, duration_s=duration_s), seed)
    res = evaluate(run, ["ekf", "ekf-sf", "oracle"])
    sigma_p0, sigma_q, shares = coast_budget(*run.episodes())
    oracle = res["oracle"].metrics
    return {
        "grade": grade,
        "family": family,
        "ratio": res["ekf"].metrics["rmse_3d"] / oracle["rmse_3d"],
        "ratio_sf": res["ekf-sf"].metrics["rmse_3d"] / oracle["rmse_3d"],
        "ekf": res["ekf"].metrics["rmse_3d"],
        "oracle": oracle["rmse_3d"],
        "nees": res["ekf"].metrics["nees_mean"],
        "nees_sf": res["ekf-sf"].metrics["nees_mean"],
        "ekf_final": res["ekf"].metrics["final_error"],
        "oracle_final": oracle["final_error"],
        "sigma_p0": sigma_p0,
        "sigma_q": sigma_q,
        **{f"share_{k}": v for k, v in shares.items()},
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--duration-s", type=float, default=3000.0)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    jobs = [
        (g, f, s, args.duration_s)
        for g, f, s in itertools.product(GRADES, FAMILIES, range(args.seeds))
    ]
    with get_context("spawn").Pool(args.jobs) as pool:
        rows = pool.map(one, jobs)
    shares = [f"share_{k}" for k in BLOCKS]
    print(
        f"{'grade':<11}{'family':<7}{'ekf/orc':>8}{'sf/orc':>7}{'ekf m':>9}{'oracle m':>9}"
        f"{'NEES':>6}{'sf':>6}{'final':>9}{'orc fin':>9}{'P0 sig':>9}{'Q sig':>9}   P0 "
        "variance share: " + " ".join(s.removeprefix("share_") for s in shares)
    )
    for g, f in itertools.product(GRADES, FAMILIES):
        mine = [r for r in rows if r["grade"] == g and r["family"] == f]
        med = {k: np.median([r[k] for r in mine]) for k in mine[0] if k not in ("grade", "family")}
        print(
            f"{g:<11}{f:<7}{med['ratio']:>8.2f}{med['ratio_sf']:>7.2f}{med['ekf']:>9.3g}"
            f"{med['oracle']:>9.3g}{med['nees']:>6.2g}{med['nees_sf']:>6.2g}"
            f"{med['ekf_final']:>9.3g}{med['oracle_final']:>9.3g}{med['sigma_p0']:>9.3g}"
            f"{med['sigma_q']:>9.3g}   " + " ".join(f"{med[s]:.2f}" for s in shares)
        )


if __name__ == "__main__":
    main()
