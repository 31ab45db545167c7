"""Time the native log format on a one-hour 100 Hz log: write (the import's last step, with
every check), read back (checks and digests included), and the run's inputs on the grid.

    python benchmarks/log_io.py [--format parquet|csv]
"""

import argparse
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from insbench.data.native import LogInfo, RecordedLog, read_log, write_log
from insbench.data.recorded import load, recorded_inputs
from insbench.sim.imu import ideal_imu
from insbench.sim.trajectory import make_trajectory


def one_hour_log():
    traj = make_trajectory("land", 3600.0, 100.0, 0)
    imu = ideal_imu(traj)
    deg = np.rad2deg(traj.lla)
    ref = {"t": traj.t, "lat_deg": deg[:, 0], "lon_deg": deg[:, 1], "height_m": traj.lla[:, 2]}
    ref |= {f"vel_{a}": traj.vel_enu[:, i] for i, a in enumerate("enu")}
    ref |= {f"q{a}": traj.quat_nb[:, i] for i, a in enumerate("wxyz")}
    fix = slice(0, None, 10)
    gnss = {k: ref[k][fix] for k in ("t", "lat_deg", "lon_deg", "height_m")}
    table = {"t": imu.t} | {f"gyro_{a}": imu.gyro[:, i] for i, a in enumerate("xyz")}
    table |= {f"accel_{a}": imu.accel[:, i] for i, a in enumerate("xyz")}
    origin = [*np.rad2deg(traj.origin_lla[:2]), float(traj.origin_lla[2])]
    info = LogInfo(source="benchmark", licence="MIT", vehicle="ground", origin_lla_deg=origin)
    return RecordedLog(info, table, gnss, ref)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--format", default="parquet", choices=("parquet", "csv"))
    args = parser.parse_args()
    log = one_hour_log()
    print(f"{platform.processor() or platform.machine()}, {len(log.imu['t'])} IMU rows")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "log"
        t0 = time.perf_counter()
        write_log(log, folder, args.format)
        t1 = time.perf_counter()
        read_log(folder)
        t2 = time.perf_counter()
        recorded_inputs(folder, 100.0, 100)
        t3 = time.perf_counter()
        load.cache_clear()
        size = sum(p.stat().st_size for p in folder.iterdir()) / 2**20
    print(
        f"{args.format}: write {t1 - t0:.2f} s, read {t2 - t1:.2f} s, run inputs "
        f"{t3 - t2:.2f} s, {size:.1f} MiB"
    )


if __name__ == "__main__":
    main()
