"""What the realistic simulation costs: ``build_run`` of a 3600 s outage run (trajectory, IMU
errors, fixes, alignment, free INS) for land and air, realistic and ideal, the trajectory
with and without a car's build or an aircraft's flight, and the GNSS errors, best of three.

    python benchmarks/realism_cost.py
"""

import dataclasses
import platform
import time

import numpy as np

import insbench as ib
from insbench.sim.gnss import GnssErrors, make_fixes
from insbench.sim.vehicle import draw_car


def best(fn, repeat=3):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main():
    print(f"{platform.processor() or platform.machine()}, numpy {np.__version__}")
    ib.build_run(ib.Scenario(protocol="outage", family="land", duration_s=900.0), 0)  # compile
    for family in ("land", "air"):
        sc = ib.Scenario(protocol="outage", family=family, grade="tactical")
        for ideal in (False, True):
            run_sc = dataclasses.replace(sc, ideal=ideal)
            s = best(lambda run_sc=run_sc: ib.build_run(run_sc, 1))
            print(f"build_run {family:<4} {'ideal' if ideal else 'realistic':<9} {s:6.2f} s")
    for family, realistic in (("land", {"car": draw_car(1)}), ("air", {"turbulence": "light"})):
        for label, kwargs in (("realistic", realistic), ("ideal", {})):
            s = best(
                lambda family=family, kwargs=kwargs: ib.make_trajectory(
                    family, 3600.0, 100.0, 1, **kwargs
                )
            )
            print(f"make_trajectory {family:<4} {label:<9} {s:6.2f} s")
    t = np.arange(1.0, 3601.0)
    errors = GnssErrors(0.47, 0.95, 1.42, 2.85, 100.0, 0.002, 20.0, miscalibrated=True)
    s = best(lambda: make_fixes(t, np.zeros((3600, 3)), 1, errors))
    print(f"make_fixes 3600 realistic fixes     {s * 1e3:6.1f} ms")


if __name__ == "__main__":
    main()
