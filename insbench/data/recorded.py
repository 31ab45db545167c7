"""A recorded log as a run's input: its sensors on insbench's regular grid, its reference as
the truth, its fixes at the position epochs; or its reference route, smoothed, as the motion
a simulated IMU feels.

Times of a run start at the log's ``t_start`` (the first instant the IMU and the reference
both cover): run time 0 is that instant, as the true initial state is at t = 0 in
simulation (docs/conventions.md).
"""

import functools

import numpy as np

from ..sim.gnss import GnssFixes
from ..sim.imu import ImuData
from ..sim.trajectory import Trajectory
from .frames import mat_local_tangent, rotation, slerp
from .native import LogError, read_log

# An epoch's fix is the receiver's latest one at or before it, carried to the epoch along the
# line through it and the fix before (when those two are at most MAX_FIX_SPAN_S apart): never
# a fix from after the epoch, never one fix for two epochs, none older than MAX_FIX_AGE epochs
# (the slack lets a receiver whose fixes jitter about the epochs give one to every epoch).
MAX_FIX_SPAN_S = 1.0
MAX_FIX_AGE = 1.5
# The reference route's smoothing: a zero-phase low-pass (4th-order Butterworth, run forwards
# and backwards) at this cutoff, so the simulated IMU feels the vehicle, not the reference's
# noise, and the motion stays twice differentiable.
ROUTE_CUTOFF_HZ = 1.0
ROUTE_ROUND_TRIP_M = 0.01  # the simulator's own round-trip bound (insbench check)


@functools.lru_cache(maxsize=4)
def load(folder):
    """The checked RecordedLog of a native log folder, read once per process."""
    return read_log(folder)


def grid(log, rate_hz, duration_s=None):
    """Run times (n + 1,) s at rate_hz from 0, and the same instants on the log's time base:
    the whole span the IMU and the reference cover, or its first ``duration_s``."""
    span = log.duration_s if duration_s is None else duration_s
    if span > log.duration_s + 1e-9:
        raise LogError(
            f"duration_s = {span:g}: the log {log.info.source!r} covers {log.duration_s:.6g} s"
        )
    n = int(np.floor(span * rate_hz + 1e-9))
    t = np.arange(n + 1) / rate_hz
    return t, log.t_start + t


def _cumulative(t, t_first, values, increments):
    """Times (N + 1,) from the first interval's start t_first, and the integral (N + 1, k) of
    the interval means (or the sums of increments) up to each."""
    times = np.concatenate([[t_first], t])
    steps = values if increments else values * np.diff(times)[:, None]
    return times, np.concatenate([np.zeros((1, values.shape[1])), np.cumsum(steps, axis=0)])


def imu_on_grid(log, t_log, rate_hz):
    """The log's IMU as interval means over the grid's intervals, in body axes: sample k is the
    mean over (t_log[k-1], t_log[k]], found from the integral of the recorded samples (each a
    mean over the interval since the previous one), so jitter and short gaps are bridged
    without biasing a mean."""
    imu = log.imu
    increments = log.info.sample_convention == "increments"
    gyro_cols, accel_cols = (log.imu_columns[1:4], log.imu_columns[4:7])
    out = []
    for cols in (gyro_cols, accel_cols):
        values = np.stack([imu[c] for c in cols], axis=1)
        times, integral = _cumulative(imu["t"], log.imu_start, values, increments)
        at = np.stack([np.interp(t_log, times, integral[:, j]) for j in range(3)], axis=1)
        out.append(np.diff(at, axis=0) * rate_hz)
    body = rotation(log.info.imu_to_body)
    gyro, accel = body.apply(out[0]), body.apply(out[1])
    temperature = imu.get("temperature")
    if temperature is not None:
        temperature = np.interp(t_log[1:], imu["t"], temperature)
    return gyro, accel, temperature


def reference_on_grid(log, t_log):
    """The reference at times t_log, at the IMU (lla rad, vel_enu m/s, quat_nb): positions and
    velocities interpolated linearly, attitude by spherical linear interpolation, and the
    position moved from the reference's point to the IMU by its lever arm (run.toml's
    reference_lever_arm_m: p_imu = p_ref - C_nb r in ENU)."""
    from ..nav.earth import enu_to_lla, lla_to_enu

    ref = log.reference
    lla = np.stack(
        [
            np.interp(t_log, ref["t"], np.deg2rad(ref["lat_deg"])),
            np.interp(t_log, ref["t"], np.deg2rad(ref["lon_deg"])),
            np.interp(t_log, ref["t"], ref["height_m"]),
        ],
        axis=1,
    )
    vel = np.stack([np.interp(t_log, ref["t"], ref[c]) for c in ("vel_e", "vel_n", "vel_u")], 1)
    quat = np.stack([ref[c] for c in ("qw", "qx", "qy", "qz")], axis=1)
    quat = slerp(ref["t"], quat, t_log)
    arm = np.asarray(log.info.reference_lever_arm_m)
    if arm.any():
        origin = log.info.origin_lla
        lla = enu_to_lla(lla_to_enu(lla, origin) - rotation(quat).apply(arm), origin)
    return lla, vel, quat


