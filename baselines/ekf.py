"""ekf, ekf-sf, ekf-nhc: a loosely coupled, closed-loop error-state EKF on GNSS position fixes.

The nominal navigation state is the library's strapdown (``ib.mechanize``) driven by the IMU
samples with the current sensor-error estimates removed; a ``filterpy`` KalmanFilter carries
the covariance of the error state

    x = [dr (3), dv (3), psi (3), db_a (3), db_g (3) | ds_a (3), ds_g (3) | dm_a (6), dm_g (6)]

(ENU position m, velocity m/s, attitude rad, accelerometer bias m/s^2, gyro bias rad/s | the
``ekf-sf`` scale factors | and, where the grade's datasheet defines one, the off-diagonal
misalignments of both triads), every component estimate minus truth. Between events (GNSS fixes,
output epochs) the strapdown runs over the IMU chunk in numba, and ``error_transition``
accumulates the transition matrix and system noise of that chunk at ``cov_rate_hz``. A fix
updates the filter and the estimated error is fed back into the nominal state and the sensor
corrections, so the error state is zero again (closed loop). The equations, their sources and
the validation are in docs/ekf.md.
"""

from dataclasses import dataclass, fields

import numpy as np
from filterpy.kalman import KalmanFilter, update
from numba import njit

import insbench as ib
from insbench.nav import (
    earth_rate_enu,
    local_enu_offset,
    mechanize_arrays,
    metres_per_radian,
    normal_gravity,
    quat_from_rotvec,
    quat_mul,
    quat_normalize,
    quat_rotate,
    radii,
    transport_rate_enu,
)
from insbench.validation import require_positive, require_range

# Error-state layout: ekf uses the first 15; ekf-sf 21, or all 33 where the grade's
# datasheet defines a misalignment.
POS, VEL, ATT = slice(0, 3), slice(3, 6), slice(6, 9)
ACC_BIAS, GYRO_BIAS = slice(9, 12), slice(12, 15)
ACC_SF, GYRO_SF = slice(15, 18), slice(18, 21)
ACC_MIS, GYRO_MIS = slice(21, 27), slice(27, 33)
N_STATES, N_STATES_SF, N_STATES_MIS = 15, 21, 33
E, N, U = 0, 1, 2  # axes inside a block
# The misalignment states: element (i, j) of the off-diagonal of M, in this order.
OFF_DIAGONAL = ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))

# The episode's initial state is the true one; these sigmas only keep P positive definite.
_INITIAL_SIGMA = ((POS, 1e-3), (VEL, 1e-4), (ATT, 1e-6))  # m, m/s, rad


@njit(cache=True)
def _skew(a0, a1, a2):
    """[a x], the cross-product matrix: [a x] b = a x b."""
    s = np.zeros((3, 3))
    s[0, 1], s[0, 2] = -a2, a1
    s[1, 0], s[1, 2] = a2, -a0
    s[2, 0], s[2, 1] = -a1, a0
    return s


@njit(cache=True)
def _dcm(q0, q1, q2, q3):
    """C_nb of the quaternion q_nb: column j is q_nb rotating the body axis e_j."""
    q = (q0, q1, q2, q3)
    c = np.empty((3, 3))
    c[:, 0] = quat_rotate(q, (1.0, 0.0, 0.0))
    c[:, 1] = quat_rotate(q, (0.0, 1.0, 0.0))
    c[:, 2] = quat_rotate(q, (0.0, 0.0, 1.0))
    return c


