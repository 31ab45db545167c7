"""The error-state EKF engine of ekf, ekf-sf, ekf-nhc and the learned filters: a loosely
coupled, closed-loop filter on GNSS position fixes.

The nominal navigation state is the library's strapdown (``mechanize_arrays``) driven by the
IMU samples with the current sensor-error estimates removed; a ``filterpy`` KalmanFilter
carries the covariance of the error state

    x = [dr (3), dv (3), psi (3), db_a (3), db_g (3) | ds_a (3), ds_g (3) | dm_a (6), dm_g (6)]

(ENU position m, velocity m/s, attitude rad, accelerometer bias m/s^2, gyro bias rad/s | the
``ekf-sf`` scale factors | and, where the grade's datasheet defines one, the off-diagonal
misalignments of both triads), every component estimate minus truth, followed by the error
states a pseudo-measurement carries (the mounting's boresight of ekf-nhc's constraint). Between
events (GNSS fixes, output epochs) the strapdown runs over the IMU chunk in numba, and
``error_transition`` accumulates the transition matrix and system noise of that chunk at
``cov_rate_hz``. A fix updates the filter and the estimated error is fed back into the nominal
state and the sensor corrections, so the error state is zero again (closed loop).
Pseudo-measurements (a motion constraint, a zero-velocity update, a learned velocity:
insbench.filters.measurements, insbench.filters.constraint) are Measurement objects that the
filter's ``aiding`` returns for a run; those due at one sample update together. The equations,
their sources and the validation are in docs/ekf.md.

The error state's layout is in insbench.filters.states, its numba kernels in
insbench.filters.dynamics. They, filterpy (a second to import: it loads scipy.stats) and the
navigation kernels are imported by the functions that run the filter, so the methods load and
instantiate without them (the command line lists every method).
"""

from dataclasses import dataclass, fields

import numpy as np

from insbench.protocol.api import Estimate
from insbench.protocol.scenario import IDEAL_START_SIGMA
from insbench.validation import InputError

from .measurements import stack_measurements
from .states import (
    ACC_BIAS,
    ACC_MIS,
    ACC_SF,
    ATT,
    GYRO_BIAS,
    GYRO_MIS,
    GYRO_SF,
    N_STATES,
    N_STATES_MIS,
    N_STATES_SF,
    OFF_DIAGONAL,
    POS,
    VEL,
    E,
    N,
    U,
)


@dataclass(frozen=True)
class FilterOutput:
    """The filter at its output epochs (after the update where a fix falls on one).

    Attributes
    ----------
    t : (K,) s
    lla, vel_enu, quat_nb : (K, 3), (K, 3), (K, 4)
        Corrected navigation state.
    accel_bias, gyro_bias : (K, 3)
        Estimated biases, m/s^2 and rad/s.
    accel_scale_factor, gyro_scale_factor : (K, 3)
        Estimated scale factors (zero for ``ekf``), fraction.
    accel_misalignment, gyro_misalignment : (K, 3, 3)
        Estimated misalignment matrices M (zero diagonal; zero unless estimated), rad.
    cov : (K, n, n)
        Error-state covariance, state order POS, VEL, ATT, ACC_BIAS, GYRO_BIAS, ACC_SF, GYRO_SF,
        ACC_MIS, GYRO_MIS (as far as n goes).
    nis : (U,)
        Normalised innovation squared y^T S^-1 y of each update (chi-square, 3 dof, if the
        filter is consistent).
    measurements : tuple of Measurement
        The pseudo-measurements it took, with what they estimated of their own states.
    """

    t: np.ndarray
    lla: np.ndarray
    vel_enu: np.ndarray
    quat_nb: np.ndarray
    accel_bias: np.ndarray
    gyro_bias: np.ndarray
    accel_scale_factor: np.ndarray
    gyro_scale_factor: np.ndarray
    accel_misalignment: np.ndarray
    gyro_misalignment: np.ndarray
    cov: np.ndarray
    nis: np.ndarray
    measurements: tuple = ()


