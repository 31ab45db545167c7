"""ekf and ekf-sf: a loosely coupled, closed-loop error-state EKF on GNSS position fixes.

The nominal navigation state is the library's strapdown (``ib.mechanize``) driven by the IMU
samples with the current sensor-error estimates removed; a ``filterpy`` KalmanFilter carries
the covariance of the error state

    x = [dr (3), dv (3), psi (3), db_a (3), db_g (3) | ds_a (3), ds_g (3)]

(ENU position m, velocity m/s, attitude rad, accelerometer bias m/s^2, gyro bias rad/s | the
``ekf-sf`` scale factors), every component estimate minus truth. Between events (GNSS fixes,
output epochs) the strapdown runs over the IMU chunk in numba, and ``error_transition``
accumulates the transition matrix and system noise of that chunk at ``cov_rate_hz``. A fix
updates the filter and the estimated error is fed back into the nominal state and the sensor
corrections, so the error state is zero again (closed loop). The equations, their sources and
the validation are in docs/ekf.md.
"""

from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter
from numba import njit

import insbench as ib
from insbench.nav import (
    earth_rate_enu,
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

# Error-state layout (ekf uses the first 15, ekf-sf all 21).
POS, VEL, ATT = slice(0, 3), slice(3, 6), slice(6, 9)
ACC_BIAS, GYRO_BIAS = slice(9, 12), slice(12, 15)
ACC_SF, GYRO_SF = slice(15, 18), slice(18, 21)
N_STATES, N_STATES_SF = 15, 21
E, N, U = 0, 1, 2  # axes inside a block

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
def _error_dynamics(lat, h, v, c_nb, f_n, c_f, c_w, gain_a, gain_g, n):
    """System matrix F (n, n) of the error state, the linearised eqs. (1)-(4) in ENU.

    Parameters
    ----------
    lat, h : float
        Latitude rad and height m of the nominal state.
    v : (3,) ENU velocity, m/s.
    c_nb : (3, 3) attitude C_nb.
    f_n : (3,) specific force in ENU, C_nb f^b, m/s^2.
    c_f, c_w : (3, 3)
        C_nb diag(f^b) and C_nb diag(omega_ib^b): how the scale-factor errors enter.
    gain_a, gain_g : (3,)
        1 / (1 + s) of the current scale-factor estimates: d(compensated) / d(raw).
    n : int
        15 (biases) or 21 (biases and scale factors).

    Notes
    -----
    With dr = T (lla_hat - lla), T = diag((R_N + h) cos L, R_M + h, 1) over (lon, lat, h) in
    E, N, U order, C_hat = (I + [psi x]) C, and sensor errors entering the compensated
    measurements as f_hat - f = -G_a (db_a + diag(f) ds_a) + noise (likewise for the gyros):

    - position (eqs. (1), (4) perturbed): d(dr)/dt = F_rr dr + dv;
    - velocity (eq. (2)): d(dv)/dt = [v x] (2 dw_ie + dw_en) - [(2 w_ie + w_en) x] dv
      - [f^n x] psi + dg^n + C df;
    - attitude (eq. (3)): d(psi)/dt = -[w_in x] psi - dw_in + C dw_ib;

    where dw_ie, dw_en are the changes of the earth and transport rates with dr and dv. The
    change of the radii of curvature with latitude is left out (relative size e^2 of terms
    already of order v / R). Same structure as Groves (2013), ch. 14 (there in NED); derived
    here in ENU.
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
    f[VEL, ACC_BIAS] = -c_nb * gain_a  # scales column j by gain_a[j]: C G_a
    # Attitude, eq. (3).
    f[ATT, POS] = -(d_ie + d_en_r)
    f[ATT, VEL] = -d_en_v
    f[ATT, ATT] = -_skew(w_ie[0] + w_en[0], w_ie[1] + w_en[1], w_ie[2] + w_en[2])
    f[ATT, GYRO_BIAS] = -c_nb * gain_g
    if n == N_STATES_SF:
        f[VEL, ACC_SF] = -c_f * gain_a
        f[ATT, GYRO_SF] = -c_w * gain_g
    return f


@njit(cache=True)
def error_transition(lla, vel, quat, gyro, accel, dt, stride, gain_a, gain_g, psd, n):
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
    gain_a, gain_g : (3,)
        1 / (1 + s) of the scale-factor estimates.
    psd : (4,)
        Spectral densities: accelerometer and gyro white noise ((m/s^2)^2/Hz, (rad/s)^2/Hz),
        accelerometer and gyro bias random walk ((m/s^2)^2/s, (rad/s)^2/s).
    n : int
        Number of error states, 15 or 21.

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
    for j0 in range(0, m, stride):
        j1 = min(j0 + stride, m)
        k = j1 - j0
        tau = k * dt
        c_nb = np.zeros((3, 3))
        c_f = np.zeros((3, 3))
        c_w = np.zeros((3, 3))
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
            c_f += c * accel[i]
            c_w += c * gyro[i]
            v += 0.5 * (vel[i] + vel[i + 1])
            lat += 0.5 * (lla[i, 0] + lla[i + 1, 0])
            h += 0.5 * (lla[i, 2] + lla[i + 1, 2])
        c_nb, c_f, c_w, v, lat, h = c_nb / k, c_f / k, c_w / k, v / k, lat / k, h / k
        f_n = c_f.sum(axis=1)  # C diag(f) 1 = C f
        a = _error_dynamics(lat, h, v, c_nb, f_n, c_f, c_w, gain_a, gain_g, n) * tau
        phi_j = np.eye(n) + a + 0.5 * (a @ a)
        # White noise enters as C G n: its density is rotated into ENU with the attitude.
        q_c = np.zeros((n, n))
        c_a, c_g = c_nb * gain_a, c_nb * gain_g
        q_c[VEL, VEL] = psd[0] * (c_a @ c_a.T)
        q_c[ATT, ATT] = psd[1] * (c_g @ c_g.T)
        q_c[ACC_BIAS, ACC_BIAS] = psd[2] * np.eye(3)
        q_c[GYRO_BIAS, GYRO_BIAS] = psd[3] * np.eye(3)
        q_j = 0.5 * tau * (phi_j @ q_c @ phi_j.T + q_c)
        phi = phi_j @ phi
        q = phi_j @ q @ phi_j.T + q_j
    return phi, q


def local_enu_offset(lla, lla_ref):
    """ENU metres of lla relative to lla_ref in the local-level frame at lla, first order.

    Parameters
    ----------
    lla, lla_ref : (..., 3) latitude rad, longitude rad, height m.

    Returns
    -------
    (..., 3) ``T (lla - lla_ref)``, T = ((R_N + h) cos L, R_M + h, 1) on (lon, lat, h).
    """
    lla, lla_ref = np.asarray(lla, dtype=float), np.asarray(lla_ref, dtype=float)
    d = lla - lla_ref
    d_lon = np.angle(np.exp(1j * d[..., 1]))  # across the antimeridian
    m_lat, m_lon = metres_per_radian(lla[..., 0], lla[..., 2])
    return np.stack([m_lon * d_lon, m_lat * d[..., 0], d[..., 2]], axis=-1)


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
    cov : (K, n, n)
        Error-state covariance, state order POS, VEL, ATT, ACC_BIAS, GYRO_BIAS, ACC_SF, GYRO_SF.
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
    cov: np.ndarray
    nis: np.ndarray


class Ekf(ib.Method):
    """Loosely coupled closed-loop error-state EKF: 15 states, GNSS position updates.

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

    @property
    def n_states(self):
        return N_STATES_SF if self.scale_factors else N_STATES

    def fit(self, train):
        """Keep the available GNSS fixes of the training episode, as geodetic positions."""
        if train.fixes is None:
            raise ib.InputError(f"{self.name}: the training episode has no GNSS fixes")
        ok = np.asarray(train.fixes.available, dtype=bool)
        self.fix_t_ = np.asarray(train.fixes.t, dtype=float)[ok]
        self.fix_lla_ = ib.enu_to_lla(train.fixes.enu[ok], train.origin_lla)
        self.fix_var_ = np.maximum(train.fixes.sigma_enu, self.gnss_sigma_floor_m) ** 2
        return self

    def predict(self, test):
        """Run the filter from the initial state over test.imu, aiding at the stored fixes.

        Returns
        -------
        Estimate
            ENU positions at test.t and their 3x3 covariance (local-level frame, m^2); info
            holds the last bias (and scale-factor) estimates with their sigmas and the NIS.
        """
        out = self.run_filter(test.imu, test.initial_state, test.grade, test.t)
        sigma = np.sqrt(np.diagonal(out.cov[-1]))
        info = {
            "n_updates": int(len(out.nis)),
            "nis_mean": float(np.mean(out.nis)) if len(out.nis) else float("nan"),
            "accel_bias": out.accel_bias[-1].tolist(),
            "accel_bias_sigma": sigma[ACC_BIAS].tolist(),
            "gyro_bias": out.gyro_bias[-1].tolist(),
            "gyro_bias_sigma": sigma[GYRO_BIAS].tolist(),
        }
        if self.scale_factors:
            info |= {
                "accel_scale_factor": out.accel_scale_factor[-1].tolist(),
                "accel_scale_factor_sigma": sigma[ACC_SF].tolist(),
                "gyro_scale_factor": out.gyro_scale_factor[-1].tolist(),
                "gyro_scale_factor_sigma": sigma[GYRO_SF].tolist(),
            }
        return ib.Estimate(
            enu=ib.lla_to_enu(out.lla, test.origin_lla), cov=out.cov[:, POS, POS], info=info
        )

    def _noise_model(self, grade):
        """Initial covariance P0 (n, n) and the spectral densities psd (4,) from the grade."""
        rate = grade.rate_hz

        def white(spec):
            # Quantization adds white noise of variance lsb^2 / 12 per sample.
            return spec.noise_density**2 + spec.quantization**2 / 12.0 / rate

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
        sigma = np.zeros(self.n_states)
        for block, s in _INITIAL_SIGMA:
            sigma[block] = s
        sigma[ACC_BIAS] = np.hypot(grade.accel.bias, grade.accel.bias_instability)
        sigma[GYRO_BIAS] = np.hypot(grade.gyro.bias, grade.gyro.bias_instability)
        if self.scale_factors:
            sigma[ACC_SF] = grade.accel.scale_factor
            sigma[GYRO_SF] = grade.gyro.scale_factor
        return np.diag(sigma**2), psd

    def run_filter(self, imu, initial_state, grade, t_out):
        """The filter over imu from initial_state, aided by the fitted fixes.

        Parameters
        ----------
        imu : ImuData
            Measured samples, the first covering the interval that starts at initial_state.t.
        initial_state : NavState
        grade : Grade
            Source of the noise model and the initial sensor-error sigmas.
        t_out : (K,) s
            Output epochs, on the IMU sample grid; fixes after the last are not used.

        Returns
        -------
        FilterOutput
        """
        ib.check_fitted(self, "fix_t_")
        n = self.n_states
        dt = 1.0 / imu.rate_hz
        stride = max(1, int(round(imu.rate_hz / self.cov_rate_hz)))
        if len(imu) == 0 or abs(imu.t[0] - dt - initial_state.t) > 1e-6 * dt:
            raise ib.InputError(
                f"{self.name}: the IMU must start at the initial state, t = {initial_state.t} s"
            )
        n_out = self._samples_to(imu, np.asarray(t_out, dtype=float), "output epochs")
        n_fix = self._samples_to(imu, self.fix_t_[self.fix_t_ <= imu.t[-1] + 0.5 * dt], "fixes")
        fix_of = dict(zip(n_fix.tolist(), range(len(n_fix)), strict=True))
        events = np.union1d(n_out, n_fix[n_fix <= n_out.max()])
        is_out = np.isin(events, n_out)

        p0, psd = self._noise_model(grade)
        kf = KalmanFilter(dim_x=n, dim_z=3)
        kf.P = p0
        kf.H = np.zeros((3, n))
        kf.H[:, POS] = np.eye(3)
        kf.R = np.diag(self.fix_var_)

        t = float(initial_state.t)
        lla = np.asarray(initial_state.lla, dtype=float)
        vel = np.asarray(initial_state.vel_enu, dtype=float)
        quat = np.asarray(initial_state.quat_nb, dtype=float)
        sensor = np.zeros((4, 3))  # accel bias, gyro bias, accel SF, gyro SF estimates
        done = 0
        rows, nis = [], []
        for k, n_k in enumerate(events):
            if n_k > done:
                gain_a, gain_g = 1.0 / (1.0 + sensor[2]), 1.0 / (1.0 + sensor[3])
                accel = (imu.accel[done:n_k] - sensor[0]) * gain_a
                gyro = (imu.gyro[done:n_k] - sensor[1]) * gain_g
                chunk = ib.ImuData(imu.t[done:n_k], gyro, accel, imu.rate_hz)
                nav = ib.mechanize(chunk, ib.NavState(t, lla, vel, quat))
                phi, q = error_transition(
                    nav.lla, nav.vel_enu, nav.quat_nb, gyro, accel, dt, stride, gain_a, gain_g,
                    psd, n,
                )  # fmt: skip
                kf.predict(F=phi, Q=q)
                kf.P = 0.5 * (kf.P + kf.P.T)
                t, lla, vel, quat = nav.t[-1], nav.lla[-1], nav.vel_enu[-1], nav.quat_nb[-1]
                done = n_k
            if n_k in fix_of:
                kf.update(local_enu_offset(lla, self.fix_lla_[fix_of[n_k]]))
                nis.append(float(kf.y[:, 0] @ kf.SI @ kf.y[:, 0]))
                lla, vel, quat, sensor = self._feed_back(kf.x[:, 0], lla, vel, quat, sensor)
                kf.x[:] = 0.0
            if is_out[k]:
                rows.append((t, lla, vel, quat, sensor.copy(), kf.P.copy()))

        take = np.searchsorted(events[is_out], n_out)  # a row per requested epoch
        t_k, lla_k, vel_k, quat_k, sens_k, cov_k = (
            np.array(c)[take] for c in zip(*rows, strict=True)
        )
        return FilterOutput(
            t=t_k,
            lla=lla_k,
            vel_enu=vel_k,
            quat_nb=quat_k,
            accel_bias=sens_k[:, 0],
            gyro_bias=sens_k[:, 1],
            accel_scale_factor=sens_k[:, 2],
            gyro_scale_factor=sens_k[:, 3],
            cov=cov_k,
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
        sensor[0] -= dx[ACC_BIAS]
        sensor[1] -= dx[GYRO_BIAS]
        if self.scale_factors:
            sensor[2] -= dx[ACC_SF]
            sensor[3] -= dx[GYRO_SF]
        return lla - d_lla, vel - dx[VEL], np.array(quat_normalize(q)), sensor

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
    """The 21-state variant: ``ekf`` plus accelerometer and gyro scale-factor states."""

    name = "ekf-sf"
    scale_factors = True
