"""EKF cost per simulated hour at 100 Hz IMU / 1 Hz GNSS, and what the covariance rate buys.

    python benchmarks/bench_ekf.py [--repeats 3]

One hour of the paper scenario (paper family and grade), aided by a fix every second
throughout and reporting the state at every fix. Times are best of the repeats after a JIT
warm-up, one core. The second table runs the same hour with the transition matrix
accumulated at several rates and gives the largest change of the positions and sensor-error
estimates against per-sample (100 Hz) propagation, in units of the filter's own sigma.
"""

import argparse
import time

import numpy as np

import insbench as ib
from insbench.baselines.ekf import Ekf, EkfScaleFactor
from insbench.filters.states import ACC_BIAS, GYRO_BIAS, GYRO_SF, POS

HOUR = 3600.0


def best_time(fn, repeats):
    fn()  # JIT warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def largest_change(out, ref):
    """max |estimate - reference| / sigma_reference over positions, biases, gyro SF."""
    sigma = np.sqrt(np.diagonal(ref.cov, axis1=1, axis2=2))
    d_pos = np.abs(ib.lla_to_enu(out.lla, ref.lla[0]) - ib.lla_to_enu(ref.lla, ref.lla[0]))
    worst = np.max(d_pos / sigma[:, POS])
    for est, truth, block in (
        (out.accel_bias, ref.accel_bias, ACC_BIAS),
        (out.gyro_bias, ref.gyro_bias, GYRO_BIAS),
        (out.gyro_scale_factor, ref.gyro_scale_factor, GYRO_SF),
    ):
        if block.stop <= sigma.shape[1]:
            worst = max(worst, np.max(np.abs(est - truth) / sigma[:, block]))
    return worst


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    run = ib.build_run(ib.Scenario(duration_s=HOUR, train_fraction=0.999), seed=0)
    train, _ = run.episodes()
    print(f"{HOUR:.0f} s at 100 Hz IMU, {len(train.t)} GNSS fixes at 1 Hz, paper grade")
    print("method   cov rate Hz   s per simulated hour   max change / sigma vs 100 Hz")
    for cls in (Ekf, EkfScaleFactor):
        ref_out = cls(cov_rate_hz=100.0).filter().run(train, train.t)
        for rate in (1.0, 10.0, 100.0):
            ekf = cls(cov_rate_hz=rate).filter()
            seconds, out = best_time(lambda ekf=ekf: ekf.run(train, train.t), args.repeats)
            per_hour = seconds * HOUR / (train.t[-1] - train.initial_state.t)
            change = largest_change(out, ref_out)
            default = "  (default)" if rate == Ekf().cov_rate_hz else ""
            print(f"{cls.name:8s} {rate:11.0f} {per_hour:22.2f} {change:30.1e}{default}")


if __name__ == "__main__":
    main()