_I3 = np.eye(3)


@dataclass
class _Sensors:
    """The filter's estimates of the IMU errors: biases b (3,) and A = I + diag(s) + M (3, 3)
    per triad, the model f~ = A f + b of insbench's error model."""

    accel_bias: np.ndarray
    gyro_bias: np.ndarray
    accel_a: np.ndarray
    gyro_a: np.ndarray

    @classmethod
    def none(cls):
        return cls(np.zeros(3), np.zeros(3), np.eye(3), np.eye(3))

    def gains(self):
        """The compensation matrices G = A^-1 of both triads."""
        return np.linalg.inv(self.accel_a), np.linalg.inv(self.gyro_a)

    def copy(self):
        return _Sensors(*(getattr(self, f.name).copy() for f in fields(self)))


class ErrorStateEkf:
    """Loosely coupled closed-loop error-state EKF: 15 states, GNSS position updates, and the
    pseudo-measurements of its aiding.

    Parameters
    ----------
    name : str
        The method it runs for, in its messages.
    cov_rate_hz : float
        Rate at which F is evaluated and the transition matrix accumulated, Hz (at most the
        IMU rate; the strapdown itself always runs at the IMU rate).
    gnss_sigma_floor_m : float
        Lower bound of the fix sigma, m, so noise-free reference positions stay well-posed.
    accel_bias_rw, gyro_bias_rw : float or None
        Bias random walk, m/s^2/sqrt(s) and rad/s/sqrt(s), a tuning knob. None takes it from
        the grade: its random walk and, for a bias instability sigma_b with correlation time
        tau, the random walk 2 sigma_b^2 / tau of the same short-term growth.
    scale_factors : bool
        Estimate the sensor-calibration states the grade's datasheet defines (``ekf-sf``).
    """

    def __init__(
        self,
        name="ekf",
        cov_rate_hz=10.0,
        gnss_sigma_floor_m=0.1,
        accel_bias_rw=None,
        gyro_bias_rw=None,
        scale_factors=False,
    ):
        self.name, self.cov_rate_hz, self.gnss_sigma_floor_m = name, cov_rate_hz, gnss_sigma_floor_m
        self.accel_bias_rw, self.gyro_bias_rw = accel_bias_rw, gyro_bias_rw
        self.scale_factors = scale_factors

    def n_states(self, grade):
        """Error states for an IMU of this grade: 15; with ``scale_factors``, 21, and 33 where
        the datasheet defines a misalignment (cross-coupling) of either triad."""
        if not self.scale_factors:
            return N_STATES
        if grade.accel.misalignment or grade.gyro.misalignment:
            return N_STATES_MIS
        return N_STATES_SF

    def noise_model(self, grade, rate_hz, n, initial_sigma=None):
        """Initial covariance P0 (n, n) and the spectral densities psd (4,) from the grade, for
        an IMU sampled at rate_hz; the navigation states' sigma (9,) is the episode's, the
        states past the sensor errors' start at zero (their measurements set them)."""

        def white(spec):
            # Quantization adds white noise of variance lsb^2 / 12 per sample.
            return spec.noise_density**2 + spec.quantization**2 / 12.0 / rate_hz

        def walk(spec, override):
            if override is not None:
                return float(override) ** 2
            return spec.random_walk**2 + 2.0 * spec.bias_instability**2 / spec.bias_corr_time_s

        psd = np.array(
            [
                white(grade.accel),
                white(grade.gyro),
                walk(grade.accel, self.accel_bias_rw),
                walk(grade.gyro, self.gyro_bias_rw),
            ]
        )
        sigma = np.zeros(n)
        # An episode without a stated sigma starts from the true state.
        nav = IDEAL_START_SIGMA if initial_sigma is None else np.asarray(initial_sigma)
        sigma[POS], sigma[VEL], sigma[ATT] = nav[0:3], nav[3:6], nav[6:9]
        sigma[ACC_BIAS] = np.hypot(grade.accel.bias, grade.accel.bias_instability)
        sigma[GYRO_BIAS] = np.hypot(grade.gyro.bias, grade.gyro.bias_instability)
        if n >= N_STATES_SF:
            sigma[ACC_SF] = grade.accel.scale_factor
            sigma[GYRO_SF] = grade.gyro.scale_factor
        if n == N_STATES_MIS:
            sigma[ACC_MIS] = grade.accel.misalignment
            sigma[GYRO_MIS] = grade.gyro.misalignment
        return np.diag(sigma**2), psd

    def run(self, episode, t_out, aiding=None):
        """The filter over episode.imu from episode.initial_state, aided by episode.fixes and
        the pseudo-measurements of ``aiding``.

        Parameters
        ----------
        episode : Episode
            Its IMU samples (the first covering the interval that starts at the initial
            state), initial state, grade (the noise model and the initial sensor-error
            sigmas), fixes and vehicle.
        t_out : (K,) s
            Output epochs, on the IMU sample grid; fixes after the last are not used.
        aiding : callable or None
            aiding(episode, last) -> the Measurements over the first ``last`` IMU samples
            (None: fixes only).

        Returns
        -------
        FilterOutput
        """
        from filterpy.kalman import KalmanFilter, update

        from insbench.nav import enu_to_lla, local_enu_offset, mechanize_arrays

        from .dynamics import error_transition

        imu, initial_state, grade = episode.imu, episode.initial_state, episode.grade
        fixes = episode.fixes
        if fixes is None:
            raise InputError(f"{self.name}: the episode has no GNSS fixes")
        ok = np.asarray(fixes.available, dtype=bool)
        fix_t = np.asarray(fixes.t, dtype=float)[ok]
        fix_lla = enu_to_lla(fixes.enu[ok], episode.origin_lla)
        dt = 1.0 / imu.rate_hz
        stride = max(1, int(round(imu.rate_hz / self.cov_rate_hz)))
        if len(imu) == 0 or abs(imu.t[0] - dt - initial_state.t) > 1e-6 * dt:
            raise InputError(
                f"{self.name}: the IMU must start at the initial state, t = {initial_state.t} s"
            )
        n_out = samples_to(imu, np.asarray(t_out, dtype=float), "output epochs")
        n_fix = samples_to(imu, fix_t[fix_t <= imu.t[-1] + 0.5 * dt], "fixes")
        fix_of = dict(zip(n_fix.tolist(), range(len(n_fix)), strict=True))
        aids = tuple(aiding(episode, n_out.max())) if aiding is not None else ()
        # The measurements' own states follow the filter's.
        n = max([self.n_states(grade), *(a.states.stop for a in aids if a.states is not None)])
        due = [frozenset(aid.samples.tolist()) for aid in aids]
        n_aid = np.unique(np.concatenate([np.zeros(0, dtype=int), *(a.samples for a in aids)]))
        events = np.union1d(np.union1d(n_out, n_fix[n_fix <= n_out.max()]), n_aid)
        is_out = np.isin(events, n_out)
        is_aid = np.isin(events, n_aid)

        p0, psd = self.noise_model(grade, imu.rate_hz, n, episode.initial_sigma)
        for aid in aids:
            if aid.states is not None:
                p0[aid.states, aid.states] = np.diag(aid.initial_sigma) ** 2
        kf = KalmanFilter(dim_x=n, dim_z=3)
        kf.P = p0
        kf.H = np.zeros((3, n))
        kf.H[:, POS] = np.eye(3)
        # Each fix with the sigma its receiver reported.
        fix_r = np.maximum(np.asarray(fixes.sigma_enu)[ok], self.gnss_sigma_floor_m) ** 2

        t = float(initial_state.t)
        lla = np.asarray(initial_state.lla, dtype=float)
        vel = np.asarray(initial_state.vel_enu, dtype=float)
        quat = np.asarray(initial_state.quat_nb, dtype=float)
        sensor = _Sensors.none()
        done = 0
        rows, nis = [], []
        for k, n_k in enumerate(events):
            if n_k > done:
                # Without calibration states A stays I, and inv(I) is I exactly.
                g_a, g_g = sensor.gains() if n >= N_STATES_SF else (_I3, _I3)
                # f_hat = A_hat^-1 (f~ - b_hat), row by row.
                accel = (imu.accel[done:n_k] - sensor.accel_bias) @ g_a.T
                gyro = (imu.gyro[done:n_k] - sensor.gyro_bias) @ g_g.T
                nav_lla, nav_vel, nav_quat = mechanize_arrays(lla, vel, quat, gyro, accel, dt)
                phi, q = error_transition(
                    nav_lla, nav_vel, nav_quat, gyro, accel, dt, stride, g_a, g_g, psd, n
                )
                kf.predict(F=phi, Q=q)
                kf.P = 0.5 * (kf.P + kf.P.T)
                t, lla, vel, quat = imu.t[n_k - 1], nav_lla[-1], nav_vel[-1], nav_quat[-1]
                done = n_k
            if n_k in fix_of:
                i = fix_of[n_k]
                kf.update(local_enu_offset(lla, fix_lla[i]), R=np.diag(fix_r[i]))
                nis.append(float(kf.y[:, 0] @ kf.SI @ kf.y[:, 0]))
                lla, vel, quat, sensor = feed_back(kf.x[:, 0], aids, lla, vel, quat, sensor)
                kf.x[:] = 0.0
            if is_aid[k]:
                parts = [
                    aid.matrices(n_k, vel, quat, n)
                    for aid, d in zip(aids, due, strict=True)
                    if n_k in d
                ]
                kf.x, kf.P = update(kf.x, kf.P, *stack_measurements(parts))
                lla, vel, quat, sensor = feed_back(kf.x[:, 0], aids, lla, vel, quat, sensor)
                kf.x[:] = 0.0
            if is_out[k]:
                rows.append((t, lla, vel, quat, sensor.copy(), kf.P.copy()))

        take = np.searchsorted(events[is_out], n_out)  # a row per requested epoch
        t_k, lla_k, vel_k, quat_k, sens_k, cov_k = (list(c) for c in zip(*rows, strict=True))

        def column(get):
            return np.array([get(sens_k[i]) for i in take])

        def split(a):  # A = I + diag(s) + M -> (s, M)
            diag = np.diagonal(a, axis1=-2, axis2=-1)
            return diag - 1.0, a - np.eye(3) - diag[..., None] * np.eye(3)

        accel_sf, accel_mis = split(column(lambda x: x.accel_a))
        gyro_sf, gyro_mis = split(column(lambda x: x.gyro_a))
        return FilterOutput(
            t=np.array(t_k)[take],
            lla=np.array(lla_k)[take],
            vel_enu=np.array(vel_k)[take],
            quat_nb=np.array(quat_k)[take],
            accel_bias=column(lambda x: x.accel_bias),
            gyro_bias=column(lambda x: x.gyro_bias),
            accel_scale_factor=accel_sf,
            gyro_scale_factor=gyro_sf,
            accel_misalignment=accel_mis,
            gyro_misalignment=gyro_mis,
            cov=np.array(cov_k)[take],
            nis=np.array(nis),
            measurements=aids,
        )