@njit(cache=True)
def _error_dynamics(lat, h, v, f_n, cg_a, cg_g, t_a, t_g, n):
    """System matrix F (n, n) of the error state, the linearised eqs. (1)-(4) in ENU.

    Parameters
    ----------
    lat, h : float
        Latitude rad and height m of the nominal state.
    v : (3,) ENU velocity, m/s.
    f_n : (3,) specific force in ENU, C f_hat, m/s^2.
    cg_a, cg_g : (3, 3)
        C G_a and C G_g: how a bias error of each body axis enters, G = A_hat^-1 the
        compensation matrix (A_hat = I + diag(s_hat) + M_hat).
    t_a, t_g : (3, 3, 3)
        t[:, i, j] = C G[:, i] f_j (w_j for the gyros): how the error of element (i, j) of A
        enters (the diagonal: scale factors; off it: misalignments).
    n : int
        15 (biases), 21 (and scale factors) or 33 (and misalignments).

    Notes
    -----
    With dr = T (lla_hat - lla), T = diag((R_N + h) cos L, R_M + h, 1) over (lon, lat, h) in
    E, N, U order, C_hat = (I + [psi x]) C, and the sensor model f~ = A f + b + n compensated
    as f_hat = A_hat^-1 (f~ - b_hat), the sensor errors enter as
    f_hat - f = -G (db + dA f) + G n, dA = A_hat - A = diag(ds) + dM (likewise for the gyros):

    - position (eqs. (1), (4) perturbed): d(dr)/dt = F_rr dr + dv;
    - velocity (eq. (2)): d(dv)/dt = [v x] (2 dw_ie + dw_en) - [(2 w_ie + w_en) x] dv
      - [f^n x] psi + dg^n + C df;
    - attitude (eq. (3)): d(psi)/dt = -[w_in x] psi - dw_in + C dw_ib;

    where dw_ie, dw_en are the changes of the earth and transport rates with dr and dv. The
    change of the radii of curvature with latitude is left out (relative size e^2 of terms
    already of order v / R). Same structure as Groves (2013), ch. 14 (there in NED); derived
    here in ENU. The scale-factor and cross-coupling states are Groves' (2013) sec. 14.2.7.
    """
    w_ie = earth_rate_enu(lat)
    w_en = transport_rate_enu(lat, h, v[0], v[1])
    r_m, r_n = radii(lat)
    rm, rn = r_m + h, r_n + h
    tan_lat, cos_lat = np.tan(lat), np.cos(lat)

    # d(omega_ie^n)/d(dr): through latitude only, dL = dr_N / (R_M + h).
    d_ie = np.zeros((3, 3))
    d_ie[1, 1], d_ie[2, 1] = -w_ie[2] / rm, w_ie[1] / rm
    # d(omega_en^n)/d(dr) and d(omega_en^n)/d(dv), omega_en^n = (-v_N/rm, v_E/rn, v_E tanL/rn).
    d_en_r = np.zeros((3, 3))
    d_en_r[2, 1] = v[0] / (rn * cos_lat**2 * rm)
    d_en_r[0, 2], d_en_r[1, 2], d_en_r[2, 2] = v[1] / rm**2, -v[0] / rn**2, -v[0] * tan_lat / rn**2
    d_en_v = np.zeros((3, 3))
    d_en_v[0, 1], d_en_v[1, 0], d_en_v[2, 0] = -1.0 / rm, 1.0 / rn, tan_lat / rn
    # Normal gravity is quadratic in h, so the central difference is its exact derivative.
    dgamma_dh = 0.5 * (normal_gravity(lat, h + 1.0) - normal_gravity(lat, h - 1.0))
    dgamma_dlat = (normal_gravity(lat + 1e-6, h) - normal_gravity(lat - 1e-6, h)) / 2e-6

    f = np.zeros((n, n))
    # Position: the perturbed D matrix of eq. (4) in metres.
    f_rr = np.zeros((3, 3))
    f_rr[E, E] = v[2] / rn - v[1] * tan_lat / rm
    f_rr[E, N], f_rr[E, U] = v[0] * tan_lat / rm, -v[0] / rn
    f_rr[N, N], f_rr[N, U] = v[2] / rm, -v[1] / rm
    f[POS, POS] = f_rr
    f[POS, VEL] = np.eye(3)
    # Velocity, eq. (2).
    v_x = _skew(v[0], v[1], v[2])
    f_vr = v_x @ (2.0 * d_ie + d_en_r)
    f_vr[U, N] -= dgamma_dlat / rm  # g^n = (0, 0, -gamma(L, h))
    f_vr[U, U] -= dgamma_dh
    f[VEL, POS] = f_vr
    f[VEL, VEL] = (
        -_skew(2.0 * w_ie[0] + w_en[0], 2.0 * w_ie[1] + w_en[1], 2.0 * w_ie[2] + w_en[2])
        + v_x @ d_en_v
    )
    f[VEL, ATT] = -_skew(f_n[0], f_n[1], f_n[2])
    f[VEL, ACC_BIAS] = -cg_a
    # Attitude, eq. (3).
    f[ATT, POS] = -(d_ie + d_en_r)
    f[ATT, VEL] = -d_en_v
    f[ATT, ATT] = -_skew(w_ie[0] + w_en[0], w_ie[1] + w_en[1], w_ie[2] + w_en[2])
    f[ATT, GYRO_BIAS] = -cg_g
    if n >= N_STATES_SF:
        for j in range(3):
            f[VEL, ACC_SF.start + j] = -t_a[:, j, j]
            f[ATT, GYRO_SF.start + j] = -t_g[:, j, j]
    if n == N_STATES_MIS:
        for k in range(6):
            i, j = OFF_DIAGONAL[k]
            f[VEL, ACC_MIS.start + k] = -t_a[:, i, j]
            f[ATT, GYRO_MIS.start + k] = -t_g[:, i, j]
    return f


