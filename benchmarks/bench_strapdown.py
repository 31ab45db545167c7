"""Throughput of ``mechanize`` and ``ideal_imu`` on a 3000 s, 100 Hz trajectory.

    python benchmarks/bench_strapdown.py [--repeats 5]

Reports IMU samples per second, best of the repeats after a JIT warm-up, on one core.
"""

import argparse
import time

import numpy as np

import insbench as ib


def best_time(fn, repeats):
    fn()  # JIT warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    traj = ib.make_trajectory("land", 3000.0, 100.0, seed=0)
    imu = ib.ideal_imu(traj)
    meas = ib.corrupt(imu, "paper", seed=0)
    state = traj.initial_state()
    n = len(imu)
    t_mech = best_time(lambda: ib.mechanize(meas, state), args.repeats)
    t_inv = best_time(lambda: ib.ideal_imu(traj), args.repeats)
    t_traj = best_time(lambda: ib.make_trajectory("land", 3000.0, 100.0, seed=0), args.repeats)
    t_corrupt = best_time(lambda: ib.corrupt(imu, "paper", seed=0), args.repeats)
    print(f"samples: {n:,} (3000 s at 100 Hz)")
    print(f"mechanize:        {n / t_mech / 1e6:8.2f} M samples/s  ({t_mech * 1e3:7.1f} ms)")
    print(f"ideal_imu:        {n / t_inv / 1e6:8.2f} M samples/s  ({t_inv * 1e3:7.1f} ms)")
    print(f"make_trajectory:  {n / t_traj / 1e6:8.2f} M samples/s  ({t_traj * 1e3:7.1f} ms)")
    print(f"corrupt (paper):  {n / t_corrupt / 1e6:8.2f} M samples/s  ({t_corrupt * 1e3:7.1f} ms)")
    assert np.all(np.isfinite(ib.mechanize(meas, state).lla))


if __name__ == "__main__":
    main()