def feed_back(dx, aids, lla, vel, quat, sensor):
    """Closed-loop correction: subtract the estimated errors dx (n,) from the nominal state
    (lla, vel, quat and the sensor corrections) and from the measurements' own states.

    The attitude error is a rotation of the navigation frame, C_hat = exp([psi x]) C, so the
    correction is the quaternion of -psi applied on the left.
    """
    from insbench.nav import metres_per_radian, quat_from_rotvec, quat_mul, quat_normalize

    for aid in aids:
        aid.feed_back(dx)

    m_lat, m_lon = metres_per_radian(lla[0], lla[2])
    dr, psi = dx[POS], dx[ATT]
    d_lla = np.array([dr[N] / m_lat, dr[E] / m_lon, dr[U]])
    q = quat_mul(quat_from_rotvec(-psi[0], -psi[1], -psi[2]), tuple(quat))
    sensor = sensor.copy()
    sensor.accel_bias -= dx[ACC_BIAS]
    sensor.gyro_bias -= dx[GYRO_BIAS]
    n = len(dx)
    if n >= N_STATES_SF:
        sensor.accel_a[np.diag_indices(3)] -= dx[ACC_SF]
        sensor.gyro_a[np.diag_indices(3)] -= dx[GYRO_SF]
    if n == N_STATES_MIS:
        for k, (i, j) in enumerate(OFF_DIAGONAL):
            sensor.accel_a[i, j] -= dx[ACC_MIS][k]
            sensor.gyro_a[i, j] -= dx[GYRO_MIS][k]
    return lla - d_lla, vel - dx[VEL], np.array(quat_normalize(q)), sensor