@njit(cache=True)
def error_transition(lla, vel, quat, gyro, accel, dt, stride, g_a, g_g, psd, n):
    """Transition matrix and system noise of the error state over one mechanized chunk.

    Parameters
    ----------
    lla, vel, quat : (m + 1, 3), (m + 1, 3), (m + 1, 4)
        Nominal states of the chunk (``ib.mechanize`` output: start state, then one per sample).
    gyro, accel : (m, 3)
        The compensated IMU samples that produced them, rad/s and m/s^2.
    dt : float
        IMU sample interval, s.
    stride : int
        Samples per covariance step: F is evaluated on the means over each step.
    g_a, g_g : (3, 3)
        The compensation matrices A_hat^-1 of the current sensor-error estimates.
    psd : (4,)
        Spectral densities: accelerometer and gyro white noise ((m/s^2)^2/Hz, (rad/s)^2/Hz),
        accelerometer and gyro bias random walk ((m/s^2)^2/s, (rad/s)^2/s).
    n : int
        Number of error states, 15, 21 or 33.

    Returns
    -------
    phi, q : (n, n)
        Phi = prod_j (I + F_j tau + (F_j tau)^2 / 2), the power series of exp(F tau)
        (Groves 2013, ch. 3), and Q accumulated as Q <- Phi_j Q Phi_j^T + Q_j with
        Q_j = (Phi_j Q_c Phi_j^T + Q_c) tau / 2 (ibid., the trapezoidal system-noise form).
    """
    m = gyro.shape[0]
    phi = np.eye(n)
    q = np.zeros((n, n))
    cols_a, cols_g = np.ascontiguousarray(g_a.T), np.ascontiguousarray(g_g.T)  # G[:, i] rows
    for j0 in range(0, m, stride):
        j1 = min(j0 + stride, m)
        k = j1 - j0
        tau = k * dt
        c_nb = np.zeros((3, 3))
        cf = np.zeros((3, 3, 3))  # cf[j] = mean of C f_j
        cw = np.zeros((3, 3, 3))
        v = np.zeros(3)
        lat = h = 0.0
        for i in range(j0, j1):
            # The attitude over sample i: mean of its end points, the mechanization's
            # midpoint attitude to second order.
            c = 0.5 * (
                _dcm(quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3])
                + _dcm(quat[i + 1, 0], quat[i + 1, 1], quat[i + 1, 2], quat[i + 1, 3])
            )
            c_nb += c
            for a in range(3):
                cf[a] += c * accel[i, a]
                cw[a] += c * gyro[i, a]
            v += 0.5 * (vel[i] + vel[i + 1])
            lat += 0.5 * (lla[i, 0] + lla[i + 1, 0])
            h += 0.5 * (lla[i, 2] + lla[i + 1, 2])
        c_nb, cf, cw, v, lat, h = c_nb / k, cf / k, cw / k, v / k, lat / k, h / k
        f_n = np.zeros(3)
        t_a = np.zeros((3, 3, 3))
        t_g = np.zeros((3, 3, 3))
        for a in range(3):
            f_n += cf[a][:, a]  # C f = sum_j C e_j f_j
            for b in range(3):
                t_a[:, b, a] = cf[a] @ cols_a[b]
                t_g[:, b, a] = cw[a] @ cols_g[b]
        cg_a, cg_g = c_nb @ g_a, c_nb @ g_g
        a_j = _error_dynamics(lat, h, v, f_n, cg_a, cg_g, t_a, t_g, n) * tau
        phi_j = np.eye(n) + a_j + 0.5 * (a_j @ a_j)
        # White noise enters as C G n: its density is rotated into ENU with the attitude.
        q_c = np.zeros((n, n))
        q_c[VEL, VEL] = psd[0] * (cg_a @ cg_a.T)
        q_c[ATT, ATT] = psd[1] * (cg_g @ cg_g.T)
        q_c[ACC_BIAS, ACC_BIAS] = psd[2] * np.eye(3)
        q_c[GYRO_BIAS, GYRO_BIAS] = psd[3] * np.eye(3)
        q_j = 0.5 * tau * (phi_j @ q_c @ phi_j.T + q_c)
        phi = phi_j @ phi
        q = phi_j @ q @ phi_j.T + q_j
    return phi, q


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


