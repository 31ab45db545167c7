"""The EKF's coasting error in GNSS outages against the grade's analytic error budget.

Per grade and family, over a few seeds of the outage protocol: the median horizontal error of
``ekf`` at the outage end, and what the classic free-inertial error budget predicts from the
grade's densities and the filter's own hand-over uncertainty. Per horizontal axis, t s into an
outage (Groves 2013, sec. 5.7 and 14.1; Titterton & Weston 2004, ch. 12):

    position at hand-over   dr
    velocity at hand-over   dv t
    residual tilt d         g d t^2 / 2
    residual gyro bias b    g b t^3 / 6        (the tilt grows as b t)
    accelerometer noise     N_a t^1.5 / sqrt(3)       (velocity random walk)
    gyro noise              g N_g t^2.5 / sqrt(20)    (angle random walk tilting the platform)

with dr, dv, d and b the filter's horizontal 1-sigma position, velocity, tilt and gyro bias at
the outage start (from its covariance: what it knows at hand-over; the accelerometer bias is
left out, as a level filter estimates tilt and horizontal accelerometer bias only in the
combination g d + b_a). Summed in quadrature, a per-axis sigma s; the
median of the 2-D horizontal error of two such axes is 1.177 s (Rayleigh). The filter's own
prediction at the outage end (the median of sqrt(P_EE + P_NN) / sqrt(2) x 1.177) is shown
beside it.

    python benchmarks/outage_budget.py [--seeds 4]
"""

import argparse

import numpy as np

import insbench as ib
from insbench.filters.ekf import ErrorStateEkf
from insbench.filters.states import ATT, GYRO_BIAS, POS, VEL
from insbench.nav.earth import GAMMA_E

RAYLEIGH_MEDIAN = np.sqrt(2.0 * np.log(2.0))  # median of |x| for x ~ N(0, s^2 I_2), over s


def budget(t, sigma0, grade):
    """Per-axis 1-sigma horizontal position error t s into a coast, and its terms, m, from the
    hand-over sigmas {"pos", "vel", "tilt", "gyro_bias"}."""
    g = GAMMA_E
    pos, vel, tilt, gyro_bias = (sigma0[k] for k in ("pos", "vel", "tilt", "gyro_bias"))
    terms = {
        "position": pos,
        "velocity": vel * t,
        "tilt": g * tilt * t**2 / 2.0,
        "gyro bias": g * gyro_bias * t**3 / 6.0,
        "accel noise": grade.accel.noise_density * t**1.5 / np.sqrt(3.0),
        "gyro noise": g * grade.gyro.noise_density * t**2.5 / np.sqrt(20.0),
    }
    return np.sqrt(sum(v**2 for v in terms.values())), terms


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=4)
    args = parser.parse_args()
    print(
        'grade       family  L s   ekf end_h   budget   own sigma   largest term  tilt "  b deg/h'
    )
    for grade in ("tactical", "industrial", "paper"):
        for family in ("land", "air"):
            sc = ib.Scenario(protocol="outage", family=family, grade=grade)
            rows = {}
            for seed in range(args.seeds):
                run = ib.build_run(sc, seed)
                _, test = run.episodes(training=False)
                starts = run.outages[:, 0]
                out = ErrorStateEkf().run(test, np.union1d(starts, run.outages[:, 1]))
                at = {t: k for k, t in enumerate(out.t)}
                truth = run.traj.enu[np.searchsorted(run.traj.t, run.outages[:, 1] - 1e-9)]
                end = ib.lla_to_enu(
                    out.lla[[at[t] for t in run.outages[:, 1]]], run.traj.origin_lla
                )
                for j, (t_s, t_e) in enumerate(run.outages):
                    var0 = np.diagonal(out.cov[at[t_s]])
                    p1 = out.cov[at[t_e]]
                    sigma0 = [
                        np.sqrt(np.mean(var0[block][:2])) for block in (POS, VEL, ATT, GYRO_BIAS)
                    ]
                    rows.setdefault(t_e - t_s, []).append(
                        (
                            np.linalg.norm((end[j] - truth[j])[:2]),
                            *sigma0,
                            np.sqrt((p1[0, 0] + p1[1, 1]) / 2.0),
                        )
                    )
            for length, values in sorted(rows.items()):
                err, pos, vel, tilt, bias, own = np.median(np.array(values), axis=0)
                sigma0 = {"pos": pos, "vel": vel, "tilt": tilt, "gyro_bias": bias}
                sigma, terms = budget(length, sigma0, sc_grade(sc))
                top = max(terms, key=terms.get)
                print(
                    f"{grade:<11} {family:<6} {length:>4.0f} {err:>11.3g} "
                    f"{RAYLEIGH_MEDIAN * sigma:>8.3g} {RAYLEIGH_MEDIAN * own:>11.3g}   {top:<12}"
                    f"{np.rad2deg(tilt) * 3600:>7.3g} {np.rad2deg(bias) * 3600:>6.3g}"
                )


def sc_grade(scenario):
    """The datasheet the filter is given (the active terms of the scenario's grade)."""
    return ib.get_grade(scenario.grade).active(scenario.terms)


if __name__ == "__main__":
    main()