def estimate(out, test):
    """The Estimate of a filter run at test.t: ENU positions and their 3x3 covariance
    (local-level frame, m^2); info holds the last bias (and scale-factor) estimates with
    their sigmas and the NIS."""
    from insbench.nav import lla_to_enu

    n = out.cov.shape[-1]
    sigma = np.sqrt(np.diagonal(out.cov[-1]))
    info = {
        "n_updates": int(len(out.nis)),
        "nis_mean": float(np.mean(out.nis)) if len(out.nis) else float("nan"),
        "accel_bias": out.accel_bias[-1].tolist(),
        "accel_bias_sigma": sigma[ACC_BIAS].tolist(),
        "gyro_bias": out.gyro_bias[-1].tolist(),
        "gyro_bias_sigma": sigma[GYRO_BIAS].tolist(),
    }
    if n >= N_STATES_SF:
        info |= {
            "accel_scale_factor": out.accel_scale_factor[-1].tolist(),
            "accel_scale_factor_sigma": sigma[ACC_SF].tolist(),
            "gyro_scale_factor": out.gyro_scale_factor[-1].tolist(),
            "gyro_scale_factor_sigma": sigma[GYRO_SF].tolist(),
        }
    if n == N_STATES_MIS:
        info |= {
            "accel_misalignment": out.accel_misalignment[-1].tolist(),
            "accel_misalignment_sigma": sigma[ACC_MIS].tolist(),
            "gyro_misalignment": out.gyro_misalignment[-1].tolist(),
            "gyro_misalignment_sigma": sigma[GYRO_MIS].tolist(),
        }
    return Estimate(enu=lla_to_enu(out.lla, test.origin_lla), cov=out.cov[:, POS, POS], info=info)


def samples_to(imu, t, what):
    """Number of IMU samples that carry the initial state to each time t (on the grid)."""
    dt = 1.0 / imu.rate_hz
    n = np.searchsorted(imu.t, t + 0.5 * dt)
    reached = np.where(n > 0, imu.t[np.maximum(n - 1, 0)], imu.t[0] - dt)
    if len(t) and np.max(np.abs(reached - t)) > 1e-6 * dt:
        raise InputError(f"{what}: times must be IMU sample times inside the record")
    return n


def samples_in(seconds, rate_hz):
    """IMU samples (at least one) in ``seconds`` s at ``rate_hz``."""
    return max(1, int(round(seconds * rate_hz)))


def gravity_of(episode):
    """Normal gravity at the episode's start, m/s^2."""
    from insbench.nav import normal_gravity

    lat, _, h = episode.initial_state.lla
    return float(normal_gravity(lat, h))