class Ekf(ib.Method):
    """Loosely coupled closed-loop error-state EKF: 15 states, GNSS position updates.

    The subclass ``ekf-sf`` adds the sensor-calibration states the grade's datasheet defines.

    Parameters
    ----------
    cov_rate_hz : float
        Rate at which F is evaluated and the transition matrix accumulated, Hz (at most the
        IMU rate; the strapdown itself always runs at the IMU rate).
    gnss_sigma_floor_m : float
        Lower bound of the fix sigma, m, so noise-free reference positions stay well-posed.
    accel_bias_rw, gyro_bias_rw : float or None
        Bias random walk, m/s^2/sqrt(s) and rad/s/sqrt(s), a tuning knob. None takes it from
        the grade: its random walk and, for a bias instability sigma_b with correlation time
        tau, the random walk 2 sigma_b^2 / tau of the same short-term growth.
    """

    name = "ekf"
    scale_factors = False

    def __init__(
        self, cov_rate_hz=10.0, gnss_sigma_floor_m=0.1, accel_bias_rw=None, gyro_bias_rw=None
    ):
        self.cov_rate_hz = require_positive("cov_rate_hz", cov_rate_hz)
        self.gnss_sigma_floor_m = require_positive("gnss_sigma_floor_m", gnss_sigma_floor_m)
        for key, value in (("accel_bias_rw", accel_bias_rw), ("gyro_bias_rw", gyro_bias_rw)):
            if value is not None:
                require_range(key, value, 0.0, np.inf)
        self.accel_bias_rw = accel_bias_rw
        self.gyro_bias_rw = gyro_bias_rw

    def n_states(self, grade):
        """Error states for an IMU of this grade: 15; with ``scale_factors``, 21, and 33 where
        the datasheet defines a misalignment (cross-coupling) of either triad."""
        if not self.scale_factors:
            return N_STATES
        if grade.accel.misalignment or grade.gyro.misalignment:
            return N_STATES_MIS
        return N_STATES_SF

    def predict(self, test):
        """Run the filter from the initial state over test.imu, aided by test.fixes (none
        inside the scored span or an outage: there it coasts).

        Returns
        -------
        Estimate
            ENU positions at test.t and their 3x3 covariance (local-level frame, m^2); info
            holds the last bias (and scale-factor) estimates with their sigmas and the NIS.
        """
        out = self.run_filter(test, test.t)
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
        return ib.Estimate(
            enu=ib.lla_to_enu(out.lla, test.origin_lla), cov=out.cov[:, POS, POS], info=info
        )

    def _noise_model(self, grade, rate_hz):
        """Initial covariance P0 (n, n) and the spectral densities psd (4,) from the grade, for
        an IMU sampled at rate_hz."""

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
        n = self.n_states(grade)
        sigma = np.zeros(n)
        for block, s in _INITIAL_SIGMA:
            sigma[block] = s
        sigma[ACC_BIAS] = np.hypot(grade.accel.bias, grade.accel.bias_instability)
        sigma[GYRO_BIAS] = np.hypot(grade.gyro.bias, grade.gyro.bias_instability)
        if n >= N_STATES_SF:
            sigma[ACC_SF] = grade.accel.scale_factor
            sigma[GYRO_SF] = grade.gyro.scale_factor
        if n == N_STATES_MIS:
            sigma[ACC_MIS] = grade.accel.misalignment
            sigma[GYRO_MIS] = grade.gyro.misalignment
        return np.diag(sigma**2), psd

    def run_filter(self, episode, t_out):
        """The filter over episode.imu from episode.initial_state, aided by episode.fixes.

        Parameters
        ----------
        episode : Episode
            Its IMU samples (the first covering the interval that starts at the initial
            state), initial state, grade (the noise model and the initial sensor-error
            sigmas), fixes and vehicle.
        t_out : (K,) s
            Output epochs, on the IMU sample grid; fixes after the last are not used.

        Returns
        -------
        FilterOutput
        """
        imu, initial_state, grade = episode.imu, episode.initial_state, episode.grade
        fixes = episode.fixes
        if fixes is None:
            raise ib.InputError(f"{self.name}: the episode has no GNSS fixes")
        ok = np.asarray(fixes.available, dtype=bool)
        fix_t = np.asarray(fixes.t, dtype=float)[ok]
        fix_lla = ib.enu_to_lla(fixes.enu[ok], episode.origin_lla)
        n = self.n_states(grade)
        dt = 1.0 / imu.rate_hz
        stride = max(1, int(round(imu.rate_hz / self.cov_rate_hz)))
        if len(imu) == 0 or abs(imu.t[0] - dt - initial_state.t) > 1e-6 * dt:
            raise ib.InputError(
                f"{self.name}: the IMU must start at the initial state, t = {initial_state.t} s"
            )
        n_out = self._samples_to(imu, np.asarray(t_out, dtype=float), "output epochs")
        n_fix = self._samples_to(imu, fix_t[fix_t <= imu.t[-1] + 0.5 * dt], "fixes")
        fix_of = dict(zip(n_fix.tolist(), range(len(n_fix)), strict=True))
        n_nhc = self._constraint_samples(episode, n_out.max())
        events = np.union1d(np.union1d(n_out, n_fix[n_fix <= n_out.max()]), n_nhc)
        is_out = np.isin(events, n_out)
        is_nhc = np.isin(events, n_nhc)

        p0, psd = self._noise_model(grade, imu.rate_hz)
        kf = KalmanFilter(dim_x=n, dim_z=3)
        kf.P = p0
        kf.H = np.zeros((3, n))
        kf.H[:, POS] = np.eye(3)
        kf.R = np.diag(np.maximum(fixes.sigma_enu, self.gnss_sigma_floor_m) ** 2)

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
                kf.update(local_enu_offset(lla, fix_lla[fix_of[n_k]]))
                nis.append(float(kf.y[:, 0] @ kf.SI @ kf.y[:, 0]))
                lla, vel, quat, sensor = self._feed_back(kf.x[:, 0], lla, vel, quat, sensor)
                kf.x[:] = 0.0
            if is_nhc[k]:
                z, r, h = self._constraint(episode, n_k, vel, quat, n)
                kf.x, kf.P = update(kf.x, kf.P, z, r, h)
                lla, vel, quat, sensor = self._feed_back(kf.x[:, 0], lla, vel, quat, sensor)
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
        )

    def _feed_back(self, dx, lla, vel, quat, sensor):
        """Closed-loop correction: subtract the estimated errors from the nominal state.

        The attitude error is a rotation of the navigation frame, C_hat = exp([psi x]) C, so
        the correction is the quaternion of -psi applied on the left.
        """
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

    def _constraint_samples(self, episode, last):
        """Sample counts (up to last) at which a motion constraint or another
        pseudo-measurement updates: none for ekf."""
        return np.zeros(0, dtype=int)

    def _constraint(self, episode, n_k, vel, quat, n):
        """The pseudo-measurement after n_k IMU samples of the episode, at the nominal
        velocity vel (3,) and attitude quat (4,): its innovation z (predicted minus measured),
        covariance R and H (rows, n). Subclasses with ``_constraint_samples`` define it."""
        raise NotImplementedError

    @staticmethod
    def _samples_to(imu, t, what):
        """Number of IMU samples that carry the initial state to each time t (on the grid)."""
        dt = 1.0 / imu.rate_hz
        n = np.searchsorted(imu.t, t + 0.5 * dt)
        reached = np.where(n > 0, imu.t[np.maximum(n - 1, 0)], imu.t[0] - dt)
        if len(t) and np.max(np.abs(reached - t)) > 1e-6 * dt:
            raise ib.InputError(f"{what}: times must be IMU sample times inside the record")
        return n


