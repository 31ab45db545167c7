"""Why a coasting EKF is over-confident: its position NEES with one error term switched off at
a time, and split into the horizontal (2 dof) and vertical (1 dof) channels.

For each grade x family x term set, over SEEDS seeds of the temporal paper protocol, prints
the median over seeds of the mean 3-dof NEES (3 if consistent), the mean horizontal NEES (2 if
consistent) and the mean vertical NEES (1 if consistent) of ekf and ekf-sf over the scored
span. A term whose removal brings the NEES to its expected value is what the filter fails to
model. The filters are told which terms are active (the episode's grade), as in a suite.

    python benchmarks/ekf_consistency.py [--seeds 8] [--jobs 2]
"""

import argparse
import itertools
from multiprocessing import get_context

import numpy as np

import insbench as ib
from insbench.nav import local_enu_offset
from insbench.protocol.metrics import nees

CASES = (
    ("paper", "air"),
    ("paper", "paper"),
    ("industrial", "land"),
    ("industrial", "air"),
    ("tactical", "air"),
)


def term_sets(grade):
    terms = ib.GRADES[grade].terms
    out = {"all": terms}
    for t in terms:
        if t != "noise":
            out[f"no {t}"] = tuple(x for x in terms if x != t)
    return out


def one(job):
    grade, family, label, terms, seed = job
    sc = ib.Scenario(family=family, grade=grade, terms=terms)
    run = ib.build_run(sc, seed)
    train, test = run.episodes()
    out = {}
    for name in ("ekf", "ekf-sf"):
        est = ib.make_method(name).fit(train).predict(test)
        origin = run.traj.origin_lla
        lla_true, lla_est = (ib.enu_to_lla(p, origin) for p in (run.truth_enu, est.enu))
        err = -local_enu_offset(lla_true, lla_est)  # T (lla_est - lla_true), T at the truth
        out[name] = (
            float(np.mean(nees(err, est.cov))),
            float(np.mean(nees(err[:, :2], est.cov[:, :2, :2]))),
            float(np.mean(err[:, 2] ** 2 / est.cov[:, 2, 2])),
        )
    return grade, family, label, out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    jobs = [
        (g, f, label, terms, s)
        for g, f in CASES
        for label, terms in term_sets(g).items()
        for s in range(args.seeds)
    ]
    with get_context("spawn").Pool(args.jobs) as pool:
        rows = pool.map(one, jobs)
    print(
        f"{'grade':<11}{'family':<7}{'terms':<22}{'ekf NEES 3d / h / v':>24}"
        f"{'ekf-sf NEES 3d / h / v':>26}"
    )
    for key, group in itertools.groupby(rows, key=lambda r: r[:3]):
        group = list(group)
        cells = []
        for name in ("ekf", "ekf-sf"):
            med = np.median([r[3][name] for r in group], axis=0)
            cells.append(" / ".join(f"{v:.3g}" for v in med))
        print(f"{key[0]:<11}{key[1]:<7}{key[2]:<22}{cells[0]:>24}{cells[1]:>26}")


if __name__ == "__main__":
    main()