def fixes_at(log, t_log, t_run, origin_lla, epoch_s):
    """GNSS fixes at the epochs t_log (run times t_run, ``epoch_s`` apart), causal: the latest
    fix at or before each epoch, unless the epoch before took it or it is older than
    MAX_FIX_AGE epochs, carried to the epoch on the line through it and the previous fix where
    those are at most MAX_FIX_SPAN_S apart. The sigma is each fix's own (the table's
    columns) or run.toml's."""
    from ..nav.earth import lla_to_enu

    gnss, info = log.gnss, log.info
    t_fix = gnss["t"]
    lla = np.stack([np.deg2rad(gnss["lat_deg"]), np.deg2rad(gnss["lon_deg"]), gnss["height_m"]], 1)
    enu = lla_to_enu(lla, origin_lla)
    tol = 1e-9 * max(1.0, abs(float(t_log[-1])))
    latest = np.searchsorted(t_fix, t_log + tol, side="right") - 1
    k = np.clip(latest, 0, len(t_fix) - 1)
    # Each fix serves one epoch at most (the first after it), and only while it is fresh.
    fresh = t_log - t_fix[k] <= MAX_FIX_AGE * epoch_s + tol
    available = (latest >= 0) & fresh & (k != np.concatenate([[-1], k[:-1]]))
    before = np.clip(k - 1, 0, None)
    span = t_fix[k] - t_fix[before]
    carried = (span > 0) & (span <= MAX_FIX_SPAN_S)
    rate = (enu[k] - enu[before]) / np.where(carried, span, np.inf)[:, None]
    at = enu[k] + rate * (t_log - t_fix[k])[:, None]
    sigma_h = gnss["sigma_h_m"][k] if "sigma_h_m" in gnss else np.full(len(k), info.gnss_sigma_h_m)
    sigma_v = gnss["sigma_v_m"][k] if "sigma_v_m" in gnss else np.full(len(k), info.gnss_sigma_v_m)
    sigma = np.stack([sigma_h, sigma_h, sigma_v], axis=1).astype(float)
    return GnssFixes(np.asarray(t_run, dtype=float), at, sigma, available)


def recorded_inputs(folder, rate_hz, step, duration_s=None):
    """A log's run on the regular grid: (traj, meas, epochs, fixes) with traj the reference at
    every grid instant (the truth the scorer reads), meas the IMU in body axes, epochs every
    ``step`` samples, the fixes at the epochs."""
    log = load(str(folder))
    t, t_log = grid(log, rate_hz, duration_s)
    lla, vel, quat = reference_on_grid(log, t_log)
    traj = Trajectory(
        t,
        lla,
        vel,
        quat,
        log.info.origin_lla,
        family="recorded",
        rate_hz=float(rate_hz),
    )
    gyro, accel, temperature = imu_on_grid(log, t_log, rate_hz)
    meas = ImuData(t[1:], gyro, accel, float(rate_hz), temperature=temperature)
    epochs = step * np.arange(1, (len(t) - 1) // step + 1)
    fixes = fixes_at(log, t_log[epochs], t[epochs], log.info.origin_lla, step / rate_hz)
    return traj, meas, epochs, fixes


def _lowpass(x, rate_hz):
    from scipy.signal import butter, sosfiltfilt

    sos = butter(4, ROUTE_CUTOFF_HZ, fs=rate_hz, output="sos")
    return sosfiltfilt(sos, x, axis=0)


def route(folder, rate_hz, duration_s=None):
    """The reference of a log as a smooth trajectory at rate_hz (run time from 0).

    ENU positions and the attitude quaternions (signs made continuous) on the grid are
    low-passed at ROUTE_CUTOFF_HZ, the quaternions normalised again (no Euler angles: a log's
    body may point its x axis up, as EuRoC's IMU does); velocity is the derivative of an
    interpolating cubic spline of the positions (C2), turned from the origin's tangent frame
    into the local level at each position, and positions the strapdown's integral of that
    velocity, so ``ideal_imu`` inverts it exactly: checked here, the mechanized ideal IMU must
    stay within ROUTE_ROUND_TRIP_M of the route.
    """
    from scipy.interpolate import CubicSpline

    from ..nav.earth import enu_to_lla, lla_to_enu
    from ..nav.strapdown import integrate_position, mechanize
    from ..sim.imu import ideal_imu

    log = load(str(folder))
    t, t_log = grid(log, rate_hz, duration_s)
    if len(t) < 4 * rate_hz / ROUTE_CUTOFF_HZ:
        raise LogError(
            f"{folder}: {t[-1]:.3g} s of route; at least {4 / ROUTE_CUTOFF_HZ:g} s "
            "are needed to smooth it"
        )
    lla, _, quat = reference_on_grid(log, t_log)
    origin = log.info.origin_lla
    enu = _lowpass(lla_to_enu(lla, origin), rate_hz)
    flips = np.cumprod(np.where(np.sum(quat[1:] * quat[:-1], axis=1) < 0, -1.0, 1.0))
    quat = _lowpass(quat * np.concatenate([[1.0], flips])[:, None], rate_hz)
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    vel_tangent = CubicSpline(t, enu, axis=0)(t, 1)
    local = mat_local_tangent(enu_to_lla(enu, origin), origin)
    vel_enu = np.einsum("nij,nj->ni", local, vel_tangent)
    positions = integrate_position(enu_to_lla(enu[:1], origin)[0], vel_enu, 1.0 / rate_hz)
    traj = Trajectory(t, positions, vel_enu, quat, origin, family="route", rate_hz=float(rate_hz))
    back = mechanize(ideal_imu(traj), traj.initial_state(), origin)
    if (error := float(np.abs(back.enu - traj.enu).max())) > ROUTE_ROUND_TRIP_M:
        raise LogError(
            f"{folder}: the route's ideal IMU mechanizes {error:.3g} m off it "
            f"(over {ROUTE_ROUND_TRIP_M} m); its motion is not smooth enough"
        )
    return traj