class EkfScaleFactor(Ekf):
    """``ekf`` plus the sensor-calibration states of the datasheet: accelerometer and gyro
    scale factors (21 states) and, where the grade defines a misalignment, the six
    off-diagonal elements of each triad's misalignment matrix (33 states)."""

    name = "ekf-sf"
    scale_factors = True


class EkfNhc(Ekf):
    """``ekf`` plus the non-holonomic constraint of a road vehicle: its velocity has no
    lateral and no vertical component in the body frame.

    The constraint is a pseudo-measurement z = (v_y^b, v_z^b) = 0 with sigma ``nhc_sigma_mps``
    every 1 / ``nhc_rate_hz`` s, aided spans and outages alike (Dissanayake et al. 2001;
    Shin 2001; Groves 2013, sec. 15.4.1). On an aircraft it does not hold: the run is skipped.

    Parameters
    ----------
    nhc_rate_hz : float
        Rate of the constraint updates, Hz (at most the IMU rate).
    nhc_sigma_mps : float
        1-sigma of the lateral and vertical body velocity the constraint allows, m/s: what
        side slip, suspension travel and the IMU's lever arm give a real car.
    """

    name = "ekf-nhc"

    def __init__(self, cov_rate_hz=10.0, gnss_sigma_floor_m=0.1, accel_bias_rw=None,
                 gyro_bias_rw=None, nhc_rate_hz=10.0, nhc_sigma_mps=0.1):  # fmt: skip
        super().__init__(cov_rate_hz, gnss_sigma_floor_m, accel_bias_rw, gyro_bias_rw)
        self.nhc_rate_hz = require_positive("nhc_rate_hz", nhc_rate_hz)
        self.nhc_sigma_mps = require_positive("nhc_sigma_mps", nhc_sigma_mps)

    def _constraint_samples(self, episode, last):
        if episode.vehicle != "ground":
            raise ib.NotApplicable(
                f"{self.name}: the non-holonomic constraint holds for ground vehicles; this "
                f"run's vehicle is {episode.vehicle!r}"
            )
        stride = max(1, int(round(episode.imu.rate_hz / self.nhc_rate_hz)))
        return np.arange(stride, last + 1, stride)

    def _constraint(self, episode, n_k, vel, quat, n):
        # The constraint's measured value is zero lateral and vertical body velocity.
        v_b, h = body_velocity(vel, quat, n, rows=slice(1, 3))
        return v_b, np.eye(2) * self.nhc_sigma_mps**2, h


def body_velocity(vel, quat, n, rows=slice(0, 3)):
    """The nominal body-frame velocity v^b = C_bn_hat v_hat (the given rows of x forward,
    y left, z up) and its H (rows, n) in the error state. With
    C_nb_hat = (I + [psi x]) C_nb, to first order v^b_hat - v^b = C_bn (dv + [v x] psi)."""
    c_bn = _dcm(*quat).T[rows]
    h = np.zeros((len(c_bn), n))
    h[:, VEL] = c_bn
    h[:, ATT] = c_bn @ _skew(*vel)
    return c_bn @ vel, h
